"""The keys that set a Bekker–Wong soil (docs/reference/files.md, [soil]) wherever one may be set: the
scenario's ``[soil]`` table, a ``[[segment]]``, a ``[[patch]]`` and a class of
``[terrain.classes]``. Their types and ranges only: a name is resolved, and the parameters
that depend on the tire (k_c/b + k_φ > 0) are checked, by :func:`hemob_mj.physics.terrain.soil_from`
(physics knows the named soils)."""
from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

SOIL_KEYS = ("n", "k_c", "k_phi", "c", "phi", "K")     # φ in degrees here, as in the files


class BekkerValues(BaseModel):
    """Explicit Bekker and Mohr–Coulomb parameters, each optional (with a named soil, they
    replace its own): the issue's bad parameters (n ≤ 0, φ outside (0°, 60°), K ≤ 0,
    negative c) are out of these ranges."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    n: float | None = Field(default=None, gt=0.0, lt=3.0)   # Bekker's rigid-wheel forms need n < 3
    k_c: float | None = Field(default=None, ge=-1e9, le=1e9)
    k_phi: float | None = Field(default=None, ge=-1e10, le=1e10)
    c: float | None = Field(default=None, ge=0.0, le=1e7)
    phi: float | None = Field(default=None, gt=0.0, lt=60.0)
    K: float | None = Field(default=None, gt=0.0, le=1.0)

    def bekker_given(self) -> dict[str, float]:
        """The parameters given, by key."""
        return {k: getattr(self, k) for k in SOIL_KEYS if getattr(self, k) is not None}


class SoilKeys(BekkerValues):
    """A place that may set a soil: ``soil`` (a named soil) and/or the six parameters."""
    soil: str | None = Field(default=None, min_length=1, max_length=100)   # a named soil (Bekker–Wong)

    def sets_soil(self) -> bool:
        """Whether the place sets a soil (a name or any parameter)."""
        return self.soil is not None or bool(self.bekker_given())
