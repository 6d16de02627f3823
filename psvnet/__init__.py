"""psvnet: PSV-Net (Net-I categorical VAE + Net-II polyline GCN), the baselines SNE-RoadSeg and
OFF-Net, training, evaluation, reports and the visual planner.

Data flow: ``psvdata`` prepared folder -> ``psvnet.data`` (torch datasets) -> ``psvnet.methods``
(trainable methods behind one interface, built from ``psvnet.models``) -> ``psvnet.train`` /
``psvnet.predict`` / ``psvnet.evaluate`` -> ``psvnet.report``; ``psvnet.planner`` consumes masks.
"""

__version__ = "0.1.0"


def __getattr__(name: str):
    """``psvnet.Predictor`` (:mod:`psvnet.api`), imported on first use so that ``import psvnet`` stays light."""
    if name == "Predictor":
        from psvnet.api import Predictor

        return Predictor
    raise AttributeError(f"module 'psvnet' has no attribute {name!r}")
