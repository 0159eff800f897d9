"""Regenerate docs/plugin.md's three layout tables (parameters, state, outputs) from the
X-macro lists of hemob_mj/plugin/src/hemob.h (HM_PARAMS, HM_STATE, HM_OUT): name, length
and meaning of each field, in order. tests/test_plugin_laws.py holds the tables to the C
layout; run this after changing a list (or merging two branches' changes to them):

    python scripts/plugin_tables.py
"""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEADER = ROOT / "hemob_mj" / "plugin" / "src" / "hemob.h"
DOC = ROOT / "docs" / "plugin.md"
LISTS = (("HM_PARAMS", "parameters"), ("HM_STATE", "state"), ("HM_OUT", "outputs"))
FIELD = re.compile(r'\s*X\((\w+), (\d+), "((?:[^"\\]|\\.)*)"\)')


def fields(header: str, macro: str) -> list[tuple[str, str, str]]:
    """(name, length, meaning) of each X(...) line of the macro, up to its last continued line."""
    body = header.split(f"#define {macro}(X)")[1]
    out = []
    for line in body.split("\n"):
        m = FIELD.match(line)
        if m:
            out.append((m[1], m[2], m[3].replace('\\"', '"').replace("|", "/")))
        if not line.rstrip().endswith("\\"):
            break
    return out


def main() -> None:
    header, doc = HEADER.read_text(), DOC.read_text()
    for macro, title in LISTS:
        rows = "\n".join(f"| `{n}` | {k} | {meaning} |" for n, k, meaning in fields(header, macro))
        table = f"| {title} field | length | meaning |\n|---|---|---|\n{rows}"
        before, rest = doc.split(f"| {title} field |", 1)
        after = rest.split("\n\n", 1)
        doc = before + table + ("\n\n" + after[1] if len(after) > 1 else "\n")
    DOC.write_text(doc)


if __name__ == "__main__":
    main()
