"""The command line's argument checks: the one-line error every bad input exits 2 with
(:class:`BadInput`), the parser that raises it instead of printing usage, numeric options
with their ranges, and output paths checked before anything runs."""
from __future__ import annotations

import argparse
import math
import os
from pathlib import Path


class BadInput(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        raise BadInput(f"{self.prog}: {message}")


def _ranged(name, lo, hi, kind=float, lo_open=False):
    def conv(text):
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if kind is float and not math.isfinite(x):
            raise argparse.ArgumentTypeError(f"must be finite, got {text}")
        ok = (x > lo if lo_open else x >= lo) and x <= hi
        if not ok:
            rng = f"{'(' if lo_open else '['}{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{x} is outside the accepted range {rng}")
        return x
    return conv


def check_out_dir(path, field: str = "--out") -> Path:
    """The output folder, refused (exit 2) when it cannot be one: an existing file, a
    folder under a file, or a place that cannot be written."""
    p = Path(path)
    if "\x00" in str(path):
        raise BadInput(f"{field}: the path contains a NUL byte")
    if p.exists() and not p.is_dir():
        raise BadInput(f"{field}: {p} exists and is not a directory")
    q = p
    while not q.exists():
        if q.parent == q:
            break
        q = q.parent
    if q.exists() and not q.is_dir():
        raise BadInput(f"{field}: {q} is a file, so {p} cannot be a directory")
    if q.exists() and not os.access(q, os.W_OK | os.X_OK):
        raise BadInput(f"{field}: {q} is not writable")
    _probe_writable(q, p, field)
    return p


def _probe_writable(q: Path, p: Path, field: str) -> None:
    """Make and remove a folder in ``q`` (the deepest existing folder of ``p``): access
    bits say nothing for root, nor of /proc or a read-only mount. Nothing is left behind."""
    import tempfile
    try:
        tempfile.TemporaryDirectory(dir=q, prefix=".hemob-probe-").cleanup()
    except OSError as e:
        raise BadInput(f"{field}: {p} cannot be created in {q}: {e.strerror or e}") from None


def check_out_file(path, field: str = "--out", suffixes: tuple[str, ...] = ()) -> Path:
    """An output file path: not a directory, its folder creatable, the suffix accepted."""
    p = Path(path)
    if p.is_dir() or str(path).endswith(("/", os.sep)):
        raise BadInput(f"{field}: {p} is a directory; give a file name")
    if suffixes and p.suffix.lower() not in suffixes:
        raise BadInput(f"{field}: {p.name} must end in {' or '.join(suffixes)}")
    check_out_dir(p.parent if str(p.parent) else ".", field)
    return p


def _engine(value: str) -> str:
    """--engine's value; ``kernel`` (a removed engine) is refused before anything is written."""
    if value == "kernel":
        from hemob_mj.engine.runner import KERNEL_GONE
        raise argparse.ArgumentTypeError(f"kernel: {KERNEL_GONE}; use --engine plugin or auto")
    return value


def add_engine(p) -> None:
    """--engine (simulate, compare): what steps the physics of the runs."""
    p.add_argument("--engine", choices=("auto", "plugin"), default="auto", type=_engine,
                   help="what steps the physics: plugin or auto (the default, the same: MuJoCo's mj_step "
                        "alone, with hemob's engine plugin); kernel, the numba kernel that stepped runs "
                        "before, was removed and is refused")


def check_compare_out(out: Path, params: dict, force: bool) -> None:
    """Refuse (exit 2) to overwrite a folder that holds another compare, unless ``force``."""
    import json
    mark = out / "compare.json"
    if force or not out.exists():
        return
    if mark.is_file():
        try:
            old = json.loads(mark.read_text())
        except (OSError, ValueError):
            old = None
        if old == params:
            return
        raise BadInput(f"--out: {out} holds another compare ({mark.name} differs); give another --out "
                       "or --force to overwrite it")
    if ((out / "summary.csv").exists() or (out / "report.md").exists()
            or any(out.glob("*/summary.json")) or any(out.glob("*/run.mcap"))):      # its runs' folders
        raise BadInput(f"--out: {out} holds results of another run; give another --out or --force to overwrite them")
