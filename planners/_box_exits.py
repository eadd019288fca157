"""The outside of a local box: a constant change on each connected piece (plant and goal moves).

Why: a plant that moves by one cell *along* a corridor shifts the whole map behind it by a
constant, the potential drop of one cell of corridor (1 / (g w) for a corridor w cells wide
and conductance g): the current between the old and the new cell is gone, and nothing else
changes. A box solve with zero outside (:mod:`planners._local_correction`) cannot hold that
shift; it leaves a residual of about 1 / L on the box's faces (L its length), and the warm
solve then needs as many iterations as from no guess at all (1024^2 serpentine, box of
radius 64: residual 2.7e-3, 5 CG iterations; a move across the corridor needs none).

Where the box cuts free space outside it into several connected pieces, each piece that holds
no moved cell takes no net change of current through its faces with the box (exactly: its
sources did not change). Inside a corridor its change is also constant away from those faces.
So the guess takes the change of each piece as a constant ``c_k`` (0 on the largest piece, the
reference: the map is only defined up to a constant), the box's change as the box solve with
those values outside, and solves for the ``c_k`` from zero net change of current through
every other piece's faces. That is a K x K system, the Schur complement of the box onto the
pieces (symmetric; the constants of a piece that only touches box cells cut off from the
rest are left at 0 by a least-squares solve). On the 1024^2 serpentine, a move along the
corridor: residual 2.7e-3 -> 2.4e-10, 5 -> 0 iterations.

Both guesses leave a residual only on the outside cells next to the box (inside the box both
solve the box's rows exactly, and further out the old map still holds), computed here from
the box's faces alone; the pieces' constants are taken where they at least halve it
(:data:`KEEP_BELOW`), so in open space, where the outside is one piece or the pieces are not
corridors, nothing changes.

Cost, once per box and operator (kept with the box's factor by
:class:`~planners._local_correction.BoxFactors`): labelling the outside (a pass over the grid:
4 ms at 1024^2, 19 ms at 128^3, and about as much again for the pieces' cells) and K solves
with the box's factor; per move, a K x K solve and adding ``c_k`` to the cells of the pieces
that are not the reference. The pieces are made where
the box is kept for several moves of a walking plant (boxes of radius 8 and more, which
stay put for radius / 4 moves), else once a second move uses the box: in 3-D (boxes of
radius 4, a new one at every step) a pass over the grid per move would not pay in open
space, where the pieces change nothing (one piece, or small pockets the faces cut off).
"""

import time
from collections import namedtuple

import numpy as np

from ._buffers import POOL
from ._jit import njit
from ._refresh import neighbour_index

__all__ = ["BoxExits", "KEEP_BELOW", "OutsidePieces", "PiecesGuess", "MAX_PIECES",
           "add_guess", "grown_enough"]

#: boxes cutting off more pieces than this get none of their constants: each costs a box
#: solve and a column of the box's size (the 1024^2 serpentine's 129^2 box cuts off 13; a
#: box among random blocks, many small pockets that do not pay)
MAX_PIECES = 64

#: the pieces' constants are taken where they leave less than this share of the face
#: residual without them: one CG iteration cuts it ~10 times, so less would not save one,
#: and where nothing outside shifts they only move the residual by round-off
KEEP_BELOW = 0.5

#: :meth:`BoxExits.guess`: the box's change, the constants of the shifted pieces (None:
#: the zero-outside answer is kept), the norm of the residual left on the outside cells next
#: to the box, and that of the zero-outside answer
PiecesGuess = namedtuple("PiecesGuess", "delta constants residual baseline")


