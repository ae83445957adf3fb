"""A plain Python walk of one ball query over a tt3d k-d tree: the reference the grouped
numba kernel (``kdtree._ball_moments_grouped``) must equal bit for bit.

It visits the tree as the kernel's docstring says a lone query does: a node whose farthest
corner lies in the ball is added whole (its moments shifted to the query's value), a node
whose nearest point lies outside is skipped, a leaf the surface cuts is tested point by
point; children are visited left first. Sums run in the kernel's order and with its
formulas, so equal bits prove that grouping queries into lanes changes nothing.
"""

import numpy as np


def ball_row(tree, values, weights, nodes, radius: float, i: int, full: bool = True):
    """Packed moments (10,) of ``values`` (M, 3, tree order) over the ball around tree
    point ``i``; ``nodes`` = ``kdtree._node_moments`` of the same values and weights."""
    xyz, box = tree.xyz, tree.box
    r2 = float(radius) * float(radius)
    q = xyz[:, i]
    s = values[i]
    acc = [0.0] * 10
    stack = [0]
    while stack:
        node = stack.pop()
        cnt = nodes[node, 0]
        if cnt == 0.0:
            continue
        lo, hi = box[node, 0::2], box[node, 1::2]
        near = [max(max(lo[d] - q[d], q[d] - hi[d]), 0.0) for d in range(3)]
        far = [max(-(lo[d] - q[d]), -(q[d] - hi[d])) for d in range(3)]
        near_ok = (near[0] * near[0] + near[1] * near[1]) + near[2] * near[2] <= r2
        far_ok = (far[0] * far[0] + far[1] * far[1]) + far[2] * far[2] <= r2
        if far_ok:
            m, c = nodes[node, 1:4], nodes[node, 4:10]
            d = [m[k] - s[k] for k in range(3)]
            acc[0] += cnt
            for k in range(3):
                acc[1 + k] += cnt * d[k]
            acc[4] += c[0] + cnt * d[0] * d[0]
            acc[7] += c[3] + cnt * d[1] * d[1]
            acc[9] += c[5] + cnt * d[2] * d[2]
            if full:
                acc[5] += c[1] + cnt * d[0] * d[1]
                acc[6] += c[2] + cnt * d[0] * d[2]
                acc[8] += c[4] + cnt * d[1] * d[2]
            continue
        if not near_ok:
            continue
        if tree.right[node] >= 0:
            stack += [tree.right[node], tree.left[node]]  # left popped first
            continue
        for t in range(tree.start[node], tree.end[node]):
            dx, dy, dz = xyz[0, t] - q[0], xyz[1, t] - q[1], xyz[2, t] - q[2]
            if not (dx * dx + dy * dy) + dz * dz <= r2:
                continue
            f = weights[t]
            d = [values[t, k] - s[k] for k in range(3)]
            acc[0] += f
            for k in range(3):
                acc[1 + k] += f * d[k]
            acc[4] += f * (d[0] * d[0])
            acc[7] += f * (d[1] * d[1])
            acc[9] += f * (d[2] * d[2])
            if full:
                acc[5] += f * (d[0] * d[1])
                acc[6] += f * (d[0] * d[2])
                acc[8] += f * (d[1] * d[2])
    out = np.full(10, np.nan)
    n = acc[0]
    out[0] = n
    if n == 0.0:
        return out
    u = [acc[1 + k] / n for k in range(3)]
    out[1:4] = [s[k] + u[k] for k in range(3)]
    out[4] = max(acc[4] / n - u[0] * u[0], 0.0)
    out[7] = max(acc[7] / n - u[1] * u[1], 0.0)
    out[9] = max(acc[9] / n - u[2] * u[2], 0.0)
    if full:
        out[5] = acc[5] / n - u[0] * u[1]
        out[6] = acc[6] / n - u[0] * u[2]
        out[8] = acc[8] / n - u[1] * u[2]
    return out
