"""``psvdata convert --shard I/N`` and ``--merge`` (disjoint shards whose merge equals one run on one machine),
``--device`` (SNE through torch on a device, here the CPU)."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest
from click.testing import CliRunner
from tinytrees import write_tiny_kitti

from psvdata.cli import main
from psvdata.convert import convert, make_config
from psvdata.errors import ConfigError, DataError
from psvdata.layout import INDEX_FILE, load_index, load_manifest

FAST = {"densify": "nearest", "test_fraction": 0.5}


@pytest.fixture(scope="module")
def kitti_tree(tmp_path_factory):
    return write_tiny_kitti(tmp_path_factory.mktemp("raw") / "kitti", n_per_cat=2)


def _frame_files(out):
    """Relative path -> sha1 of the files of a prepared folder, without the manifest and the shard folders."""
    return {p.relative_to(out).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != "manifest.json" and not p.relative_to(out).as_posix().startswith("shards/")}


def _cli(*args):
    return CliRunner().invoke(main, ["convert", "kitti", *map(str, args), "--densify", "nearest",
                                     "--test-fraction", "0.5", "--quiet"])


def test_shards_then_merge_equal_one_run(kitti_tree, tmp_path):
    config = make_config("kitti", FAST)
    whole = convert("kitti", kitti_tree, tmp_path / "whole", config, progress=False)
    out = tmp_path / "sharded"
    frames = []
    for i in (1, 2, 3):  # 4 frames in 3 shards: sizes 2, 1, 1
        res = _cli("--root", kitti_tree, "--out", out, "--shard", f"{i}/3")
        assert res.exit_code == 0, res.output
        folder = out / "shards" / f"{i:04d}-of-0003"
        assert load_manifest(folder)["status"] == "complete" and load_manifest(folder)["run"]["shard"] == [i, 3]
        frames += list(load_index(folder)["frame"])
    assert not (out / INDEX_FILE).exists()  # nothing reads the folder before the merge
    assert sorted(frames) == sorted(load_index(tmp_path / "whole")["frame"])  # disjoint and complete
    res = _cli("--root", kitti_tree, "--out", out, "--merge")
    assert res.exit_code == 0, res.output
    assert "0 frames written, 4 up to date" in res.output
    assert _frame_files(out) == _frame_files(tmp_path / "whole")
    merged, single = load_manifest(out), load_manifest(tmp_path / "whole")
    assert merged["run"]["merged_shards"] == 3 and merged["fingerprint"] == single["fingerprint"]
    assert merged["status"] == "complete" and merged["counts"] == single["counts"] == whole.counts
    # a later plain run on the merged folder finds every frame up to date
    again = convert("kitti", kitti_tree, out, config, progress=False)
    assert again.written == 0 and again.up_to_date == 4


def test_merge_refuses_missing_incomplete_or_other_parameters(kitti_tree, tmp_path):
    out = tmp_path / "p"
    config = make_config("kitti", FAST)
    with pytest.raises(DataError, match="the shard folders written by convert --shard"):
        convert("kitti", kitti_tree, out, config, merge=True, progress=False)
    convert("kitti", kitti_tree, out, config, shard=(1, 2), progress=False)
    with pytest.raises(DataError, match=r"shards 1..2 of 2.*missing \['0002-of-0002'\]"):
        convert("kitti", kitti_tree, out, config, merge=True, progress=False)
    convert("kitti", kitti_tree, out, make_config("kitti", FAST | {"split_seed": 7}), shard=(2, 2), progress=False)
    with pytest.raises(DataError, match="frames missing or converted with other parameters") as exc:
        convert("kitti", kitti_tree, out, config, merge=True, progress=False)
    assert "run the shards with the same parameters" in str(exc.value)
    assert load_manifest(out)["status"] == "failed" and not (out / INDEX_FILE).exists()
    manifest = out / "shards" / "0002-of-0002" / "manifest.json"
    manifest.write_text(json.dumps(json.loads(manifest.read_text()) | {"status": "interrupted"}))
    res = _cli("--root", kitti_tree, "--out", out, "--merge")
    assert res.exit_code == 2 and 'a shard with status "complete"' in res.output and "interrupted" in res.output
    shutil.rmtree(out / "shards" / "0002-of-0002")
    convert("kitti", kitti_tree, out, config, shard=(2, 2), progress=False)  # the same parameters: merge works
    assert convert("kitti", kitti_tree, out, config, merge=True, progress=False).up_to_date == 4


def test_bad_shard_specs(kitti_tree, tmp_path):
    for spec in ("0/2", "3/2", "1/0"):
        res = _cli("--root", kitti_tree, "--out", tmp_path / "q", "--shard", spec)
        assert res.exit_code == 2 and "expected I/N with 1 <= I <= N" in res.output, res.output
    res = _cli("--root", kitti_tree, "--out", tmp_path / "q", "--shard", "two/4")
    assert res.exit_code == 2 and "Invalid value for --shard" in res.output
    with pytest.raises(ConfigError, match="exclude each other"):
        convert("kitti", kitti_tree, tmp_path / "q", make_config("kitti", FAST), shard=(1, 2), merge=True)


def test_device_path_writes_the_same_frames(kitti_tree, tmp_path):
    """SNE through torch tensors on a device (the CPU here: the same kernel) gives the default run's files."""
    config = make_config("kitti", FAST)
    convert("kitti", kitti_tree, tmp_path / "default", config, progress=False)
    convert("kitti", kitti_tree, tmp_path / "device", config, progress=False, device="cpu")
    assert _frame_files(tmp_path / "device") == _frame_files(tmp_path / "default")
    assert load_manifest(tmp_path / "device")["run"]["device"] == "cpu"
    assert "device" not in load_manifest(tmp_path / "default")["run"]
    with pytest.raises(ConfigError, match="runs SNE in this process, expected jobs 1, got 2"):
        convert("kitti", kitti_tree, tmp_path / "x", make_config("kitti", FAST | {"jobs": 2}), device="cpu")
    res = _cli("--root", kitti_tree, "--out", tmp_path / "auto", "--device", "auto")
    assert res.exit_code == 0, res.output
    assert load_manifest(tmp_path / "auto")["run"].get("device") in (None, "cuda")
    res = _cli("--root", kitti_tree, "--out", tmp_path / "y", "--device", "bogus")
    assert res.exit_code == 2 and "--device bogus: expected a torch device" in res.output
