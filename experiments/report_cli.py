"""`archimede report ...`: the report of a recording, or its reality gap, from the command line.

    archimede report recording PATH [--nominal CSV] [--out DIR]   (experiments.report)
    archimede report gap PATH [--soil S] [--out DIR]              (experiments.gap)

Prints {"files": [...]} (one JSON line) of what it wrote; exit code 0 ok, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from experiments.gap import reality_gap, write_gap_report
from experiments.report import write_report
from experiments.runs import RunSeries
from recording import RecordingError, read_recording
from sim.soils import GROUNDS


def _load_nominal(path: Path | None) -> np.ndarray | None:
    if path is None:
        return None
    try:
        nominal = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError:
        nominal = np.loadtxt(path, delimiter=",", ndmin=2, skiprows=1)
    if nominal.ndim != 2 or nominal.shape[1] != 2:
        raise ValueError(f"nominal path {path} must be a CSV of x,y rows [m], got shape {nominal.shape}")
    return nominal


def main(argv: list[str] | None = None) -> int:
    """`archimede report recording PATH [--nominal CSV] [--out DIR]` or
    `... gap PATH [--soil S] [--out DIR]`. Exit code 0 ok, 2 bad input."""
    parser = argparse.ArgumentParser(prog="archimede report", description="Reports of Archimede recordings.")
    sub = parser.add_subparsers(dest="kind", required=True)
    rec = sub.add_parser("recording", help="figures of merit, CSV and plots of one recording")
    rec.add_argument("path", type=Path)
    rec.add_argument("--nominal", type=Path, default=None, help="CSV of x,y rows [m]: the nominal path")
    rec.add_argument("--out", type=Path, default=Path("reports"))
    gap = sub.add_parser("gap", help="reality gap: replay the recording's commands into the simulation")
    gap.add_argument("path", type=Path)
    gap.add_argument("--soil", default="hard", help=", ".join(GROUNDS))
    gap.add_argument("--out", type=Path, default=Path("reports"))
    args = parser.parse_args(argv)
    try:
        data = read_recording(args.path)
        if args.kind == "recording":
            out = write_report(RunSeries.from_recording(data, nominal=_load_nominal(args.nominal)), args.out,
                               stem=args.path.stem)
        else:
            out = write_gap_report(reality_gap(data, soil=args.soil), args.out, stem=f"{args.path.stem}_gap")
    except (ValueError, FileNotFoundError, RecordingError) as error:
        print(f"archimede report: error: {error}", file=sys.stderr)
        return 2
    print(json.dumps({"files": [str(f) for f in out["files"]]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
