"""An alias of :mod:`hemob_mj.apps.controller_plugins` (--controller FILE.py:Class) for users'
imports: that module itself, not a copy (docs/api.md, module names)."""
import sys

from hemob_mj.apps import controller_plugins as _module

sys.modules[__name__] = _module
