"""hemob: a MuJoCo simulator of a hybrid-electric 4x4 with a controllable power
transmitting unit (HE-PTU), its mobility indices and controllers."""
__version__ = "0.1.0"

import os as _os


def _source_tree_subpackages() -> None:
    """In a source checkout (``python -m hemob_mj`` run in the repository root, where this
    folder shadows the installed package) the subpackages that pyproject maps from
    ``controllers/`` and ``models/`` sit beside this folder: import them from there."""
    import importlib.util
    import sys
    from pathlib import Path
    here = Path(__file__).resolve().parent
    for sub in ("controllers", "models"):
        name = f"{__name__}.{sub}"
        folder = here.parent / sub
        if name in sys.modules or (here / sub).exists() or not (folder / "__init__.py").is_file():
            continue
        if importlib.util.find_spec(name) is not None:
            continue                      # an installed or editable mapping provides it
        spec = importlib.util.spec_from_file_location(name, folder / "__init__.py",
                                                      submodule_search_locations=[str(folder)])
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)


_source_tree_subpackages()

# numba's cache of hemob's compiled functions is keyed on all of their modules (jitcache)
from . import jitcache as _jitcache  # noqa: E402

_jitcache.install()

# Off-screen rendering goes through EGL (Mesa llvmpipe on a CPU-only machine) unless the
# user chose a backend; MuJoCo reads this when it is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")


def _register_env() -> None:
    """Register ``hemob/HEPTU-v0`` with Gymnasium (interfaces.md), when it is installed."""
    try:
        import gymnasium
    except ImportError:        # pragma: no cover - gymnasium is a dependency
        return
    if "hemob/HEPTU-v0" not in gymnasium.registry:
        gymnasium.register(id="hemob/HEPTU-v0", entry_point="hemob_mj.env:HeptuEnv")


_register_env()
