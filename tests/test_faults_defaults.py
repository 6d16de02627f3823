"""One source of defaults (issue 16): a command run outside the repository (no params.yaml) uses built-in
defaults equal to the repository's demo profile, params.yaml, section by section. The few documented
exceptions are listed in ``EXCEPTIONS`` with the reason."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
import yaml

from psvdata.cli.prior import DATASET_DEFAULTS as PRIOR_DATASET_DEFAULTS
from psvdata.config import build_config, to_dict
from psvdata.convert import make_config
from psvdata.prior import PriorConfig
from psvdata.synth import generator
from psvnet.evaluate import EvaluateConfig
from psvnet.planner import PlannerConfig
from psvnet.planner.run import WORLD_DEFAULTS, WORLD_SECTIONS
from psvnet.planner.world import RouteConfig
from psvnet.report.build import ReportConfig

PARAMS = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())

# (section, key) -> why the built-in default differs from the demo profile on purpose
EXCEPTIONS = {
    **{(f"synth.{d}", "jobs"): "run option (output identical for any jobs); 1 keeps library calls in-process"
       for d in PARAMS["synth"]},
    **{(f"convert.{d}", "jobs"): "run option (output identical for any jobs); 1 keeps library calls in-process"
       for d in PARAMS["convert"]},
    ("evaluate", "data_source"): "outside the repository nothing says the data are synthetic: 'unknown'",
    ("report", "data_source"): "outside the repository the metrics files say where the numbers come from",
}


def _defaults(section: str) -> dict[str, Any]:
    """The values a command uses for ``section`` when no parameters file exists."""
    kind, _, name = section.partition(".")
    if kind == "synth":
        return to_dict(generator(name)[0]())
    if kind == "convert":
        return to_dict(make_config(name))
    if kind == "prior":
        return to_dict(build_config(PriorConfig, dict(PRIOR_DATASET_DEFAULTS.get(name, {}))))
    if section.startswith("planner.route."):
        return WORLD_DEFAULTS[section.rsplit(".", 1)[1]]
    classes = {"evaluate": EvaluateConfig, "report": ReportConfig, "planner": PlannerConfig,
               "planner.route": RouteConfig}
    return to_dict(classes[section]())


def _sections() -> list[tuple[str, dict[str, Any]]]:
    out = [(f"{kind}.{name}", values) for kind in ("synth", "convert", "prior")
           for name, values in PARAMS[kind].items()]
    planner = dict(PARAMS["planner"])
    route = dict(planner.pop("route"))
    worlds = [(f"planner.route.{w}", route.pop(w)) for w in WORLD_SECTIONS]
    out += [("planner.route", route), *worlds, ("planner", planner)]
    return out + [("evaluate", PARAMS["evaluate"]), ("report", PARAMS["report"])]


@pytest.mark.parametrize(("section", "values"), _sections(), ids=[s for s, _ in _sections()])
def test_builtin_defaults_equal_params_yaml(section: str, values: dict[str, Any]) -> None:
    defaults = _defaults(section)
    differ = {k: (defaults.get(k, "<no such field>"), v) for k, v in values.items()
              if (section, k) not in EXCEPTIONS and defaults.get(k, "<no such field>") != v}
    assert differ == {}, f"{section}: built-in default vs params.yaml {differ}"
    for (where, key), _ in EXCEPTIONS.items():
        if where == section:
            assert defaults[key] != values[key], f"{section}.{key} no longer differs: drop it from EXCEPTIONS"


def test_every_config_field_is_a_dataclass_default() -> None:
    """No required field: a command without parameters file can always build its config."""
    for cls in (PriorConfig, EvaluateConfig, ReportConfig, PlannerConfig, RouteConfig):
        assert all(f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
                   for f in dataclasses.fields(cls)), cls.__name__
