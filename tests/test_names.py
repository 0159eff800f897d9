"""Module names that say what they hold, the old names kept (docs/api.md, module names), and a
package tree that git does not ignore."""
from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# old name -> the module it now is (hemob 0.3's names before issue 31)
RENAMED = {
    "hemob_mj.build.model": "hemob_mj.mjcf.model",
    "hemob_mj.build.texture": "hemob_mj.mjcf.texture",
    "hemob_mj.physics.soil": "hemob_mj.physics.soil_law",
    "hemob_mj.physics.soils": "hemob_mj.physics.soil_catalog",
    "hemob_mj.physics.soil_places": "hemob_mj.physics.soil_scenario",
    "hemob_mj.inputs.soilspec": "hemob_mj.inputs.soil_keys",
    "hemob_mj.apps.plugins": "hemob_mj.apps.controller_plugins",
}


@pytest.mark.parametrize("old", sorted(RENAMED))
def test_an_old_module_name_is_the_new_module(old):
    new = importlib.import_module(RENAMED[old])
    assert importlib.import_module(old) is new
    pkg, _, leaf = old.rpartition(".")
    assert getattr(importlib.import_module(pkg), leaf) is new


def test_old_names_first_in_a_fresh_process():
    """``from hemob_mj.build.model import X`` and ``import hemob_mj.build.texture`` with nothing of
    hemob's imported before; a class keeps one identity whichever name found it."""
    code = ("from hemob_mj.build.model import scene_xml\n"
            "import hemob_mj.build.texture, hemob_mj.physics.soil as old, sys\n"
            "from hemob_mj.physics.soil_law import Soil\n"
            "from hemob_mj.physics.soils import SOILS\n"
            "import hemob_mj.mjcf.model as m, hemob_mj.mjcf.texture as t\n"
            "assert scene_xml is m.scene_xml and hemob_mj.build.texture is t\n"
            "assert old.Soil is Soil and all(isinstance(s, Soil) for s in SOILS.values())\n"
            "assert sys.modules['hemob_mj.build.model'] is m\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT / "tests", timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]


def test_python_m_the_old_model_path_still_writes_the_mjcf(tmp_path):
    p = subprocess.run([sys.executable, "-m", "hemob_mj.build.model", "--write", str(tmp_path)],
                       capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    written = sorted(f.name for f in tmp_path.glob("*.xml"))
    assert written == sorted(f.name for f in (ROOT / "models").glob("*.xml")), written


def _git(*args):
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=60)


def _in_git_checkout() -> bool:
    return shutil.which("git") is not None and _git("rev-parse", "--show-toplevel").returncode == 0 \
        and Path(_git("rev-parse", "--show-toplevel").stdout.strip()).resolve() == ROOT.resolve()


# what git may ignore under the package's folders: caches, built libraries, a generated stamp
def _may_be_ignored(rel: str) -> bool:
    return "__pycache__/" in rel or rel.endswith((".so", ".pyc")) or Path(rel).name == "_built_against.py"


PACKAGE_ROOTS = ("hemob_mj", "controllers")


def _package_folders():
    for top in PACKAGE_ROOTS:
        for d in [ROOT / top, *sorted((ROOT / top).rglob("*"))]:
            if d.is_dir() and "__pycache__" not in d.parts and not d.name.endswith(".egg-info"):
                yield d


@pytest.mark.skipif(not _in_git_checkout(), reason="not in a git checkout of hemob")
def test_git_ignores_no_module_of_the_package():
    """A contributor's new module in any package folder (or a new subpackage) is seen by git, and
    no tracked or untracked file there is ignored but caches and built libraries (issue 31: the
    old ``build/`` rule hid ``hemob_mj/build/``)."""
    folders = list(_package_folders())
    assert any(f.name == "mjcf" for f in folders) and len(folders) >= 8
    probes = [str((f / "new_module_probe.py").relative_to(ROOT)) for f in folders]
    probes += [str((f / "new_subpackage_probe" / "__init__.py").relative_to(ROOT)) for f in folders]
    r = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "--no-index", "--stdin"],
                       input="\n".join(probes) + "\n", capture_output=True, text=True, timeout=60)
    assert r.returncode in (0, 1), r.stderr
    assert r.stdout == "", "ignored by git:\n" + r.stdout
    tracked = _git("ls-files", "--cached", "--ignored", "--exclude-standard", *PACKAGE_ROOTS)
    untracked = _git("ls-files", "--others", "--ignored", "--exclude-standard", *PACKAGE_ROOTS)
    bad = [f for f in (tracked.stdout + untracked.stdout).splitlines() if f and not _may_be_ignored(f)]
    assert bad == [], "ignored by git: " + ", ".join(bad)


@pytest.mark.skipif(not _in_git_checkout(), reason="not in a git checkout of hemob")
def test_the_build_rule_is_anchored_to_the_repository_root():
    """setuptools' build/ at the top stays ignored; a folder named build deeper down does not."""
    assert _git("check-ignore", "-q", "--no-index", "build/lib/x.py").returncode == 0
    assert _git("check-ignore", "-q", "--no-index", "hemob_mj/build/new.py").returncode == 1
