"""The linear densification before and after issue 26's triangulation, on every real sample scan.

    OMP_NUM_THREADS=1 .venv/bin/python tools/densify_rebaseline.py --json evals/probes/densify_rebaseline.json

"Before" is Qhull's triangulation (``scipy.interpolate.LinearNDInterpolator``, which the previous densification
equalled to float32 rounding); "after" is :func:`psvdata.geometry.densify_depth`. Per scan: the samples, the hull
pixels, the pixels whose depth differs (relative 1e-6), the largest and the median difference there, and the
pixels whose uint16 millimetre depth (the conversion's ``depth_u16``) differs.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click
import numpy as np
from scipy.interpolate import LinearNDInterpolator

from psvdata.geometry import densify_depth, lidar_to_depth
from psvdata.readers.kitti import read_kitti_calib, read_velodyne

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"


def compare(scan: Path, calib: Path) -> dict[str, float | int | str]:
    c = read_kitti_calib(calib)
    sparse = lidar_to_depth(read_velodyne(scan), c.P2.reshape(3, 4), c.R0_rect.reshape(3, 3),
                            c.Tr_velo_to_cam.reshape(3, 4), 375, 1242)
    rows, cols = np.nonzero(sparse)
    qhull = LinearNDInterpolator(np.stack([cols, rows], 1).astype(float), sparse[rows, cols].astype(float),
                                 fill_value=0)
    v, u = np.mgrid[:375, :1242]
    before = qhull(np.stack([u.ravel(), v.ravel()], 1).astype(float)).reshape(375, 1242).astype(np.float32)
    after = densify_depth(sparse, "linear")
    diff = np.abs(after - before)
    differs = diff > 1e-6 * np.maximum(before, 1.0)
    mm = np.round(after * 1000).astype(np.int64) != np.round(before * 1000).astype(np.int64)
    return {"scan": str(scan.relative_to(REAL)), "samples": int(rows.size), "hull_px": int((after > 0).sum()),
            "differing_px": int(differs.sum()), "differing_share_of_hull": float(differs.sum() / (after > 0).sum()),
            "max_abs_m": float(diff.max()), "median_abs_m_where_differing": float(np.median(diff[differs])),
            "depth_u16_px_differing": int(mm.sum()), "support_identical": bool(((after > 0) == (before > 0)).all())}


@click.command()
@click.option("--json", "json_path", type=click.Path(dir_okay=False), required=True)
def main(json_path: str) -> None:
    rows = [compare(scan, scan.parent.parent / "calib" / f"{scan.stem}.txt")
            for root in ("kitti_object/training", "kitti_road_lidar/training")
            for scan in sorted((REAL / root / "velodyne").glob("*.bin"))]
    Path(json_path).write_text(json.dumps({"command": " ".join(sys.argv), "scans": rows}, indent=1) + "\n")
    for row in rows:
        print(row)


if __name__ == "__main__":
    main()
