"""``python -m evsim.calibrate SCENARIO.toml STUDY --write FILE``: regenerate a calibrated preset.

Runs one calibration study of a scenario (:mod:`evsim.studies.calibration` does the
fit) and writes the calibrated vehicle file, every fitted value with what it was
fitted to. A command, so it sits above the pipeline beside the CLI.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from evsim.errors import EvsimError, InputError
from evsim.inputs.scenario import load_scenario
from evsim.pipeline import run_scenario


def main(argv: list[str] | None = None) -> int:
    """``python -m evsim.calibrate SCENARIO.toml STUDY --write FILE``: regenerate a calibrated preset."""
    ap = argparse.ArgumentParser(prog="python -m evsim.calibrate", description=main.__doc__)
    ap.add_argument("scenario")
    ap.add_argument("study", help="name of the calibration study in the scenario")
    ap.add_argument("--write", type=Path, help="write the calibrated vehicle file here")
    args = ap.parse_args(argv)
    try:
        sc = load_scenario(args.scenario)
        sc = _only_study(sc, args.study)
        sr = run_scenario(sc, log=lambda s: print(s, file=sys.stderr))
        st = sr.studies[0]
        st.print_summary()
        if args.write:
            args.write.write_text(st.vehicle_text(out_dir=args.write.parent), encoding="utf-8")
            print(f"wrote {args.write}")
    except EvsimError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


def _only_study(sc: Any, name: str) -> Any:
    keep = tuple(s for s in sc.studies if s["name"] == name)
    if not keep:
        raise InputError(
            "no such study",
            key="study",
            value=name,
            expected=f"one of {', '.join(s['name'] for s in sc.studies)}",
        )
    if keep[0]["kind"] != "calibration":
        raise InputError(
            "not a calibration study", key="study", value=name, expected="kind = calibration"
        )
    return replace(sc, studies=keep, claims=False, performance=None, analytic_check_kmh=None)


if __name__ == "__main__":
    raise SystemExit(main())
