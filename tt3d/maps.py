"""Top-down maps (the paper's Fig. 3): the ground frame, then a grid of per-cell layers.

Orientation, stated once: the map looks down along -up. Column index grows along ``right``,
row index grows along ``-forward``: row 0 is the farthest strip ahead, column 0 the leftmost;
``right = forward x up``. Cell (0, 0)'s outer corner is ``corner``. The frame:

- a cloud in a world or georeferenced frame (``world``: a LAS tile, a fused map) is drawn
  gravity-aligned: up = +z, forward = +y (north), right = +x (east), so the grid's columns
  and rows are the file's own easting and northing;
- a sensor's cloud: up is given (``--up``), the score's, or the dominant plane's normal;
  forward is the mean viewing direction on the ground plane (a camera's optical axis), or,
  where the views go all around (a 360 degree lidar), the sensor's forward axis +x (ROS REP
  103) on the ground plane (+y if x is nearly vertical): a small tilt never turns the map.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tt3d.cloud import where_valid
from tt3d.errors import GeometryError, ParameterError

MAX_CELLS = 25_000_000
#: cell sizes ``auto_cell`` picks from, metres
CELL_LADDER = (0.05, 0.1, 0.2, 0.25, 0.5, 1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0)
#: ``auto_cell``: fewest points the median occupied cell must hold
CELL_POINTS = 4
#: the bulk of the points a map covers by default (``map_extent``): along each ground axis,
#: outward from the span holding ``BULK_SHARE`` of the points, every point up to the first
#: empty stretch wider than ``BULK_GAP`` metres or ``BULK_GAP_SHARE`` of that span: one
#: stray return kilometres out does not set the map's extent, a lake in a survey does not
#: cut it
BULK_SHARE = 0.99
BULK_GAP = 20.0
BULK_GAP_SHARE = 0.5
BULK_SAMPLE = 8192  # about this many points (every k-th) give the bulk's quantiles
_AXES = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}


@dataclass(frozen=True)
class GroundFrame:
    """Unit vectors (3,) of the map frame in the cloud's frame, and how up was found."""

    up: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    method: str


