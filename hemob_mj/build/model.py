"""``hemob_mj.build.model``: the old name of :mod:`hemob_mj.mjcf.model` (the MJCF scene built from
a vehicle description), kept so that users' imports and ``python -m hemob_mj.build.model`` work;
it is that module itself, not a copy (docs/api.md, module names)."""
import sys

from hemob_mj.mjcf import model as _module

if __name__ == "__main__":                 # python -m hemob_mj.build.model --write DIR, as before
    raise SystemExit(_module.main())
sys.modules[__name__] = _module
