"""hemob: a MuJoCo simulator of a hybrid-electric 4x4 with a controllable power
transmitting unit (HE-PTU), its mobility indices and controllers."""
__version__ = "0.1.0"

import os as _os

# Off-screen rendering goes through EGL (Mesa llvmpipe on a CPU-only machine) unless the
# user chose a backend; MuJoCo reads this when it is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")