@dataclass(frozen=True)
class TopDownMap:
    """score : (rows, cols) float64, max score of the cell's points, NaN where no point.
    label : (rows, cols) int8, 1 obstacle, 0 traversable, -1 unknown (no scored point).
    count : (rows, cols) int64, valid points in the cell (scored or not).
    corner : (3,) the outer corner of cell (0, 0) on the plane through the lowest point.
    cell : cell side, metres.
    layers : more (rows, cols) layers by name: float64 (NaN where no point) ``mean_score``,
        ``obstacle_fraction`` (of the cell's scored points), ``min_height``, ``max_height``
        (the points' coordinate along up, metres: their z in a world frame); int8
        ``known_by``: 1 the cell's own scored points, 2 free by ray only (``tt3d.freespace``:
        no scored point, a beam crossed it low), 3 a hole (unknown: a beam would have freed
        it, but another passed below the ground claimed there), 0 unknown.
    crs : the cloud's coordinate system (WKT or EPSG:n), or None.
    map_server_frame : where a ROS map_server map (``tt3d.io.rosmap``) puts its origin:
        "ground" (the map's own axes) or "sensor" (the cloud's x-y plane, with a yaw).
    left_out : valid points beyond the map's extent (``map_extent``), not drawn.
    """

    score: np.ndarray
    label: np.ndarray
    count: np.ndarray
    corner: np.ndarray
    cell: float
    frame: GroundFrame
    threshold: float
    layers: dict = field(default_factory=dict)
    crs: str | None = None
    map_server_frame: str = "ground"
    left_out: int = 0

    #: every layer's name, in the order of the map products (GeoTIFF bands, NPZ members)
    BANDS = ("max_score", "label", "mean_score", "obstacle_fraction", "count", "min_height",
             "max_height", "known_by")

    def ground_level(self) -> float:
        """The ground's height along up (metres, the ``min_height`` layer's measure): the
        median lowest point of the traversable cells that hold points, else the corner's (the
        lowest point's) height. A map placed at the ground, not under it where one stray
        return fell 10 m below the road."""
        low = self.layers.get("min_height")
        if low is not None:
            own = self.layers.get("known_by")
            ground = (self.label == 0) & np.isfinite(low)
            if own is not None:
                ground &= own == 1
            if ground.any():
                return float(np.median(low[ground]))
        return float(self.corner @ self.frame.up)

    def bands(self) -> dict[str, np.ndarray]:
        """Every (rows, cols) layer by name, in ``BANDS`` order, in its own dtype."""
        named = {"max_score": self.score, "label": self.label, "count": self.count,
                 **self.layers}
        return {k: named[k] for k in self.BANDS}

    def missing_bands(self) -> list[str]:
        """The ``BANDS`` this map lacks (one rebuilt from an earlier results file)."""
        return [k for k in self.BANDS if k not in ("max_score", "label", "count")
                and k not in self.layers]

    @property
    def west_north(self) -> tuple[float, float]:
        """(A, B) map coordinates of the grid's outer top-left corner: A along ``right``, B
        along ``forward`` (for a world frame: easting and northing, metres)."""
        return float(self.corner @ self.frame.right), float(self.corner @ self.frame.forward)

    def npy(self) -> np.ndarray:
        """The grid saved beside the PNG: float32 max score, NaN unknown."""
        return self.score.astype(np.float32)

    def caption(self) -> str:
        rows, cols = self.score.shape
        return (f"cell {self.cell:g} m, {rows} x {cols}; top = ahead; "
                f"threshold {self.threshold:.3g}")

    @classmethod
    def from_sidecar(cls, score: np.ndarray, side: dict, layers: dict | None = None
                     ) -> TopDownMap:
        """Rebuild a map from its grid and sidecar (``tt3d report`` from a results file)
        and the other layers it kept (``count`` and ``layers``' names; a results file of an
        earlier tt3d kept none: the map then has no other layers, and no free space by ray).
        """
        score = np.asarray(score, np.float64)
        threshold = side["threshold"]
        threshold = np.nan if threshold is None else float(threshold)
        label = np.full(score.shape, -1, np.int8)
        known = np.isfinite(score)
        label[known] = (score[known] > threshold).astype(np.int8)
        layers = dict(layers or {})
        count = np.asarray(layers.pop("count", np.zeros(score.shape)), np.int64)
        layers = {k: np.asarray(v, np.int8 if k == "known_by" else np.float64)
                  for k, v in layers.items()}
        if "known_by" in layers:
            label[layers["known_by"] == 2] = 0
        frame = GroundFrame(np.array(side["up"]), -np.array(side["row_axis"]),
                            np.array(side["col_axis"]), side["up_from"])
        return cls(score, label, count, np.array(side["corner"]), float(side["cell_m"]),
                   frame, threshold, layers, side.get("crs"),
                   side.get("map_server_frame", "ground"))

    def sidecar(self) -> dict:
        """Everything needed to place the grid in the cloud's frame, JSON-ready."""
        rows, cols = self.score.shape
        return {
            "shape": [rows, cols], "cell_m": self.cell,
            "corner": self.corner.tolist(), "crs": self.crs,
            "col_axis": self.frame.right.tolist(), "row_axis": (-self.frame.forward).tolist(),
            "up": self.frame.up.tolist(), "up_from": self.frame.method,
            "row0": "farthest ahead (largest forward coordinate); column 0 is leftmost",
            "cell_center": "corner + (col + 0.5) * cell * col_axis + (row + 0.5) * cell * "
                           "row_axis",
            "value": "max score of the cell's points; NaN where the cell holds no point",
            "threshold": self.threshold,
            "label_rule": "obstacle where value > threshold, unknown where NaN; except the "
                          "free_by_ray cells: NaN (no point) but free, a beam crossed them "
                          "low (the map's known_by layer 2: the .yaml, .tif and .npz "
                          "products and the picture hold them)",
            "free_by_ray": int((self.label_source() == 2).sum()),
            "map_server_frame": self.map_server_frame,
        }

    def label_source(self) -> np.ndarray:
        """(rows, cols) int8: the ``known_by`` layer, or 1 where scored and 0 elsewhere for
        a map drawn without it."""
        if "known_by" in self.layers:
            return self.layers["known_by"]
        return np.isfinite(self.score).astype(np.int8)


