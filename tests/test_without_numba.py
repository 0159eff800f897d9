"""hemob without numba: numba is the optional ``kernel`` extra (``pip install "hemob[kernel]"``),
which only ``--engine kernel`` (hemob's numba kernel around MuJoCo's step, the engine plugin's
reference) needs. In an interpreter where ``import numba`` fails, every default command runs, on
the engine plugin, with the same results bit for bit; what needs the kernel says so in one line,
exit 2, naming the extra."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hemob_mj import jitcache

ROOT = Path(__file__).resolve().parents[1]


def _no_numba_env(tmp_path: Path, on: bool = True) -> dict:
    """The environment of an interpreter where ``import numba`` fails as if it were not
    installed (a sitecustomize that puts None in its place in sys.modules)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if on:
        site = tmp_path / "no_numba"
        site.mkdir(exist_ok=True)
        (site / "sitecustomize.py").write_text("import sys\nsys.modules['numba'] = None\n")
        env["PYTHONPATH"] = str(site)
    return env


def _hemob(args: list[str], env: dict, cwd: Path, extra: str = "") -> subprocess.CompletedProcess:
    """``hemob ARGS`` in a fresh interpreter; its stdout ends with a line naming the numba
    modules that were imported (none where numba cannot be)."""
    code = ("import sys\nfrom hemob_mj.apps.cli import main\n"
            f"rc = main({args!r})\n{extra}"
            "print('NUMBA=' + ','.join(sorted(m for m, v in sys.modules.items() "
            "if m.split('.')[0] == 'numba' and v is not None)))\nsys.exit(rc)\n")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=600)


def test_numba_is_the_kernel_extra_not_a_dependency():
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    name = lambda req: req.split(">")[0].split("=")[0].split("<")[0].strip()
    assert "numba" not in {name(r) for r in proj["dependencies"]}
    extras = proj["optional-dependencies"]
    assert "numba" in {name(r) for r in extras["kernel"]}
    assert "numba" in {name(r) for r in extras["test"]}      # the tests hold the plugin to the kernel


def test_njit_leaves_a_function_as_it_is_without_numba(monkeypatch):
    def f(x):
        return 2.0 * x
    monkeypatch.setattr(jitcache, "_NUMBA", None)
    assert jitcache.njit(f) is f
    assert jitcache.njit(cache=True, inline="always")(f) is f
    assert jitcache.plain(f) is f
    assert "hemob[kernel]" in jitcache.kernel_missing("--engine kernel")


def test_njit_is_numbas_where_numba_is_installed():
    pytest.importorskip("numba")
    f = jitcache.njit(cache=False)(lambda x: 2.0 * x)
    assert f(3.0) == 6.0 and f.signatures          # compiled, a dispatcher
    assert jitcache.kernel_missing() is None


@pytest.mark.slow
def test_a_default_run_without_numba_is_the_same_run(tmp_path):
    """The default engine (the plugin) runs a built-in HE-PTU driveline and the vectoring rear
    axle without numba, importing none of it, and writes what it writes with numba installed,
    value for value (the timings aside)."""
    for dl in ("optimized", "vectoring"):
        got = {}
        for on in (True, False):
            out = tmp_path / f"{dl}-{on}"
            p = _hemob(["simulate", "--terrain", "soil", "--driveline", dl, "--duration", "1.5",
                        "--out", str(out), "--quiet"], _no_numba_env(tmp_path, on), tmp_path)
            assert p.returncode == 0, p.stderr[-3000:]
            if on:
                assert p.stdout.splitlines()[-1] == "NUMBA=", p.stdout[-500:]
            got[on] = json.loads((out / "summary.json").read_text())
        a, b = got[True], got[False]
        assert a["engine"] == "plugin" and a.keys() == b.keys()
        timing = {"wall_time", "steps_per_second"}
        diff = {k for k in a if a[k] != b[k]} - timing
        assert diff == set(), (dl, {k: (a[k], b[k]) for k in diff})


@pytest.mark.slow
def test_what_needs_the_kernel_says_so_without_numba(tmp_path):
    """--engine kernel (simulate, compare), and auto where only the kernel runs the run (the
    tests' reference path), are exit 2 in one line naming the kernel extra, with nothing
    written (a refused compare left its compare.json, which a later compare took for another's); the environment's
    engine='kernel' and a kernel Simulation's first step are a ValueError naming it too; the
    kernel's module itself imports (hemob model builds its scene from a kernel Simulation)."""
    env = _no_numba_env(tmp_path)
    sim = ["simulate", "--terrain", "soil", "--driveline", "optimized", "--duration", "1"]
    for extra_env, args, first in (({}, [*sim, "--engine", "kernel"], "hemob simulate: argument --engine: kernel:"),
                                   ({}, ["compare", "--duration", "1", "--engine", "kernel"],
                                    "hemob compare: argument --engine: kernel:"),
                                   ({"HEMOB_REFERENCE": "1"}, sim, "--engine auto: the reference path")):
        out = tmp_path / "run"
        p = _hemob([*args, "--out", str(out)], {**env, **extra_env}, tmp_path)
        err = p.stderr.strip()
        assert p.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, p.stderr
        assert err.startswith(first) and jitcache.KERNEL_EXTRA in err, err
        assert not out.exists()
    code = ("import gymnasium as gym, hemob_mj\n"
            "from hemob_mj.engine import kernel\n"
            "from hemob_mj.engine.sim import Protocol, Simulation\n"
            "from hemob_mj.inputs.vehicle import load_vehicle\n"
            "from hemob_mj.physics.terrain import Terrain, preset_scenario\n"
            "errs = []\n"
            "try:\n    gym.make('hemob/HEPTU-v0', engine='kernel')\nexcept ValueError as e:\n    errs.append(str(e))\n"
            "v = load_vehicle()\n"
            "sim = Simulation(v, Terrain(preset_scenario('soil', seed=0, length=100.0), track=v.geometry.track),"
            " 'optimized', Protocol('speed', 4.0))\n"
            "try:\n    sim.run_steps(10)\nexcept ValueError as e:\n    errs.append(str(e))\n"
            "print(repr(errs))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    errs = eval(p.stdout.strip().splitlines()[-1])
    assert len(errs) == 2 and errs[0].startswith("engine='kernel':"), errs
    assert all(jitcache.KERNEL_EXTRA in e for e in errs), errs
