"""planners.avoid_hugepage_stalls: when NumPy's huge-page advice is turned off."""

import pytest

from planners import _memory


@pytest.fixture
def switch(monkeypatch):
    """Record calls of NumPy's switch instead of changing the test process's NumPy."""
    calls = []
    import numpy._core.multiarray as multiarray

    monkeypatch.setattr(multiarray, "_set_madvise_hugepage", calls.append)
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    return calls


@pytest.mark.parametrize(
    "mode, turned_off",
    [("madvise", True), ("defer+madvise", True), ("always", False), ("defer", False),
     ("never", False), (None, False)],
)
def test_the_advice_goes_where_advised_faults_compact(mode, turned_off, switch, monkeypatch):
    monkeypatch.setattr(_memory, "_defrag_mode", lambda: mode)
    assert _memory.avoid_hugepage_stalls() is turned_off
    assert switch == ([False] if turned_off else [])


def test_numpy_s_own_switch_wins(switch, monkeypatch):
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    assert _memory.avoid_hugepage_stalls("madvise") is False and switch == []


def test_the_defrag_file_is_read_for_its_bracketed_mode(tmp_path):
    path = tmp_path / "defrag"
    path.write_text("always defer defer+madvise [madvise] never\n", encoding="ascii")
    assert _memory._defrag_mode(path) == "madvise"
    path.write_text("no brackets\n", encoding="ascii")
    assert _memory._defrag_mode(path) is None
    assert _memory._defrag_mode(tmp_path / "missing") is None
