"""hemob: a MuJoCo simulator of a hybrid-electric 4x4 with a controllable power
transmitting unit (HE-PTU), its mobility indices and controllers."""
__version__ = "0.3.0"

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

def _plugin_release_check() -> None:
    """One line where hemob's engine plugin was built against another MuJoCo release than
    the one installed (their structs differ), with the command that rebuilds it."""
    import warnings
    from hemob_mj.plugin import built_against, mismatch
    why = mismatch()
    if why is not None and built_against() is not None:
        warnings.warn(why, RuntimeWarning, stacklevel=3)


_plugin_release_check()

# Off-screen rendering goes through EGL (Mesa llvmpipe on a CPU-only machine) unless the
# user chose a backend; MuJoCo reads this when it is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")


ENV_ID = "hemob/HEPTU-v0"


def register_env() -> None:
    """Register ``hemob/HEPTU-v0`` with Gymnasium (the ``gymnasium.envs`` entry point of
    pyproject.toml names this function). The environment's module is imported only by
    ``gymnasium.make``."""
    import gymnasium
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="hemob_mj.apps.env:HeptuEnv",
                           vector_entry_point="hemob_mj.apps.vec_env:HeptuVectorEnv")


class _RegisterOnGymnasiumImport:
    """``import hemob_mj`` does not import gymnasium (about 150 ms): where gymnasium is
    already imported the environment is registered at once, else when it is imported (this
    finder wraps gymnasium's own loader once and steps aside). Gymnasium 1.x no longer loads
    the ``gymnasium.envs`` entry points itself."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        import sys
        sys.meta_path.remove(self)
        from importlib.util import find_spec
        spec = find_spec(name)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_register(module):
            exec_module(module)
            register_env()
        spec.loader.exec_module = exec_then_register
        return spec


def _register_env() -> None:
    import sys
    if "gymnasium" in sys.modules:
        register_env()
    elif not any(isinstance(f, _RegisterOnGymnasiumImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _RegisterOnGymnasiumImport())


_register_env()


# Module paths of hemob 0.2 (``hemob_mj.sim``, ``hemob_mj.terrain``, …) that users' scripts
# import: each resolves to the module of its layer, the same module object (not a copy).
_MOVED = {
    "vehicle": "inputs.vehicle",
    "plugins": "apps.controller_plugins",
    "tire": "physics.tire",
    "terrain": "physics.terrain",
    "driveline": "physics.driveline",
    "indices": "physics.indices",
    "quasistatic": "physics.quasistatic",
    "model": "mjcf.model",
    "texture": "mjcf.texture",
    "log": "io.log",
    "foxglove": "io.foxglove",
    "live": "io.live",
    "kstate": "engine.kstate",
    "sim": "engine.sim",
    "task": "engine.task",
    "runner": "engine.runner",
    "cli": "apps.cli",
    "study": "apps.study",
    "sweep": "apps.sweep",
    "render": "apps.render",
    "env": "apps.env",
    "plot": "apps.plot",
}


class _MovedModuleFinder:
    """Resolves ``hemob_mj.<old name>`` to its module in the layer subpackages."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        head, _, name = fullname.rpartition(".")
        if head != __name__ or name not in _MOVED:
            return None
        import importlib.util
        return importlib.util.spec_from_loader(fullname, _MovedModuleLoader(name))


class _MovedModuleLoader:
    def __init__(self, name):
        self.name = name

    def create_module(self, spec):
        import importlib
        return importlib.import_module(f"{__name__}.{_MOVED[self.name]}")

    def exec_module(self, module):
        pass


def _install_moved_finder() -> None:
    import sys
    if not any(isinstance(f, type) and f is _MovedModuleFinder for f in sys.meta_path):
        sys.meta_path.insert(0, _MovedModuleFinder)


_install_moved_finder()
