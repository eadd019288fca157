"""Occupancy maps: images, generated mazes and random obstacle fields.

Every function returns a boolean array ``blocked`` indexed ``[row, col]`` (or ``[i0, i1, ...]``
in n-D), ``True`` where an obstacle sits. The array's flat C-order index is the node index of a
:class:`planners.GridGraph` of the same shape, so ``blocked.ravel()`` is the ``blocked`` mask a
solver takes.
"""

from __future__ import annotations

import os

import numpy as np

from ._jit import njit

__all__ = ["load_map", "serpentine_maze", "dfs_maze", "random_blocks", "free_cells"]


def _rng(seed):
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def _shape(size, dims=2, name="size"):
    if np.isscalar(size):
        size = (size,) * dims
    shape = tuple(int(s) for s in size)
    if len(shape) < 1 or any(s < 1 for s in shape):
        raise ValueError(f"{name} must be positive, got {size!r}")
    return shape


#: full-scale value of the greyscale modes whose conversion to RGBA clips at 255: 16-bit
#: (Pillow opens 16-bit PNGs as I;16, older Pillow as I) and float. Mode I (32-bit integer)
#: is read as 16-bit data, not by its 32-bit range: that is what it holds from a 16-bit file,
#: and dividing those by 2**31 - 1 would make the whole map an obstacle; a 32-bit image with
#: values above 65535 is refused.
_FULL_SCALE = {"I;16": 65535, "I;16L": 65535, "I;16B": 65535, "I;16N": 65535, "I": 65535,
               "F": 1.0}


def _wide_luminance(image, path):
    """Luminance in [0, 1] of a 16-bit (modes I;16* and I) or float (F) greyscale image,
    divided by the mode's full scale in :data:`_FULL_SCALE`; pixels equal to the image's
    transparent value read as free."""
    values = np.asarray(image, dtype=float)
    full = _FULL_SCALE[image.mode]
    if not (np.isfinite(values).all() and values.min() >= 0.0 and values.max() <= full):
        hint = (" (mode I is read as 16-bit data; save a 32-bit map as 16-bit or float)"
                if image.mode == "I" else "")
        raise ValueError(f"map image {path}: mode {image.mode} pixel values must lie in "
                         f"[0, {full:g}], got [{values.min():g}, {values.max():g}]{hint}")
    luminance = values / full
    transparent = image.info.get("transparency")
    if isinstance(transparent, int | float):
        luminance[values == transparent] = 1.0
    return luminance


def load_map(path, threshold=0.5):
    """Read a map image: dark pixels are obstacles.

    Parameters
    ----------
    path : str or os.PathLike
        An image file Pillow can read (PNG, BMP, ...). Transparent pixels count as free space.
        Greyscale images wider than 8 bits are scaled by their full range: 16-bit (Pillow
        modes I;16 and I, values in [0, 65535]) by 1/65535, float (mode F) taken as
        luminance in [0, 1]; values outside that range raise ``ValueError``. Mode I, 32-bit
        integers, is read as 16-bit data (older Pillow opens 16-bit PNGs as I), so a 32-bit
        image with values above 65535 is refused rather than scaled by its 32-bit range.
    threshold : float, default 0.5
        Luminance in [0, 1] below which a pixel is an obstacle.

    Returns
    -------
    blocked : ndarray of bool, shape (rows, cols)
    """
    if not 0.0 < float(threshold) < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
    path = os.fspath(path)
    if os.path.isdir(path):
        raise ValueError(f"map image {path} is a directory, not an image file")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"map image not found: {path}")
    from PIL import Image

    try:
        with Image.open(path) as image:
            if image.mode in _FULL_SCALE:
                return _wide_luminance(image, path) < threshold
            rgba = image.convert("RGBA")
    except Image.DecompressionBombError as error:  # Pillow's own guard (~179 Mpixel)
        raise MemoryError(f"map image {path}: {error}") from None
    except OSError as error:  # UnidentifiedImageError, a truncated file, ...
        raise ValueError(f"map image {path} is not an image Pillow can read ({error})") from None
    # Composite on white so that transparent regions read as free space.
    white = Image.new("RGBA", rgba.size, (255, 255, 255, 255))
    gray = Image.alpha_composite(white, rgba).convert("L")
    luminance = np.asarray(gray, dtype=float) / 255.0
    return luminance < threshold


