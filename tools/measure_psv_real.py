"""The distribution behind ``tests/test_psv_real.py``'s thresholds: its real-frame run over training seeds.

    OMP_NUM_THREADS=1 .venv/bin/python tools/measure_psv_real.py --seeds 8 --json evals/probes/psv_real_seeds.json

Writes one row per seed (the prediction's IoU on the real um_000000 GT, the prior's, the lower-two-thirds
reference's) and their min / mean / max.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import click
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_psv_real import EPOCHS, train_and_score  # noqa: E402


@click.command()
@click.option("--seeds", default=8, show_default=True, help="training seeds 0 .. N-1")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), required=True)
def main(seeds: int, json_path: str) -> None:
    real = ROOT.parent / "shared" / "data" / "real"
    rows = []
    for seed in range(seeds):
        with tempfile.TemporaryDirectory() as folder:
            rows.append({"seed": seed, **train_and_score(real, Path(folder), seed)})
        print(rows[-1], flush=True)
    summary = {k: {"min": float(np.min([r[k] for r in rows])), "mean": float(np.mean([r[k] for r in rows])),
                   "max": float(np.max([r[k] for r in rows]))} for k in rows[0] if k != "seed"}
    gap = [r["iou"] - r["lower_iou"] for r in rows]
    summary["iou_minus_lower"] = {"min": float(np.min(gap)), "mean": float(np.mean(gap)), "max": float(np.max(gap))}
    out = {"command": " ".join(sys.argv), "epochs": EPOCHS, "rows": rows, "summary": summary}
    Path(json_path).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
