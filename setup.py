"""Builds hemob's MuJoCo engine plugin (hemob_mj/plugin/src/*.c) against the headers of the
exact MuJoCo release that will run it: the ``mujoco-core`` wheel of the build environment
(pyproject's ``[build-system] requires`` pins it; ``[project] dependencies`` pins the same
release for the runtime, and tests/test_plugin_build.py holds the two equal).

The library is not a Python extension module: it is loaded by ``mujoco.mj_loadPluginLibrary``
(hemob_mj.plugin.register). The release it was built against is written beside it
(``_built_against.py``), and ``import hemob_mj.plugin`` refuses another release in one line.
"""
from __future__ import annotations

import importlib.metadata
import importlib.util
import os
import shutil
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
SRC = Path("hemob_mj") / "plugin" / "src"
NO_COMPILER = ("hemob: building its MuJoCo plugin needs a C compiler, and none was found "
               "(install gcc or clang: `apt-get install gcc` on Debian/Ubuntu, "
               "`xcode-select --install` on macOS), then run the install again")


def _mujoco():
    """The mujoco package folder and release of the build environment, without importing it."""
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        sys.exit("hemob: the build needs the mujoco-core wheel (pyproject's [build-system] requires)")
    folder = Path(list(spec.submodule_search_locations)[0])
    version = importlib.metadata.version("mujoco-core")
    if not (folder / "include" / "mujoco" / "mjplugin.h").is_file():
        sys.exit(f"hemob: no MuJoCo headers under {folder}/include")
    return folder, version


class PluginBuild(build_ext):
    """build_ext for a plain shared library: no PyInit_ symbol, a clear message without a
    compiler, and the MuJoCo release recorded beside the library."""

    def get_export_symbols(self, ext):
        return []

    def get_ext_filename(self, ext_name):
        # libhemob_plugin.so (not .cpython-311-x86_64-linux-gnu.so): it is not a Python module
        parts = ext_name.split(".")
        suffix = {"darwin": ".dylib", "win32": ".dll"}.get(sys.platform, ".so")
        return os.path.join(*parts[:-1], parts[-1] + suffix)

    def run(self):
        cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
        if not (shutil.which(os.environ.get("CC", "").split()[0] if os.environ.get("CC") else cc)
                or shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")):
            sys.exit(NO_COMPILER)
        super().run()
        _, version = _mujoco()
        record = f'"""Written by setup.py: the MuJoCo release this plugin was built against."""\nMUJOCO_VERSION = {version!r}\n'
        targets = {Path(self.build_lib) / "hemob_mj" / "plugin"}
        if self.inplace:
            targets = {HERE / "hemob_mj" / "plugin"}
        for folder in targets:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / "_built_against.py").write_text(record)

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except Exception as err:  # a missing compiler shows up here as a failed spawn
            if "command" in str(err).lower() and "not found" in str(err).lower() or \
                    isinstance(err, FileNotFoundError):
                sys.exit(NO_COMPILER)
            raise


def _extension() -> Extension:
    folder, version = _mujoco()
    sources = sorted(str(p) for p in SRC.glob("*.c"))
    link = ["-lm"]
    if sys.platform.startswith("linux"):
        # the release's own soname (already loaded by `import mujoco`); $ORIGIN finds the
        # installed wheel's copy beside site-packages/hemob_mj/plugin too
        link = [f"-l:libmujoco.so.{version}", "-Wl,-rpath,$ORIGIN/../../mujoco", "-lm"]
    elif sys.platform == "darwin":
        link = [f"-lmujoco.{version}", "-Wl,-rpath,@loader_path/../../mujoco"]
    return Extension(
        "hemob_mj.plugin.libhemob_plugin",
        sources=sources,
        depends=sorted(str(p) for p in SRC.glob("*.h")),
        include_dirs=[str(folder / "include"), str(SRC)],
        library_dirs=[str(folder)],
        # op for op as written: no fused multiply-adds, no reassociation (the tests compare
        # with the numpy oracle to 1e-12)
        extra_compile_args=["-std=c11", "-O2", "-ffp-contract=off", "-fno-fast-math",
                            "-fvisibility=hidden", "-Wall", "-Wno-unused-function"],
        extra_link_args=link,
    )


setup(ext_modules=[_extension()], cmdclass={"build_ext": PluginBuild})
