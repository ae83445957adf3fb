"""The traversability score of every point: eqs. 1-5 of the paper, exactly, and the
alternative scores measured against it (``ScoreParams.method``).

1. ball neighbours: all x_j with ||x_j - x_i|| <= r_c;
2. r_c = 2**c / sqrt(m * n) (or radii given in metres);
3. tau_i^c = per-component population std of the unit normals in that ball;
4. tau_i = |tau_i^fine - tau_i^coarse| component-wise;
5. score_i = population std of the 3 components of tau_i.

Coordinates are centred near the middle of the valid points' box before anything else, so
clouds far from the origin (map frames, survey offsets) keep their precision; the offset is
chosen so that the subtraction is exact (``tt3d.engine.whole.exact_centre``): the engine's
differences of points are the file's, bit for bit. The offset, the point count of eq. 2 and
the ground's up are the whole cloud's (``WholeCloud``), also when a tile is scored.
"""

from __future__ import annotations

import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field

import numpy as np

from tt3d.cloud import Cloud, in_world_frame, where_valid
from tt3d.engine import kdtree
from tt3d.engine.classify import classify, labels_at
from tt3d.engine.normals import knn_normals, radius_normals
from tt3d.engine.threads import beside, engine_threads
from tt3d.engine.whole import WholeCloud
from tt3d.params import ScoreParams


@dataclass(frozen=True)
class ScoreResult:
    """Everything the score produced; each array keeps the cloud's shape S ((H, W) or (N,)).

    score : S float64, eq. 5; NaN where invalid or unscored.
    label : S int8, 1 obstacle, 0 traversable, -1 invalid or unscored.
    normals : S + (3,) float64, unit normals used at the fine scale (NaN where none).
    tau : (2,) + S + (3,) float64, tau^c for (fine, coarse), for method "paper"; the
        other methods compute no tau: (0,) + S + (3,).
    radii : (fine, coarse) metres.
    threshold : the score above which a point is an obstacle.
    timings : wall seconds per stage (tree, normals, scale_<c>, score, classify; for
        "terrain" ground, support, classify). Stages may overlap: on two engine threads or
        more the ground fit runs beside the support, so they need not add up to the
        score's wall time.
    parts : method "terrain": per-point arrays of shape S: ``slope_deg`` (degrees against
        up, NaN where no support qualified), ``step_m`` (metres above the local ground),
        ``support_m`` (the ball's radius, NaN where none qualified). Empty otherwise.
    up : (3,) the ground's up direction used by "terrain" (None for the other methods);
        ``up_from`` says how it was found.
    """

    score: np.ndarray
    label: np.ndarray
    normals: np.ndarray
    tau: np.ndarray
    scales: tuple
    radii: tuple
    threshold: float
    valid: np.ndarray
    params: ScoreParams
    timings: dict = field(default_factory=dict)
    parts: dict = field(default_factory=dict)
    up: np.ndarray | None = None
    up_from: str | None = None

    def params_record(self) -> dict:
        """Every parameter that shapes the result, JSON-ready, with ``radii`` the radii
        actually used (metres). The thread count is left out: results do not depend on it,
        and files written with any count are byte-identical."""
        rec = self.params.to_dict()
        rec.pop("threads")
        rec["radii_from"] = "scales" if self.params.radii is None else "given"
        if self.params.method == "terrain":
            rec["radii_from"] = "support grown from the data"
        rec["radii"] = [float(r) for r in self.radii]
        if self.up is not None:
            rec["up_used"] = [float(v) for v in self.up]
            rec["up_from"] = self.up_from
        rec["threshold_used"] = None if not np.isfinite(self.threshold) else self.threshold
        return rec

    @property
    def obstacle_fraction(self) -> float:
        scored = self.label >= 0
        return float((self.label == 1).sum() / scored.sum()) if scored.any() else float("nan")


class _Stopwatch:
    def __init__(self):
        self.seconds: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        yield
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - t0


def score_cloud(cloud: Cloud, params: ScoreParams = ScoreParams(),
                whole: WholeCloud | None = None) -> ScoreResult:
    """Score every point of ``cloud``; the cloud is not modified.

    ``whole`` gives the parameters that depend on the whole cloud (tt3d.engine.whole) when
    ``cloud`` is a tile of a larger one; by default they are the cloud's own.

    >>> rng = np.random.default_rng(0)
    >>> xy = rng.uniform(-1, 1, (400, 2))
    >>> plane = Cloud.from_xyz(np.c_[xy, np.zeros(400)], origin=[0, 0, 1])
    >>> r = score_cloud(plane, ScoreParams(method="slope", radii=(0.5, 5.0)))
    >>> float(np.nanmax(r.score)) < 1e-12
    True
    """
    from tt3d.engine.compiled import tell_if_compiling
    from tt3d.engine.heap import retain_freed_memory

    params = params.validate()
    cloud = Cloud.of(cloud)
    retain_freed_memory()  # the arrays of one score reused by the next (tt3d.engine.heap)
    watch = _Stopwatch()
    with engine_threads(params.thread_count()):
        tell_if_compiling(params.method)
        valid = cloud.valid
        pts = where_valid(cloud.xyz, valid)
        if params.method == "terrain":
            return _score_terrain(cloud, valid, pts, params, whole, watch)
        if whole is None:
            with watch.stage("ground"):
                whole = WholeCloud.of(pts, cloud.origin, cloud.size, params,
                                      in_world_frame(cloud))
        return _score_radii(cloud, valid, pts, params, whole, watch)


