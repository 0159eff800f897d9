"""An alias of :mod:`hemob_mj.inputs.soil_keys` (the keys that set a soil) for users' imports:
that module itself, not a copy (docs/api.md, module names)."""
import sys

from hemob_mj.inputs import soil_keys as _module

sys.modules[__name__] = _module
