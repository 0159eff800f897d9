"""``Simulation`` (hemob_mj.plugin.runs.PluginSimulation: a vehicle on a terrain, stepped by
MuJoCo's ``mj_step`` through hemob's engine plugin) and the names its callers import with it
(``Protocol``, ``SimulationDiverged``, ``History``, ...; from hemob_mj.engine.simbase).

Module settings, read when a run is built (set them here): ``ISLANDS`` (False: MuJoCo's
constraint islands off; the vehicle is one tree, so the solve is the same bit for bit) and
``OFF_ROUTE`` (m, the cross-track error beyond which a run on a route stops)."""
from __future__ import annotations

from hemob_mj.engine.simbase import *  # noqa: F401,F403 — the public names, re-exported
from hemob_mj.engine.simbase import ISLANDS, OFF_ROUTE, SimulationBase  # noqa: F401 — the settings' defaults
from hemob_mj.plugin.runs import PluginSimulation as Simulation  # noqa: F401
