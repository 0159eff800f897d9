"""The package's build: one MuJoCo pin for the plugin's headers and the runtime, a wheel that
carries the plugin built against that release and no second libmujoco, and that wheel
installed into a fresh virtual environment running `hemob model` and `hemob simulate`."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pins():
    py = tomllib.loads((ROOT / "pyproject.toml").read_text())
    build = [r for r in py["build-system"]["requires"] if r.startswith("mujoco-core")]
    run = [r for r in py["project"]["dependencies"] if re.match(r"mujoco\b", r)]
    return py, build, run


def test_one_mujoco_pin_serves_the_build_and_the_runtime():
    py, build, run = _pins()
    assert len(build) == 1 and len(run) == 1, (build, run)
    b, r = build[0].split("==")[1].strip(), run[0].split("==")[1].strip()
    assert b == r, (b, r)
    # cibuildwheel's repair keeps the mujoco wheel's own library out of hemob's wheel
    repair = py["tool"]["cibuildwheel"]["linux"]["repair-wheel-command"]
    assert f"--exclude libmujoco.so.{b}" in repair
    from hemob_mj.plugin import built_against, installed_mujoco
    assert built_against() == b == installed_mujoco()


@pytest.mark.slow
def test_a_built_wheel_installs_into_a_fresh_venv_and_runs(tmp_path):
    # the sources as git would ship them, outside the working tree (the build writes build/)
    src = tmp_path / "src"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                           text=True, check=True).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    for f in files:
        if (ROOT / f).is_file() and not f.startswith(".venv"):
            (src / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, src / f)
    wheels = tmp_path / "wheels"
    # pyproject's own build requirements in an isolated build environment, as `pip install .`
    # builds it (this environment's setuptools may be older than the build needs)
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                          "-w", str(wheels), str(src)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    (whl,) = wheels.glob("hemob-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    (meta,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    needs = [ln for ln in zipfile.ZipFile(whl).read(meta).decode().splitlines() if ln.startswith("Requires-Dist:")]
    numba = [ln for ln in needs if ln.split(":", 1)[1].strip().startswith("numba")]
    assert not numba, numba         # nothing requires numba, not even an extra: the kernel was removed
    assert "hemob_mj/plugin/libhemob_plugin.so" in names and "hemob_mj/plugin/_built_against.py" in names
    assert {"hemob_mj/plugin/src/hemob.h", "hemob_mj/plugin/src/vehicle.c"} <= set(names)      # its sources
    assert not [n for n in names if "libmujoco" in n], "no second MuJoCo library in the wheel"
    assert "-linux_" in whl.name or "-macosx_" in whl.name, whl.name     # a platform wheel, not py3-none-any
    # a fresh venv with only hemob's wheel; its dependencies read from this environment's
    # site-packages (a path, so this environment's own hemob is not imported)
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    res = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(whl)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    import mujoco
    site_new = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              capture_output=True, text=True, check=True).stdout.strip()
    Path(site_new, "deps.pth").write_text(str(Path(mujoco.__file__).parents[1]) + "\n")
    # and without numba, which the wheel does not require: the venv is an install without it,
    # even where this environment's site-packages would have it
    Path(site_new, "no_numba.pth").write_text("import sys; sys.modules['numba'] = None\n")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(py), "-c", "import mujoco, hemob_mj, hemob_mj.plugin as p; "
                            "print(hemob_mj.__file__); print(p.LIBRARY); print(p.built_against())"],
                           capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert where.returncode == 0, where.stderr[-2000:]
    mod, lib, release = where.stdout.split()
    assert mod.startswith(str(venv)) and lib.startswith(str(venv)), (mod, lib)
    assert release == mujoco.__version__
    hemob = venv / "bin" / "hemob"
    run = subprocess.run([str(hemob), "model", "--terrain", "soil", "--out", str(tmp_path / "model")],
                         capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tmp_path / "model" / "scene.xml").is_file()
    run = subprocess.run([str(hemob), "simulate", "--terrain", "soil", "--driveline", "optimized", "--duration", "0.5", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tmp_path / "run" / "summary.json").is_file() and (tmp_path / "run" / "run.mcap").is_file()
    run = subprocess.run([str(hemob), "simulate", "--terrain", "soil", "--driveline", "optimized", "--duration", "0.5",
                          "--engine", "kernel", "--out", str(tmp_path / "run-kernel")],
                         capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    from hemob_mj.engine.runner import KERNEL_GONE
    err = run.stderr.strip()
    assert run.returncode == 2 and KERNEL_GONE in err and len(err.splitlines()) == 1, run.stderr[-2000:]
    assert not (tmp_path / "run-kernel" / "summary.json").exists()
