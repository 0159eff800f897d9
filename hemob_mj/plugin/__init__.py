"""hemob's MuJoCo engine plugin, ``hemob.vehicle``: the vehicle's per-step physics in C, so
that ``mj_step`` alone drives it (in hemob, in MuJoCo's viewer, in ``mujoco.rollout`` and in
``mujoco.Batch``).

The library (``libhemob_plugin.so`` beside this file) is built by the package's build
(setup.py) against the headers of the exact MuJoCo release that runs it, and registered
with MuJoCo by :func:`register`: ``import mujoco`` calls it through the ``mujoco.plugins``
entry point, and hemob calls it before it compiles a scene, so scripts, subprocesses and
Dask workers that load a hemob scene have it either way.

:func:`layout` gives the plugin's parameter, state and output fields by name, as the C
code declares them (src/hemob.h): the parameters are the model's ``hemob_params`` numeric,
the state is ``plugin_state``, the outputs are the plugin sensor ``hemob``.

This module imports nothing heavy: ``import mujoco`` runs it.
"""
from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NAME = "libhemob_plugin" + {"darwin": ".dylib", "win32": ".dll"}.get(sys.platform, ".so")
PLUGIN = "hemob.vehicle"
REBUILD = 'pip install --force-reinstall --no-deps "hemob"  (or, in a source checkout, pip install -e .)'


def _find_library() -> Path:
    """The library beside this file; in a source checkout that was installed without ``-e``
    (``python -m hemob_mj`` run in it imports the checkout), the installed package's."""
    here = HERE / NAME
    if here.is_file():
        return here
    for entry in sys.path:
        found = Path(entry or ".").resolve() / "hemob_mj" / "plugin" / NAME
        if found.is_file():
            return found
    return here


LIBRARY = _find_library()
_registered = False
_lib = None


class PluginError(RuntimeError):
    """The plugin library is missing, or was built against another MuJoCo release."""


def built_against() -> str | None:
    """The MuJoCo release the library was built against (recorded by the build beside it), or None."""
    import re
    rec = LIBRARY.parent / "_built_against.py"
    m = re.search(r"MUJOCO_VERSION = '([^']+)'", rec.read_text()) if rec.is_file() else None
    return m.group(1) if m else None


def installed_mujoco() -> str | None:
    """The installed ``mujoco`` release, read from its package metadata's folder name beside
    it (no import of mujoco, nor of importlib.metadata: ``import hemob_mj`` stays light)."""
    import importlib.util
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        return None
    site = Path(list(spec.submodule_search_locations)[0]).parent
    found = sorted(site.glob("mujoco-[0-9]*.dist-info"))
    if len(found) == 1:
        return found[0].name[len("mujoco-"):-len(".dist-info")]
    from importlib import metadata
    try:
        return metadata.version("mujoco")
    except metadata.PackageNotFoundError:
        return None


def mismatch() -> str | None:
    """One line saying why the plugin cannot run under the installed MuJoCo, or None."""
    built = built_against()
    if built is None or not LIBRARY.is_file():
        return f"hemob: its MuJoCo plugin is not built ({LIBRARY.name} missing); rebuild: {REBUILD}"
    running = installed_mujoco()
    if running is not None and running != built:
        return (f"hemob: its MuJoCo plugin was built against MuJoCo {built}, and MuJoCo {running} "
                f"is installed (their structs differ); rebuild: {REBUILD}")
    return None


def register() -> None:
    """Load the plugin library into MuJoCo (once per process; later calls do nothing)."""
    global _registered
    if _registered:
        return
    why = mismatch()
    if why is not None:
        raise PluginError(why)
    import mujoco
    mujoco.mj_loadPluginLibrary(str(LIBRARY))
    _registered = True


def library():
    """The plugin library through ctypes: its laws (``hm_*``) and its layout, for tests and
    for :func:`layout`. Registers the plugin first (loading it registers it)."""
    global _lib
    if _lib is None:
        import ctypes
        register()
        lib = ctypes.CDLL(str(LIBRARY))
        lib.hm_layout.restype = ctypes.c_char_p
        lib.hm_layout.argtypes = [ctypes.c_int]
        lib.hm_layout_version.restype = ctypes.c_int
        _lib = lib
    return _lib


def layout(which: str) -> dict[str, tuple[int, int]]:
    """``params``, ``state`` or ``outputs``: {field: (offset, length)} as the C code lays them out."""
    code = {"params": 0, "state": 1, "outputs": 2}[which]
    out, off = {}, 0
    for item in library().hm_layout(code).decode().strip(",").split(","):
        name, n = item.split(":")
        out[name] = (off, int(n))
        off += int(n)
    return out


def layout_version() -> int:
    return int(library().hm_layout_version())