def _score_radii(cloud: Cloud, valid: np.ndarray, pts: np.ndarray, params: ScoreParams,
                 whole: WholeCloud, watch: _Stopwatch) -> ScoreResult:
    """The methods of the paper's radius rule (paper, slope, don, unevenness), on the
    cloud's ``valid`` mask and its (M, 3) valid points ``pts``."""
    radii = params.radii_for(whole.size)
    scales = params.scales if params.radii is None else (None, None)

    m = pts.shape[0]
    paper = params.method == "paper"
    flat_normals = np.full((m, 3), np.nan)
    flat_tau = np.full((2 if paper else 0, m, 3), np.nan)  # tau only where eq. 3 is used
    if m:
        pts = pts - whole.centre
        origin = cloud.origin - whole.centre
        with watch.stage("tree"):
            tree = kdtree.build_tree(pts)
        if params.method == "paper":
            tau_t, normals_t = tau_per_radius(tree, origin, radii, params, watch, scales)
            flat_tau[:, tree.perm] = tau_t
        else:
            score_t, normals_t = _other_method(tree, origin, radii, params, watch, scales)
        flat_normals[tree.perm] = normals_t

    with watch.stage("score"):
        if params.method == "paper":
            flat_tau_i = np.abs(flat_tau[0] - flat_tau[1])  # eq. 4
            flat_score = flat_tau_i.std(axis=1)  # eq. 5, population std
        else:
            flat_score = np.full(m, np.nan)
            if m:
                flat_score[tree.perm] = score_t
    with watch.stage("classify"):
        threshold, _ = classify(flat_score, params.threshold, params.auto_mads)
    return assemble(valid, params, whole, threshold, flat_score, flat_normals, flat_tau,
                    timings=watch.seconds)


def _score_terrain(cloud: Cloud, valid: np.ndarray, pts: np.ndarray, params: ScoreParams,
                   whole: WholeCloud | None, watch: _Stopwatch) -> ScoreResult:
    """Method "terrain" (tt3d.engine.terrain): score, label, normals and parts, on the
    cloud's ``valid`` mask and its (M, 3) valid points ``pts``. Without a ``whole``, the
    cloud's own is computed, its ground fit (up, bare earth) beside the support, which
    does not need it (``threads.beside``; the "ground" stage's time overlaps the
    "support"'s)."""
    from tt3d.engine.terrain import TerrainParts, parts_of_support, support_in_cube_order

    if whole is None:
        with watch.stage("ground"):
            known = WholeCloud.without_ground(pts, cloud.size, params)

        def fit() -> WholeCloud:
            with watch.stage("ground"):
                return known.with_ground(pts, cloud.origin, params, in_world_frame(cloud))
        fitting = beside(fit)
    else:
        known = whole
        fitting = nullcontext(lambda: whole)
    m = pts.shape[0]
    with fitting as fitted:
        if m:
            with watch.stage("support"):
                first = support_in_cube_order(
                    pts - known.centre, r0=params.support_radius,
                    r_max=known.support_top or params.max_support_radius,
                    min_count=params.support_points, corner=known.corner)
        whole = fitted()
    rows = None
    if m:
        with watch.stage("support"):
            parts = parts_of_support(first, whole.up, slope_limit=params.slope_limit,
                                     step_limit=params.step_limit, anchor=whole.anchor,
                                     bare=whole.bare, sensor=whole.sensor,
                                     clearance=params.clearance)
            rows = np.flatnonzero(valid)[first.order]  # where each computed value goes
        flat = parts._asdict()
    else:
        flat = {name: np.full((0, 3) if name == "normals" else 0, np.nan)
                for name in TerrainParts._fields}
    with watch.stage("classify"):
        threshold, _ = classify(flat["score"], params.threshold, params.auto_mads)
    parts_out = {"slope_deg": flat["slope"], "step_m": flat["step"],
                 "support_m": flat["radius"], "overhead": flat["overhead"]}
    return assemble(valid, params, whole, threshold, flat["score"], flat["normals"],
                    parts=parts_out, timings=watch.seconds, rows=rows)


