"""Large work arrays reused from one solve to the next, without first-touch page faults.

A cold solve on a 1024^2 grid allocates ~100 MiB of grid-sized arrays (conductances, the
aggregate map, the CG and cycle vectors, ...). The operating system maps fresh memory one
4 KiB page at a time, zeroed at its first touch. Repeated solves paid ~25 000 page faults
each on this project's machine, 40-95 ms of system time against a ~0.3 s solve: mostly
because a reference cycle (banded kernels -> their level) kept every solve's arrays until
the garbage collector ran, so the allocator could not reuse them (fixed in
:mod:`planners._grid_bands`); with that fixed, glibc still gave ~6 000 pages per solve back
to the system and took them again. With this pool as well a repeated solve faults none
(A/B in one process, 10 solves: 1024^2 blocks ~0.30 -> 0.285 s, serpentine 0.216-0.23 ->
0.204-0.21 s).

:data:`POOL` hands out arrays backed by buffers it keeps: a buffer is free again once no
array made from it is alive (NumPy views keep their base alive, and so does a compiled
kernel's reference), which the pool reads off the buffer's reference count. A request takes a
free buffer of exactly its size (the same grid asks for the same sizes again); the free
buffers kept are capped (:attr:`BufferPool.max_free_bytes`, 1 GiB or 1/16 of the memory),
the least recently used dropped first, and :func:`release_buffers` drops them all. Arrays under
:data:`MIN_BYTES` come from NumPy directly: its allocator handles them well.
"""

import sys
import threading
from contextlib import contextmanager

import numpy as np

from ._grid import available_memory_bytes

__all__ = ["POOL", "SCRATCH", "BufferPool", "ZeroedScratch", "release_buffers"]

#: arrays smaller than this come from NumPy directly
MIN_BYTES = 1 << 20
#: default cap on the bytes held in free buffers: 1 GiB, or 1/16 of the machine's memory
#: where that is less (a 1024^2 solve's pooled arrays take ~100 MiB, a 128^3 one's ~230 MiB)
MAX_FREE_BYTES = min(1 << 30, available_memory_bytes() // 16)


def _refs(buffers, k):
    """The reference count of ``buffers[k]``, read the same way every time."""
    return sys.getrefcount(buffers[k])


# the count of a buffer that only the pool's list holds (None: no reference counts, e.g.
# PyPy; then every array comes from NumPy)
_IDLE = _refs([np.empty(1, np.uint8)], 0) if hasattr(sys, "getrefcount") else None


class BufferPool:
    """Buffers of exact byte sizes, handed out as arrays and taken back when unused.

    Parameters
    ----------
    max_free_bytes : int
        At most this many bytes are kept in buffers no array uses (default
        :data:`MAX_FREE_BYTES`).
    """

    def __init__(self, max_free_bytes=MAX_FREE_BYTES):
        if int(max_free_bytes) < 0:
            raise ValueError(f"max_free_bytes must be >= 0, got {max_free_bytes!r}")
        self.max_free_bytes = int(max_free_bytes)
        self._buffers = {}  # nbytes -> list of uint8 base arrays, least recently used first
        self._used = {}  # id(buffer) -> when it was last handed out
        self._clock = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def empty(self, shape, dtype=np.float64):
        """An uninitialised array (like ``np.empty``), from a free buffer if one fits."""
        dtype = np.dtype(dtype)
        shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if nbytes < MIN_BYTES or _IDLE is None:
            return np.empty(shape, dtype)
        with self._lock:
            buffer = self._take(nbytes)
        return buffer.view(dtype).reshape(shape)

    def zeros(self, shape, dtype=np.float64):
        """An array of zeros (like ``np.zeros``), from a free buffer if one fits."""
        out = self.empty(shape, dtype)
        out.fill(0)
        return out

    def _take(self, nbytes):
        self._clock += 1
        same = self._buffers.setdefault(nbytes, [])
        for k in range(len(same)):
            if _refs(same, k) == _IDLE:
                self._used[id(same[k])] = self._clock
                self.hits += 1
                return same[k]
        self.misses += 1
        self._trim(self.max_free_bytes - nbytes)
        buffer = np.empty(nbytes, np.uint8)
        same.append(buffer)
        self._used[id(buffer)] = self._clock
        return buffer

    def free_bytes(self):
        """Bytes in buffers that no array uses."""
        with self._lock:
            return sum(size for size, _ in self._free())

    def _free(self):
        out = []
        for size, same in self._buffers.items():
            for k in range(len(same)):
                if _refs(same, k) == _IDLE:
                    out.append((size, k))
        return out

    def _trim(self, budget):
        """Drop free buffers, least recently used first, until at most ``budget`` bytes
        stay free."""
        free = self._free()
        total = sum(size for size, _ in free)
        if total <= budget:
            return
        free.sort(key=lambda item: self._used[id(self._buffers[item[0]][item[1]])])
        dropped = {}
        for size, k in free:  # least recently used first
            if total <= budget:
                break
            dropped.setdefault(size, set()).add(k)
            total -= size
        for size, ks in dropped.items():
            same = self._buffers[size]
            for k in ks:
                del self._used[id(same[k])]
            self._buffers[size] = [b for k, b in enumerate(same) if k not in ks]

    def release(self):
        """Drop every free buffer (memory goes back to the system)."""
        with self._lock:
            self._trim(0)
            self._buffers = {size: same for size, same in self._buffers.items() if same}


#: the planners' pool
POOL = BufferPool()


class ZeroedScratch:
    """Grid-sized arrays of zeros lent to compiled searches that touch few of their entries
    and set those back to zero before they return (a ball's search marks a few thousand of
    a million cells): the next borrower needs no pass over the grid and no fresh pages
    (``np.zeros`` of a 1024^2 int32 array: 0.09 ms a call, and a ball's searches and system
    take three such arrays per obstacle move). One set of arrays per thread; an array whose
    borrower raised is dropped, not lent again.
    """

    def __init__(self):
        self._local = threading.local()

    @contextmanager
    def borrow(self, n, dtype):
        """An array of ``n`` zeros of ``dtype``; the borrower must leave it all zero."""
        store = self._local.__dict__.setdefault("arrays", {})
        key = (int(n), np.dtype(dtype).str)
        array = store.pop(key, None)  # a nested borrow of the same kind gets another
        if array is None:
            array = np.zeros(int(n), dtype)
        yield array
        store[key] = array  # (not reached if the borrower raised)

    def release(self):
        """Drop this thread's arrays."""
        self._local.__dict__.pop("arrays", None)


#: the planners' zeroed scratch arrays
SCRATCH = ZeroedScratch()


def release_buffers():
    """Return the planners' kept free work buffers (and this thread's scratch arrays) to
    the system; they are made again by the next solve that needs them."""
    POOL.release()
    SCRATCH.release()
