"""The command line's bad input and its output paths, checked before anything runs (exit 2,
one line naming the option): :mod:`hemob_mj.apps.cli` re-exports them."""
from __future__ import annotations

import os
from pathlib import Path


class BadInput(Exception):
    """Bad input: the command says it in one line and exits 2."""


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
