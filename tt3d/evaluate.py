"""How well a scored frame separates obstacles from ground, against per-point truth.

Truth: label > 0 is an obstacle (box, rock, ditch, step, pole), 0 ground, < 0 invalid
(ignored). A point counts where both the truth and the scored frame are valid. Reported
overall and by true range bin, plus the paper's two known failures apart: the false-obstacle
rate on ground within 2 pixels of a depth step of more than 0.3 m (shadow edges) and on
ground beyond 6 m.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

RANGE_BINS = ((0.0, 2.0), (2.0, 4.0), (4.0, 6.0), (6.0, 7.5))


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
             distance: np.ndarray) -> dict:
    """Metrics of a scored frame against truth; all arrays of one shape ((H, W) or (N,))."""
    if not (score.shape == pred_label.shape == truth.shape == distance.shape):
        raise ValueError(f"shapes differ: score {score.shape}, truth {truth.shape}")
    ok = (truth >= 0) & (pred_label >= 0) & np.isfinite(score)
    obstacle = truth > 0
    pred = pred_label == 1
    out = classification(pred[ok], obstacle[ok])
    out["roc_auc"] = roc_auc(score[ok], obstacle[ok])
    out["by_range"] = {}
    for lo, hi in RANGE_BINS:
        m = ok & (distance >= lo) & (distance < hi)
        out["by_range"][f"{lo:g}-{hi:g} m"] = classification(pred[m], obstacle[m])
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