def map_up(given: np.ndarray | None, result) -> tuple[np.ndarray | None, str]:
    """The map's up: ``given`` (--up), else the one the score found (method terrain), else
    None (the map fits its own dominant plane); and where it came from."""
    if given is not None:
        return given, "given (--up)"
    if result.up is not None:
        return np.asarray(result.up, np.float64), f"the score's ({result.up_from})"
    return None, ""


def parse_up(text: str) -> np.ndarray:
    """'z', '-y' or 'x,y,z' -> unit (3,) vector; ParameterError otherwise.

    >>> parse_up("-y").tolist()
    [-0.0, -1.0, -0.0]
    """
    t = text.strip().lower()
    sign = -1.0 if t.startswith("-") else 1.0
    if t.lstrip("+-") in _AXES:
        return sign * np.array(_AXES[t.lstrip("+-")], dtype=float)
    try:
        v = np.array([float(p) for p in t.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) == 0:
        raise ParameterError("up", f"must be x, y, z, -x, -y, -z or three numbers 'a,b,c', "
                             f"got {text!r}")
    return v / np.linalg.norm(v)


def fit_ground_up(points: np.ndarray, origin: np.ndarray, tol: float | None = None,
                  iterations: int = 200, seed: int = 0) -> np.ndarray:
    """Normal (3,) of the dominant plane of (M, 3) ``points`` (RANSAC, then least squares on
    the inliers), pointing to the side of the plane where ``origin`` (the sensor) is.

    tol : inlier distance in metres; default 1 % of the cloud's bounding-box diagonal.
    Deterministic for a given ``seed``.
    """
    if len(points) < 3:
        raise GeometryError(f"no plane: {len(points)} points")
    rng = np.random.default_rng(seed)
    sample = points if len(points) <= 20000 else points[rng.choice(len(points), 20000, False)]
    if tol is None:
        tol = 0.01 * float(np.linalg.norm(np.ptp(sample, axis=0))) or 1e-6
    triples = np.array([rng.choice(len(sample), 3, replace=False) for _ in range(iterations)])
    a, b, c = (sample[triples[:, k]] for k in range(3))
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 0
    if not ok.any():
        raise GeometryError("no plane: the points are collinear")
    n, a = n[ok] / norm[ok, None], a[ok]
    offset = np.einsum("ij,ij->i", a, n)
    # hypotheses are ranked on at most 4000 of the points (the plane is then refit on all
    # the sample's inliers): 64 hypotheses at a time, bounded memory
    probe = sample if len(sample) <= 4000 else sample[rng.choice(len(sample), 4000, False)]
    counts = np.concatenate([(np.abs(probe @ n[i:i + 64].T - offset[i:i + 64]) < tol).sum(0)
                             for i in range(0, len(n), 64)])
    best = int(np.argmax(counts))  # the first of the best, as a loop would keep
    inl = sample[np.abs(sample @ n[best] - offset[best]) < tol]
    w, v = np.linalg.eigh(np.cov((inl - inl.mean(axis=0)).T))
    up = v[:, 0]
    if (origin - inl.mean(axis=0)) @ up < 0:
        up = -up
    return up


#: the gravity-aligned frame of a world or georeferenced cloud
WORLD = "world frame (+z up, +y north)"


def ground_frame(points: np.ndarray, origin: np.ndarray, up: np.ndarray | None,
                 up_from: str = "given (--up)", world: bool = False) -> GroundFrame:
    """The map frame for (M, 3) valid ``points`` seen from ``origin``; see module doc.
    ``up_from`` says where a given ``up`` came from; ``world``: the cloud is in a world or
    georeferenced frame (drawn gravity-aligned unless ``up`` is given)."""
    method = up_from
    if world and up is None:
        x, y, z = np.eye(3)
        return GroundFrame(z, y, x, WORLD)
    if up is None:
        up = fit_ground_up(points, origin)
        method = "dominant plane (RANSAC)"
    view = points - origin
    norm = np.linalg.norm(view, axis=1)
    ahead = norm > 0  # a point at the sensor has no direction
    view = ((where_valid(view, ahead) / norm[ahead, None]).mean(axis=0) if ahead.any()
            else np.zeros(3))
    fwd = view - (view @ up) * up
    if np.linalg.norm(fwd) < 0.2:  # views all around: the sensor's forward axis, +x
        fwd = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        fwd = fwd - (fwd @ up) * up
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    return GroundFrame(up, fwd, right / np.linalg.norm(right), method)


@dataclass(frozen=True)
class Grid:
    """Where the valid points fall in a top-down grid: ``inside`` (M,) bool, which valid
    points lie within its extent (``map_extent``); ``flat`` (K,) the cell index of each of
    those (row * cols + col), the grid's shape, its corner and the frame; ``points`` (K, 3)
    those points themselves, in order."""

    flat: np.ndarray
    rows: int
    cols: int
    corner: np.ndarray
    cell: float
    frame: GroundFrame
    points: np.ndarray
    inside: np.ndarray


def map_extent(a: np.ndarray, b: np.ndarray, extent: float | None,
               centre: tuple[float, float]) -> np.ndarray:
    """(M,) bool: the points at ground coordinates ``a``, ``b`` ((M,) metres) a map covers.
    ``extent`` None: the bulk (``BULK_SHARE``, ``BULK_GAP``: every point but those beyond an
    empty stretch wider than the gap; the span's quantiles from every k-th point,
    ``BULK_SAMPLE``); a number: ``extent`` metres either side of
    ``centre`` (the sensor's (a, b)); inf: every point.

    >>> a = np.r_[np.linspace(0, 10, 999), 3000.0]
    >>> int(map_extent(a, np.zeros(1000), None, (0.0, 0.0)).sum())  # the stray left out
    999
    """
    if extent is not None:
        if np.isinf(extent):
            return np.ones(a.shape, bool)
        return (np.abs(a - centre[0]) <= extent) & (np.abs(b - centre[1]) <= extent)
    inside = np.ones(a.shape, bool)
    tail = (1.0 - BULK_SHARE) / 2 * 100
    for x in (a, b):
        if not x.size or x.max() - x.min() <= BULK_GAP:  # no stretch wider than the gap
            continue
        # the quantiles of every k-th point: the bulk's span, 2.7 -> 0.3 ms on a scan
        lo, hi = np.percentile(x[::max(1, x.size // BULK_SAMPLE)], [tail, 100 - tail])
        gap = max(BULK_GAP, BULK_GAP_SHARE * (hi - lo))
        top = _before_gap(np.sort(x[x > hi]), hi, gap)
        bottom = -_before_gap(np.sort(-x[x < lo]), -lo, gap)
        if top < np.inf or bottom > -np.inf:
            inside &= (x >= bottom) & (x <= top)
    return inside


def _before_gap(beyond: np.ndarray, edge: float, gap: float) -> float:
    """The last of the sorted values ``beyond`` (all > ``edge``) reached from ``edge`` in
    steps of at most ``gap``; inf where every one is (nothing to leave out)."""
    steps = np.diff(np.r_[edge, beyond])
    wide = np.flatnonzero(steps > gap)
    if not wide.size:
        return np.inf
    return edge if wide[0] == 0 else float(beyond[wide[0] - 1])


def auto_cell(a: np.ndarray, b: np.ndarray) -> float:
    """The map cell (metres) that fits points at ground coordinates ``a``, ``b`` ((M,)
    metres): the smallest of ``CELL_LADDER`` whose median occupied cell holds at least
    ``CELL_POINTS`` points (the largest if none does). A depth camera's dense frame gets
    5 cm, a spinning lidar scan 0.2-0.5 m, an airborne tile metres.

    >>> g = np.arange(0, 10, 0.1)
    >>> a, b = np.meshgrid(g, g)
    >>> auto_cell(a.ravel(), b.ravel())
    0.2
    """
    for cell in CELL_LADDER:
        ia = np.floor((a - a.min()) / cell).astype(np.int64)
        ib = np.floor((b - b.min()) / cell).astype(np.int64)
        _, counts = np.unique(ia * (int(ib.max()) + 1) + ib, return_counts=True)
        if np.median(counts) >= CELL_POINTS:
            return cell
    return CELL_LADDER[-1]


def grid_of(xyz: np.ndarray, valid: np.ndarray, origin: np.ndarray,
            cell: float | None = 0.05, up: np.ndarray | None = None,
            up_from: str = "given (--up)", world: bool = False,
            extent: float | None = np.inf) -> Grid:
    """The top-down grid of the valid points of ``xyz``; see the module doc for orientation.
    ``cell`` None picks one that fits the data (``auto_cell``); ``extent`` which points it
    covers (``map_extent``: None the bulk, default every point)."""
    if cell is not None and not (np.isfinite(cell) and cell > 0):
        raise ParameterError("cell", f"must be positive metres, got {cell}")
    pts = where_valid(xyz, valid)
    if len(pts) < 3:
        raise GeometryError("too few valid points for a map")
    centre = pts.mean(axis=0)
    rel = pts - centre
    frame = ground_frame(rel, origin - centre, up, up_from, world)
    a = rel @ frame.right
    b = rel @ frame.forward
    h = rel @ frame.up
    o = origin - centre
    inside = map_extent(a, b, extent, (float(o @ frame.right), float(o @ frame.forward)))
    if not inside.all():
        if inside.sum() < 3:
            raise GeometryError("too few points within the map's extent")
        pts, rel, a, b, h = pts[inside], rel[inside], a[inside], b[inside], h[inside]
    if cell is None:
        cell = auto_cell(a, b)
    a0, b1 = a.min(), b.max()
    if frame.method == WORLD:  # grid lines on whole multiples of the cell in world x, y
        a0 = np.floor((a0 + centre @ frame.right) / cell) * cell - centre @ frame.right
        b1 = np.ceil((b1 + centre @ frame.forward) / cell) * cell - centre @ frame.forward
    with np.errstate(over="ignore", invalid="ignore"):
        cols_f = np.floor((a.max() - a0) / cell) + 1
        rows_f = np.floor((b1 - b.min()) / cell) + 1
        fits = cols_f * rows_f <= MAX_CELLS  # False also for inf and NaN (a 5e-324 m cell)
    if not fits:
        raise ParameterError("cell", f"{cell:g} m gives a {rows_f:.3g} x {cols_f:.3g} map "
                                     f"(over {MAX_CELLS} cells) of points spanning "
                                     f"{b1 - b.min():.4g} x {a.max() - a0:.4g} m; use a "
                                     "larger cell, or a smaller map_extent",
                             params=("map_extent",))
    cols, rows = int(cols_f), int(rows_f)
    if rows * cols > MAX_CELLS:
        raise ParameterError("cell", f"{cell:g} m gives a {rows} x {cols} map (over "
                                     f"{MAX_CELLS} cells); use a larger cell")
    c = np.minimum(((a - a0) / cell).astype(np.int64), cols - 1)
    r = np.minimum(((b1 - b) / cell).astype(np.int64), rows - 1)
    corner = centre + a0 * frame.right + b1 * frame.forward + h.min() * frame.up
    return Grid(r * cols + c, rows, cols, corner, float(cell), frame, pts, inside)


def top_down_map(xyz: np.ndarray, score: np.ndarray, valid: np.ndarray, origin: np.ndarray,
                 threshold: float, cell: float | None = 0.05, up: np.ndarray | None = None,
                 up_from: str = "given (--up)", world: bool = False,
                 crs: str | None = None, rays=None,
                 extent: float | None = np.inf) -> TopDownMap:
    """Rasterize per-point ``score`` (shape S) of ``xyz`` (S + (3,)) into a top-down grid.

    Each cell holds the maximum score of its points (and the layers of ``TopDownMap``);
    cells with no scored point are unknown, unless ``rays`` (``tt3d.freespace.Rays``, the
    sensor's position) is given: then a cell a beam to a traversable return crossed low
    is free (``known_by`` 2; ``tt3d.freespace``). A cell's own scored points always win.
    ``extent``: which points the map covers (``map_extent``); the others are counted in
    ``left_out``.
    """
    g = grid_of(xyz, valid, origin, cell, up, up_from, world, extent)
    size = g.rows * g.cols
    s = where_valid(score, valid)
    if not g.inside.all():
        s = s[g.inside]
    pts = g.points
    scored = np.isfinite(s)
    cells = g.flat[scored]
    grid = np.full(size, -np.inf)
    np.maximum.at(grid, cells, s[scored])
    grid[np.isinf(grid)] = np.nan
    count = np.bincount(g.flat, minlength=size).reshape(g.rows, g.cols)
    n_scored = np.bincount(cells, minlength=size)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.bincount(cells, weights=s[scored], minlength=size) / n_scored
        obstacles = np.bincount(cells, weights=(s[scored] > threshold).astype(float),
                                minlength=size) / n_scored
    height = pts @ g.frame.up
    low, high = np.full(size, np.inf), np.full(size, -np.inf)
    np.minimum.at(low, g.flat, height)
    np.maximum.at(high, g.flat, height)
    low[np.isinf(low)] = np.nan
    high[np.isinf(high)] = np.nan
    shape = (g.rows, g.cols)
    grid = grid.reshape(shape)
    label = np.full(grid.shape, -1, np.int8)
    known = np.isfinite(grid)
    label[known] = (grid[known] > threshold).astype(np.int8)
    known_by = known.astype(np.int8)
    if rays is not None:
        free, holes = _free_by_ray(where_valid(pts, scored), s[scored] <= threshold, g,
                                   rays)
        free &= ~known
        label[free] = 0
        known_by[free] = 2
        known_by[holes & ~known] = 3
    layers = {"mean_score": mean.reshape(shape), "obstacle_fraction": obstacles.reshape(shape),
              "min_height": low.reshape(shape), "max_height": high.reshape(shape),
              "known_by": known_by}
    return TopDownMap(grid, label, count, g.corner, g.cell, g.frame, float(threshold),
                      layers, crs, left_out=int((~g.inside).sum()))


def _free_by_ray(returns: np.ndarray, traversable: np.ndarray, g: Grid, rays):
    """(free, holes), (rows, cols) bool each: the cells of grid ``g`` free by ray and those
    a hole vetoed (``tt3d.freespace.free_cells``), from the beams of ``rays.origin`` to the
    (K, 3) scored ``returns``."""
    from tt3d.freespace import free_cells

    def uv(p):
        d = p - g.corner
        return (d @ g.frame.right) / g.cell, -(d @ g.frame.forward) / g.cell

    free, holes = free_cells(returns, traversable, rays, g.frame.up, uv, g.rows, g.cols,
                             g.cell)
    return free.reshape(g.rows, g.cols), holes.reshape(g.rows, g.cols)
