"""`archimede soil ...`: the soils as soil files (sim.soil_file).

    archimede soil show NAME    print a built-in soil (hard, tephra, eac1a, or setup A / B) as a
                                soil file, to start a new one from
    archimede soil check FILE   read a soil file and print its soil as JSON (exit 2 naming the
                                bad field)
    archimede soil list         the built-in names

Exit codes: 0 ok, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sim.soil_file import load_soil_file, soil_toml, soil_values
from sim.soils import GROUNDS, SETUPS, resolve_ground


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="archimede soil", description="The simulated soils as soil files (TOML).")
    sub = parser.add_subparsers(dest="action", required=True)
    show = sub.add_parser("show", help="print a built-in soil as a soil file")
    show.add_argument("name", help=", ".join(GROUNDS))
    check = sub.add_parser("check", help="read a soil file; print its soil as JSON")
    check.add_argument("path", type=Path)
    sub.add_parser("list", help="the built-in soil and setup names")
    args = parser.parse_args(argv)
    try:
        if args.action == "show":
            soil, wheel_set = resolve_ground(args.name)
            header = f"setup {args.name}: this soil with the {wheel_set} wheels" if args.name in SETUPS else None
            sys.stdout.write(soil_toml(soil, header=header))
        elif args.action == "check":
            print(json.dumps(soil_values(load_soil_file(args.path)), indent=2, sort_keys=True))
        else:
            print("\n".join(GROUNDS))
    except ValueError as error:
        print(f"archimede soil: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
