"""Users' own HE-PTU controllers: ``--controller FILE.py:Class`` or ``module:Class``.

The class implements :mod:`hemob_mj.controllers.base` (``uses_terrain``, ``reset()``,
``update(Measurement, TerrainQuery | None) -> Command``) and is constructed as ``Class(vehicle)``
when its constructor takes an argument, else ``Class()``; its label is :func:`label_of`'s
(docs/controllers.md).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from pathlib import Path

from hemob_mj.physics.driveline import DRIVELINES


class PluginError(ValueError):
    """A controller SPEC that cannot be loaded; the message names the SPEC (CLI: exit 2)."""


@dataclass(frozen=True)
class ControllerSpec:
    """A loadable reference to a controller class: picklable, so that worker processes
    (compare, sweeps, vector environments) load the same class themselves."""
    spec: str       # as the user gave it (messages)
    label: str
    source: str     # the same with an absolute file path (worker processes)

    def load(self):
        return load_class(self.source, self.spec)

    def make(self, vehicle):
        return instantiate(self.load(), vehicle, self.spec)


def _load_module(spec: str, target: str):
    if _is_file(target):
        path = Path(target).expanduser()
        if not path.is_file():
            raise PluginError(f"--controller {spec}: no such file {target}")
        # one module per file content location, so two files named alike do not collide
        key = "hemob_plugin_" + hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:12]
        if key in sys.modules:
            return sys.modules[key]
        ispec = importlib.util.spec_from_file_location(key, path)
        if ispec is None or ispec.loader is None:
            raise PluginError(f"--controller {spec}: {target} is not a Python file")
        mod = importlib.util.module_from_spec(ispec)
        sys.modules[key] = mod
        try:
            ispec.loader.exec_module(mod)
        except BaseException as e:
            sys.modules.pop(key, None)
            if isinstance(e, KeyboardInterrupt):
                raise
            raise PluginError(f"--controller {spec}: importing {target} raised "
                              f"{type(e).__name__}: {e}") from None
        return mod
    try:
        return importlib.import_module(target)
    except BaseException as e:
        if isinstance(e, KeyboardInterrupt):
            raise
        raise PluginError(f"--controller {spec}: cannot import module {target!r}: "
                          f"{type(e).__name__}: {e}") from None


def _is_file(target: str) -> bool:
    return target.endswith(".py") or "/" in target or target.startswith(".")


def load_class(spec: str, shown: str | None = None):
    """The controller class that SPEC names (``FILE.py:Class`` or ``module:Class``)."""
    if shown is not None and shown != spec:
        try:
            return load_class(spec)
        except PluginError as e:
            raise PluginError(str(e).replace(spec, shown, 1)) from None
    if not isinstance(spec, str) or spec.count(":") < 1:
        raise PluginError(f"--controller {spec}: expected FILE.py:Class or module:Class")
    target, _, cls_name = spec.rpartition(":")
    if not target or not cls_name.isidentifier():
        raise PluginError(f"--controller {spec}: expected FILE.py:Class or module:Class")
    mod = _load_module(spec, target)
    cls = getattr(mod, cls_name, None)
    if cls is None:
        raise PluginError(f"--controller {spec}: {target} has no class {cls_name!r}")
    if not inspect.isclass(cls):
        raise PluginError(f"--controller {spec}: {cls_name} is not a class")
    if not callable(getattr(cls, "update", None)):
        raise PluginError(f"--controller {spec}: class {cls_name} has no update(measurement, terrain) "
                          "method")
    return cls


def label_of(cls) -> str:
    """The class attribute ``name`` if it is a non-empty string, else the class name."""
    name = getattr(cls, "name", None)
    return name if isinstance(name, str) and name.strip() else cls.__name__


def instantiate(cls, vehicle, spec: str):
    try:
        params = [p for p in inspect.signature(cls).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    except (TypeError, ValueError):
        params = []
    try:
        obj = cls(vehicle) if params else cls()
    except Exception as e:  # noqa: BLE001
        raise PluginError(f"--controller {spec}: constructing {cls.__name__} raised "
                          f"{type(e).__name__}: {e}") from None
    if not callable(getattr(obj, "update", None)):
        raise PluginError(f"--controller {spec}: {cls.__name__} has no update() method")
    if getattr(obj, "reset", None) is not None and not callable(obj.reset):
        raise PluginError(f"--controller {spec}: {cls.__name__}.reset is not a method")
    if not isinstance(getattr(obj, "uses_terrain", False), bool):
        raise PluginError(f"--controller {spec}: {cls.__name__}.uses_terrain must be True or False")
    return obj


def resolve(spec: str) -> ControllerSpec:
    """Load SPEC once (errors exit 2 before anything runs) and return its picklable handle."""
    cls = load_class(spec)
    label = label_of(cls)
    if label in DRIVELINES:
        raise PluginError(f"--controller {spec}: its label {label!r} is a built-in driveline; "
                          "give the class another `name`")
    if not label.isprintable() or len(label) > 80:
        raise PluginError(f"--controller {spec}: its label must be printable, at most 80 characters")
    target, _, cls_name = spec.rpartition(":")
    source = f"{Path(target).expanduser().resolve()}:{cls_name}" if _is_file(target) else spec
    return ControllerSpec(spec, label, source)
