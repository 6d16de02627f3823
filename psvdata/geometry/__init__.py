"""Pure geometry functions (no I/O, no config): projection, densification, normals, disparity, BEV.

Shapes are in each docstring and checked at entry; a wrong shape raises a ValueError naming the
expected and actual shapes.
"""
