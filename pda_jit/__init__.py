"""The numba flags of the project's packages, and a kernel cache that notices every edit.

``cache=True`` writes compiled kernels to disk, so the second run of a command does not
recompile (numba compile time is user time). But numba checks a cached kernel against the
source file of the kernel alone, while its machine code holds every compiled function it
calls, inlined, from other modules too: after an edit there it loads the old code without a
word (numba issue #1833). Here an edit to the interpolation in ``planners._speed`` left the
compiled streamline of ``planners._streamline_kernels`` on the old one, which a test caught.

So kernels defined in the project's packages (:data:`PACKAGES`) are cached by locators
whose source stamp is the content hash of the kernel's file *and of every project module it
imports*, transitively (:func:`source_closure`): a kernel is compiled again whenever any
code it could have inlined changed, and only then. The locators are numba's own
(``NUMBA_CACHE_DIR`` if set, else the source tree's ``__pycache__``, else the user-wide
cache directory) with that stamp; kernels of other packages keep numba's locators. Cost:
the project's files are read once per process (imports found by a regular expression); the
stamps of the 158 kernels took 38 ms at import, under cProfile.

Calls to the project's kernels from compiled code are typed without the values of their
scalar constant arguments (:func:`_unliteral_project_calls`): numba would compile a callee
once per combination of constants its callers pass. Three 2-D plans on a fresh cache (64^2 and
600^2 mazes, 300^2 random blocks) compiled for 32.7 s before, 21.7 s after, with the same
run times (cold solves and the sim benchmark, alternated).
"""

from __future__ import annotations

import hashlib
import os
import re
from functools import cache

import numba
from numba.core import caching, config

__all__ = ["JIT_OPTIONS", "PACKAGES", "CompileTimer", "njit", "source_closure", "source_stamp"]

JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}

#: top-level packages whose kernels get the closure stamp (directories beside this one)
PACKAGES = ("sim", "planners", "pda_net", "pda_jit")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# a module-level ``from X import names`` (names possibly in parentheses over several lines,
# with comments) or ``import X``: unindented, so imports inside functions are not followed
# (see source_closure)
_IMPORT = re.compile(
    rb"^(?:from[ \t]+([.\w]+)[ \t]+import[ \t]+(\((?:[^)#]|#[^\n]*)*\)|[^\n#]*)"
    rb"|import[ \t]+([^\n#]+))",
    re.M,
)


def njit(function=None, **overrides):
    """``numba.njit`` with the project's flags; usable bare or with overrides."""
    options = {**JIT_OPTIONS, **overrides}
    if function is None:
        return lambda f: numba.njit(**options)(f)
    return numba.njit(**options)(function)


class CompileTimer:
    """Seconds numba spends compiling kernels (of any package) inside a ``with`` block:
    ``with CompileTimer() as timer: ...``, then ``timer.seconds``. Loading a kernel from the
    cache is not compiling; nested compilations count once (numba's own ``TimingListener``
    on its "numba:compile" event). A first run's time is mostly this, which a report should
    keep apart from the work it measures. Meant for one thread's work: numba's events are
    process-wide, and a compilation another thread began before the block would unbalance
    the count."""

    def __init__(self):
        from numba.core import event

        self._listener = event.TimingListener()

    def __enter__(self):
        from numba.core import event

        event.register("numba:compile", self._listener)
        return self

    def __exit__(self, *exc_info):
        from numba.core import event

        event.unregister("numba:compile", self._listener)

    @property
    def seconds(self):
        return self._listener.duration if self._listener.done else 0.0


def _module_file(name, root):
    """The file of module ``name`` (dotted, absolute) under ``root``, or None."""
    base = os.path.join(root, *name.split("."))
    for path in (base + ".py", os.path.join(base, "__init__.py")):
        if os.path.isfile(path):
            return path
    return None


def _package_of(path, root):
    """Dotted package of a module file under ``root``: ``planners`` for planners/_x.py."""
    relative = os.path.relpath(os.path.dirname(path), root)
    return relative.replace(os.sep, ".")


@cache
def _read(path, mtime_ns, size, root, packages):
    """(content hash, project files it imports) of one file, memoised on its stat."""
    with open(path, "rb") as handle:
        source = handle.read()
    package = _package_of(path, root)
    names = []
    for source_module, imported, plain in _IMPORT.findall(source):
        if plain:  # import a.b as c, d
            names += [part.split()[0] for part in plain.decode().split(",") if part.strip()]
            continue
        module = source_module.decode()
        if module.startswith("."):  # relative to this file's package
            dots = len(module) - len(module.lstrip("."))
            parts = package.split(".")
            parent = parts[: len(parts) - (dots - 1)] if dots > 1 else parts
            module = ".".join(parent + ([module.lstrip(".")] if module.lstrip(".") else []))
        # ``from pkg import sub``: names may be submodules; the module itself counts when
        # some name is not one (an object defined there)
        listed = re.sub(r"#[^\n]*", "", imported.decode()).strip().strip("()")
        items = [item.split() for item in listed.split(",")]
        subs = [f"{module}.{item[0]}" for item in items if item and item[0].isidentifier()]
        found = [name for name in subs if _module_file(name, root) is not None]
        names += found
        if len(found) < len(subs) or not subs:
            names.append(module)
    files = set()
    for name in names:
        if name.split(".")[0] in packages:
            found = _module_file(name, root)
            if found is not None and found != path:
                files.add(found)
    return hashlib.sha256(source).digest(), frozenset(files)


