"""``hemob_mj.build``: the old name of :mod:`hemob_mj.mjcf` (the MJCF scene of a vehicle),
kept for users' imports: ``hemob_mj.build.model`` and ``hemob_mj.build.texture`` are the
modules of ``hemob_mj.mjcf`` themselves (docs/api.md, module names)."""


def __getattr__(name):
    """``hemob_mj.build.model`` as an attribute: the module of ``hemob_mj.mjcf``."""
    if name in ("model", "texture"):
        import importlib
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
