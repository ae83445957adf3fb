"""tt3d: terrain traversability of 3D point clouds from the variation of multi-scale normals.

The library never prints or exits; :mod:`tt3d.cli` alone turns errors into messages.
"""

__version__ = "0.1.0"
