"""The simulation users build: ``Simulation``, a vehicle on a terrain with its driveline,
protocol, controllers and steering, which MuJoCo's ``mj_step`` drives through hemob's engine
plugin (:class:`hemob_mj.plugin.runs.PluginSimulation`), and the names a run's callers import
with it (``Protocol``, ``SimulationDiverged``, ``History``, ...; their homes are
:mod:`hemob_mj.engine.simbase` and the modules it names).

The module settings a run reads when it is built (set them here): ``ISLANDS`` (False: MuJoCo's
constraint islands off, the same solve bit for bit on one kinematic tree) and ``OFF_ROUTE``
(m, the cross-track error beyond which a run on a route stops off it)."""
from __future__ import annotations

from hemob_mj.engine.simbase import *  # noqa: F401,F403 — the public names, re-exported
from hemob_mj.engine.simbase import ISLANDS, OFF_ROUTE, SimulationBase  # noqa: F401 — the settings' defaults
from hemob_mj.plugin.runs import PluginSimulation as Simulation  # noqa: F401
