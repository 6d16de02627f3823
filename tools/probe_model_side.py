#!/usr/bin/env python3
"""Re-runnable model-side fault probe (issue 28): train, evaluate, predict, info, export, plan, report, the
Python API ``psvnet.Predictor`` and interrupted runs, each fed a fault (or, as a control, valid input).

Usage (from the repository root, with the project's virtualenv)::

    OMP_NUM_THREADS=1 .venv/bin/python tools/probe_model_side.py --out evals/probes/model_side.json

It builds tiny inputs in a temporary folder (the helpers of ``tests/prepared_fixture.py`` and
``tests/tinypsv.py``: a prepared folder of 6 + 2 road frames of 48x160, its prior, a tiny PSV-Net trained by
``psvnet train`` for one epoch, an untrained OFF-Net checkpoint), then runs every probe: the CLI as
subprocesses (``psvnet ...`` / ``psvdata ...`` of this virtualenv, exit code, stderr, output folders
inspected after the run) and the API in this process. Each probe's outcome is one of

    clean         a clear error (CLI: exit code 2, one ``Error:`` line naming the file / input, no traceback;
                  API: a ValueError / DataError naming the input), or a correct result for valid input;
    traceback     a traceback, another exit code, or an error that does not name the input (obscure);
    silent_wrong  exit code 0 / a result where an error was due (or a wrong result for valid input);
    stale_output  an earlier output left beside a failed run;
    leak          a temporary or partial file left behind.

Writes ``--out`` (JSON: every probe with id, finding, command or call, expected, observed, outcome) and the
Markdown table beside it (same stem, ``.md``), each atomically. Exit code 0 when every probe is clean, 1
otherwise. ``--jobs`` probes run at once (subprocesses; default 2); ``--only`` runs the probes whose id
contains one of the given texts; ``--keep`` keeps the temporary folder.

Over the 400-line guide on purpose: a catalogue of 100 probe cases, each a few lines, read top to bottom.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the tiny-input helpers of the test suite
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from prepared_fixture import write_tiny_prepared, write_tiny_prior  # noqa: E402
from tinypsv import ground_depth  # noqa: E402

from psvdata.io import read_png, write_json, write_png  # noqa: E402
from psvdata.layout import prepared_frames  # noqa: E402

OUTCOMES = ("clean", "traceback", "silent_wrong", "stale_output", "leak")
BIN = Path(sys.executable).parent  # psvnet / psvdata of this virtualenv
SIZE = (36, 120)  # network input size of the tiny runs
PREPARED_SIZE = (48, 160)
FRAME = (75, 250)  # the API probes' frame
K = np.array([[200.0, 0.0, 125.0], [0.0, 200.0, 30.0], [0.0, 0.0, 1.0]])
TRAIN_PARAMS = ("train:\n  common: {epochs: 1, steps: null, batch_size: 3, input_size: [36, 120], val_fraction: 0.0,\n"
                "           monitor_frames: 2}\n  psv: {vertices: 8, net1_base: 4, net1_levels: 2, net2_base: 2, "
                "gcn_hidden: 8, gcn_blocks: 1}\n")
# frames are first read inside the epoch loop (no batch-norm re-estimation or monitor frames read them before)
LATE_PARAMS = TRAIN_PARAMS.replace("monitor_frames: 2}", "monitor_frames: 0, bn_frames: 0}")
INTERRUPT_EPOCHS = 30  # 2 steps per epoch: last.pt after epochs 13, 25 (the 25-step cadence) and 30


@dataclass
class Record:
    id: str
    finding: int | str  # the issue-28 finding (1-10) or "clean-already"
    kind: str  # cli | api
    call: str
    expected: str
    observed: str
    outcome: str
    seconds: float = 0.0


@dataclass
class Run:
    rc: int
    out: str  # stdout + stderr
    stdout: str = ""

    @property
    def error(self) -> str:
        lines = [ln.strip() for ln in self.out.replace("\r", "\n").splitlines()]
        return next((ln for ln in lines if ln.startswith("Error:")), "")

    def tail(self, n: int = 2) -> str:
        """The last ``n`` lines of stdout (of stderr when stdout is empty), progress bars left out."""
        text = self.stdout if self.stdout.strip() else self.out
        lines = [ln.strip() for ln in text.replace("\r", "\n").splitlines() if ln.strip()]
        return " | ".join(lines[-n:])


class Ctx:
    """The shared inputs (built once) and the temporary root every probe works under."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.prepared = write_tiny_prepared(root / "prepared", n_train=6, n_test=2, size=PREPARED_SIZE)
        self.prior = write_tiny_prior(self.prepared, root / "prior.npy")
        self.other_prior = write_tiny_prior(self.prepared, root / "other_prior.npy", seed=5, a=0.5)
        self.params = root / "train.yaml"
        self.params.write_text(TRAIN_PARAMS)
        self.late_params = root / "late.yaml"
        self.late_params.write_text(LATE_PARAMS)
        self.run_dir = root / "run"  # the tiny PSV-Net of the first probe (psvnet train)
        self.model = self.run_dir / "model.pt"
        self.off_model = root / "off.pt"
        self._lock = threading.Lock()
        self._straight: Path | None = None
        self._predictors: dict[str, Any] = {}

    def folder(self, name: str) -> Path:
        path = self.root / name
        path.mkdir(parents=True, exist_ok=True)
        return path

    def copy_prepared(self, name: str) -> Path:
        dst = self.root / name
        shutil.copytree(self.prepared, dst)
        return dst

    def copy_run(self, name: str) -> Path:
        dst = self.root / name
        shutil.copytree(self.run_dir, dst)
        return dst

    def short(self, text: str) -> str:
        return text.replace(str(self.root), "$PROBE").replace(f"{BIN}/", "")

    def predictor(self, which: str) -> Any:
        import psvnet

        with self._lock:
            if which not in self._predictors:
                path = self.model if which == "psv" else self.off_model
                self._predictors[which] = psvnet.Predictor.from_checkpoint(path)
            return self._predictors[which]

    def straight(self) -> Path:
        """The uninterrupted reference run of the interrupt probes (trained once, on first use)."""
        with self._lock:
            if self._straight is None:
                out = self.root / "straight"
                r = cli(self, ["psvnet", *self.train_args(out), "--epochs", str(INTERRUPT_EPOCHS)])
                if r.rc != 0:
                    raise RuntimeError(f"reference run failed: {r.tail(4)}")
                self._straight = out / "model.pt"
            return self._straight

    def train_args(self, out: Path, prepared: Path | None = None, params: Path | None = None) -> list[str]:
        return ["train", "--params", str(params or self.params), "--prepared", str(prepared or self.prepared),
                "--prior", str(self.prior), "--out", str(out)]


# --- running and judging ---------------------------------------------------------------------------------------

def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1",
            "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}


def _argv(args: list[str]) -> list[str]:
    return [str(BIN / args[0]), *args[1:]] if args[0] in ("psvnet", "psvdata") else args


