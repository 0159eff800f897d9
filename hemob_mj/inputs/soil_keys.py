"""The keys that set a Bekker–Wong or a cone-index soil (docs/reference/files.md, [soil]): in the
scenario's ``[soil]``, a ``[[segment]]``, a ``[[patch]]`` and a class of ``[terrain.classes]``.
Types and ranges only: names, and what depends on the tire (k_c/b + k_φ > 0), are resolved and
checked by :func:`hemob_mj.physics.terrain.soil_from`."""
from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

SOIL_KEYS = ("n", "k_c", "k_phi", "c", "phi", "K")     # φ in degrees here, as in the files
CONE_KEYS = ("ci", "rci", "soil_type")                  # the cone-index law's (docs/cone-index.md)


class BekkerValues(BaseModel):
    """Explicit Bekker and Mohr–Coulomb parameters, each optional (with a named soil, they
    replace its own), and the cone-index law's keys."""
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    n: float | None = Field(default=None, gt=0.0, lt=3.0)   # Bekker's rigid-wheel forms need n < 3
    k_c: float | None = Field(default=None, ge=-1e9, le=1e9)
    k_phi: float | None = Field(default=None, ge=-1e10, le=1e10)
    c: float | None = Field(default=None, ge=0.0, le=1e7)
    phi: float | None = Field(default=None, gt=0.0, lt=60.0)
    K: float | None = Field(default=None, gt=0.0, le=1.0)
    # the cone-index law (docs/cone-index.md): the cone index CI or the rating cone index RCI,
    # kPa (one of them), and the soil's grain class
    ci: float | None = Field(default=None, gt=0.0, le=1e5)
    rci: float | None = Field(default=None, gt=0.0, le=1e5)
    soil_type: Literal["fine", "coarse"] | None = None

    def cone_given(self) -> dict:
        """The cone-index keys given, by key."""
        return {k: getattr(self, k) for k in CONE_KEYS if getattr(self, k) is not None}

    def bekker_given(self) -> dict[str, float]:
        """The parameters given, by key."""
        return {k: getattr(self, k) for k in SOIL_KEYS if getattr(self, k) is not None}


class SoilKeys(BekkerValues):
    """A place that may set a soil: ``soil`` (a named soil) and/or the six parameters, or the
    cone-index law's ``ci``/``rci`` (and ``soil_type``)."""
    soil: str | None = Field(default=None, min_length=1, max_length=100)   # a named soil (Bekker–Wong)
    # "segment" or "patch": that place refuses Eq. 15's mu_px, k, f_r beside a soil (inert there)
    soil_place: ClassVar[str | None] = None

    def sets_soil(self) -> bool:
        """Whether the place sets a soil (a name or any parameter)."""
        return self.soil is not None or bool(self.bekker_given()) or bool(self.cone_given())

    @model_validator(mode="after")
    def _soil_or_eq15(self):
        both = [q for q in ("mu_px", "k", "f_r") if getattr(self, q, None) is not None]
        if self.soil_place and both and self.sets_soil():
            raise ValueError(f"{both[0]}: a {self.soil_place} sets a soil or Eq. 15's mu_px, k, f_r, not both "
                             "(the soil's law acts there)")
        return self
