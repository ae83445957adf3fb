"""The step envelope's grid of cells (``tt3d.engine.terrain.ground_envelope``): square cells
in the plane normal to up, each occupied cell holding its lowest height, stored either as a
dense flat grid (nu x span,) of every cell (inf where empty) or as sorted int64 keys
u x span + v of the occupied cells with their lowest heights in that order (a survey's
sparse cells). Shared by the envelope, the hollows and the visible-ground rule
(``tt3d.engine.visible``)."""

from __future__ import annotations

import numpy as np
from numba import njit

from tt3d.engine.cells import first_at_least

#: the lowest height of an occupied cell that holds no ground of its own (a lone low, or a
#: cell whose returns were all seen through the ground): finite, so the cell takes its
#: envelope from its neighbours; never lower than any of them
NO_GROUND = 1e300


@njit(cache=True, nogil=True)
def slot(cells, low, span, dense, u, v):
    """Index into ``low`` of the occupied cell (u, v), -1 if none (see the module doc)."""
    if u < 0 or v < 0 or v >= span:
        return -1
    key = u * span + v
    if dense:
        return key if key < low.shape[0] and low[key] < np.inf else -1
    lo = first_at_least(cells, key)  # a binary search of the sorted cell keys
    return lo if lo < cells.shape[0] and cells[lo] == key else -1
