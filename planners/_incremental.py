"""Obstacle-dependent grid arrays updated where a few cells changed, instead of recomputed.

An obstacle move on a 1024^2 grid changes a handful of cells, but the weighted degree and the
connected components of free space are n-long: recomputed they cost ~11 ms and ~9 ms per move
(~25 ms and ~22 ms at 128^3), as much as a multigrid set-up's larger steps. Here both are
patched in a box around the changed cells. The degree patch is bit-identical to a full
recomputation; the component patch keeps the old labels and applies only where it can prove
that no component split, merged, appeared or vanished, and otherwise says so (None), so the
caller labels afresh.
"""

import numpy as np
import scipy.ndimage as ndi

from ._refresh import dilate, neighbour_index

__all__ = ["components_after_change", "degree_at"]

#: a component patch looks at the changed cells' bounding box grown by this many cells
COMPONENT_MARGIN = 2
#: ... and gives up (the caller labels afresh) above this many cells in the box
COMPONENT_MAX_BOX = 1 << 16


def degree_at(graph, free, cells):
    """Weighted degree of the grid cells ``cells`` (flat indices) with free cells ``free``
    (bool, flat), summed in the order of :meth:`GridGraph.degree` (axis by axis, forward edge
    before backward edge), so the values are the same bit for bit."""
    shape = tuple(graph.shape)
    coords = np.array(np.unravel_index(cells, shape))
    here = free[cells]
    out = np.zeros(cells.size)
    for axis, g in enumerate(graph.axis_conductance):
        for step in (1, -1):
            nb, exists = neighbour_index(coords, axis, step, shape, graph.periodic)
            out += g * (here & exists & free[nb])
    return out


def degree_after_change(graph, old_blocked, old_degree, blocked, max_changed):
    """``graph.degree(blocked)`` from the degree of ``old_blocked``, or None where more than
    ``max_changed`` cells differ (recomputing is then as cheap)."""
    changed = np.flatnonzero(old_blocked != blocked)
    if changed.size > max_changed:
        return None
    out = old_degree.copy()
    if changed.size:
        cells = dilate(graph, changed)
        out[cells] = degree_at(graph, ~blocked, cells)
    return out


def components_after_change(graph, old_blocked, old_components, blocked,
                            margin=COMPONENT_MARGIN, max_box=COMPONENT_MAX_BOX):
    """``(n_comp, labels)`` of ``blocked`` from those of ``old_blocked``, or None if that
    cannot be shown cheaply.

    Let B be the bounding box of the changed cells grown by ``margin``, and its rim the cells
    of B with a neighbour outside B (unchanged cells). Paths between cells outside B are the
    same as before except for their stretches through B, which enter and leave it at rim
    cells. So if the free rim cells fall into the same groups when connected within B before
    and after, and every piece of free space within B touches the rim, before and after,
    then each component keeps its cells outside B and its rim cells, no component is made or
    lost, and the old labels stand, with the cells inside B labelled after the rim cells
    their piece touches. Anything else (a piece cut off or sealed in the box, two pieces
    joined, a box too large or reaching across a periodic seam): None.
    """
    n_comp, old_labels = old_components
    changed = np.flatnonzero(old_blocked != blocked)
    if changed.size == 0:
        return n_comp, old_labels
    shape = tuple(graph.shape)
    coords = np.unravel_index(changed, shape)
    lo = [int(c.min()) - margin for c in coords]
    hi = [int(c.max()) + margin + 1 for c in coords]
    for axis, n in enumerate(shape):
        if graph.periodic[axis] and (lo[axis] < 0 or hi[axis] > n or hi[axis] - lo[axis] == n):
            return None  # the box would reach across the seam, where labelling cannot see
        lo[axis], hi[axis] = max(lo[axis], 0), min(hi[axis], n)  # a grid face: no outside
    if np.prod([h - l for l, h in zip(lo, hi, strict=True)]) > max_box:
        return None
    # the rim: box faces with cells outside them (a grid face has none, unless it wraps)
    rim = np.zeros([h - l for l, h in zip(lo, hi, strict=True)], dtype=bool)
    for axis, n in enumerate(shape):
        periodic = graph.periodic[axis]
        face = [slice(None)] * len(shape)
        if lo[axis] > 0 or periodic:
            face[axis] = 0
            rim[tuple(face)] = True
        if hi[axis] < n or periodic:
            face[axis] = -1
            rim[tuple(face)] = True
    box = tuple(slice(l, h) for l, h in zip(lo, hi, strict=True))
    structure = ndi.generate_binary_structure(len(shape), 1)
    pieces = []
    for mask in (old_blocked, blocked):
        free = ~mask.reshape(shape)[box]
        labels, count = ndi.label(free, structure=structure)
        if np.unique(labels[rim & free]).size != count:
            return None  # a piece of free space in the box does not touch its rim
        pieces.append(labels)
    old_piece, new_piece = pieces[0][rim], pieces[1][rim]  # the rim is unchanged: same cells
    on = old_piece > 0
    pairs = np.unique(np.stack([old_piece[on], new_piece[on]]), axis=1)
    if not (pairs.shape[1] == np.unique(pairs[0]).size == np.unique(pairs[1]).size):
        return None  # the rim's groups changed: a component split or merged
    labels = old_labels.copy()
    box_labels = labels.reshape(shape)[box]
    label_of_piece = np.full(pieces[1].max() + 1, -1, dtype=labels.dtype)
    label_of_piece[new_piece[on]] = box_labels[rim][on]
    box_labels[...] = label_of_piece[pieces[1]]
    return n_comp, labels