def assemble(valid: np.ndarray, params: ScoreParams, whole: WholeCloud, threshold: float,
             score: np.ndarray, normals: np.ndarray, tau: np.ndarray | None = None,
             parts: dict | None = None, timings: dict | None = None,
             rows: np.ndarray | None = None) -> ScoreResult:
    """The ScoreResult of a cloud whose valid points (``valid``, shape S) have the results
    ``score`` (M,), ``normals`` (M, 3), ``tau`` (T, M, 3) and ``parts`` ({name: (M,)}):
    every array placed in shape S (NaN, label -1 elsewhere), labels at ``threshold``.
    The values are the valid points' in their order, or where ``rows`` (M,) is given, those
    of the points at these flat indices of shape S (a permutation of the valid ones)."""
    shape = valid.shape

    def placed(a, fill=np.nan):
        out = np.full(shape + a.shape[1:], fill, a.dtype)
        if rows is None:
            out[valid] = a
        else:  # an index scatter: a boolean mask after a reorder was twice the work
            out.reshape((-1,) + a.shape[1:])[rows] = a
        return out

    tau = np.zeros((0, len(score), 3)) if tau is None else tau
    full_tau = np.full(tau.shape[:1] + shape + (3,), np.nan)
    if rows is None:
        full_tau[:, valid] = tau
    else:
        full_tau.reshape((tau.shape[0], valid.size, 3))[:, rows] = tau
    terrain = params.method == "terrain"
    radii = params.radii_for(whole.size)
    if terrain and whole.support_top is not None:  # the ladder's top for this cloud
        radii = (radii[0], float(whole.support_top))
    return ScoreResult(placed(score), placed(labels_at(score, threshold), -1),
                       placed(normals), full_tau, () if terrain else tuple(params.scales),
                       radii, threshold, valid, params,
                       timings or {}, {k: placed(v) for k, v in (parts or {}).items()},
                       whole.up, whole.up_from)


def _stage_name(scales, radii, k):
    return f"scale_{scales[k]}" if scales[k] is not None else f"radius_{radii[k]:g}"


def tau_per_radius(tree, origin, radii, params, watch=None, scales=None):
    """tau^c (eq. 3) for each radius, in tree order: (len(radii), M, 3), and the first
    radius's normals. ``watch`` (a _Stopwatch) records seconds per stage if given."""
    watch = watch or _Stopwatch()
    scales = scales or (None,) * len(radii)
    taus = np.full((len(radii), tree.points.shape[0], 3), np.nan)
    used_normals = None
    if params.normals == "base":
        with watch.stage("normals"):
            normals = base_normals(tree, origin, params)
        used_normals = normals
    for k, r in enumerate(radii):
        with watch.stage(_stage_name(scales, radii, k)):
            if params.normals == "scale":
                normals = radius_normals(tree, origin, r, params.min_points)
                if used_normals is None:
                    used_normals = normals
            taus[k] = ball_std(tree, normals, r, params.min_points)
    return taus, used_normals


def _other_method(tree, origin, radii, params, watch, scales):
    """Scores of the non-paper methods in tree order, and the fine-scale normals."""
    if params.method == "unevenness":
        with watch.stage("normals"):
            normals = base_normals(tree, origin, params)
        with watch.stage(_stage_name(scales, radii, 0)):
            ball = normal_ball(tree, normals, radii[0])
            score = 1.0 - np.linalg.norm(ball.mean, axis=1)
            score[ball.count < params.min_points] = np.nan
        return score, normals
    fine_coarse = []
    for k, r in enumerate(radii):
        with watch.stage(_stage_name(scales, radii, k)):
            fine_coarse.append(radius_normals(tree, origin, r, params.min_points))
    don = np.linalg.norm(fine_coarse[0] - fine_coarse[1], axis=1) / 2  # in [0, 1]
    if params.method == "slope":
        return np.degrees(2 * np.arcsin(np.minimum(don, 1.0))), fine_coarse[0]
    return don, fine_coarse[0]


def base_normals(tree, origin, params: ScoreParams) -> np.ndarray:
    """Base-scale normals in tree order: k nearest neighbours, or a ball if normal_radius."""
    if params.normal_radius is not None:
        return radius_normals(tree, origin, params.normal_radius, params.min_points)
    return knn_normals(tree, origin, params.normal_k, params.min_points)


def normal_ball(tree, normals: np.ndarray, radius: float) -> kdtree.Moments:
    """Count, mean and variances of the normals in each ball; NaN normals left out."""
    has = np.isfinite(normals).all(axis=1)
    return kdtree.ball_moments(tree, np.where(has[:, None], normals, 0.0),
                               has.astype(np.float64), radius, full=False)


def ball_std(tree, normals: np.ndarray, radius: float, min_points: int) -> np.ndarray:
    """Eq. 3: per-component population std of the normals in each ball, tree order (M, 3).

    Points without a normal (NaN) are left out of every ball; a ball with fewer than
    ``min_points`` normals gives NaN.
    """
    ball = normal_ball(tree, normals, radius)
    out = np.sqrt(ball.comoment[:, kdtree.DIAGONAL])
    out[ball.count < min_points] = np.nan
    return out


