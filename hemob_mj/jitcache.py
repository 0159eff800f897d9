"""numba's on-disk cache of hemob's compiled functions, keyed on all of their sources.

numba keys a cached function on its own file only, so a kernel cached in ``kernel.py``
would not notice an edit of a function it calls in ``tire.py`` or ``terrain.py`` and would
go on running the old code. hemob's functions are cached instead under a stamp of every
hemob module that uses numba (:func:`stamp`): an edit of any of them recompiles them all,
once (20-40 s). Installed users never edit, so for them nothing changes.

It works through numba's documented locator list (``NUMBA_CACHE_LOCATOR_CLASSES``):
:func:`install` puts :class:`HemobLocator` first in it, before numba's own locators, which
still serve every other package. It leaves the cache's place where numba puts it
(``NUMBA_CACHE_DIR``, else ``__pycache__`` beside the file, else the user-wide cache).
Importing this module does not import numba.

numba is an optional extra (``pip install "hemob[kernel]"``): only ``--engine kernel`` (hemob's
numba kernel around MuJoCo's step, kept as the engine plugin's reference) needs it. Where it is
not installed, :func:`njit` leaves each function as it is, plain Python, which is what the
engine plugin's run path and the Python-side callers run anyway (:func:`plain`).
"""
from __future__ import annotations

import hashlib
import os
import re
import sys
import types
from pathlib import Path

_HERE = Path(__file__).resolve().parent
ENV = "NUMBA_CACHE_LOCATOR_CLASSES"
NAME = f"{__name__}.HemobLocator"
NUMBA_LOCATORS = "UserProvidedCacheLocator,InTreeCacheLocator,UserWideCacheLocator,IPythonCacheLocator,ZipCacheLocator"


def roots() -> list[Path]:
    """The folders of hemob's modules: the package, its layer subpackages, and
    ``controllers/`` of a source tree (installed, it is one of the package's subfolders)."""
    out = [_HERE, *sorted(p.parent for p in _HERE.glob("*/__init__.py"))]
    if (_HERE.parent / "pyproject.toml").is_file():
        out.append(_HERE.parent / "controllers")
    return [p for p in dict.fromkeys(out) if p.is_dir()]


def _ours(py_file: str) -> bool:
    p = Path(py_file).resolve().parent
    return any(p == r for r in roots())


_IMPORT = re.compile(r"^\s*from\s+(?:\.|hemob_mj\.)([\w.]*)\s+import\s+([\w, *]+)", re.M)


def _module_file(dotted: str, folders) -> Path | None:
    """The file of hemob module ``a.b`` (relative to the package) among ``folders``."""
    parts = dotted.split(".")
    for r in folders:
        r = Path(r)
        for base in (r, r.parent):
            f = base.joinpath(*parts).with_suffix(".py")
            if f.is_file() and f.resolve().parent in {Path(x).resolve() for x in folders}:
                return f
    return None


def compiled_sources(folders=None) -> list[Path]:
    """The modules in ``folders`` (hemob's, by default) that use numba, and the hemob
    modules they import from (whose constants compiled code may have frozen), transitively."""
    folders = list(folders) if folders is not None else roots()
    files = set()
    todo = []
    for r in folders:
        for f in sorted(Path(r).glob("*.py")):
            text = f.read_text(encoding="utf-8", errors="replace")
            if "import numba" in text or "from numba" in text or "jitcache import njit" in text:
                todo.append(f)
    while todo:
        f = todo.pop()
        if f in files:
            continue
        files.add(f)
        for mod, names in _IMPORT.findall(f.read_text(encoding="utf-8", errors="replace")):
            cands = [mod] if mod else []
            cands += [f"{mod}.{n.strip()}" if mod else n.strip() for n in names.split(",") if n.strip() != "*"]
            for c in cands:
                g = _module_file(c, folders)
                if g is not None and g not in files:
                    todo.append(g)
    return sorted(files, key=lambda p: (p.parent.name, p.name))


