"""Candidate rules of issue 24 measured offline on the default score's own per-point parts.

Scores every labelled cloud of bench/accuracy.py once (the RELLIS-3D OS1-64 and VLP-32C
scans with `../shared/data`, the ten simulated ToF scenes), keeps each point's slope, step,
hollow flag and support radius, checks that the default's rule rebuilt from them gives the
engine's labels exactly, then applies each candidate rule to those parts and prints one
table row per rule: the figures issue 24's targets are about. None of these rules is part
of tt3d; docs/accuracy.md quotes this table.

    .venv/bin/python bench/prototypes/rules_issue24.py [--per-cloud]

The features that need neighbours (what rises above a point, what lies under it, the
point's place in its support) use scipy's cKDTree balls of the support's radius, an
approximation of the engine's blended cubes: enough to see whether a rule separates.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "bench"), str(ROOT)]

import accuracy as A  # noqa: E402

import tt3d.engine.terrain as T  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.evaluate import classification  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402

GATE = T.CELL * math.tan(math.radians(T.GROUND_SLOPE))  # the slope gate, 3.5 cm
STEP_LIMIT, SLOPE_LIMIT = 0.2, 30.0
FINEST_RUNG = ScoreParams().support_radius  # metres, 0.15


def _parts_of(cloud) -> dict:
    """The default score of ``cloud`` with its per-point parts, the hollow flags and the
    engine's labels, flat over the cloud's points."""
    seen = {}
    envelope, in_order = T.ground_envelope, T.support_in_cube_order

    def keep_envelope(*a, **k):
        e = envelope(*a, **k)
        seen["hollow"] = e.hollow
        return e

    def keep_order(*a, **k):
        first = in_order(*a, **k)
        seen["order"] = first.order
        return first

    T.ground_envelope, T.support_in_cube_order = keep_envelope, keep_order
    try:
        r = score_cloud(cloud, ScoreParams(threads=2))
    finally:
        T.ground_envelope, T.support_in_cube_order = envelope, in_order
    valid = r.valid.ravel()
    hollow = np.zeros(valid.size, bool)
    hollow[np.flatnonzero(valid)[seen["order"]]] = seen["hollow"]
    return {"xyz": cloud.xyz.reshape(-1, 3), "valid": valid, "up": r.up,
            "label": r.label.ravel(), "slope": r.parts["slope_deg"].ravel(),
            "step": r.parts["step_m"].ravel(), "radius": r.parts["support_m"].ravel(),
            "hollow": hollow}


def clouds() -> dict:
    """{name: parts + truth (1 obstacle, 0 traversable, -1 neither) + range + kind}."""
    out = {}
    for name, (cloud, labels, _) in A.labelled_scans().items():
        lab = labels.ravel()
        c = _parts_of(cloud)
        c["truth"] = np.where(np.isin(lab, list(A.RELLIS_OBSTACLE)), 1,
                              np.where(np.isin(lab, list(A.RELLIS_GROUND)), 0, -1))
        c["range"] = np.linalg.norm(c["xyz"][:, :2], axis=1)
        c["kind"] = "lidar"
        out["VLP-32C" if "VLP" in name else "OS1"] = c
    tmp = tempfile.mkdtemp()
    for _, folder in A.SCENE_SETS:
        for spec_path in sorted(folder.glob("*.yaml")):
            spec, f, cloud = A.scene_frame(tmp, spec_path)
            c = _parts_of(cloud)
            t = np.where(np.isfinite(f.distance), f.label, -1).ravel()
            c["truth"] = np.where(t > 0, 1, t)
            c["range"] = f.true_distance.ravel()
            c["kind"] = "tof"
            out[spec.name] = c
    return out


def default_score(c: dict, gate: float = GATE) -> np.ndarray:
    """The default's score rebuilt from the parts (gate: the step above which the slope
    counts)."""
    ground = (c["step"] <= gate) & ~c["hollow"]
    s = np.fmax(np.where(ground, 0.0, c["slope"] / SLOPE_LIMIT), c["step"] / STEP_LIMIT)
    s[~np.isfinite(c["slope"])] = np.nan
    return s


def labels_of(score: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(score), (score > 1).astype(np.int8), -1)


def _horizontal(c: dict):
    up = c["up"]
    a = np.cross(up, [1.0, 0, 0] if abs(up[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    return np.c_[c["xyz"] @ a, c["xyz"] @ b], c["xyz"] @ up


def overhead(c: dict, radius=0.2, lo=0.5, hi=2.0) -> np.ndarray:
    """(N,) bool: a return between ``lo`` and ``hi`` metres above the point within
    ``radius`` metres horizontally (something the robot would pass under)."""
    uv, h = _horizontal(c)
    vi = np.flatnonzero(c["valid"])
    out = np.zeros(len(h), bool)
    for k, nb in enumerate(cKDTree(uv[vi]).query_ball_point(uv[vi], radius)):
        dh = h[vi[nb]] - h[vi[k]]
        out[vi[k]] = ((dh > lo) & (dh < hi)).any()
    return out


def porous_low_layer(c: dict, radius=0.3, top=0.5, soil=0.1, rough=None) -> np.ndarray:
    """(N,) bool, for points over the step limit: within ``radius`` metres horizontally
    at least ``soil`` of the returns lie within 0.1 m of the ground, none stands more
    than ``top`` above it and, if ``rough`` is given, the returns above the soil depart
    from a quadratic surface by more than ``rough`` metres rms (grass, not a rock)."""
    uv, h = _horizontal(c)
    st = c["step"]
    vi = np.flatnonzero(c["valid"])
    tree = cKDTree(uv[vi])
    out = np.zeros(len(h), bool)
    idx = np.flatnonzero(c["valid"] & (st > STEP_LIMIT) & (st < 0.8))
    for i, nb in zip(idx, tree.query_ball_point(uv[idx], radius)):
        j = vi[nb]
        if np.mean(st[j] < 0.1) < soil or np.nanmax(st[j]) > top:
            continue
        if rough is not None:
            layer = j[st[j] >= 0.1]
            if len(layer) < 8:
                continue
            d = uv[layer] - uv[i]
            design = np.c_[np.ones(len(d)), d, d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2]
            coef, *_ = np.linalg.lstsq(design, h[layer], rcond=None)
            if np.sqrt(np.mean((design @ coef - h[layer]) ** 2)) <= rough:
                continue
        out[i] = True
    return out


def above_centroid(c: dict) -> np.ndarray:
    """(N,) the point's height above its support's centroid, in support radii (NaN where
    the slope would not count anyway)."""
    xyz, up, st = c["xyz"], c["up"], c["step"]
    cand = (c["slope"] > SLOPE_LIMIT) & ~((st <= GATE) & ~c["hollow"]) & (st <= STEP_LIMIT)
    vi = np.flatnonzero(c["valid"])
    idx = np.flatnonzero(cand)
    out = np.full(len(xyz), np.nan)
    for i, nb in zip(idx, cKDTree(xyz[vi]).query_ball_point(xyz[idx], c["radius"][idx] * 1.2)):
        out[i] = (xyz[i] - xyz[vi[nb]].mean(axis=0)) @ up / c["radius"][i]
    return out


def rules() -> dict:
    """{name: function(parts) -> labels}."""
    def gated(g):
        return lambda c: labels_of(default_score(c, g))

    def plus_overhead(c):
        lab = labels_of(default_score(c))
        lab[overhead(c) & (lab >= 0)] = 1
        return lab

    def freed(sparse=False, **kw):
        def rule(c):
            s = default_score(c)
            free = porous_low_layer(c, **kw) & np.isfinite(s)
            if sparse:  # only where the support had to grow past the finest rung
                free &= c["radius"] > FINEST_RUNG * (1 + 1e-9)
            return labels_of(np.where(free, np.minimum(s, 1.0), s))
        return rule

    def not_above_centroid(c):
        s = default_score(c)
        drop = (above_centroid(c) > 0.3) & (c["step"] <= STEP_LIMIT)
        return labels_of(np.where(drop, c["step"] / STEP_LIMIT, s))

    def step_without_surface(c):
        s = default_score(c)
        high = ~np.isfinite(s) & c["valid"] & (c["step"] > STEP_LIMIT)
        s[high] = c["step"][high] / STEP_LIMIT
        return labels_of(s)

    return {
        "default (as built)": gated(GATE),
        "slope gate at 5 cm": gated(0.05),
        "slope gate at 10 cm": gated(0.10),
        "ground under a return 0.5-2 m up within 0.2 m: obstacle": plus_overhead,
        "porous low layer (soil within 0.3 m, top <= 0.5 m) freed": freed(),
        "the same, only where rough (> 5 cm rms)": freed(rough=0.05),
        "the same, only where sparse (support past the finest rung)": freed(sparse=True),
        "no slope where the point is 0.3 r above its support's centroid":
            not_above_centroid,
        "a step over the limit counts without a surface": step_without_surface,
    }


def figures(c: dict, lab: np.ndarray):
    """F1 (all labelled points; ToF within 5 m), false obstacles %, and the worst
    false-obstacle band % among bands of >= 100 ground points."""
    t, p = c["truth"], lab == 1
    keep = (t >= 0) if c["kind"] == "lidar" else (t >= 0) & (c["range"] < 5)
    f1 = classification(p[keep], (t == 1)[keep])["f1"] or 0.0
    g = t == 0
    bands = A.LIDAR_BANDS if c["kind"] == "lidar" else A.TOF_BANDS
    worst = max((100 * p[m].mean() for a, b in bands
                 for m in [g & (c["range"] >= a) & (c["range"] < b)] if m.sum() >= 100),
                default=float("nan"))
    return f1, 100 * p[g].mean(), worst


def main() -> None:
    data = clouds()
    for name, c in data.items():  # the parts rebuild the engine's labels exactly
        assert (labels_of(default_score(c)) == c["label"]).all(), name
    tof = [n for n, c in data.items() if c["kind"] == "tof"]
    head = ["rule", "OS1 F1", "OS1 false obst.", "VLP-32C F1", "VLP-32C false obst.",
            "ToF scenes F1 >= 0.9", "ToF F1 lowest", "ToF scenes with a band > 2 %"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for name, rule in rules().items():
        got = {n: figures(c, rule(c)) for n, c in data.items()}
        lidar = [f"{got[n][0]:.3f} | {got[n][1]:.1f} %" if n in got else "- | -"
                 for n in ("OS1", "VLP-32C")]
        f1s = [got[n][0] for n in tof]
        print(f"| {name} | {' | '.join(lidar)} | {sum(f >= 0.9 for f in f1s)} of {len(tof)} "
              f"| {min(f1s):.3f} | {sum(got[n][2] > 2.0 for n in tof)} |", flush=True)
        if "--per-cloud" in sys.argv:
            for n, (f1, fo, worst) in got.items():
                print(f"|   {n} | F1 {f1:.3f} | false obstacles {fo:.2f} % | worst band "
                      f"{worst:.1f} % |")


if __name__ == "__main__":
    main()
