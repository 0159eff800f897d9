"""Re-export Foxglove's official JSON Schemas of /tf and /scene into
hemob_mj/schemas/foxglove/ (a developer's tool: the run log only reads the shipped files).

    python scripts/export_foxglove_schemas.py [--version 2.1.0] [--check]

It fetches the npm package ``@foxglove/schemas`` with ``npm pack`` into a temporary folder,
unpacks it and has node write ``JSON.stringify(schema, null, 2)`` of the package's
``jsonschema`` export for each schema the log uses, unmodified. ``--check`` writes nothing
and exits 1 where the shipped files differ from the export. Needs npm and node (and the
npm registry).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

PACKAGE = "@foxglove/schemas"
VERSION = "2.1.0"
SCHEMAS = ("FrameTransforms", "SceneUpdate")
OUT = Path(__file__).resolve().parents[1] / "hemob_mj" / "schemas" / "foxglove"

# node: each named schema of the package's jsonschema export, as JSON text with a newline
EXPORT_JS = """
const schemas = require(process.argv[1] + "/package/jsonschema.js");
const fs = require("fs");
for (const name of process.argv.slice(3)) {
  fs.writeFileSync(process.argv[2] + "/" + name + ".json", JSON.stringify(schemas[name], null, 2) + "\\n");
}
"""


def export(version: str, dest: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(["npm", "pack", f"{PACKAGE}@{version}", "--silent"], cwd=tmp,
                             capture_output=True, text=True, check=True)
        tgz = Path(tmp) / out.stdout.strip().splitlines()[-1]
        with tarfile.open(tgz) as tar:
            tar.extractall(tmp, filter="data")
        subprocess.run(["node", "-e", EXPORT_JS, tmp, str(dest), *SCHEMAS], check=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--version", default=VERSION)
    ap.add_argument("--check", action="store_true", help="compare with the shipped files, write nothing")
    a = ap.parse_args()
    if not a.check:
        OUT.mkdir(parents=True, exist_ok=True)
        export(a.version, OUT)
        print(f"wrote {', '.join(s + '.json' for s in SCHEMAS)} of {PACKAGE} {a.version} to {OUT}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        export(a.version, Path(tmp))
        differ = [s for s in SCHEMAS
                  if (Path(tmp) / f"{s}.json").read_bytes() != (OUT / f"{s}.json").read_bytes()]
    for s in differ:
        print(f"{s}.json differs from {PACKAGE} {a.version}'s export", file=sys.stderr)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
