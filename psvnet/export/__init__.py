"""Exports of a trained checkpoint: KITTI road benchmark submissions (:mod:`~psvnet.export.kitti`, BEV
lookup of the official devkit in :mod:`~psvnet.export.bev`) and ONNX graphs (:mod:`~psvnet.export.onnx`)."""
