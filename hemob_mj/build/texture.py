"""``hemob_mj.build.texture``: the old name of :mod:`hemob_mj.mjcf.texture` (the μ_px colour scale and
the terrain's texture), kept so that users' imports work; it is that module itself, not a copy
(docs/api.md, module names)."""
import sys

from hemob_mj.mjcf import texture as _module

sys.modules[__name__] = _module
