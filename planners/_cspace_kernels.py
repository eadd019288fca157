"""Compiled collision check of the arm's configurations (see :mod:`planners._cspace`).

One configuration at a time: its link points, in the order of
:func:`~planners._cspace.arm_link_points`, are checked against the obstacles until one hits,
so a colliding configuration stops early and no (configurations x points x 3) array is
made. The arithmetic is the NumPy path's operation for operation (``base + s (elbow -
base)`` with ``s = k / n``; the box inflated before the comparison; a ball's squared
distance summed over x, y, z in that order), so both give the same grid; the NumPy path is
the reference the tests compare with.

Obstacles come packed (:func:`planners._cspace.pack_obstacles`): ``kinds`` (int64, 0 box,
1 ball, 2 floor) and ``values`` (float64, one row of 6 per obstacle: box lower and upper
corner; ball centre and radius; floor height).
"""

from ._jit import njit
from ._threads import get_num_threads, run_bands

__all__ = ["BOX", "BALL", "FLOOR", "occupied_configurations"]

BOX, BALL, FLOOR = 0, 1, 2


@njit
def _inflated(kinds, values, inflate):
    """The obstacles grown by ``inflate``, as the NumPy path computes them: box corners
    ``lower - inflate`` and ``upper + inflate``, a ball's ``(radius + inflate) ** 2``, a
    floor's ``height + inflate``."""
    grown = values.copy()
    for k in range(kinds.shape[0]):
        if kinds[k] == BOX:
            for a in range(3):
                grown[k, a] = values[k, a] - inflate
                grown[k, 3 + a] = values[k, 3 + a] + inflate
        elif kinds[k] == BALL:
            grown[k, 3] = (values[k, 3] + inflate) ** 2
        else:
            grown[k, 0] = values[k, 0] + inflate
    return grown


@njit(inline="always")
def _hits(p0, p1, p2, kinds, grown):
    for k in range(kinds.shape[0]):
        kind = kinds[k]
        if kind == BOX:
            if (grown[k, 0] <= p0 <= grown[k, 3] and grown[k, 1] <= p1 <= grown[k, 4]
                    and grown[k, 2] <= p2 <= grown[k, 5]):
                return True
        elif kind == BALL:
            d0, d1, d2 = p0 - grown[k, 0], p1 - grown[k, 1], p2 - grown[k, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 <= grown[k, 3]:
                return True
        elif p2 < grown[k, 0]:
            return True
    return False


@njit
def _check_strided(elbow, hand, base, samples, kinds, grown, out, start, step):
    """``out[i]`` for configurations i = start, start + step, ... (a thread's share:
    interleaved, so that colliding configurations, which stop early, spread evenly)."""
    for i in range(start, elbow.shape[0], step):
        hit = False
        for link in range(2):
            if link == 0:
                a0, a1, a2 = base[0], base[1], base[2]
                b0, b1, b2 = elbow[i, 0], elbow[i, 1], elbow[i, 2]
            else:
                a0, a1, a2 = elbow[i, 0], elbow[i, 1], elbow[i, 2]
                b0, b1, b2 = hand[i, 0], hand[i, 1], hand[i, 2]
            e0, e1, e2 = b0 - a0, b1 - a1, b2 - a2
            for k in range(1, samples + 1):
                s = k / samples
                if _hits(a0 + s * e0, a1 + s * e1, a2 + s * e2, kinds, grown):
                    hit = True
                    break
            if hit:
                break
        out[i] = hit


#: fewer configurations than this stay on one thread
THREADED_CONFIGURATIONS = 20_000


def occupied_configurations(elbow, hand, base, samples, kinds, values, inflate, out):
    """``out[i]`` = some of the ``2 samples`` link points of configuration i (elbow and hand
    positions ``(m, 3)``, shoulder at ``base``) lies inside an obstacle grown by ``inflate``.
    On the planners' threads (:mod:`planners._threads`); the same answer on any number."""
    grown = _inflated(kinds, values, float(inflate))
    threads = get_num_threads() if elbow.shape[0] >= THREADED_CONFIGURATIONS else 1
    args = (elbow, hand, base, int(samples), kinds, grown, out)
    run_bands(_check_strided, args, [(k, threads) for k in range(threads)])
