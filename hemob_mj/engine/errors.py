"""What a Simulation raises: a controller's exception, and a divergence of the physics."""
from __future__ import annotations


class ControllerFailed(RuntimeError):
    """An exception raised inside a controller's ``update`` (CLI: exit 1 with the label,
    the time and the message; the log so far stays readable)."""

    def __init__(self, label: str, t: float, error: BaseException):
        self.label, self.t, self.error = label, t, error
        super().__init__(f"controller {label!r} raised {type(error).__name__} at t = {t:.3f} s: "
                         f"{error}")


class SimulationDiverged(RuntimeError):
    def __init__(self, t: float, reason: str):
        super().__init__(f"simulation diverged at t = {t:.3f} s: {reason}")
        self.t = t
        self.reason = reason
