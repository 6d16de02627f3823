"""psvdata: raw driving datasets -> the prepared inputs of PSV-Net.

Pipeline: ``readers`` (one per dataset) -> ``geometry`` (depth, normals) -> ``layout`` (the one
prepared layout) -> consumed by ``psvnet``. ``synth`` writes all four raw formats procedurally.
"""

__version__ = "0.1.0"
