"""Mapless visual planner over the predicted navigable space (paper section III-C, model-spec section 7).

A binary navigable mask -> ground-plane SEDF (:mod:`~psvnet.planner.sedf`) -> a library of
constant-curvature arcs (:mod:`~psvnet.planner.primitives`) projected with the camera model
(:mod:`~psvnet.planner.camera`) -> cost ``w1 C_collision + w2 C_target`` with infeasible arcs removed ->
the argmin (:mod:`~psvnet.planner.plan`). :mod:`~psvnet.planner.route` drives a synthetic route with it
(receding horizon); :mod:`~psvnet.planner.figure` draws the paper-style pictures;
:func:`~psvnet.planner.bench.bench_planner` times one step.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from psvnet.planner.bench import bench_planner
from psvnet.planner.camera import GroundCamera
from psvnet.planner.config import PlannerConfig
from psvnet.planner.plan import Goal, Planner, PlanResult, make_planner
from psvnet.planner.route import RouteResult, run_route
from psvnet.planner.world import RouteConfig

__all__ = ["GroundCamera", "Goal", "Planner", "PlanResult", "PlannerConfig", "RouteConfig", "RouteResult",
           "bench_planner", "make_planner", "plan", "run_route"]

_PLANNERS: dict[tuple[Any, ...], Planner] = {}
_CACHED = 8  # planners kept (one per camera, resolution and config; building one projects every primitive)


def plan(mask: Any, camera: GroundCamera, goal: Goal | float = 0.0, *, config: PlannerConfig = PlannerConfig(),
         memory: np.ndarray | None = None) -> PlanResult:
    """One planning step on a navigable mask, e.g. the mask of :class:`psvnet.Predictor`.

    Args:
        mask: (H, W) bool / {0, 1} navigable mask (numpy or torch).
        camera: the camera over the ground; resized to the mask's resolution when it differs
            (:meth:`GroundCamera.resized`).
        goal: a :class:`Goal`, or a heading in degrees from straight ahead (positive right).
        config: planner parameters (params.yaml ``planner``).
        memory: optional BEV of earlier frames (:meth:`Planner.carry`).

    Returns:
        the :class:`PlanResult` (``chosen_curvature`` in 1/m, positive turns right; ``feasible``).
        The planner of a (camera, size, config) is built once and reused.
    """
    m = mask.detach().cpu().numpy() if hasattr(mask, "detach") else np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"plan: expected an (H, W) mask, got shape {m.shape}")
    size = (int(m.shape[0]), int(m.shape[1]))
    if (camera.height, camera.width) != size:
        camera = camera.resized(size)
    key = (np.asarray(camera.P, np.float64).tobytes(), size, repr(config))
    planner = _PLANNERS.get(key)
    if planner is None:
        if len(_PLANNERS) >= _CACHED:
            _PLANNERS.pop(next(iter(_PLANNERS)))
        planner = _PLANNERS[key] = Planner(config, camera)
    return planner.plan(m, goal if isinstance(goal, Goal) else Goal(heading_deg=float(goal)), memory)
