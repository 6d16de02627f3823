"""The closed-loop route runs of ``psvnet plan --route`` (``reports/planner_route/<world>/<source>/``) as a
README section: one row per world, mask source and seed.

Decision: a run is read from its ``summary.json`` (multi-seed, :func:`psvnet.planner.run.routes_summary`) or,
for a single seed, its ``route.json``; a route that did not reach its goal, or collided, is shown as
**failed** with its status; a missing run is listed as missing, never dropped.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from psvdata.io import read_json
from psvnet.report.tables import markdown_table

ROUTES_DIR = "planner_route"  # under the reports folder
WORLDS = ("outdoor", "indoor")
SOURCES = ("predicted", "predicted_ours", "exact")  # the paper's PSV-Net, "PSV-Net, ours" (psvx), the exact masks


def route_runs(root: str | Path) -> list[dict[str, Any]]:
    """Every route run under ``root`` (``<world>/<source>/``), one dict per seed with ``world``, ``source``
    and the route summary keys; a missing ``<world>/<source>`` gives one entry with ``missing: True``."""
    root = Path(root)
    runs = []
    for world in WORLDS:
        for source in SOURCES:
            folder = root / world / source
            if (folder / "summary.json").is_file():
                entries = read_json(folder / "summary.json")["runs"]
            elif (folder / "route.json").is_file():
                entries = [{"seed": None, **read_json(folder / "route.json")}]
            else:
                runs.append({"world": world, "source": source, "missing": True})
                continue
            runs += [{"world": world, "source": source, "missing": False, **e} for e in entries]
    return runs


def _number(value: Any, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def route_section(runs: list[dict[str, Any]]) -> list[str]:
    """Markdown lines of the route section (an empty list when no run exists at all)."""
    if all(r["missing"] for r in runs):
        return []
    header = ["world", "masks", "seed", "status", "collisions", "distance (m)", "min clearance (m)",
              "mean mask IoU", "plan ms/step", "predict ms/step", "collision events", "step ms"]
    rows = []
    for r in runs:
        if r["missing"]:
            rows.append([r["world"], r["source"], "-", "missing", "-", "-", "-", "-", "-", "-", "-", "-"])
            continue
        ok = r["status"] == "reached" and r["collisions"] == 0
        status = r["status"] if ok else f"**failed** ({r['status']})"
        rows.append([r["world"], r["source"], "-" if r["seed"] is None else str(r["seed"]), status,
                     str(r["collisions"]), _number(r.get("distance_m"), 1), _number(r.get("min_clearance_m"), 2),
                     _number(r.get("mean_mask_iou"), 3), _number(r.get("median_plan_ms"), 1),
                     _number(r.get("median_predict_ms"), 1),
                     "-" if r.get("collision_events") is None else str(r["collision_events"]),
                     _number(r.get("median_step_ms"), 1)])
    present = [r for r in runs if not r["missing"]]
    passed = sum(r["status"] == "reached" and r["collisions"] == 0 for r in present)
    wrong = [f"- {r['world']} {r['source']} seed {r['seed']}: " + ", ".join(
                 f"{name} {share:.2f}" for name, share in sorted(r["called_free_by_surface"].items(),
                                                                 key=lambda kv: -kv[1]) if share >= 0.05)
             + f"; navigable pixels missed {r['missed_free_share']:.2f}"
             for r in present if r["source"] != "exact" and r.get("called_free_by_surface")]
    return ["## Closed-loop routes (planner on predicted and exact masks)", "",
            "Each test route (seeds of `planner.route.<world>.seeds`, never trained on) driven by the receding-"
            "horizon planner on PSV-Net's predictions (0 % labels, trained on frames of the world's other seeds; "
            "`predicted`: the paper's PSV-Net, `predicted_ours`: \"PSV-Net, ours\", psvx, trained alike) "
            "and, as the control, on the exact free space. A route that does not reach its goal or collides is "
            "**failed**. Mean mask IoU: the planned-on mask against the exact free space, over the frames; "
            "times are medians per step (prediction includes the SNE normals; step: prediction + planning). "
            "Collisions count the executed steps that touched an obstacle or left the road; collision events "
            "the runs of consecutive such steps (one obstacle driven over). GIFs: "
            "`planner_route/<world>/<masks>/seed_<s>/route.gif`.", "",
            markdown_table(header, rows), f"{passed} of {len(present)} routes reached the goal without collision.",
            ""] + (["Where the predicted masks go wrong: per surface, the share of its (non-navigable) pixels "
                    "called navigable over all frames (shares >= 0.05):", "", *wrong, ""] if wrong else [])
