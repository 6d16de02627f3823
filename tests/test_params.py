"""Both profiles (params.yaml = demo, params-paper.yaml = paper) have the same sections and keys, and
every stage's typed config accepts them: a typo in either file fails here, not hours into a run."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from psvdata.config import build_config, read_params
from psvdata.convert import make_config
from psvdata.prior import PriorConfig
from psvdata.synth import generator
from psvnet.evaluate import EvaluateConfig
from psvnet.methods import METHODS, method_class
from psvnet.planner.run import route_configs
from psvnet.planner.world import WORLDS
from psvnet.report.build import ReportConfig
from psvnet.train_config import load_train_config

ROOT = Path(__file__).resolve().parents[1]
PROFILES = [ROOT / "params.yaml", ROOT / "params-paper.yaml"]


def _keys(tree: object, prefix: str = "") -> set[str]:
    if not isinstance(tree, dict):
        return set()
    return {f"{prefix}{k}" for k in tree} | {key for k, v in tree.items() for key in _keys(v, f"{prefix}{k}.")}


def test_profiles_have_the_same_keys() -> None:
    demo, paper = (yaml.safe_load(p.read_text()) for p in PROFILES)
    assert _keys(demo) == _keys(paper)
    assert set(demo["train"]) == {"common", *METHODS}  # "off" must stay a string key (YAML 1.1 reads off as False)


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.name)
def test_every_stage_config_accepts_the_profile(profile: Path) -> None:
    params = yaml.safe_load(profile.read_text())
    for name in params["synth"]:
        config_class, _ = generator(name)
        build_config(config_class, params["synth"][name], where=f"synth.{name}")
    for name in params["raw"]:
        make_config(name, params["convert"][name])
    for name, section in params["prior"].items():
        build_config(PriorConfig, section, where=f"prior.{name}")
    for dataset in params["datasets"]:
        for method in METHODS:
            config = load_train_config(profile, {"dataset": dataset, "method": method, "labels": 0.01})
            build_config(method_class(method).Config, config.params, where=f"train.{method}")
            assert Path(config.out) == Path("runs") / dataset / method / "labels_1"
    build_config(EvaluateConfig, read_params(profile, "evaluate"), where="evaluate")
    build_config(ReportConfig, read_params(profile, "report"), where="report")
    for world in WORLDS:  # planner.route holds the plain world's keys and the outdoor / indoor overrides
        route_configs(params["planner"], world)
    assert set(params["speed"]) == {"repeats", "size", "variants"}
