"""``hemob_mj.physics.soils``: the old name of :mod:`hemob_mj.physics.soil_catalog` (the named soils of
Wong's table), kept so that users' imports work; it is that module itself, not a copy (docs/api.md,
module names)."""
import sys

from hemob_mj.physics import soil_catalog as _module

sys.modules[__name__] = _module
