"""The non-optimized driveline: HE-PTU with u_HE-PTU held constant (default 1.0,
the conventional ratio; paper §4, case 3)."""
from __future__ import annotations

from .base import Command, Measurement


class FixedRatio:
    uses_terrain = False
    # the plugin's run calls it at the first control instant only and holds its u; a subclass
    # that changes what it does must not declare it
    runs_in_kernel = "fixed"

    def __init__(self, u: float = 1.0):
        self.u = u

    def reset(self) -> None:
        pass

    def update(self, m: Measurement, terrain=None) -> Command:
        return Command(u_hept=self.u)
