"""docs/area-maps.md's maps: `hemob area` on the sample region of `hemob area --example`
(a real DEM that ships with matplotlib), its report and map copied into docs/.

    python scripts/area_maps.py [--out runs/area-maps] [--docs docs] [--workers N]

The runs are durable: a second call with the same --out only redraws.
"""
from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from hemob_mj.apps.area import load_area_spec, write_example
from hemob_mj.apps.area_run import area


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="runs/area-maps")
    ap.add_argument("--docs", default="docs")
    ap.add_argument("--workers", type=int, default=None)
    a = ap.parse_args()
    out, docs = Path(a.out), Path(a.docs)
    spec = load_area_spec(write_example(out / "example"))
    t0 = time.perf_counter()
    res = area(spec, out / "result", workers=a.workers, progress=True)
    print(f"{res['runs']} runs ({res['ran']} this time, {res['failed']} failed) over {res['units']} units, "
          f"{time.perf_counter() - t0:.1f} s")
    (docs / "data").mkdir(parents=True, exist_ok=True)
    shutil.copy(out / "result" / "map_p_go.png", docs / "area_jacksboro.png")
    shutil.copy(out / "result" / "route_map.png", docs / "area_jacksboro_route.png")
    shutil.copy(out / "result" / "report.md", docs / "data" / "area_jacksboro_report.md")
    print(f"→ {docs / 'area_jacksboro.png'}, {docs / 'area_jacksboro_route.png'}, "
          f"{docs / 'data' / 'area_jacksboro_report.md'}")


if __name__ == "__main__":
    main()
