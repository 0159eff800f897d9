"""Named soils: Bekker pressure–sinkage and Mohr–Coulomb shear parameters from the table
of terrain values in J. Y. Wong, *Theory of Ground Vehicles* (Wiley; Table 2.3 of the 3rd ed.
2001 and the 4th ed. 2008, "Values of terrain parameters"), converted to SI (k_c kN/m^(n+1) →
N/m^(n+1), k_φ kN/m^(n+2) → N/m^(n+2), c kPa → Pa). Where the table lists a soil at more than one
moisture content, the first (driest) row is taken, and its moisture is named.

The table gives no shear deformation modulus K; the values here follow Wong's text
(ch. 2, "shear stress–shear displacement"): about 1 cm for firm sandy terrain, 2.5 cm for loose
sand and undisturbed fresh snow, 0.6 cm for clay at maximum compaction. They are our
assignment per soil class, not measured values of these soils.
"""
from __future__ import annotations

from hemob_mj.physics.soil_law import Soil

_T = "Wong, Theory of Ground Vehicles, Table 2.3"
_K = "K assigned from Wong's text (not in the table)"

SOILS: dict[str, Soil] = {
    # Land Locomotion Laboratory (LLL), 0 % moisture
    "dry-sand": Soil(1.10, 0.99e3, 1528.43e3, 1.04e3, 28.0, 0.025, f"{_T}: dry sand (LLL), 0 %; {_K}: loose sand"),
    # LLL, 15 % moisture
    "sandy-loam": Soil(0.70, 5.27e3, 1515.04e3, 1.72e3, 29.0, 0.025, f"{_T}: sandy loam (LLL), 15 %; {_K}"),
    # Thailand, 38 % moisture
    "clayey-soil": Soil(0.50, 13.19e3, 692.15e3, 4.14e3, 13.0, 0.006, f"{_T}: clayey soil (Thailand), 38 %; {_K}: clay"),
    # Waterways Experiment Station (WES), 25 % moisture
    "heavy-clay": Soil(0.13, 12.70e3, 1555.95e3, 68.95e3, 34.0, 0.006, f"{_T}: heavy clay (WES), 25 %; {_K}: clay"),
    # WES, 22 % moisture
    "lean-clay": Soil(0.20, 16.43e3, 1724.69e3, 68.95e3, 20.0, 0.006, f"{_T}: lean clay (WES), 22 %; {_K}: clay"),
    # Wong's own measurements
    "lete-sand": Soil(0.79, 102e3, 5301e3, 1.3e3, 31.1, 0.025, f"{_T}: LETE sand (Wong); {_K}: loose sand"),
    "upland-sandy-loam": Soil(1.10, 74.6e3, 2080e3, 3.3e3, 33.7, 0.01, f"{_T}: Upland sandy loam (Wong), 51 %; {_K}: firm sandy terrain"),
    "rubicon-sandy-loam": Soil(0.66, 6.9e3, 752e3, 3.7e3, 29.8, 0.01, f"{_T}: Rubicon sandy loam (Wong), 43 %; {_K}: firm sandy terrain"),
    "north-gower-clayey-loam": Soil(0.73, 41.6e3, 2471e3, 6.1e3, 26.6, 0.006, f"{_T}: North Gower clayey loam (Wong), 46 %; {_K}: clay"),
    "grenville-loam": Soil(1.01, 0.06e3, 5880e3, 3.1e3, 29.8, 0.01, f"{_T}: Grenville loam (Wong), 24 %; {_K}"),
    # snow
    "snow-us": Soil(1.60, 4.37e3, 196.72e3, 1.03e3, 19.7, 0.025, f"{_T}: snow (U.S., Harrison); {_K}: fresh snow"),
    "snow-sweden": Soil(1.44, 10.55e3, 66.08e3, 6.0e3, 20.7, 0.025, f"{_T}: snow (Sweden); {_K}: fresh snow"),
}