def stamp_of(files) -> str:
    """A digest of the names and contents of ``files``."""
    h = hashlib.sha256()
    for f in files:
        h.update(Path(f).name.encode())
        h.update(b"\0")
        h.update(Path(f).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


_STAMP = None
_NUMBA = False      # not looked for yet


def numba_module():
    """numba, or None where it is not installed (it is the optional ``kernel`` extra)."""
    global _NUMBA
    if _NUMBA is False:
        try:
            import numba
        except ImportError:
            numba = None
        _NUMBA = numba
    return _NUMBA


KERNEL_EXTRA = 'pip install "hemob[kernel]"'   # beside an installed hemob (from a checkout: ".[kernel]")
KERNEL_NEEDS = f"hemob's numba kernel needs numba, an optional extra ({KERNEL_EXTRA})"


def kernel_missing(what: str = "--engine kernel") -> str | None:
    """Why ``what`` (a run on hemob's numba kernel) cannot run here: numba is not installed;
    None where it is."""
    if numba_module() is not None:
        return None
    return f"{what}: {KERNEL_NEEDS}"


def njit(*args, **kwargs):
    """``numba.njit(*args, **kwargs)`` where numba is installed; else the function itself (as a
    bare decorator or called with numba's options), run as Python."""
    nb = numba_module()
    if nb is not None:
        return nb.njit(*args, **kwargs)
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return args[0]
    return lambda fn: fn


def stamp() -> str:
    """The stamp of hemob's compiled sources in this process (read once)."""
    global _STAMP
    if _STAMP is None:
        _STAMP = stamp_of(compiled_sources())
    return _STAMP


class HemobLocator:
    """A numba cache locator for hemob's functions: the locator numba would pick (a user's
    cache directory, the in-tree ``__pycache__``, the user-wide cache), with the source
    stamp of all hemob's compiled modules instead of the function's file alone."""

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _ours(py_file):
            return None
        for keyed in _keyed_locators():
            loc = keyed.from_function(py_func, py_file)
            if loc is not None:
                return loc
        return None


_KEYED = None


def _keyed_locators():
    global _KEYED
    if _KEYED is None:
        from numba.core import caching

        def keyed(base):
            return type(f"Hemob{base.__name__}", (base,), {"get_source_stamp": lambda self: ("hemob", stamp())})
        _KEYED = [keyed(b) for b in (caching.UserProvidedCacheLocator, caching.InTreeCacheLocator,
                                      caching.UserWideCacheLocator)]
    return _KEYED


def install() -> None:
    """Put :class:`HemobLocator` first in numba's locator list (the environment variable,
    which numba reads when it is imported or reloads its configuration; also in numba's
    configuration where numba is imported already)."""
    have = os.environ.get(ENV, "")
    if NAME not in have.split(","):
        os.environ[ENV] = f"{NAME},{have or NUMBA_LOCATORS}"
    cfg = sys.modules.get("numba.core.config")
    if cfg is not None and hasattr(cfg, "CACHE_LOCATOR_CLASSES"):
        cfg.CACHE_LOCATOR_CLASSES = os.environ[ENV]


def plain(fn):
    """The Python function a numba dispatcher ``fn`` compiles, run as Python: its globals'
    dispatchers (the compiled functions it calls) are theirs too, so calling it compiles
    nothing. One source serves both: the kernel's loop calls the compiled function, the
    engine plugin's run loop (which steps no kernel) and the Python-side callers call this.
    A function that is no dispatcher is returned as it is."""
    return _plain(fn, {})


def _plain(fn, memo):
    py = getattr(fn, "py_func", None)
    if py is None:
        return fn
    if id(fn) in memo:
        return memo[id(fn)]
    g = dict(py.__globals__)
    out = types.FunctionType(py.__code__, g, py.__name__, py.__defaults__, py.__closure__)
    out.__doc__, out.__qualname__, out.__module__ = py.__doc__, py.__qualname__, py.__module__
    memo[id(fn)] = out
    for name in py.__code__.co_names:          # the names it reads (the functions it calls among them)
        v = g.get(name)
        if getattr(v, "py_func", None) is not None:
            g[name] = _plain(v, memo)
    return out
