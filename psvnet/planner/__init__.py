"""Mapless visual planner over the predicted navigable space (paper section III-C, model-spec section 7).

A binary navigable mask -> ground-plane SEDF (:mod:`~psvnet.planner.sedf`) -> a library of
constant-curvature arcs (:mod:`~psvnet.planner.primitives`) projected with the camera model
(:mod:`~psvnet.planner.camera`) -> cost ``w1 C_collision + w2 C_target`` with infeasible arcs removed ->
the argmin (:mod:`~psvnet.planner.plan`). :mod:`~psvnet.planner.route` drives a synthetic route with it
(receding horizon); :mod:`~psvnet.planner.figure` draws the paper-style pictures;
:func:`~psvnet.planner.bench.bench_planner` times one step.
"""

from __future__ import annotations

from psvnet.planner.bench import bench_planner
from psvnet.planner.camera import GroundCamera
from psvnet.planner.config import PlannerConfig
from psvnet.planner.plan import Goal, Planner, PlanResult, make_planner
from psvnet.planner.route import RouteConfig, RouteResult, run_route

__all__ = ["GroundCamera", "Goal", "Planner", "PlanResult", "PlannerConfig", "RouteConfig", "RouteResult",
           "bench_planner", "make_planner", "run_route"]
