"""Start-up imports only what a command uses (docs/performance.md, start-up): ``import hemob_mj``,
``hemob --help`` and ``hemob simulate`` load none of the heavy packages they do not need."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

# packages no plain run needs: each costs 0.15–1 s to import (scipy.signal alone about 1 s)
HEAVY = ("scipy.signal", "dask", "distributed", "rasterio", "matplotlib", "gymnasium")


def _modules_after(code: str, tmp_path) -> set[str]:
    """The modules loaded in a fresh interpreter after ``code`` (run in ``tmp_path``): the entries
    of sys.modules that hold a module (one set to None is an import blocked, not a module loaded)."""
    script = code + ("\nimport json, sys\nprint('MODULES=' + json.dumps(sorted("
                     "k for k, v in sys.modules.items() if v is not None)))\n")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    line = [x for x in p.stdout.splitlines() if x.startswith("MODULES=")][-1]
    return set(json.loads(line[len("MODULES="):]))


def _loaded(mods: set[str], names) -> list[str]:
    return [n for n in names if n in mods or any(m.startswith(n + ".") for m in mods)]


def test_import_hemob_mj_loads_no_heavy_package(tmp_path):
    mods = _modules_after("import hemob_mj", tmp_path)
    assert "hemob_mj" in mods
    assert _loaded(mods, HEAVY + ("numba", "mujoco", "scipy")) == []


def test_help_needs_neither_numba_nor_mujoco(tmp_path):
    mods = _modules_after("from hemob_mj.apps.cli import main\n"
                          "try:\n    main(['--help'])\nexcept SystemExit as e:\n    assert e.code == 0\n",
                          tmp_path)
    assert "hemob_mj.apps.cli" in mods
    assert _loaded(mods, HEAVY + ("numba", "mujoco", "scipy", "pydantic")) == []


def test_simulate_check_builds_the_terrain_without_scipy_signal(tmp_path):
    """--check builds the vehicle, the preset's terrain (its random profiles) and the output
    path, as the run does."""
    mods = _modules_after("from hemob_mj.apps.cli import main\n"
                          "assert main(['simulate', '--driveline', 'optimized', '--terrain', 'soil', "
                          "'--duration', '0.05', '--out', 'out', '--check', '--quiet']) == 0\n", tmp_path)
    assert "hemob_mj.physics.terrain" in mods and "hemob_mj.physics.terrain_fields" in mods
    assert _loaded(mods, HEAVY) == []


@pytest.mark.slow
def test_a_simulate_run_loads_no_heavy_package(tmp_path):
    """A whole run (MJCF scene and its texture, the engine plugin, MCAP log with its Foxglove
    scene): the default engine gives a built-in driveline's run to the plugin, and nothing
    imports numba (where it is installed: hemob no longer has a use for it)."""
    mods = _modules_after("from hemob_mj.apps.cli import main\n"
                          "assert main(['simulate', '--driveline', 'optimized', '--terrain', 'soil', "
                          "'--duration', '0.05', '--out', 'out', '--quiet']) == 0\n", tmp_path)
    assert (tmp_path / "out" / "run.mcap").is_file() and (tmp_path / "out" / "summary.json").is_file()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["engine"] == "plugin"
    assert {"mujoco", "hemob_mj.engine.runner", "hemob_mj.io.log", "hemob_mj.plugin.runs"} <= mods
    assert _loaded(mods, HEAVY + ("numba",)) == []


def test_bad_input_is_still_exit_2_with_the_errors_imported_late(tmp_path):
    """main() catches the bad-input errors of the modules a command imported (a scenario's,
    then a vehicle file's), without importing them up front: in a fresh interpreter."""
    (tmp_path / "bad.toml").write_text('name = "x"\nbase = "soil"\nlength = -5.0\n')
    (tmp_path / "v.toml").write_text("[wheel]\n")         # no name
    code = ("import contextlib, io, json\nfrom hemob_mj.apps.cli import main\nout = []\n"
            "for extra in (['--terrain', 'bad.toml'], ['--terrain', 'soil', '--vehicle', 'v.toml']):\n"
            "    err = io.StringIO()\n    with contextlib.redirect_stderr(err):\n"
            "        rc = main(['simulate', '--driveline', 'optimized', *extra, '--check'])\n"
            "    out.append([rc, err.getvalue()])\nprint(json.dumps(out))\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    for (rc, err), field in zip(json.loads(p.stdout.splitlines()[-1]), ("length", "name:")):
        assert rc == 2 and len(err.strip().splitlines()) == 1 and field in err and "Traceback" not in err, err


# what start-up no longer imports is replaced by the same numbers


@pytest.mark.parametrize("a", [0.0, 0.3, float(__import__("math").exp(-0.05 / 1.25)), 0.9999])
def test_the_profiles_filter_is_lfilter_bit_for_bit(a):
    """terrain_fields.first_order_filter is scipy.signal.lfilter([b], [1, −a], x) to the bit, so a
    seed's terrain is what it was with scipy.signal."""
    import numpy as np
    from scipy.signal import lfilter

    from hemob_mj.physics.terrain_fields import first_order_filter
    rng = np.random.default_rng(7)
    for n in (1, 2, 50, 20_000):
        x = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 4)
        for b in (1.0, (1 - a * a) ** 0.5 or 1.0, 0.37):
            ref = lfilter([b], [1.0, -a], x)
            got = first_order_filter(b, a, x)
            assert got.dtype == ref.dtype and np.array_equal(got.view(np.int64), ref.view(np.int64)), (n, b)


def test_the_mu_colour_scale_is_matplotlibs_rdylgn():
    """texture.mu_color is matplotlib's RdYlGn colormap (its 256-colour table) on [lo, hi], out of
    range clipped to the ends, without importing matplotlib."""
    import numpy as np
    import matplotlib

    from hemob_mj.mjcf.texture import mu_color
    cmap = matplotlib.colormaps["RdYlGn"]
    rng = np.random.default_rng(3)
    for mu, lo, hi in ((rng.uniform(-1.0, 3.0, (40, 60)), 0.05, 1.2), (np.linspace(0.05, 1.2, 256 * 40 + 1), 0.05, 1.2),
                       (np.array([0.0, 0.5, 1.0]), 0.0, 1.0), ([0.2, 0.9], 0.1, 0.6)):
        ref = cmap(np.clip((np.asarray(mu) - lo) / (hi - lo), 0, 1))[..., :3]
        got = mu_color(mu, lo, hi)
        assert got.shape == ref.shape and np.array_equal(got, ref)
