"""hemob: a MuJoCo simulator of a hybrid-electric 4x4 with a controllable power
transmitting unit (HE-PTU), its mobility indices and controllers."""
__version__ = "0.1.0"

import os as _os

# Off-screen rendering goes through EGL (Mesa llvmpipe on a CPU-only machine) unless the
# user chose a backend; MuJoCo reads this when it is first imported.
_os.environ.setdefault("MUJOCO_GL", "egl")


def _register_env() -> None:
    """Register ``hemob/HEPTU-v0`` with Gymnasium (interfaces.md), when it is installed."""
    try:
        import gymnasium
    except ImportError:        # pragma: no cover - gymnasium is a dependency
        return
    if "hemob/HEPTU-v0" not in gymnasium.registry:
        gymnasium.register(id="hemob/HEPTU-v0", entry_point="hemob_mj.env:HeptuEnv")


_register_env()
