"""Write the reference tables of docs/vehicles.md from the vehicle spec.

    python tools/vehicle_doc.py            # rewrite the part between the markers
    python tools/vehicle_doc.py --check    # exit 1 if docs/vehicles.md is out of date

The tables come from :func:`evsim.inputs.starter.vehicle_reference_markdown`, which
reads :data:`evsim.inputs.vehicle.VEHICLE_SPEC` (the declarations the loader
validates against), so the document cannot drift from what evsim accepts;
``tests/cli/test_own_car.py`` runs the check.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from evsim.inputs.starter import vehicle_reference_markdown  # noqa: E402

DOC = ROOT / "docs" / "vehicles.md"
BEGIN, END = "<!-- vehicle-reference:begin -->", "<!-- vehicle-reference:end -->"


def rendered(text: str) -> str:
    """``text`` with the part between the markers replaced by the current tables."""
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{vehicle_reference_markdown()}{END}{tail}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the document is out of date")
    args = ap.parse_args()
    text = DOC.read_text(encoding="utf-8")
    new = rendered(text)
    if args.check:
        if new != text:
            print(f"{DOC}: out of date; run python tools/vehicle_doc.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