def serpentine_maze(size, corridor=1, wall=1):
    """A serpentine (boustrophedon) maze: horizontal walls with gaps at alternating ends.

    Parameters
    ----------
    size : int or (int, int)
        Map shape (rows, cols).
    corridor : int, default 1
        Width of the corridors and of the gaps, in cells.
    wall : int, default 1
        Thickness of the walls, in cells.

    Returns
    -------
    blocked : ndarray of bool, shape (rows, cols)
        The first corridor starts at row 0; the one path runs down the rows, so (0, 0) and the
        last free cell of the last corridor are the two ends.
    """
    rows, cols = _shape(size)
    corridor, wall = int(corridor), int(wall)
    if corridor < 1 or wall < 1:
        raise ValueError("corridor and wall must be at least 1 cell")
    if cols <= corridor:
        raise ValueError(f"size {size!r} too small for corridor {corridor}")
    blocked = np.zeros((rows, cols), dtype=bool)
    period = corridor + wall
    for k, top in enumerate(range(corridor, rows, period)):
        blocked[top : top + wall, :] = True
        if k % 2 == 0:
            blocked[top : top + wall, cols - corridor :] = False
        else:
            blocked[top : top + wall, :corridor] = False
    return blocked


#: the four steps of the maze's depth-first search, in the order its options are listed
STEPS = ((-1, 0), (1, 0), (0, -1), (0, 1))
#: a draw in [0, 12) taken modulo the number of options (1 to 4, all dividing 12) picks each
#: option with the same probability
DRAW_RANGE = 12


def _maze_draws(seed, n_r, n_c):
    """The random numbers of a maze of n_r x n_c cells: one per cell carved (all but the
    first), drawn at once so that the search itself can be compiled."""
    return _rng(seed).integers(0, DRAW_RANGE, size=max(n_r * n_c - 1, 0), dtype=np.uint8)


@njit
def _carve(blocked, n_r, n_c, draws):
    """Randomised depth-first search over the n_r x n_c maze cells (at odd indices of
    ``blocked``), in place: the next cell is the unvisited neighbour number
    ``draws[k] % (number of them)`` in :data:`STEPS` order. Python twin:
    :func:`_carve_reference`."""
    visited = np.zeros((n_r, n_c), dtype=np.bool_)
    stack = np.empty((n_r * n_c, 2), dtype=np.int64)
    options = np.empty(4, dtype=np.int64)
    top = 0
    stack[0, 0] = 0
    stack[0, 1] = 0
    visited[0, 0] = True
    blocked[1, 1] = False
    k = 0
    while top >= 0:
        r = stack[top, 0]
        c = stack[top, 1]
        m = 0
        for s in range(4):
            nr = r + STEPS[s][0]
            nc = c + STEPS[s][1]
            if 0 <= nr < n_r and 0 <= nc < n_c and not visited[nr, nc]:
                options[m] = s
                m += 1
        if m == 0:
            top -= 1
            continue
        s = options[draws[k] % m]
        k += 1
        nr = r + STEPS[s][0]
        nc = c + STEPS[s][1]
        visited[nr, nc] = True
        blocked[2 * nr + 1, 2 * nc + 1] = False
        blocked[r + nr + 1, c + nc + 1] = False  # the wall between the two cells
        top += 1
        stack[top, 0] = nr
        stack[top, 1] = nc