class BoxExits:
    """The connected pieces of free space outside a box and their coupling through it.

    Parameters
    ----------
    graph : GridGraph
    unknown : ndarray of bool (n_nodes,)
        The solved cells.
    cells : ndarray of int64
        The box's solved cells (sorted flat indices), as in the box system.
    factor : object with ``solve``
        The box system's factor (zero outside).
    pieces : OutsidePieces, optional
        Where the last outside's labelling is kept (an obstacle's ball, move after move);
        default: labelled afresh.

    Attributes
    ----------
    n_pieces : int
        Pieces that touch the box, the reference included (0: none outside).
    n_shifted : int
        Cells of the pieces other than the reference (their constants apply there).
    """

    def __init__(self, graph, unknown, cells, factor, pieces=None):
        shape = tuple(graph.shape)
        inside = np.zeros(graph.n_nodes, dtype=bool)
        inside[cells] = True
        outside = unknown & ~inside
        coords = np.array(np.unravel_index(cells, shape))
        box_at, out_at, g_at = [], [], []  # the box's faces: (box cell, outside cell, g)
        for axis, g in enumerate(graph.axis_conductance):
            for step in (-1, 1):
                neighbour, exists = neighbour_index(coords, axis, step, shape, graph.periodic)
                use = exists & outside[neighbour]
                box_at.append(np.flatnonzero(use))
                out_at.append(neighbour[use])
                g_at.append(np.full(box_at[-1].size, float(g)))
        self.n_pieces = 0
        self.n_shifted = 0
        if not sum(a.size for a in box_at):
            return
        self._box_at = np.concatenate(box_at)
        out_at = np.concatenate(out_at)
        self._g = np.concatenate(g_at)
        if pieces is None:
            pieces = OutsidePieces()  # labelled afresh, kept nowhere
        labels, n_labels, all_sizes = pieces.label(graph, outside)
        piece_of_face = labels[out_at]
        # the pieces in the order the faces first meet them, not by label: the same
        # constants, in the same order, whatever numbered the pieces (a patched labelling)
        touching, first = np.unique(piece_of_face, return_index=True)
        touching = touching[np.argsort(first)]
        self.n_pieces = int(touching.size)
        # the cells next to the box, each once (their residual is what the guesses leave)
        self._cell_of_face = np.unique(out_at, return_inverse=True)[1]
        self._n_face_cells = int(self._cell_of_face.max()) + 1
        if not 2 <= touching.size <= MAX_PIECES + 1:  # the reference and MAX_PIECES more
            return
        sizes = all_sizes[touching]
        others = touching[np.arange(touching.size) != np.argmax(sizes)]
        index = np.full(n_labels + 1, -1, dtype=np.int32)
        index[others] = np.arange(others.size)
        self._piece = index[piece_of_face]  # per face: which constant, -1 the reference
        # kept with the box: 4-byte indices (the shifted pieces may be half the grid)
        self._members, self._member_piece = pieces.members(others, index,
                                                           int(all_sizes[others].sum()))
        self.n_shifted = int(self._members.size)
        k = others.size
        own = self._own = self._piece >= 0  # faces onto a piece that takes a constant
        face_piece = self._piece[own]
        # phi_j: the box's answer to value 1 on piece j's outside cells (0 elsewhere)
        drive = np.zeros((cells.size, k))
        np.add.at(drive, (self._box_at[own], face_piece), self._g[own])
        self._phi = np.asarray(factor.solve(drive)).reshape(cells.size, k)
        # net current into piece i: sum over its faces of g (box value - c_i)
        total_g = np.bincount(face_piece, weights=self._g[own], minlength=k)
        coupling = np.zeros((k, k))
        np.add.at(coupling, face_piece, self._g[own, None] * self._phi[self._box_at[own]])
        self._system = np.diag(total_g) - coupling

    def guess(self, delta):
        """The better of the zero-outside ``delta`` (the box solve's answer) and its
        improvement by the pieces' constants: a :data:`PiecesGuess`."""
        if self.n_pieces == 0:  # nothing outside touches the box: no residual left there
            return PiecesGuess(delta, None, 0.0, 0.0)
        current = self._g * delta[self._box_at]
        before = self._face_residual(current)
        if self.n_shifted == 0:
            return PiecesGuess(delta, None, before, before)
        own = self._own
        drive = np.bincount(self._piece[own], weights=current[own],
                            minlength=self._phi.shape[1])
        constants = np.linalg.lstsq(self._system, drive, rcond=None)[0]
        improved = delta + self._phi @ constants
        outside_value = np.where(own, constants[np.maximum(self._piece, 0)], 0.0)
        after = self._face_residual(self._g * (improved[self._box_at] - outside_value))
        if not after < KEEP_BELOW * before:  # (constants of round-off size, where the box's
            return PiecesGuess(delta, None, before, before)  # outside does not shift at all)
        return PiecesGuess(improved, constants, after, before)

    def apply(self, x, constants):
        """Add the pieces' constants to ``x`` (n_nodes,) in place."""
        add_constants(x, self._members, self._member_piece, np.asarray(constants, dtype=float))

    def _face_residual(self, current):
        """Norm of the residual on the outside cells next to the box, from the currents
        through the faces (box value minus outside value, times g)."""
        per_cell = np.bincount(self._cell_of_face, weights=current, minlength=self._n_face_cells)
        return float(np.sqrt(np.dot(per_cell, per_cell)))


