"""Packaging: what `pip install .` declares and what `import hemob_mj` costs."""
from __future__ import annotations

import ast
import importlib.metadata as md
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT / "tests",
                         timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_hemob_mj_leaves_the_heavy_packages_out():
    # a module counts where it was loaded: sys.modules[m] is None is an import blocked, not made
    got = _python("import sys, hemob_mj; "
                  "print(sorted(m for m in ('gymnasium', 'dask', 'distributed', 'matplotlib', 'mujoco', "
                  "'numba') if sys.modules.get(m) is not None))")
    assert got == "[]", f"import hemob_mj imported {got}"


@pytest.mark.slow
def test_the_environment_is_registered_whichever_is_imported_first():
    for first in ("import hemob_mj, gymnasium", "import gymnasium, hemob_mj",
                  "import hemob_mj; import gymnasium.spaces; import gymnasium"):
        got = _python(f"{first}; print('hemob/HEPTU-v0' in gymnasium.registry, "
                      "'hemob_mj.apps.env' in __import__('sys').modules)")
        # registered, and the environment's own module is left for gymnasium.make to import
        assert got == "True False", (first, got)
    # gymnasium's "module:id" form imports the package that registers the id
    got = _python("import gymnasium; e = gymnasium.make('hemob_mj:hemob/HEPTU-v0', duration=0.5); "
                  "print(type(e.unwrapped).__name__)")
    assert got == "HeptuEnv"


def test_entry_point_names_the_registration_function():
    ep = PYPROJECT["project"]["entry-points"]["gymnasium.envs"]
    assert list(ep.values()) == ["hemob_mj:register_env"]
    import hemob_mj
    assert callable(hemob_mj.register_env)


def test_license_is_an_spdx_string_and_the_file_is_its_full_text():
    proj = PYPROJECT["project"]
    assert proj["license"] == "Apache-2.0"
    assert proj["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    # the full text: its nine sections and the appendix, not a notice pointing elsewhere
    for n, title in enumerate(("Definitions", "Grant of Copyright License", "Grant of Patent License",
                               "Redistribution", "Submission of Contributions", "Trademarks",
                               "Disclaimer of Warranty", "Limitation of Liability",
                               "Accepting Warranty or Additional Liability"), start=1):
        assert re.search(rf"^\s*{n}\. {title}\.", text, re.M), title
    assert "END OF TERMS AND CONDITIONS" in text
    backend = PYPROJECT["build-system"]["requires"]
    st = next(r for r in backend if r.startswith("setuptools"))
    assert int(re.search(r">=(\d+)", st).group(1)) >= 77      # SPDX license strings (PEP 639)


def _requirement_names(reqs) -> set[str]:
    return {re.match(r"[A-Za-z0-9_.-]+", r).group(0).lower().replace("_", "-") for r in reqs}


def test_every_package_the_code_imports_is_declared_and_every_declared_one_is_used():
    """Each third-party import in hemob_mj/ and controllers/ (lazy ones included) is a
    dependency or an extra of pyproject.toml, and each dependency is imported somewhere."""
    imported: set[str] = set()
    for folder in ("hemob_mj", "controllers"):
        for f in (ROOT / folder).rglob("*.py"):
            for n in ast.walk(ast.parse(f.read_text())):
                if isinstance(n, ast.Import):
                    imported |= {a.name.split(".")[0] for a in n.names}
                elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                    imported.add(n.module.split(".")[0])
    imported -= set(sys.stdlib_module_names) | {"hemob_mj", "controllers", "models"}
    proj = PYPROJECT["project"]
    required = _requirement_names(proj["dependencies"])
    extras = set().union(*(_requirement_names(v) for v in proj["optional-dependencies"].values()))
    dists = md.packages_distributions()
    used = set()
    for mod in sorted(imported):
        names = {d.lower().replace("_", "-") for d in dists.get(mod, [mod])}
        assert names & (required | extras), f"{mod} is imported but {sorted(names)} is not declared"
        used |= names
    assert required <= used, f"declared but never imported: {sorted(required - used)}"
