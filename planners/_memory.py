"""Large-array allocation on Linux: NumPy's huge-page advice and transparent huge pages.

NumPy marks every allocation of 4 MiB or more with ``madvise(MADV_HUGEPAGE)``. Where the
kernel's transparent-huge-page ``defrag`` setting is ``madvise`` or ``defer+madvise`` (the
default of many distributions), a page fault in such memory compacts memory synchronously
when no huge page is free, instead of falling back to small pages (numpy#31590). The
multigrid set-up allocates dozens of grid-sized arrays, and a process's first solve pays for
it: on this project's machine one 128^3 cold solve took 1.93 s with the advice and 1.21 s
without; ``pda-net plan`` on a 1001^2 maze 4.8-5.3 s and 4.4 s; a fresh 16 MiB array cost
48 ms to touch instead of 3 ms (medians). :func:`avoid_hugepage_stalls` turns the advice off
where it stalls and nothing else asked for it.
"""

import os

__all__ = ["avoid_hugepage_stalls"]

DEFRAG = "/sys/kernel/mm/transparent_hugepage/defrag"


def _defrag_mode(path=DEFRAG):
    """The bracketed (active) mode of the kernel's THP defrag setting, or None."""
    try:
        with open(path, encoding="ascii") as file:
            text = file.read()
    except OSError:
        return None
    start, end = text.find("["), text.find("]")
    return text[start + 1 : end] if 0 <= start < end else None


def avoid_hugepage_stalls(defrag_mode=None):
    """Stop NumPy advising huge pages if a fault in advised memory compacts synchronously.

    Does nothing when ``NUMPY_MADVISE_HUGEPAGE`` is set (NumPy's own switch, read at its
    import: the user chose), when the defrag mode does not stall on advised memory, or
    when this NumPy has no switch. It changes process-wide NumPy state, which is why the
    ``pda-net`` command calls it and the library does not.

    Parameters
    ----------
    defrag_mode : str, optional
        The THP defrag mode; default: read from ``/sys/kernel/mm/transparent_hugepage``.

    Returns
    -------
    bool
        Whether the advice was turned off.
    """
    if "NUMPY_MADVISE_HUGEPAGE" in os.environ:
        return False
    mode = _defrag_mode() if defrag_mode is None else defrag_mode
    if mode not in ("madvise", "defer+madvise"):
        return False
    try:
        from numpy._core.multiarray import _set_madvise_hugepage
    except ImportError:  # a NumPy without the switch
        return False
    _set_madvise_hugepage(False)
    return True
