"""The kernel cache stamps a kernel with every project module it imports (pda_jit)."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pda_jit
from pda_jit import source_closure, source_stamp


def write(root, relative, text):
    path = os.path.join(root, *relative.split("/"))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as handle:
        handle.write(textwrap.dedent(text))
    return path


def tree(root):
    """A package ``pkg`` with relative, absolute, parenthesised, two-dot and lazy imports."""
    write(root, "pkg/__init__.py", "")
    a = write(root, "pkg/a.py", """\
        from .b import f
        from . import (  # submodules, over two lines, with (a comment)
            c,  # the c module, not pkg/__init__.py
            g,
        )
        import numpy as np


        def lazy():
            from . import h  # inside a function: not followed
        """)
    write(root, "pkg/b.py", "import pkg.sub.e as e\ndef f():\n    return 1\n")
    write(root, "pkg/c.py", "X = 1\n")
    write(root, "pkg/g.py", "Y = 1\n")
    write(root, "pkg/h.py", "Z = 1\n")
    write(root, "pkg/d.py", "from .a import f  # imports a, a does not import it\n")
    write(root, "pkg/sub/__init__.py", "")
    write(root, "pkg/sub/e.py", "from .. import d  # two dots\n")
    return a


def test_the_closure_follows_every_kind_of_project_import(tmp_path):
    root = str(tmp_path)
    a = tree(root)
    got = {os.path.relpath(p, root) for p in source_closure(a, root, ("pkg",))}
    # ``from . import c, g`` names submodules only: pkg/__init__.py defines nothing a kernel
    # could use; numpy is not the project's; the lazy import of h is not followed
    expected = {"pkg/a.py", "pkg/b.py", "pkg/c.py", "pkg/g.py", "pkg/d.py", "pkg/sub/e.py"}
    assert got == {p.replace("/", os.sep) for p in expected}
    # an object imported from a package makes its __init__ part of the closure
    write(root, "pkg/sub/e.py", "from .. import d, VALUE\n")
    got = {os.path.relpath(p, root) for p in source_closure(a, root, ("pkg",))}
    assert os.path.join("pkg", "__init__.py") in got
    only_c = source_closure(os.path.join(root, "pkg", "c.py"), root, ("pkg",))
    assert [os.path.relpath(p, root) for p in only_c] == [os.path.join("pkg", "c.py")]


def test_the_stamp_changes_with_any_file_of_the_closure_and_no_other(tmp_path):
    root = str(tmp_path)
    a = tree(root)
    before = source_stamp(a, root, ("pkg",))
    c = os.path.join(root, "pkg", "c.py")
    write(root, "pkg/unrelated.py", "Y = 2\n")
    write(root, "pkg/h.py", "Z = 2\n")  # imported lazily only
    assert source_stamp(a, root, ("pkg",)) == before
    write(root, "pkg/c.py", "X = 2\n")
    os.utime(c, ns=(1, 1))  # a different stat, so the memo reads the file again
    assert source_stamp(a, root, ("pkg",)) != before
    assert source_stamp(c, root, ("pkg",)) != before


def test_the_real_kernels_depend_on_what_they_inline():
    streamline = source_closure(os.path.join(pda_jit.ROOT, "planners", "_streamline_kernels.py"))
    names = {os.path.relpath(p, pda_jit.ROOT).replace(os.sep, "/") for p in streamline}
    assert {"planners/_speed.py", "planners/_jit.py", "pda_jit/__init__.py"} <= names
    loop = source_closure(os.path.join(pda_jit.ROOT, "sim", "_compiled_loop.py"))
    names = {os.path.relpath(p, pda_jit.ROOT).replace(os.sep, "/") for p in loop}
    assert {"sim/_arm.py", "sim/_bioreactor.py"} <= names
    assert not any(n.startswith("planners/") for n in names)


def test_an_edit_to_an_inlined_function_recompiles_the_cached_kernel(tmp_path):
    # Two processes share a cache: the second must see the edit made between them to a
    # function the cached kernel inlined from another module (numba alone would load the
    # stale machine code: numba issue #1833)
    root = str(tmp_path)
    shutil.copytree(os.path.dirname(pda_jit.__file__), os.path.join(root, "pda_jit"),
                    ignore=shutil.ignore_patterns("__pycache__"))
    write(root, "sim/__init__.py", "")  # a stand-in project package
    write(root, "sim/inner.py", """\
        from pda_jit import njit

        @njit(inline="always")
        def value():
            return 1
        """)
    write(root, "sim/outer.py", """\
        from pda_jit import njit
        from .inner import value

        @njit
        def kernel():
            return value() + 10
        """)
    run = [sys.executable, "-c", "import sim.outer as o; print(o.kernel())"]
    env = {**os.environ, "PYTHONPATH": root}
    env.pop("NUMBA_CACHE_DIR", None)
    first = subprocess.run(run, cwd=root, env=env, capture_output=True, text=True, check=True)
    assert first.stdout.split() == ["11"]
    assert any(name.endswith(".nbi") for name in os.listdir(os.path.join(root, "sim",
                                                                           "__pycache__")))
    write(root, "sim/inner.py", """\
        from pda_jit import njit

        @njit(inline="always")
        def value():
            return 2
        """)
    second = subprocess.run(run, cwd=root, env=env, capture_output=True, text=True, check=True)
    assert second.stdout.split() == ["12"]


def test_project_modules_import_project_code_at_the_top_level_or_inside_functions():
    # the closure follows unindented imports only: an import of project code in an indented
    # module-level block (if, try, with) could bring a kernel code the stamp does not cover
    import ast

    offenders = []
    for package in pda_jit.PACKAGES:
        for path in sorted((Path(pda_jit.ROOT) / package).rglob("*.py")):
            def visit(node, in_function, path=path):
                for child in ast.iter_child_nodes(node):
                    inside = in_function or isinstance(
                        child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                    if (isinstance(child, ast.Import | ast.ImportFrom) and child.col_offset
                            and not in_function):
                        names = ([child.module or ""] if isinstance(child, ast.ImportFrom)
                                 else [alias.name for alias in child.names])
                        if getattr(child, "level", 0) or any(
                                n.split(".")[0] in pda_jit.PACKAGES for n in names):
                            offenders.append(f"{path}:{child.lineno}")
                    visit(child, inside)

            visit(ast.parse(path.read_text()), False)
    assert not offenders


def test_the_compile_timer_counts_compiling_and_not_running():
    import numba

    kernel = numba.njit(lambda x: x + 1)  # not cached: the first call compiles
    with pda_jit.CompileTimer() as first:
        kernel(1.0)
    with pda_jit.CompileTimer() as second:
        kernel(2.0)  # the same signature: compiled already
    with pda_jit.CompileTimer() as third:
        kernel(3)  # a new signature compiles again
    assert first.seconds > 0 and third.seconds > 0
    assert second.seconds == 0.0
    # and only inside the block: the listener is gone afterwards
    with pda_jit.CompileTimer() as outer:
        pass
    numba.njit(lambda x: x - 1)(1.0)
    assert outer.seconds == 0.0
    # a timer entered again adds to its count (pda-net plan: the solve, then the figure)
    before = first.seconds
    with first:
        kernel(4.0j)  # a complex argument: a third signature
    assert first.seconds > before and pda_jit.CompileTimer().seconds == 0.0


def test_calls_between_project_kernels_compile_one_specialisation_for_any_constants(tmp_path):
    # numba types a constant argument of a nested call by its value (Literal[int](0)) and
    # would compile the callee once per constant; the project's calls are typed without
    # the values, and calls into other packages keep numba's typing
    root = str(tmp_path)
    shutil.copytree(os.path.dirname(pda_jit.__file__), os.path.join(root, "pda_jit"),
                    ignore=shutil.ignore_patterns("__pycache__"))
    kernels = """\
        from pda_jit import njit

        @njit
        def callee(k, flag):
            return k + 1 if flag else k - 1

        @njit
        def caller():
            return callee(0, True) + callee(1, False) + callee(2, True)

        @njit
        def first(mapping):
            return mapping["a"]

        @njit
        def literal_dict():  # a literal dict keeps its literal type (it has no plain one)
            return first({"a": 1, "b": 2.0})
        """
    write(root, "sim/__init__.py", "")  # a stand-in project package
    write(root, "sim/kernels.py", kernels)
    write(root, "other/__init__.py", "")  # not a project package
    write(root, "other/kernels.py", kernels)
    script = textwrap.dedent("""\
        import sim.kernels as s, other.kernels as o
        print(s.caller(), len(s.callee.overloads), o.caller(), len(o.callee.overloads),
              s.literal_dict())
        """)
    env = {**os.environ, "PYTHONPATH": root, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    run = subprocess.run([sys.executable, "-c", script], cwd=root, env=env,
                         capture_output=True, text=True, check=True)
    project_value, project_count, other_value, other_count, first = map(int, run.stdout.split())
    assert project_value == other_value == 1 + 0 + 3 and first == 1
    assert project_count == 1
    assert other_count == 3  # numba's own typing: (0, True), (1, False), (2, True)
