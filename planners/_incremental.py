"""Component labels of a grid's free space updated where a few cells changed.

An obstacle move on a 1024^2 grid changes a handful of cells, but labelling the connected
components of free space costs ~9 ms (~22 ms at 128^3), as much as a multigrid set-up's
larger steps. Here the old labels are kept where it can be proven that no component split,
merged, appeared or vanished, and patched in a box around the changed cells; otherwise the
caller is told (None) and labels afresh. The box in which the labels may differ is what
the re-planner's next problem patches too (:class:`planners._solve.FreeSpace` with
``previous``): the reached region and the Neumann diagonal (the weighted degree), which
cost ~0.7 and ~1.7 ms over a 1024^2 grid. The same rim argument patches the labels of a
local guess's outside (:class:`planners._box_exits.OutsidePieces`, :func:`box_relabel`).
"""

import numpy as np
import scipy.ndimage as ndi

from ._buffers import POOL

__all__ = ["box_relabel", "components_after_change", "patch_components"]

#: a component patch looks at the changed cells' bounding box grown by this many cells
COMPONENT_MARGIN = 2
#: ... and gives up (the caller labels afresh) above this many cells in the box
COMPONENT_MAX_BOX = 1 << 16


def components_after_change(graph, old_blocked, old_components, blocked,
                            margin=COMPONENT_MARGIN, max_box=COMPONENT_MAX_BOX):
    """``(n_comp, labels)`` of ``blocked`` from those of ``old_blocked``, or None if that
    cannot be shown cheaply (see :func:`box_relabel`; blocked cells are labelled -1)."""
    patch = patch_components(graph, old_blocked, old_components, blocked, margin, max_box)
    return None if patch is None else patch[:2]


def patch_components(graph, old_blocked, old_components, blocked, margin=COMPONENT_MARGIN,
                     max_box=COMPONENT_MAX_BOX, in_place=False):
    """:func:`components_after_change` with the box the labels may differ in:
    ``(n_comp, labels, box)``, ``box`` a tuple of slices (None: the same mask, and the
    labels are the old array), or None. ``in_place``: the old labels are patched and
    returned (their owner lets go of the old ones: a re-planner's last free space), not
    a copy (8 MiB at 1024^2)."""
    n_comp, old_labels = old_components
    changed = np.flatnonzero(old_blocked != blocked)
    if changed.size == 0:
        return n_comp, old_labels, None
    patch = box_relabel(graph, old_blocked, blocked, old_labels, changed, background=-1,
                        masks_free=False, margin=margin, max_box=max_box)
    if patch is None:
        return None
    box, box_labels = patch
    labels = old_labels
    if not in_place:
        labels = POOL.empty(old_labels.shape, old_labels.dtype)  # no fresh pages to fault in
        np.copyto(labels, old_labels)
    labels.reshape(tuple(graph.shape))[box] = box_labels
    return n_comp, labels, box


def box_relabel(graph, old_mask, new_mask, labels, changed, background, masks_free=True,
                margin=COMPONENT_MARGIN, max_box=COMPONENT_MAX_BOX):
    """The connected components of the free cells after a change, from their labels before,
    in a box around the changed cells: ``(box, box_labels)`` (a tuple of slices and the
    labels in it, ``background`` where not free), or None if that cannot be shown cheaply.
    Outside the box the labels stand.

    ``old_mask``, ``new_mask``: bool (n_nodes,), the free cells (``masks_free``) or the
    blocked ones; ``labels``: the components before, ``background`` where not free;
    ``changed``: the flat indices where the masks differ (not empty).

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
    for mask in (old_mask, new_mask):
        free = mask.reshape(shape)[box]
        if not masks_free:
            free = ~free
        box_pieces, count = ndi.label(free, structure=structure)
        if np.unique(box_pieces[rim & free]).size != count:
            return None  # a piece of free space in the box does not touch its rim
        pieces.append(box_pieces)
    old_piece, new_piece = pieces[0][rim], pieces[1][rim]  # the rim is unchanged: same cells
    on = old_piece > 0
    pairs = np.unique(np.stack([old_piece[on], new_piece[on]]), axis=1)
    if not (pairs.shape[1] == np.unique(pairs[0]).size == np.unique(pairs[1]).size):
        return None  # the rim's groups changed: a component split or merged
    old_box = labels.reshape(shape)[box]
    label_of_piece = np.full(pieces[1].max() + 1, background, dtype=labels.dtype)
    label_of_piece[new_piece[on]] = old_box[rim][on]
    return box, label_of_piece[pieces[1]]
