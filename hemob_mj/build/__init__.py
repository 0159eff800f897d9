"""``hemob_mj.build``: the old name of :mod:`hemob_mj.mjcf`, the package that builds the MuJoCo
scene (MJCF) of a vehicle description, kept so that users' imports work:
``from hemob_mj.build.model import scene_xml`` and ``import hemob_mj.build.texture`` give the
modules of ``hemob_mj.mjcf`` themselves (docs/api.md, module names). New code imports
``hemob_mj.mjcf``."""


def __getattr__(name):
    """``hemob_mj.build.model`` as an attribute: the module of ``hemob_mj.mjcf``."""
    if name in ("model", "texture"):
        import importlib
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