def grown_enough(ratio, previous, residual, previous_residual, contained):
    """The rule that ends a local guess's growth (a plant's box, an obstacle's ball): with
    no pieces (``residual`` None), once the change on its open sides relative to its peak
    (``ratio``) is ``contained`` or fell less than ten times since the region half as wide
    (``previous``); with pieces, the same for the residual left on its faces."""
    if residual is None:
        return ratio <= contained or (previous is not None and ratio > 0.1 * previous)
    return residual <= contained or (previous_residual is not None
                                     and residual > 0.1 * previous_residual)


#: a local guess's next region (a box or ball twice as wide) is assumed to cost this many
#: times the last one per axis: 2^dim times the cells, and factors that grow faster than
#: their cells (a banded factor's work goes with cells x bandwidth)
GROWTH_COST_PER_AXIS = 3.0


def next_region_late(deadline, last_seconds, dim):
    """Whether the next, twice as wide region of a local guess would end past a
    ``time.perf_counter()`` deadline (None: none), the last one having taken
    ``last_seconds``: under an on-line update's time budget it is then not made."""
    if deadline is None:
        return False
    return time.perf_counter() + last_seconds * GROWTH_COST_PER_AXIS**dim > deadline


def add_guess(x0, cells, delta, exits, constants):
    """Add a local guess to ``x0`` in place: ``delta`` at ``cells`` and, where the pieces
    outside took ``constants`` (not None), those; returns the cells outside shifted."""
    shifted = 0
    if constants is not None:
        exits.apply(x0, constants)
        shifted = exits.n_shifted
    x0[cells] += delta
    return shifted


class OutsidePieces:
    """The connected pieces of a box's or ball's outside, kept for the next one.

    An obstacle moving back and forth leaves the same outside around its ball, and one
    moving on changes it only around the ball. So the last labelling is kept: reused as it
    is where the outside did not change, patched in a box around the cells that changed
    where that is exact (:func:`planners._incremental.box_relabel`), else labelled afresh
    (:func:`outside_labels`); and so are the cells of the pieces that take constants, while
    the labels and those pieces stay. The labels' numbers may then differ from a fresh
    labelling's, the partition may not (tested); :class:`BoxExits` does not depend on them.
    Measured at 1024^2: on the serpentine (an obstacle moving across the corridor) a
    labelling 3.5 ms and its sizes 0.7 ms; comparing an outside with the last 0.17 ms.
    """

    def __init__(self):
        #: how many outsides were labelled afresh, patched, and found unchanged
        self.counts = {"labelled": 0, "patched": 0, "unchanged": 0}
        self._outside = None  # bool (n_nodes,): the outside last labelled
        self._grid = None  # (shape, periodic) of its grid
        self._labels = None
        self._n_labels = 0
        self._sizes = None  # cells per label, label 0 (not outside) included
        self._members = None  # (pieces, members, piece of each member) last asked for

    def label(self, graph, outside):
        """(labels, count, cells per label) of ``outside`` (bool, n_nodes): the pieces
        numbered from 1, 0 elsewhere (flat int32), as :func:`outside_labels`."""
        from ._incremental import box_relabel

        last = self._outside
        grid = (tuple(graph.shape), tuple(graph.periodic))
        if last is not None and self._grid == grid:
            changed = np.flatnonzero(last != outside)
            if changed.size == 0:
                self.counts["unchanged"] += 1
                return self._labels, self._n_labels, self._sizes
            patch = box_relabel(graph, last, outside, self._labels, changed, background=0)
            if patch is not None:
                box, box_labels = patch
                view = self._labels.reshape(tuple(graph.shape))[box]
                bins = self._n_labels + 1
                self._sizes += (np.bincount(box_labels.ravel(), minlength=bins)
                                - np.bincount(view.ravel(), minlength=bins))
                view[...] = box_labels
                last[changed] = outside[changed]
                self._members = None
                self.counts["patched"] += 1
                return self._labels, self._n_labels, self._sizes
        self._labels, self._n_labels = outside_labels(graph, outside)
        self._sizes = label_sizes(self._labels, self._n_labels)
        self._outside = outside.copy()
        self._grid = grid
        self._members = None
        self.counts["labelled"] += 1
        return self._labels, self._n_labels, self._sizes

    def members(self, pieces, index, count):
        """:func:`piece_members` of the last labelling for the labels ``pieces`` (numbered
        by ``index``, in that order), kept while the labels and those pieces stay."""
        kept = self._members
        if kept is not None and np.array_equal(kept[0], pieces):
            return kept[1], kept[2]
        wide = self._labels.size >= 2**31
        members, piece = piece_members(self._labels, index, wide, count)
        self._members = (pieces.copy(), members, piece)
        return members, piece


