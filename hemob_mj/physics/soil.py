"""``hemob_mj.physics.soil``: the old name of :mod:`hemob_mj.physics.soil_law` (the Bekker–Wong
tire–terrain law), kept so that users' imports work; it is that module itself, not a copy
(docs/api.md, module names)."""
import sys

from hemob_mj.physics import soil_law as _module

sys.modules[__name__] = _module
