"""The drivelines' and differentials' names (docs/drivelines.md), apart from their laws in
:mod:`hemob_mj.physics.driveline` (which re-exports them), so that the command line's choices
import neither the laws nor numpy."""
from __future__ import annotations

HEPTU_DRIVELINES = ("non-optimized", "optimized", "adaptive")
# (center, front axle, rear axle) of the built-in drivelines without an HE-PTU (docs/drivelines.md)
BUILTIN_LAYOUTS = {
    "conventional": ("open", "open", "open"),
    "part-time": ("locked", "open", "open"),
    "locked": ("locked", "locked", "locked"),
    "torsen": ("torsen", "open", "torsen"),
    "lsd": ("clutch", "open", "clutch"),
    "vectoring": ("open", "open", "vectoring"),
}
DRIVELINES = ("conventional", "non-optimized", "optimized", "adaptive", "part-time", "locked", "torsen", "lsd",
              "vectoring")
STUDY_DRIVELINES = ("optimized", "conventional", "non-optimized")
PARTS = ("center", "front_axle", "rear_axle")
DIFF_TYPES = ("open", "locked", "torsen", "clutch", "vectoring")      # code: the index (src: HM_DIFF_*)
DIFF_OPEN, DIFF_TORSEN, DIFF_CLUTCH = 0, 2, 3
