"""Which side of the threshold is 'obstacle'? ROC AUC of the literal score (eqs. 1-5) against
ground-truth obstacle labels on simulated CamCube frames, for both normal modes and noise
levels. AUC > 0.5: high score = obstacle; AUC < 0.5: the polarity is inverted.

    .venv/bin/python bench/polarity.py

Prints a markdown table (docs/method.md quotes it).
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tt3d.cloud import Cloud  # noqa: E402
from tt3d.engine.score import score_cloud  # noqa: E402
from tt3d.params import ScoreParams  # noqa: E402
from tt3d.sim import CONTAINER, ROCK, Camera, simulate  # noqa: E402


def auc(score, positive):
    """Mann-Whitney ROC AUC; ties count one half."""
    from scipy.stats import rankdata

    ok = np.isfinite(score)
    s, y = score[ok], positive[ok]
    r = rankdata(s)
    n1 = int(y.sum())
    n0 = len(y) - n1
    return (r[y].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)


def main():
    print("| noise | normals | AUC all obstacles | container only | rocks only |"
          " obstacle fraction (auto) |")
    print("|---|---|---|---|---|---|")
    for k in (0, 1, 3):
        cam = Camera(noise_floor=0.005 * k, noise_rel=0.002 * k)
        for mode in ("scale", "base"):
            vals = []
            for seed in (0, 1, 2):
                f = simulate(camera=cam, seed=seed, noise=k > 0)
                r = score_cloud(Cloud.from_xyz(f.xyz), ScoreParams(method="paper", normals=mode))
                ok = f.label >= 0
                s, lab = r.score[ok], f.label[ok]
                vals.append((auc(s, lab > 0), auc(s[lab != ROCK], lab[lab != ROCK] == CONTAINER),
                             auc(s[lab != CONTAINER], lab[lab != CONTAINER] == ROCK),
                             r.obstacle_fraction))
            m = np.mean(vals, axis=0)
            print(f"| x{k} | {mode} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} | {m[3]:.3f} |")
    print("\nmeans over seeds 0, 1, 2; noise x1 = 5 mm + 0.2 % of range (1 sigma)")


if __name__ == "__main__":
    main()
