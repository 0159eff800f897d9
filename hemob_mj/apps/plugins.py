"""``hemob_mj.apps.plugins``: the old name of :mod:`hemob_mj.apps.controller_plugins` (the u_HE-PTU
controller plug-ins (--controller FILE.py:Class)), kept so that users' imports work; it is that
module itself, not a copy (docs/api.md, module names)."""
import sys

from hemob_mj.apps import controller_plugins as _module

sys.modules[__name__] = _module
