"""hemob without numba: the numba kernel was removed and the engine plugin steps every run, so
nothing of hemob imports numba, even where a user has it installed for something else (it
would cost a run the import, and a cache directory)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_import_and_a_simulate_run_import_no_numba_where_it_is_importable(tmp_path: Path):
    """In an interpreter where ``import numba`` would succeed (a stand-in package first on the
    path, which records that it was imported), ``import hemob_mj`` and a whole ``hemob
    simulate`` run (scene, plugin, log, summary) leave it unimported."""
    fake = tmp_path / "site" / "numba"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("import os\nopen(os.environ['NUMBA_MARK'], 'w').write('imported')\n"
                                      "def njit(*a, **k):\n    return a[0] if a and callable(a[0]) else (lambda f: f)\n")
    mark = tmp_path / "numba-imported"
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
           "PYTHONPATH": str(fake.parent), "NUMBA_MARK": str(mark)}
    # the stand-in is what `import numba` finds in that interpreter
    probe = subprocess.run([sys.executable, "-c", "import numba, sys; print(numba.__file__)"], capture_output=True,
                           text=True, env=env, cwd=tmp_path, timeout=60)
    assert probe.returncode == 0 and probe.stdout.strip() == str(fake / "__init__.py"), probe.stderr
    mark.unlink()
    code = ("import sys\nimport hemob_mj\nassert 'numba' not in sys.modules, 'import hemob_mj'\n"
            "from hemob_mj.apps.cli import main\n"
            "rc = main(['simulate', '--terrain', 'soil', '--driveline', 'optimized', '--duration', '0.3', "
            "'--out', 'out', '--quiet'])\n"
            "print('NUMBA=' + ','.join(sorted(m for m, v in sys.modules.items() "
            "if m.split('.')[0] == 'numba' and v is not None)))\nsys.exit(rc)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    assert p.stdout.splitlines()[-1] == "NUMBA=", p.stdout[-500:]
    assert not mark.exists()
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["engine"] == "plugin"
