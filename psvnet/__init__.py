"""psvnet: PSV-Net (Net-I categorical VAE + Net-II polyline GCN), the baselines SNE-RoadSeg and
OFF-Net, training, evaluation, reports and the visual planner.

Data flow: ``psvdata`` prepared folder -> ``psvnet.data`` (torch datasets) -> ``psvnet.methods``
(trainable methods behind one interface, built from ``psvnet.models``) -> ``psvnet.train`` /
``psvnet.predict`` / ``psvnet.evaluate`` -> ``psvnet.report``; ``psvnet.planner`` consumes masks.
"""

__version__ = "0.1.0"