def cli(ctx: Ctx, args: list[str], timeout: float = 240) -> Run:
    """Run ``args`` (``psvnet ...``) in the probe root; exit code and stdout + stderr."""
    try:
        p = subprocess.run(_argv(args), cwd=ctx.root, env=_env(), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        return Run(-1, f"timed out after {timeout} s: {exc.stdout or ''}{exc.stderr or ''}")
    return Run(p.returncode, p.stdout + p.stderr, p.stdout)


def start(ctx: Ctx, args: list[str], log: Path) -> subprocess.Popen:
    handle = log.open("w")
    return subprocess.Popen(_argv(args), cwd=ctx.root, env=_env(), stdout=handle, stderr=subprocess.STDOUT,
                            text=True)


def wait_for(predicate: Callable[[], bool], proc: subprocess.Popen | None, timeout: float = 180) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        if proc is not None and proc.poll() is not None:
            return predicate()
        time.sleep(0.05)
    return False


def files_under(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.exists() else []


def judge_error(ctx: Ctx, r: Run, names: Iterable[str], *, stale: Iterable[Path] = (),
                partial: Iterable[Path] = (), leak_dirs: Iterable[Path] = ()) -> tuple[str, str]:
    """Outcome of a run where an error is due: exit 2 and one Error line naming ``names``; ``stale``: earlier
    outputs that must be gone; ``partial``: outputs of this run that must not exist; ``leak_dirs``: folders that
    must hold no file (or not exist)."""
    if "Traceback" in r.out:
        last = [ln for ln in r.out.splitlines() if ln.strip()][-1:]
        return "traceback", ctx.short(f"exit {r.rc}, traceback ending {last}")
    if r.rc == 0:
        return "silent_wrong", ctx.short(f"exit 0: {r.tail()}")
    if r.rc != 2:
        return "traceback", ctx.short(f"exit {r.rc} (not the user-error code 2): {r.tail()}")
    missing = [n for n in names if n not in r.error]
    if not r.error or missing or r.out.count("Error:") != 1:
        return "traceback", ctx.short(f"exit 2, but the message does not name {missing}: {r.error or r.tail()}")
    left = [p for p in stale if p.exists()]
    if left:
        return "stale_output", ctx.short(f"exit 2 ({r.error}); earlier outputs left: {[str(p) for p in left]}")
    leaked = [p for p in partial if p.exists()] + [p for d in leak_dirs for p in files_under(d)]
    if leaked:
        return "leak", ctx.short(f"exit 2 ({r.error}); files left: {[str(p) for p in leaked]}")
    return "clean", ctx.short(f"exit 2: {r.error}")


def judge_ok(ctx: Ctx, r: Run, problems: list[str]) -> tuple[str, str]:
    """Outcome of a run on valid input: exit 0, no traceback, no ``problems`` with its outputs."""
    if "Traceback" in r.out or r.rc not in (0,):
        return ("traceback", ctx.short(f"exit {r.rc}: {r.error or r.tail()}"))
    if problems:
        return "silent_wrong", ctx.short(f"exit 0 but {'; '.join(problems)}")
    return "clean", ctx.short(f"exit 0: {r.tail(1)}")


def record(ctx: Ctx, pid: str, finding: int | str, args: list[str] | str, expected: str,
           outcome: tuple[str, str], kind: str = "cli", seconds: float = 0.0) -> Record:
    call = args if isinstance(args, str) else shlex.join(args)
    return Record(pid, finding, kind, ctx.short(call), expected, outcome[1], outcome[0], round(seconds, 2))


def cli_error(ctx: Ctx, pid: str, finding: int | str, args: list[str], expected: str, names: Iterable[str],
              **checks: Any) -> Record:
    t0 = time.monotonic()
    r = cli(ctx, args)
    return record(ctx, pid, finding, args, expected, judge_error(ctx, r, names, **checks),
                  seconds=time.monotonic() - t0)


def cli_ok(ctx: Ctx, pid: str, finding: int | str, args: list[str], expected: str,
           check: Callable[[Run], list[str]], shown: str | None = None) -> Record:
    """A run on valid input: exit 0, no traceback, and no problem that ``check`` finds in the run and its
    outputs (``shown``: the call as the table shows it, default ``args``)."""
    t0 = time.monotonic()
    r = cli(ctx, args)
    return record(ctx, pid, finding, args if shown is None else shown, expected, judge_ok(ctx, r, check(r)),
                  seconds=time.monotonic() - t0)


def api_error(ctx: Ctx, pid: str, finding: int | str, call: str, fn: Callable[[], Any], names: Iterable[str],
              expected: str = "") -> Record:
    """An API call that must raise ValueError (DataError is one) whose message holds every name."""
    names = list(names)
    t0 = time.monotonic()
    try:
        result = fn()
    except ValueError as exc:
        missing = [n for n in names if n not in str(exc)]
        outcome = ("traceback", f"{type(exc).__name__} not naming {missing}: {exc}") if missing else \
            ("clean", f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # any other type is an obscure exception for the caller
        outcome = ("traceback", f"{type(exc).__name__}: {exc}")
    else:
        outcome = ("silent_wrong", f"returned {_describe(result)}")
    return record(ctx, pid, finding, call, expected or f"ValueError naming {names}", outcome, "api",
                  time.monotonic() - t0)


def api_ok(ctx: Ctx, pid: str, finding: int | str, call: str, fn: Callable[[], list[str]], expected: str) -> Record:
    t0 = time.monotonic()
    try:
        problems = fn()
    except Exception as exc:
        outcome = ("traceback", f"{type(exc).__name__}: {exc}")
    else:
        outcome = ("silent_wrong", "; ".join(problems)) if problems else ("clean", "as expected")
    return record(ctx, pid, finding, call, expected, outcome, "api", time.monotonic() - t0)


def _describe(result: Any) -> str:
    if isinstance(result, tuple) and result and hasattr(result[0], "shape"):
        mask = np.asarray(result[0].cpu() if torch.is_tensor(result[0]) else result[0])
        return f"a mask {mask.shape} ({mask.mean():.0%} navigable)"
    return repr(result)[:200]


# --- helpers that damage copies of the inputs -----------------------------------------------------------------

def frame_file(prepared: Path, split: str, index: int, modality: str) -> Path:
    return prepared / prepared_frames(prepared, split)[index].row[modality]


def put_normals(path: Path, value: float, where: tuple[Any, ...] = (slice(None), 3, slice(4, 7))) -> None:
    normals = np.load(path)
    normals[where] = value
    np.save(path, normals)


def truncate(path: Path, keep: int = 300) -> None:
    path.write_bytes(path.read_bytes()[:keep])


def bad_label(path: Path, value: int = 7) -> None:
    label = read_png(path, mode="gray")
    label[10, :5] = value
    write_png(path, label)


def broken_checkpoint(ctx: Ctx, name: str, kind: str = "truncated") -> Path:
    path = ctx.root / name
    if kind == "truncated":
        path.write_bytes(ctx.model.read_bytes()[:4000])
    else:
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    return path


def image_folder(ctx: Ctx, name: str) -> Path:
    """A folder of the test frames' RGB PNGs with their normals/<stem>.npy partners."""
    folder = ctx.folder(name)
    for frame in prepared_frames(ctx.prepared, "test"):
        shutil.copy(ctx.prepared / frame.row["rgb"], folder / f"{frame.frame}.png")
        (folder / "normals").mkdir(exist_ok=True)
        shutil.copy(ctx.prepared / frame.row["normals"], folder / "normals" / f"{frame.frame}.npy")
    return folder


def evaluate_args(ckpt: Path, prepared: Path, out: Path, *extra: str) -> list[str]:
    return ["psvnet", "evaluate", "--checkpoint", str(ckpt), "--prepared", str(prepared), "--dataset", "kitti",
            "--out", str(out), "--no-diagnose", *extra]


def predict_args(ckpt: Path, source: Path, out: Path, *extra: str) -> list[str]:
    return ["psvnet", "predict", "--checkpoint", str(ckpt), "--input", str(source), "--out", str(out), *extra]


def state_dict(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def same_weights(a: Path, b: Path) -> bool:
    sa, sb = state_dict(a), state_dict(b)
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


PROBES: list[tuple[str, Callable[[Ctx], list[Record]]]] = []


def probe(name: str) -> Callable[[Callable[[Ctx], list[Record]]], Callable[[Ctx], list[Record]]]:
    def register(func: Callable[[Ctx], list[Record]]) -> Callable[[Ctx], list[Record]]:
        PROBES.append((name, func))
        return func
    return register


# --- setup probes (their outputs feed the others) ------------------------------------------------------------

def setup_model(ctx: Ctx) -> list[Record]:
    """psvnet train of the tiny PSV-Net every checkpoint probe uses; an untrained OFF-Net checkpoint."""
    def check(r: Run) -> list[str]:
        expected_files = ["model.pt", "last.pt", "history.csv", "config.json", "live"]
        problems = [f"no {n}" for n in expected_files if not (ctx.run_dir / n).exists()]
        return problems + (["a .lock left"] if (ctx.run_dir / ".lock").exists() else [])

    rec = cli_ok(ctx, "valid-train", "clean-already", ["psvnet", *ctx.train_args(ctx.run_dir)],
                 "exit 0; model.pt, last.pt, history.csv, config.json, live/; no .lock", check)
    if rec.outcome != "clean":
        raise RuntimeError(f"the tiny training failed: {rec.observed}")
    from psvnet.checkpoint import save_checkpoint
    from psvnet.methods import build_method

    torch.manual_seed(0)
    params = {"embed_dim": 32}
    off = build_method("off", params, (32, 96))
    save_checkpoint(ctx.off_model, {"method": "off", "method_params": params, "input_size": [32, 96], "prior": None,
                                    "train_config": {}, "dataset": "kitti", "label_fraction": 0.0, "epoch": 0,
                                    "state_dict": off.state_dict()})
    return [rec]


# --- finding 1: psvnet.Predictor input contracts -----------------------------------------------------------------

@probe("F1 predictor")
def f1_predictor(ctx: Ctx) -> list[Record]:
    psv, off = ctx.predictor("psv"), ctx.predictor("off")
    depth = ground_depth(FRAME, K)
    n = depth.size
    rgb = np.random.default_rng(0).integers(0, 256, (*FRAME, 3), dtype=np.uint8)
    out: list[Record] = []

    def bad_k(where: tuple[int, int], value: float) -> np.ndarray:
        k = K.copy()
        k[where] = value
        return k

    few_nan = np.where(np.arange(n).reshape(FRAME) % 97 == 0, np.nan, depth).astype(np.float32)
    errors: list[tuple[str, str, Callable[[], Any], list[str]]] = [
        ("F1-depth-all-zero", "P(np.zeros((75, 250)), K)", lambda: psv(np.zeros_like(depth), K),
         ["depth: expected", "all zero", "frame 0"]),
        ("F1-depth-all-nan", "P(np.full((75, 250), nan), K)", lambda: psv(np.full_like(depth, np.nan), K),
         ["depth: expected", f"{n} NaN"]),
        ("F1-depth-all-inf", "P(np.full((75, 250), inf), K)", lambda: psv(np.full_like(depth, np.inf), K),
         ["depth: expected", f"{n} infinite"]),
        ("F1-depth-negated", "P(-depth, K)", lambda: psv(-depth, K), ["depth: expected", f"{n} negative"]),
        ("F1-depth-few-nan", "P(depth with every 97th value NaN, K)", lambda: psv(few_nan, K),
         ["depth: expected", "NaN"]),
        ("F1-depth-empty-frame-of-batch", "P(np.stack([depth, zeros]), K)",
         lambda: psv(np.stack([depth, np.zeros_like(depth)]), K), ["depth: expected", "frame 1 of 2"]),
        ("F1-depth-channel-axis", "P(depth[..., None], K)", lambda: psv(depth[..., None], K),
         ["depth: expected", "(75, 250, 1)"]),
        ("F1-depth-channel-axis-torch", "P(torch depth (H, W, 1), K)",
         lambda: psv(torch.from_numpy(depth)[..., None], K), ["depth: expected", "(75, 250, 1)"]),
        ("F1-depth-5d", "P(depth[None, None, None], K)", lambda: psv(depth[None, None, None], K),
         ["depth: expected"]),
        ("F1-depth-mixed-sizes", "P([depth 75x250, depth 60x200], K)",
         lambda: psv([depth, ground_depth((60, 200), K)], K), ["depth: expected", "(75, 250), (60, 200)"]),
        ("F1-depth-empty-list", "P([], K)", lambda: psv([], K), ["depth: expected", "empty list"]),
        ("F1-K-fx-zero", "P(depth, K with fx = 0)", lambda: psv(depth, bad_k((0, 0), 0.0)), ["K: expected", "fx = 0"]),
        ("F1-K-fx-negative", "P(depth, K with fx = -200)", lambda: psv(depth, bad_k((0, 0), -200.0)),
         ["K: expected", "fx = -200"]),
        ("F1-K-fy-negative", "P(depth, K with fy = -200)", lambda: psv(depth, bad_k((1, 1), -200.0)),
         ["K: expected", "fy = -200"]),
        ("F1-K-other-image-size", "P(depth, K with cx = 600)", lambda: psv(depth, bad_k((0, 2), 600.0)),
         ["K: expected", "cx = 600"]),
        ("F1-K-nan", "P(depth, K with fx = NaN)", lambda: psv(depth, bad_k((0, 0), np.nan)),
         ["K: expected", "NaN or infinite"]),
        ("F1-K-shape", "P(depth, K[:2, :2])", lambda: psv(depth, K[:2, :2]), ["K: expected", "(2, 2)"]),
        ("F1-K-per-frame-count", "P(2 frames, 3 per-frame K)", lambda: psv(np.stack([depth, depth]), np.stack([K] * 3)),
         ["K: expected", "(3, 3, 3)"]),
        ("F1-off-depth-channel-axis", "O(depth[..., None], K, rgb)", lambda: off(depth[..., None], K, rgb),
         ["depth: expected", "(75, 250, 1)"]),
        ("F1-off-rgb-float-0-255", "O(depth, K, rgb.astype(float32))", lambda: off(depth, K, rgb.astype(np.float32)),
         ["rgb: expected", "values in [0, 255]"]),
        ("F1-off-rgb-int64", "O(depth, K, rgb.astype(int64))", lambda: off(depth, K, rgb.astype(np.int64)),
         ["rgb: expected", "int64"]),
        ("F1-off-rgb-nan", "O(depth, K, float rgb with a NaN)",
         lambda: off(depth, K, np.where(rgb == 7, np.nan, rgb / 255.0).astype(np.float32)), ["rgb: expected"]),
        ("F1-off-rgb-missing", "O(depth, K)", lambda: off(depth, K), ["rgb"]),
        ("F1-off-rgb-other-size", "O(depth, K, rgb[:60])", lambda: off(depth, K, rgb[:60]),
         ["rgb: expected", "(60, 250, 3)"]),
    ]
    for pid, call, fn, names in errors:
        out.append(api_error(ctx, pid, 1, call, fn, names))

    def single() -> list[str]:
        mask, poly = psv(depth, K)
        problems = [] if mask.shape == FRAME and mask.dtype == bool else [f"mask {mask.shape} {mask.dtype}"]
        if poly is None or poly.ndim != 2 or poly.shape[1] != 2 or not np.isfinite(poly).all():
            problems.append(f"polyline {None if poly is None else poly.shape}")
        return problems

    def as_list() -> list[str]:
        a, b = psv([depth, depth], K), psv(np.stack([depth, depth]), K)
        return [] if (a[0] == b[0]).all() and (a[1] == b[1]).all() else ["a list differs from the stacked batch"]

    def torch_b1hw() -> list[str]:
        a = psv(depth, K)
        b = psv(torch.from_numpy(depth)[None, None], torch.from_numpy(K))
        return [] if (b[0][0].numpy() == a[0]).all() else ["torch (B, 1, H, W) differs from numpy (H, W)"]

    def float_rgb() -> list[str]:
        a, b = off(depth, K, rgb), off(depth, K, rgb.astype(np.float32) / 255.0)
        return [] if (a[0] == b[0]).all() else ["float RGB in [0, 1] differs from uint8"]

    def missing_depth() -> list[str]:
        holes = depth.copy()
        holes[::3, ::5] = 0.0  # 0 = no depth: valid
        mask, _ = psv(holes, K)
        return [] if mask.shape == FRAME else [f"mask {mask.shape}"]

    def k34() -> list[str]:
        a, b = psv(depth, K), psv(depth, np.hstack([K, np.zeros((3, 1))]))
        return [] if (a[0] == b[0]).all() else ["K (3, 4) differs from K (3, 3)"]

    oks = [
        ("F1-valid-single-frame", "P(depth, K)", single, "mask (75, 250) bool, finite (T, 2) polyline"),
        ("F1-valid-list-batch", "P([depth, depth], K) vs P(np.stack(...), K)", as_list, "the same answer"),
        ("F1-valid-torch-b1hw", "P(torch (1, 1, H, W), torch K)", torch_b1hw, "the numpy answer"),
        ("F1-valid-off-float-rgb", "O(depth, K, rgb / 255.0) vs O(depth, K, rgb)", float_rgb, "the same mask"),
        ("F1-valid-missing-depth", "P(depth with zeros, K)", missing_depth, "a mask (0 = no depth is valid)"),
        ("F1-valid-K-3x4", "P(depth, [K | 0])", k34, "the answer of K (3, 3)"),
    ]
    for pid, call, fn, expected in oks:
        out.append(api_ok(ctx, pid, "clean-already", call, fn, expected))
    return out


# --- finding 2 and 6: damaged normals -------------------------------------------------------------------------

@probe("F2 F6 normals")
def damaged_normals(ctx: Ctx) -> list[Record]:
    out = []
    cases = [  # (id suffix, finding, damage, expected words)
        ("nan", 2, lambda p: put_normals(p, np.nan), ["finite normals", "NaN or infinite"]),
        ("inf", 2, lambda p: put_normals(p, np.inf), ["finite normals", "NaN or infinite"]),
        ("truncated", 6, truncate, ["a complete numpy .npy file", "truncated"]),
    ]
    for suffix, finding, damage, words in cases:
        # train: a train frame; the run folder must stay empty (nothing written)
        if suffix != "inf":  # NaN and infinite values meet the same check
            prep = ctx.copy_prepared(f"normals-{suffix}-train-prep")
            bad = frame_file(prep, "train", 4, "normals")
            damage(bad)
            run = ctx.root / f"normals-{suffix}-train-run"
            out.append(cli_error(ctx, f"F{finding}-train-{suffix}-normals", finding,
                                 ["psvnet", *ctx.train_args(run, prep)], "exit 2 naming the .npy; nothing written",
                                 [str(bad), *words], leak_dirs=[run]))
        # evaluate / predict: the second test frame (the first is scored / written before it is read)
        prep = ctx.copy_prepared(f"normals-{suffix}-prep")
        bad = frame_file(prep, "test", 1, "normals")
        damage(bad)
        ev = ctx.root / f"normals-{suffix}-eval"
        out.append(cli_error(ctx, f"F{finding}-evaluate-{suffix}-normals", finding,
                             evaluate_args(ctx.model, prep, ev / "metrics.json", "--batch-size", "1"),
                             "exit 2 naming the .npy; no metrics, CSV or example left", [str(bad), *words],
                             leak_dirs=[ev]))
        if suffix == "inf":
            continue
        pr = ctx.root / f"normals-{suffix}-pred"
        out.append(cli_error(ctx, f"F{finding}-predict-{suffix}-normals", finding,
                             predict_args(ctx.model, prep, pr, "--split", "test", "--batch", "1"),
                             "exit 2 naming the .npy; no mask, overlay or polyline left", [str(bad), *words],
                             leak_dirs=[pr]))
    # an image folder's normals/<stem>.npy partner
    for suffix, finding, damage, words in cases[:1]:
        folder = image_folder(ctx, f"images-{suffix}")
        bad = sorted((folder / "normals").glob("*.npy"))[1]
        damage(bad)
        pr = ctx.root / f"images-{suffix}-pred"
        out.append(cli_error(ctx, f"F{finding}-predict-image-folder-{suffix}-normals", finding,
                             predict_args(ctx.model, folder, pr, "--batch", "1"),
                             "exit 2 naming the .npy; nothing left in --out", [str(bad), *words], leak_dirs=[pr]))
    return out


# --- finding 3: one run folder, one run --------------------------------------------------------------------------

@probe("F3 concurrent")
def f3_concurrent(ctx: Ctx) -> list[Record]:
    out_dir = ctx.root / "concurrent"
    first_args = ["psvnet", *ctx.train_args(out_dir), "--epochs", "100000"]
    second_args = ["psvnet", *ctx.train_args(out_dir), "--epochs", "1"]
    t0 = time.monotonic()
    first = start(ctx, first_args, ctx.root / "concurrent-first.log")
    records = []
    try:
        started = wait_for(lambda: (out_dir / "config.json").is_file(), first)
        config_before = (out_dir / "config.json").read_text() if started else ""
        second = cli(ctx, second_args)
        outcome = judge_error(ctx, second, [str(out_dir / ".lock"), str(first.pid), "held by running process"])
        if outcome[0] == "clean" and (out_dir / "config.json").read_text() != config_before:
            outcome = ("stale_output", "the refused training rewrote config.json")
        if not started:
            log = (ctx.root / "concurrent-first.log").read_text()[-300:]
            outcome = ("traceback", f"the first training did not start: {log}")
        records.append(record(ctx, "F3-second-training-into-a-busy-folder", 3,
                              shlex.join(first_args) + " &  then  " + shlex.join(second_args),
                              "the second exits 2 naming OUT/.lock and the first's pid; writes nothing", outcome,
                              seconds=time.monotonic() - t0))
        t1 = time.monotonic()
        first.send_signal(signal.SIGTERM)
        first.wait(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    log = (ctx.root / "concurrent-first.log").read_text()
    left = [n for n in (".lock", "model.pt") if (out_dir / n).exists()]
    if "Traceback" in log or first.returncode != 128 + signal.SIGTERM:
        outcome = ("traceback", f"exit {first.returncode}: {log[-300:]}")
    elif left:
        outcome = ("leak", f"exit 143 but left {left}")
    else:
        outcome = ("clean", "exit 143; no .lock, no model.pt")
    records.append(record(ctx, "CA-sigterm-releases-the-lock", "clean-already", "kill -TERM <the first training>",
                          "exit 143, no traceback, .lock removed, no model.pt", outcome, seconds=time.monotonic() - t1))
    return records


@probe("F3 locks")
def f3_locks(ctx: Ctx) -> list[Record]:
    records = []
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out_dir = ctx.folder("stale-lock")
    (out_dir / ".lock").write_text(f"{dead.pid} {os.uname().nodename} 2000-01-01T00:00:00\n")
    args = ["psvnet", *ctx.train_args(out_dir)]

    def taken_over(r: Run) -> list[str]:
        problems = [] if "taking over the stale lock" in r.out and str(dead.pid) in r.out else ["no stale-lock line"]
        problems += ["a .lock left"] if (out_dir / ".lock").exists() else []
        return problems + ([] if (out_dir / "model.pt").is_file() else ["no model.pt"])

    records.append(cli_ok(ctx, "F3-stale-lock-taken-over", 3, args, "exit 0, 'taking over the stale lock', lock "
                          "released", taken_over, shown=f"echo '{dead.pid} ...' > OUT/.lock; " + shlex.join(args)))
    out_dir = ctx.folder("other-host-lock")
    (out_dir / ".lock").write_text("12345 another-host.example 2000-01-01T00:00:00\n")
    records.append(cli_error(ctx, "F3-lock-of-another-host", 3, ["psvnet", *ctx.train_args(out_dir)],
                             "exit 2: held by process 12345 on host another-host.example",
                             [str(out_dir / ".lock"), "12345", "another-host.example"],
                             partial=[out_dir / "config.json", out_dir / "model.pt"]))
    (out_dir / ".lock").unlink()  # the probe's own lock, which the refused training rightly left alone
    return records


# --- finding 4: label values outside {0, 1, 255} -----------------------------------------------------------------

@probe("F4 labels")
def f4_labels(ctx: Ctx) -> list[Record]:
    records = []
    prep = ctx.copy_prepared("label-eval-prep")
    bad = frame_file(prep, "test", 1, "label")
    bad_label(bad, 7)
    ev = ctx.root / "label-eval"
    records.append(cli_error(ctx, "F4-evaluate-label-value-7", 4,
                             evaluate_args(ctx.model, prep, ev / "metrics.json", "--batch-size", "1"),
                             "exit 2 naming the PNG and the values found; nothing written",
                             [str(bad), "found values 7 x 5"], leak_dirs=[ev]))
    prep = ctx.copy_prepared("label-train-prep")
    bad = frame_file(prep, "train", 5, "label")
    bad_label(bad, 128)
    for pid, params in (("F4-supervised-train-label-value-128", ctx.params),
                        ("F4-supervised-train-label-value-128-read-in-the-loop", ctx.late_params)):
        run = ctx.root / pid
        records.append(cli_error(ctx, pid, 4, ["psvnet", *ctx.train_args(run, prep, params), "--labels", "1"],
                                 "exit 2 naming the PNG; no config.json or live/ left", [str(bad), "found values 128"],
                                 leak_dirs=[run]))
    return records


# --- finding 5: psvnet plan --mask with a calibration of another size ---------------------------------------------

KITTI_CALIB = {  # KITTI road um_000000 (a 375x1242 camera)
    "P0": "721.5377 0 609.5593 0 0 721.5377 172.854 0 0 0 1 0",
    "P1": "721.5377 0 609.5593 -387.5744 0 721.5377 172.854 0 0 0 1 0",
    "P2": "721.5377 0 609.5593 44.85728 0 721.5377 172.854 0.2163791 0 0 1 0.002745884",
    "P3": "721.5377 0 609.5593 -337.2877 0 721.5377 172.854 2.369057 0 0 1 0.004915215",
    "R0_rect": "0.9999239 0.00983776 -0.007445048 -0.009869795 0.9999421 -0.004278459 0.007402527 0.004351614 "
               "0.9999631",
    "Tr_velo_to_cam": "0.007533745 -0.9999714 -0.000616602 -0.004069766 0.01480249 0.0007280733 -0.9998902 "
                      "-0.07631618 0.9998621 0.007523790 0.01480755 -0.2717806",
    "Tr_imu_to_velo": "0.9999976 0.0007553071 -0.002035826 -0.8086759 -0.0007854027 0.9998898 -0.01482298 "
                      "0.3195559 0.002024406 0.01482454 0.9998881 -0.7997231",
    "Tr_cam_to_road": "0.9999570839814 -0.005508724949246 -0.007452906591504 0.009610489538319 0.005425697507328 "
                      "0.9999234779341 -0.01111504746388 -1.59713440191 0.007513565886504 0.01107413060494 "
                      "0.9999104059534 0.278860629806",
}
KITTI_TXT = "".join(f"{key}: {values}\n" for key, values in KITTI_CALIB.items())


@probe("F5 plan")
def f5_plan(ctx: Ctx) -> list[Record]:
    folder = ctx.folder("plan")
    mask = np.zeros((125, 414), np.uint8)
    mask[70:, 100:300] = 255
    write_png(folder / "mask.png", mask)
    (folder / "empty.yaml").write_text("")
    big = [[481.0, 0.0, 406.0], [0.0, 481.0, 115.2], [0.0, 0.0, 1.0]]  # the camera at twice the mask's size
    write_json(folder / "big.json", {"K": big, "camera_height_m": 1.65})
    (folder / "kitti.txt").write_text(KITTI_TXT)  # KITTI's 375x1242 camera
    truncated = folder / "truncated.png"
    truncated.write_bytes((folder / "mask.png").read_bytes()[:60])

    def plan(*args: str) -> list[str]:
        return ["psvnet", "plan", "--params", str(folder / "empty.yaml"), *args]

    records = [
        cli_error(ctx, "F5-plan-calib-of-another-size", 5,
                  plan("--mask", str(folder / "mask.png"), "--calib", str(folder / "big.json"), "--out",
                       str(folder / "out-big")),
                  "exit 2 naming the calib and the 125x414 image; no --out",
                  [str(folder / "big.json"), "125x414", "cx=406"], leak_dirs=[folder / "out-big"]),
        cli_error(ctx, "F5-plan-kitti-calib-of-another-size", 5,
                  plan("--mask", str(folder / "mask.png"), "--calib", str(folder / "kitti.txt"), "--out",
                       str(folder / "out-kitti")),
                  "exit 2 naming the calib .txt", [str(folder / "kitti.txt"), "125x414"],
                  leak_dirs=[folder / "out-kitti"]),
    ]
    args = plan("--mask", str(folder / "mask.png"), "--calib", str(folder / "big.json"), "--calib-size", "250,828",
                "--out", str(folder / "out-sized"))
    records.append(cli_ok(ctx, "F5-plan-calib-size-given", 5, args, "exit 0 (--calib-size says the K fits); a plan",
                          lambda r: [] if files_under(folder / "out-sized") else ["no plan written"]))
    return records


# --- finding 7: reruns leave no stale output -----------------------------------------------------------------------

@probe("F7 evaluate reruns")
def f7_evaluate(ctx: Ctx) -> list[Record]:
    records = []
    folder = ctx.folder("rerun-eval")
    metrics = folder / "metrics.json"
    side = [metrics.with_name(f"metrics_{s}.csv") for s in ("per_image", "pr", "history")]
    ok_args = evaluate_args(ctx.model, ctx.prepared, metrics, "--examples", "1")
    def scored(r: Run) -> list[str]:
        problems = [f"no {p.name}" for p in [metrics, *side] if not p.is_file()]
        if metrics.is_file() and json.loads(metrics.read_text()).get("n_images") != 2:
            problems.append("n_images != 2")
        return problems + ([] if files_under(folder / "metrics_examples") else ["no examples"])

    records.append(cli_ok(ctx, "valid-evaluate", "clean-already", ok_args,
                          "exit 0; metrics.json (2 images), CSVs, examples", scored))
    broken = broken_checkpoint(ctx, "rerun-eval-broken.pt")
    records.append(cli_error(ctx, "F7-evaluate-rerun-unreadable-checkpoint", 7,
                             evaluate_args(broken, ctx.prepared, metrics, "--examples", "1"),
                             "exit 2 naming the checkpoint; the earlier metrics, CSVs and examples removed",
                             [str(broken), "torch cannot load"], stale=[metrics, *side, folder / "metrics_examples"]))
    examples = ctx.folder("rerun-eval-examples")
    (examples / "notes.txt").write_text("mine")
    m2 = folder / "m2.json"
    r = cli(ctx, evaluate_args(ctx.model, ctx.prepared, m2, "--examples", "2", "--examples-dir", str(examples)))
    earlier = [p for p in files_under(examples) if p.name != "notes.txt"]
    outcome = judge_error(ctx, cli(ctx, evaluate_args(broken, ctx.prepared, m2, "--examples-dir", str(examples))),
                          [str(broken)], stale=[m2, *earlier])
    if outcome[0] == "clean" and not (examples / "notes.txt").is_file():
        outcome = ("silent_wrong", "removed notes.txt, a file evaluate does not write")
    if r.rc != 0 or not earlier:
        outcome = ("traceback", f"the first evaluation failed: {r.tail()}")
    records.append(record(ctx, "F7-evaluate-rerun-examples-dir", 7,
                          shlex.join(evaluate_args(broken, ctx.prepared, m2, "--examples-dir", str(examples))),
                          "exit 2; the earlier example files in --examples-dir removed, other files kept", outcome))
    before = ctx.model.read_bytes()
    rec = cli_error(ctx, "F7-evaluate-out-is-the-checkpoint", 7, evaluate_args(ctx.model, ctx.prepared, ctx.model),
                    "exit 2 (--out is the checkpoint); checkpoint untouched", [str(ctx.model), "the checkpoint itself"])
    if rec.outcome == "clean" and (not ctx.model.is_file() or ctx.model.read_bytes() != before):
        rec.outcome, rec.observed = "silent_wrong", "the checkpoint was changed"
    records.append(rec)
    return records


@probe("F7 predict reruns")
def f7_predict(ctx: Ctx) -> list[Record]:
    records = []
    out_dir = ctx.root / "rerun-pred"
    ok_args = predict_args(ctx.model, ctx.prepared, out_dir, "--split", "test")
    def outputs() -> list[Path]:
        return [p for p in files_under(out_dir) if p.name.endswith(("_mask.png", "_overlay.png", "_polyline.json"))]

    def predicted(r: Run) -> list[str]:
        written = outputs()
        problems = [] if len(written) == 6 else [f"{len(written)} files instead of 2 x 3"]
        for mask in out_dir.glob("*_mask.png"):
            values = set(np.unique(read_png(mask, mode="gray")).tolist())
            if not values <= {0, 255} or read_png(mask, mode="gray").shape != PREPARED_SIZE:
                problems.append(f"{mask.name}: values {values}")
        return problems

    records.append(cli_ok(ctx, "valid-predict", "clean-already", ok_args,
                          "exit 0; mask (0/255, 48x160), overlay and polyline per test frame", predicted))
    written = outputs()
    (out_dir / "notes.txt").write_text("mine")
    broken = broken_checkpoint(ctx, "rerun-pred-broken.pt")
    rec = cli_error(ctx, "F7-predict-rerun-unreadable-checkpoint", 7,
                    predict_args(broken, ctx.prepared, out_dir, "--split", "test"),
                    "exit 2; the earlier masks, overlays and polylines removed; notes.txt kept",
                    [str(broken)], stale=written)
    if rec.outcome == "clean" and not (out_dir / "notes.txt").is_file():
        rec.outcome, rec.observed = "silent_wrong", "removed notes.txt, a file predict does not write"
    records.append(rec)
    cli(ctx, ok_args)
    written = outputs()
    records.append(cli_error(ctx, "F7-predict-rerun-missing-input", 7,
                             predict_args(ctx.model, ctx.root / "no-such-folder", out_dir),
                             "exit 2 naming the input; the earlier masks removed",
                             [str(ctx.root / "no-such-folder")], stale=written))
    return records


@probe("F7 train reruns")
def f7_train(ctx: Ctx) -> list[Record]:
    records = []
    run = ctx.copy_run("rerun-train-inputs")
    before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    args = ["psvnet", *ctx.train_args(run), "--prior", str(ctx.root / "no-such-prior.npy")]
    rec = cli_error(ctx, "F7-train-rerun-bad-prior-keeps-the-earlier-run", 7, args,
                    "exit 2 naming the prior; the earlier run's files unchanged", [str(ctx.root / "no-such-prior.npy")])
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    if rec.outcome == "clean" and after != before:
        rec.outcome, rec.observed = "stale_output", f"the earlier run changed: {sorted(set(before) ^ set(after))}"
    records.append(rec)
    # fails while reading a training frame inside the loop: no earlier model.pt beside a new config.json
    prep = ctx.copy_prepared("rerun-train-prep")
    bad = frame_file(prep, "train", 5, "label")
    bad_label(bad, 9)
    run = ctx.copy_run("rerun-train-late")
    old = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
    args = ["psvnet", *ctx.train_args(run, prep, ctx.late_params), "--labels", "1"]
    t0 = time.monotonic()
    r = cli(ctx, args)
    outcome = judge_error(ctx, r, [str(bad), "found values 9"])
    if outcome[0] == "clean":
        now = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
        mixed = (now.get("config.json") != old.get("config.json")) and any(
            now.get(n) == old.get(n) for n in ("model.pt", "last.pt", "history.csv") if n in now)
        if mixed:
            kept = sorted(n for n in now if n != "config.json")
            outcome = ("stale_output", f"a new config.json beside the earlier {kept}")
        elif now != old and "model.pt" in now:
            outcome = ("stale_output", "files of two runs")
    records.append(record(ctx, "F7-train-rerun-fails-in-the-loop", 7, args,
                          "exit 2 naming the PNG, before the folder is touched: never a new config.json beside the "
                          "earlier model.pt", outcome,
                          seconds=time.monotonic() - t0))
    return records


# --- finding 8: resume ----------------------------------------------------------------------------------------------

@probe("F8 resume refused")
def f8_refused(ctx: Ctx) -> list[Record]:
    records = []
    for pid, extra, words in (
        ("F8-resume-changed-prior", ["--prior", str(ctx.other_prior)], ["prior:", "the arrays differ"]),
        ("F8-resume-changed-method-params", ["--set", "vertices=12"], ["method_params"]),
    ):
        run = ctx.copy_run(pid)
        before = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
        args = ["psvnet", *ctx.train_args(run), "--resume", "--epochs", "2", *extra]
        rec = cli_error(ctx, pid, 8, args, "exit 2 naming last.pt and the change; nothing written",
                        [str(run / "last.pt"), *words])
        after = {p.name: p.read_bytes() for p in run.iterdir() if p.is_file()}
        if rec.outcome == "clean" and after != before:
            rec.outcome, rec.observed = "stale_output", "the refused resume changed the run folder"
        records.append(rec)
    run = ctx.root / "resume-nothing"
    line = f"nothing to resume in {run} (no last.pt): starting from scratch"
    records.append(cli_ok(ctx, "F8-resume-without-last-pt", 8, ["psvnet", *ctx.train_args(run), "--resume"],
                          f"exit 0 and '{ctx.short(line)}'",
                          lambda r: ([] if line in r.out else ["no 'nothing to resume' line"])
                          + ([] if (run / "model.pt").is_file() else ["no model.pt"])))
    return records


def interrupted(ctx: Ctx, name: str, sig: int) -> list[Record]:
    """Interrupt a run after its first mid-run last.pt, resume it, compare with the uninterrupted run."""
    out_dir = ctx.root / name
    args = ["psvnet", *ctx.train_args(out_dir), "--epochs", str(INTERRUPT_EPOCHS)]
    label = "kill -9" if sig == signal.SIGKILL else "kill -TERM"
    tag = "kill9" if sig == signal.SIGKILL else "sigterm"
    records: list[Record] = []
    t0 = time.monotonic()
    proc = start(ctx, args, ctx.root / f"{name}.log")
    try:
        seen = wait_for(lambda: (out_dir / "last.pt").is_file(), proc)
        running = proc.poll() is None
        proc.send_signal(sig)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    log = (ctx.root / f"{name}.log").read_text()
    epoch = torch.load(out_dir / "last.pt", weights_only=False)["epoch"] if seen else None
    if sig == signal.SIGKILL:
        if not seen or not running:
            outcome = ("silent_wrong", f"no last.pt before the end of the run (last.pt seen: {seen}, epoch {epoch})")
        else:
            outcome = ("clean", f"last.pt of epoch {epoch} of {INTERRUPT_EPOCHS} written mid-run")
        records.append(record(ctx, "F8-last-pt-written-mid-run", 8, shlex.join(args) + f"; {label} after last.pt",
                              f"last.pt after the epoch reaching 25 steps (epoch 13 of {INTERRUPT_EPOCHS})", outcome,
                              seconds=time.monotonic() - t0))
    else:
        left = [n for n in (".lock", "model.pt") if (out_dir / n).exists()]
        if "Traceback" in log or proc.returncode != 128 + signal.SIGTERM:
            outcome = ("traceback", f"exit {proc.returncode}: {log[-300:]}")
        else:
            outcome = ("leak", f"left {left}") if left else ("clean", "exit 143; no .lock, no model.pt")
        records.append(record(ctx, "CA-sigterm-mid-run", "clean-already", shlex.join(args) + f"; {label}",
                              "exit 143, no traceback, no .lock, no model.pt", outcome, seconds=time.monotonic() - t0))
    if not seen or not running:
        return records
    leftover = out_dir / ".last.pt.abc123.pt.tmp"  # what a kill -9 during a checkpoint write leaves
    if sig == signal.SIGKILL:
        leftover.write_bytes(b"\0" * 1000)
    resume_args = [*args, "--resume"]
    t1 = time.monotonic()
    r = cli(ctx, resume_args)
    resumed_ok = r.rc == 0 and "Traceback" not in r.out
    problems = [] if f"resuming psv from {out_dir / 'last.pt'} after epoch {epoch}" in r.out else ["no resume line"]
    if sig == signal.SIGKILL and "taking over the stale lock" not in r.out:
        problems.append("the kill -9's lock was not taken over")
    straight = ctx.straight()
    if resumed_ok and not same_weights(out_dir / "model.pt", straight):
        problems.append("weights differ from the uninterrupted run")
    records.append(record(ctx, f"CA-{tag}-then-resume-identical-weights", "clean-already", resume_args,
                          "exit 0, 'resuming ... after epoch N', model.pt equal to the uninterrupted run's",
                          judge_ok(ctx, r, problems), seconds=time.monotonic() - t1))
    if sig == signal.SIGKILL:
        outcome = ("leak", f"{leftover.name} left") if leftover.exists() else ("clean", "the leftover .tmp removed")
        if not resumed_ok:
            outcome = ("traceback", f"exit {r.rc}: {r.tail()}")
        records.append(record(ctx, "F8-kill9-leftover-tmp-removed", 8, f"touch OUT/{leftover.name}; "
                              + shlex.join(resume_args), "the leftover .tmp removed (logged)", outcome))
        tsv = out_dir / "live" / "plots" / "metrics" / "train" / "loss.tsv"
        rows = list(csv.DictReader(tsv.open(), delimiter="\t")) if tsv.is_file() else []
        steps = [int(row["step"]) for row in rows]
        if not resumed_ok or not steps:
            outcome = ("traceback", f"no dvclive curve ({tsv.name}): exit {r.rc}")
        elif steps != sorted(set(steps)):
            outcome = ("silent_wrong", f"duplicated dvclive points: {steps}")
        else:
            outcome = ("clean", f"{len(steps)} points, steps strictly increasing")
        records.append(record(ctx, "F8-dvclive-no-duplicate-after-resume", 8,
                              "read OUT/live/plots/metrics/train/loss.tsv",
                              f"one point per epoch ({INTERRUPT_EPOCHS}), none twice", outcome))
    return records


@probe("F8 kill -9")
def f8_kill(ctx: Ctx) -> list[Record]:
    return interrupted(ctx, "kill9", signal.SIGKILL)


@probe("CA sigterm")
def ca_sigterm(ctx: Ctx) -> list[Record]:
    return interrupted(ctx, "sigterm", signal.SIGTERM)


# --- finding 9: psvnet report --------------------------------------------------------------------------------------

def _metrics(**changes: Any) -> dict:
    record_ = {"schema": "psvnet.metrics/1", "method": "psv", "train_dataset": "kitti", "test_dataset": "kitti",
               "label_fraction": 0.0, "head": "net2", "fit": "resize", "n_images": 1,
               "per_image": {"iou": {"mean": 0.5, "std": 0.0}}, "pooled": {"iou": 0.5}}
    return {k: v for k, v in {**record_, **changes}.items() if v is not None}


@probe("F9 report")
def f9_report(ctx: Ctx) -> list[Record]:
    records = []
    for missing in ("method", "per_image"):
        runs = ctx.folder(f"report-no-{missing}")
        write_json(runs / "a" / "metrics.json", _metrics())
        write_json(runs / "b" / "metrics.json", _metrics(**{missing: None}, test_dataset="orfd"))
        reports = ctx.root / f"report-no-{missing}-out"
        records.append(cli_error(ctx, f"F9-report-metrics-without-{missing}", 9,
                                 ["psvnet", "report", "--runs", str(runs), "--out", str(reports)],
                                 f"exit 2 naming b/metrics.json and '{missing}'; no reports",
                                 [str(runs / "b" / "metrics.json"), f"no {missing}"], leak_dirs=[reports]))
    records.append(cli_error(ctx, "F9-report-missing-runs", 9,
                             ["psvnet", "report", "--runs", str(ctx.root / "no-runs"), "--out",
                              str(ctx.root / "report-none-out")],
                             "exit 2 naming the path", [str(ctx.root / "no-runs"), "no such path"],
                             leak_dirs=[ctx.root / "report-none-out"]))
    return records


# --- finding 10: a directory as --checkpoint ---------------------------------------------------------------------

@probe("F10 directory")
def f10_directory(ctx: Ctx) -> list[Record]:
    run = ctx.run_dir
    hint = f"pass {run / 'model.pt'}"
    found = [str(run), "found a directory", hint]
    out = {name: ctx.root / f"dir-{name}" for name in ("eval", "pred", "onnx", "kitti", "plan")}
    cases = [
        ("F10-info-directory", ["psvnet", "info", str(run)], found, None),
        ("F10-evaluate-directory", evaluate_args(run, ctx.prepared, out["eval"] / "m.json"), found, out["eval"]),
        ("F10-predict-directory", predict_args(run, ctx.prepared, out["pred"]), found, out["pred"]),
        ("F10-export-onnx-directory", ["psvnet", "export", "onnx", "--checkpoint", str(run), "--out",
                                       str(out["onnx"] / "e2.onnx")], found, out["onnx"]),
        ("F10-export-kitti-directory", ["psvnet", "export", "kitti-benchmark", "--checkpoint", str(run), "--root",
                                        str(ctx.prepared), "--out", str(out["kitti"])], found, out["kitti"]),
        ("F10-plan-checkpoint-directory", ["psvnet", "plan", "--checkpoint", str(run), "--input", str(ctx.prepared),
                                           "--out", str(out["plan"])], [str(run), "directory"], out["plan"]),
    ]
    return [cli_error(ctx, pid, 10, args, "exit 2: found a directory (pass DIR/model.pt)", names,
                      leak_dirs=[] if folder is None else [folder])
            for pid, args, names, folder in cases]


# --- clean already: checkpoints, options, indexes, files -----------------------------------------------------------

@probe("CA checkpoints")
def ca_checkpoints(ctx: Ctx) -> list[Record]:
    records = []
    for kind in ("truncated", "random"):
        ckpt = broken_checkpoint(ctx, f"{kind}.pt", kind)
        words = [str(ckpt), "torch cannot load"]
        cases = [(f"CA-{kind}-checkpoint-info", ["psvnet", "info", str(ckpt)], [])]
        if kind == "truncated":
            cases += [
                (f"CA-{kind}-checkpoint-evaluate",
                 evaluate_args(ckpt, ctx.prepared, ctx.root / "trunc-eval" / "m.json"), [ctx.root / "trunc-eval"]),
                (f"CA-{kind}-checkpoint-predict", predict_args(ckpt, ctx.prepared, ctx.root / "trunc-pred"),
                 [ctx.root / "trunc-pred"]),
            ]
        else:
            cases.append((f"CA-{kind}-checkpoint-export-onnx", ["psvnet", "export", "onnx", "--checkpoint", str(ckpt),
                                                              "--out", str(ctx.root / "random-onnx" / "e2.onnx")],
                          [ctx.root / "random-onnx"]))
        for pid, args, dirs in cases:
            records.append(cli_error(ctx, pid, "clean-already", args, "exit 2 naming the checkpoint", words,
                                     leak_dirs=dirs))
    missing = ctx.root / "no-such.pt"
    records.append(cli_error(ctx, "CA-missing-checkpoint-evaluate", "clean-already",
                             evaluate_args(missing, ctx.prepared, ctx.root / "missing-eval" / "m.json"),
                             "exit 2: no such file", [str(missing), "no such file"],
                             leak_dirs=[ctx.root / "missing-eval"]))
    records.append(cli_error(ctx, "CA-wrong-method", "clean-already",
                             predict_args(ctx.model, ctx.prepared, ctx.root / "method-pred", "--method", "sne"),
                             "exit 2: a checkpoint of method 'sne', found method 'psv'",
                             [str(ctx.model), "'sne'", "'psv'"], leak_dirs=[ctx.root / "method-pred"]))
    records.append(cli_error(ctx, "CA-evaluate-unknown-head", "clean-already",
                             evaluate_args(ctx.model, ctx.prepared, ctx.root / "head-eval" / "m.json", "--head",
                                           "net3"),
                             "exit 2 naming the heads", [str(ctx.model), "net3", "net2"],
                             leak_dirs=[ctx.root / "head-eval"]))
    records.append(cli_error(ctx, "CA-evaluate-other-dataset", "clean-already",
                             ["psvnet", "evaluate", "--checkpoint", str(ctx.model), "--prepared", str(ctx.prepared),
                              "--dataset", "orfd", "--out", str(ctx.root / "ds-eval" / "m.json")],
                             "exit 2 naming manifest.json", [str(ctx.prepared / "manifest.json"), "'orfd'"],
                             leak_dirs=[ctx.root / "ds-eval"]))
    records.append(cli_ok(ctx, "valid-info", "clean-already", ["psvnet", "info", str(ctx.model)],
                          "exit 0; method psv, input [36, 120]",
                          lambda r: [] if "method        psv" in r.out and "input [36, 120]" in r.out
                          else ["info lacks method / input size"]))
    return records


@probe("CA options")
def ca_options(ctx: Ctx) -> list[Record]:
    records = []
    for pid, value in (("CA-train-labels-2", "2"),):
        run = ctx.root / pid
        records.append(cli_error(ctx, pid, "clean-already", ["psvnet", *ctx.train_args(run), "--labels", value],
                                 "exit 2 naming --labels", ["labels"], leak_dirs=[run]))
    return records


@probe("CA prepared")
def ca_prepared(ctx: Ctx) -> list[Record]:
    records = []
    empty = ctx.copy_prepared("empty-index")
    index = empty / "index.csv"
    index.write_text(index.read_text().splitlines()[0] + "\n")
    for pid, args, dirs in (
        ("CA-empty-index-train", ["psvnet", *ctx.train_args(ctx.root / "empty-train", empty)],
         [ctx.root / "empty-train"]),
        ("CA-empty-index-evaluate", evaluate_args(ctx.model, empty, ctx.root / "empty-eval" / "m.json"),
         [ctx.root / "empty-eval"]),
        ("CA-empty-index-predict", predict_args(ctx.model, empty, ctx.root / "empty-pred"), [ctx.root / "empty-pred"]),
    ):
        records.append(cli_error(ctx, pid, "clean-already", args, "exit 2 naming index.csv", [str(index)],
                                 leak_dirs=dirs))
    absent = ctx.root / "no-prepared"
    records.append(cli_error(ctx, "CA-missing-prepared-train", "clean-already",
                             ["psvnet", *ctx.train_args(ctx.root / "absent-train", absent)],
                             "exit 2 naming the folder's index.csv", [str(absent / "index.csv")],
                             leak_dirs=[ctx.root / "absent-train"]))
    prep = ctx.copy_prepared("missing-rgb")
    gone = frame_file(prep, "test", 1, "rgb")
    gone.unlink()
    records.append(cli_error(ctx, "CA-missing-rgb-evaluate", "clean-already",
                             evaluate_args(ctx.model, prep, ctx.root / "missing-rgb-eval" / "m.json"),
                             "exit 2 naming the PNG", [str(gone), "no such file"],
                             leak_dirs=[ctx.root / "missing-rgb-eval"]))
    prep = ctx.copy_prepared("missing-normals")
    gone = frame_file(prep, "test", 0, "normals")
    gone.unlink()
    records.append(cli_error(ctx, "CA-missing-normals-predict", "clean-already",
                             predict_args(ctx.model, prep, ctx.root / "missing-normals-pred", "--split", "test"),
                             "exit 2 naming the .npy", [str(gone), "no such file"],
                             leak_dirs=[ctx.root / "missing-normals-pred"]))
    prep = ctx.copy_prepared("missing-label")
    gone = frame_file(prep, "test", 1, "label")
    gone.unlink()
    records.append(cli_error(ctx, "CA-missing-label-evaluate", "clean-already",
                             evaluate_args(ctx.model, prep, ctx.root / "missing-label-eval" / "m.json"),
                             "exit 2 naming the label PNG", [str(gone)], leak_dirs=[ctx.root / "missing-label-eval"]))
    prep = ctx.copy_prepared("shape-normals")
    for split, i in (("test", 1), ("train", 2)):
        path = frame_file(prep, split, i, "normals")
        np.save(path, np.load(path)[:, :40])
    shape_test, shape_train = frame_file(prep, "test", 1, "normals"), frame_file(prep, "train", 2, "normals")
    records.append(cli_error(ctx, "CA-wrong-shape-normals-evaluate", "clean-already",
                             evaluate_args(ctx.model, prep, ctx.root / "shape-eval" / "m.json"),
                             "exit 2 naming the .npy and its shape", [str(shape_test), "(3, 40, 160)"],
                             leak_dirs=[ctx.root / "shape-eval"]))
    records.append(cli_error(ctx, "CA-wrong-shape-normals-train", "clean-already",
                             ["psvnet", *ctx.train_args(ctx.root / "shape-train", prep)],
                             "exit 2 naming the .npy and its shape", [str(shape_train), "(3, 40, 160)"],
                             leak_dirs=[ctx.root / "shape-train"]))
    prep = ctx.copy_prepared("dtype-normals")
    path = frame_file(prep, "test", 0, "normals")
    np.save(path, np.load(path).astype(np.float64))
    records.append(cli_error(ctx, "CA-wrong-dtype-normals-predict", "clean-already",
                             predict_args(ctx.model, prep, ctx.root / "dtype-pred", "--split", "test"),
                             "exit 2 naming the .npy and its dtype", [str(path), "float64"],
                             leak_dirs=[ctx.root / "dtype-pred"]))
    return records


# --- clean already: an interrupted synth + convert (the first stages of dvc repro) ----------------------------------

@probe("CA synth convert")
def ca_synth_convert(ctx: Ctx) -> list[Record]:
    records = []
    empty = ctx.root / "empty.yaml"
    empty.write_text("")
    synth = ["psvdata", "synth", "kitti", "--frames", "3", "--width", "160", "--height", "48", "--seed", "0",
             "--quiet", "--params", str(empty)]
    reference, raw = ctx.root / "raw-reference", ctx.root / "raw"
    t0 = time.monotonic()
    cli(ctx, [*synth, "--out", str(reference)])
    proc = start(ctx, [*synth, "--out", str(raw)], ctx.root / "synth.log")
    wait_for(lambda: len(files_under(raw)) >= 3, proc)
    stopped = proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=60)
    r = cli(ctx, [*synth, "--out", str(raw)])
    ref = {p.relative_to(reference): p.read_bytes() for p in files_under(reference)}
    got = {p.relative_to(raw): p.read_bytes() for p in files_under(raw)}
    problems = [] if stopped else ["could not interrupt (it finished first)"]
    if got != ref:
        problems.append(f"the rerun differs from an uninterrupted synth ({len(set(got) ^ set(ref))} files differ "
                        f"in name, {sum(got.get(k) != v for k, v in ref.items())} in content)")
    records.append(record(ctx, "CA-interrupted-synth-rerun", "clean-already",
                          shlex.join([*synth, "--out", str(raw)]) + " (SIGTERM mid-run, then again)",
                          "the rerun equals an uninterrupted synth, file for file", judge_ok(ctx, r, problems),
                          seconds=time.monotonic() - t0))
    prepared = ctx.root / "converted"
    convert = ["psvdata", "convert", "kitti", "--root", str(reference), "--out", str(prepared), "--quiet", "--jobs",
               "1", "--params", str(empty)]
    t1 = time.monotonic()
    proc = start(ctx, convert, ctx.root / "convert.log")
    wait_for(lambda: len(list((prepared / "records").rglob("*.json"))) >= 1, proc)
    stopped = proc.poll() is None
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=60)
    log = (ctx.root / "convert.log").read_text()
    problems = [] if stopped else ["could not interrupt (it finished first)"]
    if stopped and (prepared / "index.csv").exists():
        problems.append("an interrupted conversion left index.csv")
    if "Traceback" in log:
        problems.append(f"traceback on SIGTERM: {log[-200:]}")
    r = cli(ctx, convert)
    try:
        rows = len(prepared.joinpath("index.csv").read_text().splitlines()) - 1
        status = json.loads((prepared / "manifest.json").read_text()).get("status")
    except (OSError, ValueError):
        rows, status = 0, None
    frames = len([p for p in (reference / "training" / "image_2").glob("*.png")  # the default categories
                  if p.name.startswith(("um_", "umm_"))])
    if rows != frames or status not in (None, "complete"):
        problems.append(f"after the rerun: {rows} of {frames} frames indexed, status {status}")
    if stopped and "up to date" in r.out and " 0 up to date" in r.out:
        problems.append("the rerun redid every frame")
    records.append(record(ctx, "CA-interrupted-convert-rerun", "clean-already",
                          shlex.join(convert) + " (SIGTERM mid-run, then again)",
                          "no index.csv after the interruption; the rerun resumes and indexes every frame",
                          judge_ok(ctx, r, problems), seconds=time.monotonic() - t1))
    return records


def global_leftovers(ctx: Ctx) -> Record:
    leftovers = [p for p in ctx.root.rglob("*") if p.name.endswith(".tmp") or p.name == ".lock"]
    outcome = ("leak", ctx.short(str([str(p) for p in leftovers]))) if leftovers else ("clean", "none")
    return record(ctx, "global-no-tmp-or-lock-left", 8, "find $PROBE -name '*.tmp' -o -name .lock",
                  "no temporary file or lock left anywhere after every probe", outcome)


# --- report ---------------------------------------------------------------------------------------------------------

def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def markdown(records: list[Record], counts: dict[str, int], seconds: float, command: str) -> str:
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|").replace("\n", " ")

    lines = ["# Model-side fault probe (issue 28)", "",
             f"`{command}`: {len(records)} probes in {seconds:.0f} s (tools/probe_model_side.py; inputs built in a "
             "temporary folder, shown as `$PROBE`).", "",
             "| outcome | probes |", "|---|---|", *[f"| {k} | {counts[k]} |" for k in OUTCOMES], "",
             "| id | finding | kind | outcome | command / call | expected | observed |",
             "|---|---|---|---|---|---|---|"]
    for r in records:
        lines.append(f"| {r.id} | {r.finding} | {r.kind} | {r.outcome} | `{cell(r.call)}` | {cell(r.expected)} | "
                     f"{cell(r.observed)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "evals" / "probes" / "model_side.json")
    parser.add_argument("--jobs", type=int, default=2, help="probes run at once")
    parser.add_argument("--only", nargs="*", default=None, help="run the probe groups whose name contains a text")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    t0 = time.monotonic()
    root = Path(tempfile.mkdtemp(prefix="psvnet-probe-"))
    try:
        ctx = Ctx(root)
        records = setup_model(ctx)
        chosen = [(n, f) for n, f in PROBES if not args.only or any(o in n for o in args.only)]
        order = sorted(chosen, key=lambda p: p[0] not in ("F8 kill -9", "CA sigterm", "F3 concurrent",
                                                            "CA synth convert"))
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            futures = {name: pool.submit(func, ctx) for name, func in order}
        for name, _ in chosen:
            try:
                records += futures[name].result()
            except Exception as exc:  # a probe that could not run is reported, not hidden
                records.append(Record(f"probe-group-{name}", "-", "-", name, "the probe group runs",
                                      f"{type(exc).__name__}: {exc}", "traceback"))
        records.append(global_leftovers(ctx))
    finally:
        if args.keep:
            print(f"kept {root}", file=sys.stderr)
        else:
            shutil.rmtree(root, ignore_errors=True)
    seconds = time.monotonic() - t0
    counts = {k: sum(r.outcome == k for r in records) for k in OUTCOMES}
    command = "OMP_NUM_THREADS=1 .venv/bin/python tools/probe_model_side.py --out " + (
        str(args.out.resolve().relative_to(ROOT)) if args.out.resolve().is_relative_to(ROOT) else str(args.out))
    document = {"issue": 28, "command": command, "seconds": round(seconds, 1), "probes": len(records),
                "counts": counts, "records": [asdict(r) for r in records]}
    write_atomic(args.out, json.dumps(document, indent=1) + "\n")
    write_atomic(args.out.with_suffix(".md"), markdown(records, counts, seconds, command))
    print(f"{len(records)} probes in {seconds:.0f} s: " + ", ".join(f"{counts[k]} {k}" for k in OUTCOMES))
    for r in records:
        if r.outcome != "clean":
            print(f"  {r.outcome}: {r.id}: {r.observed}")
    return 0 if counts["clean"] == len(records) else 1


if __name__ == "__main__":
    sys.exit(main())