def _carve_reference(blocked, n_r, n_c, draws):
    """:func:`_carve` as plain Python (the slow, obvious twin the tests compare with)."""
    visited = np.zeros((n_r, n_c), dtype=bool)
    stack = [(0, 0)]
    visited[0, 0] = True
    blocked[1, 1] = False
    draws = iter(draws.tolist())
    while stack:
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in STEPS
                   if 0 <= r + dr < n_r and 0 <= c + dc < n_c and not visited[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        nr, nc = options[next(draws) % len(options)]
        visited[nr, nc] = True
        blocked[2 * nr + 1, 2 * nc + 1] = False
        blocked[r + nr + 1, c + nc + 1] = False
        stack.append((nr, nc))


def dfs_maze(size, seed=None, corridor=1):
    """A perfect maze (a spanning tree of cells) carved by randomised depth-first search.

    Parameters
    ----------
    size : int or (int, int)
        Map shape (rows, cols) before scaling by ``corridor``; cells sit at odd indices, so
        odd sizes give a closed outer wall.
    seed : int, numpy.random.Generator or None
        The generator draws one number per cell carved, all at once (since session 11: a
        seed gives another maze than with the earlier step-by-step draws).
    corridor : int, default 1
        Each map cell is repeated ``corridor`` times along both axes (wider corridors and
        walls, for smooth streamlines).

    Returns
    -------
    blocked : ndarray of bool, shape (rows * corridor, cols * corridor)
        Cell (1, 1) and the cell nearest the opposite corner are always free.
    """
    rows, cols = _shape(size)
    if rows < 3 or cols < 3:
        raise ValueError(f"size must be at least 3, got {size!r}")
    corridor = int(corridor)
    if corridor < 1:
        raise ValueError("corridor must be at least 1")
    n_r, n_c = (rows - 1) // 2, (cols - 1) // 2
    blocked = np.ones((rows, cols), dtype=bool)
    _carve(blocked, n_r, n_c, _maze_draws(seed, n_r, n_c))
    if corridor > 1:
        blocked = np.repeat(np.repeat(blocked, corridor, axis=0), corridor, axis=1)
    return blocked


def random_blocks(size, density=0.2, block_size=(1, 4), seed=None, keep_free=(), margin=0):
    """A random field of axis-aligned rectangular (box) obstacles, in any dimension.

    Parameters
    ----------
    size : int or tuple of int
        Map shape; an int means a square 2-D map.
    density : float, default 0.2
        Target fraction of blocked cells, in [0, 0.9].
    block_size : (int, int), default (1, 4)
        Inclusive range of box side lengths, in cells (drawn per axis).
    seed : int, numpy.random.Generator or None
    keep_free : sequence of cells
        Cells that stay free (e.g. start and goal), together with ``margin`` cells around them.
    margin : int, default 0

    Returns
    -------
    blocked : ndarray of bool, shape ``size``
    """
    shape = _shape(size)
    if not 0.0 <= float(density) <= 0.9:
        raise ValueError(f"density must be in [0, 0.9], got {density!r}")
    low, high = (int(b) for b in block_size)
    if not 1 <= low <= high:
        raise ValueError(f"block_size must be 1 <= low <= high, got {block_size!r}")
    rng = _rng(seed)
    blocked = np.zeros(shape, dtype=bool)
    n_cells = blocked.size
    target = int(round(density * n_cells))
    keep = [tuple(int(x) for x in cell) for cell in keep_free]
    for cell in keep:
        if len(cell) != len(shape) or any(not 0 <= x < s for x, s in zip(cell, shape, strict=True)):
            raise ValueError(f"keep_free cell {cell} outside the map of shape {shape}")
    # Draw boxes in batches; the loop ends after a bounded number of rounds even when the
    # kept-free cells make the target unreachable.
    for _ in range(10_000):
        if np.count_nonzero(blocked) >= target:
            break
        sides = rng.integers(low, high + 1, size=len(shape))
        corner = [
            rng.integers(0, max(1, s - side + 1)) for s, side in zip(shape, sides, strict=True)
        ]
        box = tuple(slice(c, c + side) for c, side in zip(corner, sides, strict=True))
        blocked[box] = True
        for cell in keep:
            around = tuple(slice(max(0, x - margin), x + margin + 1) for x in cell)
            blocked[around] = False
    return blocked


def free_cells(blocked):
    """Cells (as an int array of shape (n_free, ndim)) where ``blocked`` is False, C order."""
    return np.argwhere(~np.asarray(blocked, dtype=bool))
