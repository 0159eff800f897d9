"""Write the area of docs/area-maps.md's "A class under both laws": dem.npy and lc.npy.

    python examples/area-dual/make_area.py            # writes them beside this script
    hemob area examples/area-dual/area.toml --workers 2

An 800 m × 600 m plane of 10 m cells (80 × 60, row 0 north, as area.toml's `cell` and the
default `rows` read a bare .npy) rising 0.2 eastwards, and its class raster on the same grid:
class 1 west of x = 400 m, class 7 east of it. area.toml gives each class both a Bekker–Wong
soil and a cone index, so each unit runs under both laws. No random part: the files are the
same on every run of this script.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

CELL = 10.0                    # m
NX, NY = 80, 60                # cells: their centres span 790 × 590 m, 7 × 5 units of 100 m
GRADE = 0.2                    # rise over run, eastwards


def main(folder: Path | None = None) -> None:
    folder = Path(folder) if folder is not None else Path(__file__).resolve().parent
    x = np.arange(NX) * CELL
    np.save(folder / "dem.npy", 100.0 + GRADE * np.tile(x, (NY, 1)))
    cls = np.ones((NY, NX), dtype=np.int16)
    cls[:, NX // 2:] = 7
    np.save(folder / "lc.npy", cls)


if __name__ == "__main__":
    main()
