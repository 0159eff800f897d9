"""``hemob_mj.physics.soil_places``: the old name of :mod:`hemob_mj.physics.soil_scenario` (where a
scenario sets its soils), kept so that users' imports work; it is that module itself, not a copy
(docs/api.md, module names)."""
import sys

from hemob_mj.physics import soil_scenario as _module

sys.modules[__name__] = _module
