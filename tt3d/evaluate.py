"""How well a scored frame separates obstacles from ground, against per-point truth.

Truth: label > 0 is an obstacle (box, rock, ditch, step, pole), 0 ground, < 0 invalid or
left out (``tt3d.sim``'s IGNORE border; a data set's classes mapped by a ``ClassMap``). A
point counts where the truth is labelled and the scored cloud has it; a point the score
left unknown counts as not obstacle. Reported overall and by true range bin, plus the
paper's two known failures apart: the false-obstacle rate on ground within 2 pixels of a
depth step of more than 0.3 m (shadow edges) and on ground beyond 6 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

RANGE_BINS = ((0.0, 2.0), (2.0, 4.0), (4.0, 6.0), (6.0, 7.5))  # a ToF camera's range
LIDAR_BINS = ((0.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, np.inf))
#: the farthest 5 % of the truth's points beyond this (metres): a lidar's range, its bins
TOF_RANGE = 7.5
ROLES = ("traversable", "obstacle", "ignore")


@dataclass(frozen=True)
class ClassMap:
    """Which label ids of a data set are traversable, obstacle or left out (``tt3d eval
    --classes``): ``classes`` {id: (name, role)}, role one of ``ROLES``; an id not listed is
    left out."""

    name: str
    classes: dict

    @classmethod
    def from_dict(cls, d, where: str = "classes") -> ClassMap:
        """From a class file's mapping (``name``, ``classes: {id: [name, role]}``);
        ParameterError naming what is wrong."""
        from tt3d.errors import ParameterError

        if not isinstance(d, dict) or not isinstance(d.get("classes"), dict):
            raise ParameterError(f"{where}: a class file maps 'classes' to {{id: [name, "
                                 f"role]}}")
        out = {}
        for k, v in d["classes"].items():
            if (not isinstance(k, int) or isinstance(k, bool) or not isinstance(v, list)
                    or len(v) != 2 or v[1] not in ROLES):
                raise ParameterError(f"{where}: class {k!r}: {v!r} is not [name, role] with "
                                     f"an integer id and a role of {list(ROLES)}")
            out[k] = (str(v[0]), v[1])
        return cls(str(d.get("name", where)), out)

    def truth(self, ids: np.ndarray) -> np.ndarray:
        """``evaluate``'s truth (int64, ids' shape) of label ``ids``: 1 obstacle,
        0 traversable, -1 left out."""
        ids = np.asarray(ids).astype(np.int64)
        out = np.full(ids.shape, -1, np.int64)
        for k, (_, role) in self.classes.items():
            if role != "ignore":
                out[ids == k] = 1 if role == "obstacle" else 0
        return out


def range_bins(distance: np.ndarray) -> tuple:
    """A ToF camera's bins (``RANGE_BINS``), or a lidar's (``LIDAR_BINS``) where the farthest
    5 % of the finite ``distance`` lie beyond ``TOF_RANGE``."""
    d = distance[np.isfinite(distance)]
    return LIDAR_BINS if d.size and np.percentile(d, 95) > TOF_RANGE else RANGE_BINS


def roc_auc(score: np.ndarray, positive: np.ndarray) -> float | None:
    """Mann-Whitney ROC AUC of ``score`` for ``positive`` (ties count one half).

    >>> roc_auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([False, False, True, True]))
    0.75
    """
    from scipy.stats import rankdata

    n1 = int(positive.sum())
    n0 = int(positive.size - n1)
    if n1 == 0 or n0 == 0:
        return None
    ranks = rankdata(score)
    return float((ranks[positive].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def classification(pred: np.ndarray, truth: np.ndarray) -> dict:
    """Precision, recall, F1 and IoU of the obstacle class; None where undefined."""
    tp = int((pred & truth).sum())
    fp = int((pred & ~truth).sum())
    fn = int((~pred & truth).sum())

    def ratio(a, b):
        return None if b == 0 else a / b

    precision, recall = ratio(tp, tp + fp), ratio(tp, tp + fn)
    f1 = None if not precision or not recall else 2 * precision * recall / (precision +
                                                                          recall)
    return {"points": int(pred.size), "obstacles": int(truth.sum()), "tp": tp, "fp": fp,
            "fn": fn, "precision": precision, "recall": recall, "f1": f1,
            "iou": ratio(tp, tp + fp + fn)}


def shadow_edges(true_distance: np.ndarray, step: float = 0.3, width: int = 2) -> np.ndarray:
    """(H, W) pixels within ``width`` pixels of a depth step of more than ``step`` metres."""
    d = np.nan_to_num(true_distance, nan=1e3)
    edge = np.zeros(d.shape, bool)
    jump_x = np.abs(np.diff(d, axis=1)) > step
    jump_y = np.abs(np.diff(d, axis=0)) > step
    edge[:, 1:] |= jump_x
    edge[:, :-1] |= jump_x
    edge[1:] |= jump_y
    edge[:-1] |= jump_y
    return ndimage.binary_dilation(edge, iterations=width)


def evaluate(score: np.ndarray, pred_label: np.ndarray, truth: np.ndarray,
             distance: np.ndarray, bins: tuple | None = None,
             valid: np.ndarray | None = None) -> dict:
    """Metrics of a scored frame against truth; all arrays of one shape ((H, W) or (N,)).
    ``bins``: the range bins (metres), default ``range_bins(distance)``. ``valid``: the
    scored cloud's points (bool); its points the score left unknown (label -1) count as
    not obstacle, as ``bench/accuracy.py`` counts them (a tool that leaves a point unknown
    has not called it an obstacle), and their share is ``unscored``. Without ``valid``,
    only the scored points count. The ROC AUC is of the scored points."""
    if not (score.shape == pred_label.shape == truth.shape == distance.shape):
        raise ValueError(f"shapes differ: score {score.shape}, truth {truth.shape}")
    scored = (pred_label >= 0) & np.isfinite(score)
    ok = (truth >= 0) & (scored if valid is None else valid)
    obstacle = truth > 0
    pred = pred_label == 1
    out = classification(pred[ok], obstacle[ok])
    out["unscored"] = float((~scored[ok]).mean()) if ok.any() else None
    out["roc_auc"] = roc_auc(score[ok & scored], obstacle[ok & scored])
    out["by_range"] = {}
    for lo, hi in bins or range_bins(distance):
        m = ok & (distance >= lo) & (distance < hi)
        name = f"{lo:g}-{hi:g} m" if np.isfinite(hi) else f"> {lo:g} m"
        out["by_range"][name] = classification(pred[m], obstacle[m])
    ground = ok & (truth == 0)
    far = ground & (distance > 6.0)
    out["false_obstacles_beyond_6m"] = _rate(pred, far)
    if truth.ndim == 2:
        edges = ground & shadow_edges(distance)
        out["false_obstacles_shadow_edges"] = _rate(pred, edges)
    return out


def _rate(pred, mask):
    n = int(mask.sum())
    return {"points": n, "rate": None if n == 0 else float(pred[mask].mean())}
