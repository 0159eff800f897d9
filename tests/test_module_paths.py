"""hemob 0.2's module paths (users' scripts import them) resolve to the layered modules."""
from __future__ import annotations

import importlib
import pickle
import subprocess
import sys
from pathlib import Path

import pytest

import hemob_mj

OLD = sorted(hemob_mj._MOVED)
PKG = Path(hemob_mj.__file__).parent


@pytest.mark.parametrize("old", OLD)
def test_old_path_is_the_same_module(old):
    a = importlib.import_module(f"hemob_mj.{old}")
    b = importlib.import_module(f"hemob_mj.{hemob_mj._MOVED[old]}")
    assert a is b
    assert getattr(hemob_mj, old) is b


# the modules of hemob 0.2 (records, its compiled log splicing, is gone with the SDK's writer;
# kernel, the numba kernel, with the kernel itself: the engine plugin steps every run)
V02 = {"cli", "driveline", "env", "foxglove", "indices", "log", "model", "plot", "plugins",
       "quasistatic", "render", "runner", "sim", "study", "sweep", "terrain", "tire", "vehicle"}


def test_every_module_of_0_2_has_its_old_path():
    assert V02 <= set(hemob_mj._MOVED)
    for old, new in hemob_mj._MOVED.items():
        assert (PKG / (new.replace(".", "/") + ".py")).is_file(), (old, new)


@pytest.mark.parametrize("gone", ["kernel", "engine.kernel", "engine.mjabi", "jitcache"])
def test_the_removed_kernels_modules_are_an_import_error(gone):
    """The numba kernel's modules were removed, old path and new: a script that imports them
    fails at the import, not later on a module that is half there."""
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module(f"hemob_mj.{gone}")


def test_old_names_import_the_classes_and_pickle_by_their_new_path():
    from hemob_mj.sim import Simulation
    from hemob_mj.terrain import Terrain
    from hemob_mj.engine.sim import Simulation as S2
    assert Simulation is S2
    assert b"hemob_mj.physics.terrain" in pickle.dumps(Terrain)


def test_unknown_module_is_still_an_import_error():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("hemob_mj.no_such_module")


def test_old_path_first_in_a_fresh_process():
    """Importing an old path first (no other hemob module loaded) gives the layered module."""
    code = ("import hemob_mj.runner as r, sys; "
            "assert r.__name__ == 'hemob_mj.engine.runner', r.__name__; "
            "assert sys.modules['hemob_mj.runner'] is sys.modules['hemob_mj.engine.runner']")
    subprocess.run([sys.executable, "-c", code], check=True)