def outside_labels(graph, outside):
    """(labels, count): the connected pieces of the cells ``outside`` (bool, n_nodes),
    numbered from 1, 0 elsewhere, as a flat int32 array (``scipy.ndimage.label`` on the grid;
    with periodic axes, :meth:`GridGraph.connected_components`, which merges across them)."""
    import scipy.ndimage as ndi

    if any(graph.periodic):
        count, labels = graph.connected_components(~outside)
        return (labels + 1).astype(np.int32), int(count)
    structure = ndi.generate_binary_structure(graph.dim, 1)
    labels = POOL.empty(tuple(graph.shape), np.int32)  # reused: no fresh pages to fault in
    count = ndi.label(outside.reshape(tuple(graph.shape)), structure=structure, output=labels)
    return labels.reshape(-1), int(count)


def piece_members(labels, index, wide, count=None):
    """The cells whose piece takes a constant (``index[label] >= 0``) and that constant's
    number, in cell order: int32 arrays (int64 cells if ``wide``); ``count``, how many there
    are, if known (the pieces' sizes), else a pass over ``labels`` counts them."""
    if count is None:
        count = _count_members(labels, index)
    members = np.empty(count, dtype=np.int64 if wide else np.int32)
    piece = np.empty(count, dtype=np.int32)
    _fill_members(labels, index, members, piece)
    return members, piece


@njit
def label_sizes(labels, n_labels):
    """Cells per label ``0..n_labels`` (``np.bincount(labels, minlength=n_labels + 1)``,
    without its conversion of the int32 labels to int64 first: 3.2 against ~0.9 ms at
    1024^2). Four counters per label, one per cell modulo 4: the long runs of one label
    would otherwise chain every increment to the last (2.2 ms)."""
    acc = np.zeros((4, n_labels + 1), dtype=np.int64)
    n = labels.size
    m = n - n % 4
    for i in range(0, m, 4):
        acc[0, labels[i]] += 1
        acc[1, labels[i + 1]] += 1
        acc[2, labels[i + 2]] += 1
        acc[3, labels[i + 3]] += 1
    for i in range(m, n):
        acc[0, labels[i]] += 1
    return acc[0] + acc[1] + acc[2] + acc[3]


@njit
def _count_members(labels, index):
    count = 0
    for v in labels:
        if index[v] >= 0:
            count += 1
    return count


@njit
def _fill_members(labels, index, members, piece):
    k = 0
    for cell in range(labels.size):
        j = index[labels[cell]]
        if j >= 0:
            members[k] = cell
            piece[k] = j
            k += 1


@njit
def add_constants(x, members, piece, constants):
    """x[members] += constants[piece], in place."""
    for k in range(members.size):
        x[members[k]] += constants[piece[k]]