def _stat_read(path, root, packages):
    st = os.stat(path)
    return _read(path, st.st_mtime_ns, st.st_size, root, packages)


def source_closure(path, root=ROOT, packages=PACKAGES):
    """The project files a module imports, transitively, with the module itself (sorted).

    Only module-level imports count (unindented lines): a kernel calls the globals of its
    own module, which only those bring in, while the lazy imports inside Python functions
    (``import sim`` in ``planners._cspace``, say) would tie nearly every kernel to the whole
    project. So an import that a kernel's code depends on must not sit in an indented
    module-level block (``if``, ``try``); ``tests/test_jit_cache.py`` checks the packages
    for that.
    """
    path = os.path.abspath(path)
    seen, todo = {path}, [path]
    while todo:
        for found in _stat_read(todo.pop(), root, packages)[1]:
            if found not in seen:
                seen.add(found)
                todo.append(found)
    return sorted(seen)


def source_stamp(path, root=ROOT, packages=PACKAGES):
    """Content hash over :func:`source_closure` (file names relative to ``root``)."""
    digest = hashlib.sha256()
    for file in source_closure(path, root, packages):
        digest.update(os.path.relpath(file, root).encode())
        digest.update(_stat_read(file, root, packages)[0])
    return digest.hexdigest()


def _in_project(py_file, root=ROOT, packages=PACKAGES):
    relative = os.path.relpath(os.path.abspath(py_file), root)
    return relative.split(os.sep)[0] in packages and not relative.startswith("..")


class _ClosureStamp:
    """Locator mixin: project files only, stamped by their import closure."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _in_project(py_file):
            return None
        return super().from_function(py_func, py_file)

    def get_source_stamp(self):
        return source_stamp(self._py_file)


def _numba_class(name):
    # numba dropped the leading underscore of these names in 0.6x; both are internal API
    return getattr(caching, name, None) or getattr(caching, "_" + name)


class UserProvidedClosureLocator(_ClosureStamp, _numba_class("UserProvidedCacheLocator")):
    """numba's locator for ``NUMBA_CACHE_DIR`` with the closure stamp."""


class InTreeClosureLocator(_ClosureStamp, _numba_class("InTreeCacheLocator")):
    """numba's in-tree (``__pycache__``) locator with the closure stamp."""


class UserWideClosureLocator(_ClosureStamp, _numba_class("UserWideCacheLocator")):
    """numba's user-wide locator (read-only installs) with the closure stamp."""


LOCATORS = (UserProvidedClosureLocator, InTreeClosureLocator, UserWideClosureLocator)


def _install():
    if getattr(config, "CACHE_LOCATOR_CLASSES", None):
        return  # the user chose the locators (NUMBA_CACHE_LOCATOR_CLASSES)
    classes = _numba_class("CacheImpl")._locator_classes
    for position, locator in enumerate(LOCATORS):  # in numba's order, before numba's own
        if locator not in classes:
            classes.insert(position, locator)


_install()


#: the literal types whose values calls between the project's kernels drop (scalars: the
#: others, a literal list or dict of constants, have no plain type to fall back to)
_SCALAR_LITERALS = ("IntegerLiteral", "BooleanLiteral", "StringLiteral")


@cache
def _project_file(filename):
    try:
        return _in_project(filename)
    except ValueError:  # (Windows: another drive than the project's)
        return False


def _unliteral_project_calls():
    """Type the scalar constant arguments of calls to the project's kernels by their types,
    not their values: numba types a constant argument of a nested call as
    ``Literal[int](0)`` and compiles the callee once per combination of constants (the 2-D
    pipelined smoother was compiled three times, 1.5-2.2 s each, by callers passing it other
    constants). The callee decides (a kernel of another package calling a project kernel is
    typed the same way); the project's kernels never ask for a literal (``numba.literally``
    would fail in them). Where numba's internals differ from what this expects, nothing is
    changed: kernels then compile as numba types them, only more often."""
    from numba.core import types

    original = getattr(getattr(types, "Dispatcher", None), "get_call_type", None)
    if original is None or getattr(original, "_pda_unliteral", False):
        return
    scalar = tuple(getattr(types, name) for name in _SCALAR_LITERALS if hasattr(types, name))

    def plain(argument):
        return types.unliteral(argument) if isinstance(argument, scalar) else argument

    def get_call_type(self, context, args, kws, *rest):
        code = getattr(getattr(self.dispatcher, "py_func", None), "__code__", None)
        if code is not None and _project_file(code.co_filename):
            args = tuple(plain(a) for a in args)
            kws = {name: plain(a) for name, a in kws.items()}
        return original(self, context, args, kws, *rest)

    get_call_type._pda_unliteral = True
    types.Dispatcher.get_call_type = get_call_type


_unliteral_project_calls()
