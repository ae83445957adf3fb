"""The point-cloud container passed between loaders, the engine and the writers."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True)
class Cloud:
    """A point cloud, organized or not.

    xyz : (H, W, 3) or (N, 3) float64 ndarray, metres. Invalid points hold NaN or Inf, or
        lie exactly at the sensor origin where that means no return; see :attr:`valid`.
    fields : extra per-point arrays by name (intensity, rgb, ...), each of shape
        ``self.shape`` or ``self.shape + (k,)``.
    origin : (3,) float64, the sensor position in the cloud's frame (PCD VIEWPOINT, else 0).
    source : where the cloud came from (a path or a description).
    meta : what the loader wants reported (camera used, ToF cleaning counts), JSON-ready.
    crs : the coordinate system of ``xyz`` as WKT (or ``"EPSG:n"``), None where the file
        names none (a sensor frame). Maps of a cloud with a crs are drawn in it (GeoTIFF).
    header : what the reader knew of the file beyond points and fields, JSON-ready, for a
        writer of the same format to keep (LAS: point format, scales, offsets, VLRs); None.
    no_return_at_origin : whether points exactly at the sensor origin are pixels or beams
        with no return (invalid) rather than points. None (default): so in an organized
        frame (depth cameras, range images, organized PointCloud2 write 0, 0, 0 there), and
        in a point set only where two or more points lie exactly there (a sensor dump's
        empty beams; one point at 0, 0, 0 is a point). A reader whose format says sets it:
        LAS False (LAS holds no empty returns), KITTI ``.bin`` True.

    >>> c = Cloud.from_xyz(np.zeros((2, 3, 3)))
    >>> c.shape, c.organized, int(c.valid.sum())
    ((2, 3), True, 0)
    """

    xyz: np.ndarray
    fields: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    source: str = "<memory>"
    meta: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    crs: str | None = None
    header: MappingProxyType | None = None
    no_return_at_origin: bool | None = None

    @classmethod
    def from_xyz(cls, xyz, fields=None, origin=None, source="<memory>", meta=None, *,
                 crs=None, header=None, no_return_at_origin=None) -> Cloud:
        """Build a Cloud, converting ``xyz`` to float64 and checking shapes."""
        xyz = np.asarray(xyz, dtype=np.float64)
        if xyz.ndim not in (2, 3) or xyz.shape[-1] != 3:
            raise ValueError(f"xyz must be (N, 3) or (H, W, 3), got {xyz.shape}")
        shape = xyz.shape[:-1]
        fields = dict(fields or {})
        for name, arr in fields.items():
            if np.shape(arr)[: len(shape)] != shape:
                raise ValueError(f"field {name!r} has shape {np.shape(arr)}, cloud is {shape}")
        origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
        if origin.shape != (3,):
            raise ValueError(f"origin must be (3,), got {origin.shape}")
        return cls(xyz, MappingProxyType(fields), origin, str(source),
                   MappingProxyType(dict(meta or {})), crs,
                   None if header is None else MappingProxyType(dict(header)),
                   no_return_at_origin)

    @classmethod
    def of(cls, points, origin=None) -> Cloud:
        """``points`` if it is a Cloud, else a Cloud of an (N, 3) or (H, W, 3) array (with
        ``origin``, the sensor position, default 0)."""
        if isinstance(points, Cloud):
            return points
        return cls.from_xyz(points, origin=origin)

    def __reduce__(self):  # MappingProxyType does not pickle: send plain dicts
        return (_rebuild, (self.xyz, dict(self.fields), self.origin, self.source,
                           dict(self.meta), self.crs,
                           None if self.header is None else dict(self.header),
                           self.no_return_at_origin))

    def with_points(self, xyz, fields) -> Cloud:
        """This cloud (origin, source, meta, crs, header, its no-return rule) with other
        points and fields."""
        return Cloud.from_xyz(xyz, fields, self.origin, self.source, self.meta, crs=self.crs,
                              header=self.header, no_return_at_origin=self.no_return_at_origin)

    @property
    def shape(self) -> tuple[int, ...]:
        """(H, W) for an organized cloud, (N,) otherwise."""
        return self.xyz.shape[:-1]

    @property
    def organized(self) -> bool:
        return self.xyz.ndim == 3

    @property
    def size(self) -> int:
        """Number of points, valid or not (m * n for an organized frame)."""
        return int(np.prod(self.shape))

    @property
    def valid(self) -> np.ndarray:
        """Boolean mask of ``self.shape``: finite coordinates, and not exactly at the sensor
        origin where that means no return (``no_return_at_origin``; by default in an
        organized frame, and in a point set where two or more points lie exactly there: no
        two real returns coincide at the sensor, a sensor dump's empty beams do)."""
        x, y, z = (self.xyz[..., k] for k in range(3))  # a column at a time: 6x as fast
        finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        if self.no_return_at_origin is False:
            return finite
        o = self.origin
        with np.errstate(invalid="ignore"):
            at_origin = (x == o[0]) & (y == o[1]) & (z == o[2])
        if self.no_return_at_origin is None and not self.organized and \
                np.count_nonzero(at_origin) < 2:
            return finite
        return finite & ~at_origin


def where_valid(a: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``a[valid]`` for an array ``a`` of shape S + T and a boolean mask ``valid`` of shape
    S: the rows where it holds, in order, as (K,) + T. The same values as numpy's boolean
    index, 8-10 times as fast for points (a (204, 204, 3) frame's 1.2 ms against 0.13):
    one ``compress`` of the flat rows.

    >>> where_valid(np.arange(12.0).reshape(2, 2, 3), np.array([[True, False], [False, True]]))
    array([[ 0.,  1.,  2.],
           [ 9., 10., 11.]])
    """
    flat = a.reshape((-1,) + a.shape[valid.ndim:])
    return np.compress(valid.reshape(-1), flat, axis=0)


def _rebuild(xyz, fields, origin, source, meta, crs, header, no_return_at_origin) -> Cloud:
    return Cloud.from_xyz(xyz, fields, origin, source, meta, crs=crs, header=header,
                          no_return_at_origin=no_return_at_origin)


class FieldSpec(NamedTuple):
    name: str
    dtype: str
    unit: str
    meaning: str


#: Every per-point field tt3d writes (``tt3d.io.columns`` has the order, and where the input's
#: own fields go). The writers and docs/formats.md use it.
OUTPUT_FIELDS = (
    FieldSpec("x", "float32 or float64", "m", "point position, as read; NaN where invalid"),
    FieldSpec("y", "float32 or float64", "m", "point position, as read; NaN where invalid"),
    FieldSpec("z", "float32 or float64", "m", "point position, as read; NaN where invalid"),
    FieldSpec("nx", "float32", "1", "unit normal used at the first scale, toward the sensor "
              "(named tt3d_nx ... where the input has normals)"),
    FieldSpec("ny", "float32", "1", "unit normal, y component"),
    FieldSpec("nz", "float32", "1", "unit normal, z component"),
    FieldSpec("red, green, blue", "uint8", "-",
              "colour: blue traversable to red obstacle by score; grey invalid (only where "
              "the input has no colour)"),
    FieldSpec("(the input's fields)", "as read", "as read", "carried through by name"),
    FieldSpec("tt3d_score", "float32", "1", "traversability score; NaN where invalid"),
    FieldSpec("tt3d_label", "int8", "-", "1 obstacle, 0 traversable, -1 invalid or unscored"),
    FieldSpec("tt3d_tau{c}_{axis}", "float32", "1",
              "per-component std of the neighbours' normals at scale c (eq. 3); "
              "method paper only (the other methods compute no tau)"),
    FieldSpec("tt3d_slope_deg", "float32", "degree",
              "method terrain: the surface's slope against up, 0..90; NaN without support"),
    FieldSpec("tt3d_step_m", "float32", "m", "method terrain: height above the local ground"),
    FieldSpec("tt3d_support_m", "float32", "m",
              "method terrain: radius of the point's grown ball; NaN where none qualified"),
    FieldSpec("tt3d_overhead", "float32", "-",
              "method terrain: 1 where the point stands more than the clearance above the "
              "local ground under it (the robot passes under it; its label stays its "
              "surface's), 0 below; NaN where unscored"),
)


def in_world_frame(cloud: Cloud) -> bool:
    """Is the cloud in a world or georeferenced frame (its map then gravity-aligned, in its
    own x, y; its origin no sensor's)? Yes for a coordinate system named, or a LAS file
    (survey data)."""
    return cloud.crs is not None or (cloud.header or {}).get("format") == "las"
