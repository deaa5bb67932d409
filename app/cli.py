"""The `archimede` command line: serve, scenario, bench, campaign, report.

    archimede serve [--backend sim|rover] [--host 127.0.0.1] [--port 8000] [--token T] [--config FILE]
                    [--allowed-host HOST[:PORT]]... [--allowed-origin SCHEME://HOST[:PORT]]...
                    [--rover-url ws://...] [--rover-config FILE] [--shadow-sim] [--recordings DIR]
    archimede scenario ...      -> experiments.scenario_cli.main(argv)
    archimede bench NAME ...    -> bench.NAME.main(argv) (kinematics, sim, latency; all runs the three;
                                   --json PATH merges results, machine and calibration into a file)
    archimede campaign ...      -> experiments.campaign.main(argv) (SPEC [--workers N] [--ray ADDRESS] ...)
    archimede report ...        -> experiments.report_cli.main(argv) (recording PATH | gap PATH ...)
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pydantic import ValidationError

BENCHES = ("kinematics", "sim", "latency", "all")
#: Commands that hand the rest of the line to another package's main(argv).
DELEGATED = {"scenario": "experiments.scenario_cli", "campaign": "experiments.campaign", "report": "experiments.report_cli"}
#: Exit status for a refused configuration or an unknown command.
USAGE_ERROR = 2


def _serve_parser(subparsers) -> None:
    serve = subparsers.add_parser("serve", help="run the teleop server (simulation by default)")
    serve.add_argument("--backend", choices=("sim", "rover"), help="what to drive (default sim)")
    serve.add_argument("--host", help="address to bind (default 127.0.0.1; off-loopback needs a token)")
    serve.add_argument("--port", type=int, help="TCP port (default 8000; 0 picks a free one)")
    serve.add_argument("--token", help="token that guards driving (or set ARCHIMEDE_TOKEN)")
    serve.add_argument("--config", dest="config_file", help="TOML file with settings (flags and env override it)")
    serve.add_argument(
        "--allowed-host", dest="allowed_hosts", action="append", metavar="HOST[:PORT]",
        help="another Host name this server answers to (repeatable; 127.0.0.1, localhost, [::1] and --host need none)",
    )
    serve.add_argument(
        "--allowed-origin", dest="allowed_origins", action="append", metavar="SCHEME://HOST[:PORT]",
        help="another web page origin that may open the WebSockets and change things (repeatable)",
    )
    serve.add_argument("--mode", help="drive mode at start")
    serve.add_argument("--terrain", choices=("flat", "incline", "heightfield"), help="simulated terrain (default flat)")
    serve.add_argument("--slope", dest="slope_deg", type=float, help="incline slope [deg], 0..30")
    serve.add_argument("--soil", choices=("hard", "A", "B", "tephra", "eac1a"), help="simulated ground (default hard)")
    serve.add_argument("--wheel-set", choices=("low_grousers", "high_grousers"), help="wheel set (default: the soil's)")
    serve.add_argument("--seed", type=int, help="seed of the heightfield and the soil variation")
    serve.add_argument("--rover-url", help="rosbridge URL of the real rover (backend rover)")
    serve.add_argument("--rover-config", help="rover_link TOML/JSON configuration (backend rover)")
    serve.add_argument(
        "--shadow-sim", action="store_true", default=None, help="run the simulation alongside the real rover"
    )
    serve.add_argument("--recordings", dest="recordings_dir", help="directory of the session recordings (default recordings)")
    serve.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))


def _settings_error(error: ValidationError) -> str:
    lines = []
    for item in error.errors():
        field = ".".join(str(p) for p in item["loc"]) or "settings"
        message = item["msg"].removeprefix("Value error, ")
        lines.append(f"  {field}: {message}")
    return "archimede serve: refusing to start:\n" + "\n".join(lines)


def serve(args: argparse.Namespace) -> int:
    from app.backends import BackendUnavailable, check_backend
    from app.server import serve as run_server
    from app.settings import Settings

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    overrides = {
        name: value
        for name, value in (
            ("backend", args.backend),
            ("host", args.host),
            ("port", args.port),
            ("token", args.token),
            ("config_file", args.config_file),
            ("allowed_hosts", args.allowed_hosts),
            ("allowed_origins", args.allowed_origins),
            ("mode", args.mode),
            ("terrain", args.terrain),
            ("slope_deg", args.slope_deg),
            ("soil", args.soil),
            ("wheel_set", args.wheel_set),
            ("seed", args.seed),
            ("rover_url", args.rover_url),
            ("rover_config", args.rover_config),
            ("shadow_sim", args.shadow_sim),
            ("recordings_dir", args.recordings_dir),
        )
        if value is not None
    }
    try:
        settings = Settings(**overrides)
        check_backend(settings)
    except ValidationError as error:
        print(_settings_error(error), file=sys.stderr)
        return USAGE_ERROR
    except (ValueError, BackendUnavailable) as error:
        print(f"archimede serve: refusing to start: {error}", file=sys.stderr)
        return USAGE_ERROR
    return run_server(settings)


def _delegate(module: str, argv: list[str]) -> int:
    try:
        return int(importlib.import_module(module).main(argv) or 0)
    except SystemExit as exit_:  # an argparse exit (--help, bad arguments) inside the delegate
        if exit_.code is None or isinstance(exit_.code, int):
            return exit_.code or 0
        print(exit_.code, file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # scenario, bench NAME, campaign and report hand the rest of the line, options included, to
    # their own parser; argparse would try to read those options itself.
    if argv[:1] and argv[0] in DELEGATED:
        return _delegate(DELEGATED[argv[0]], argv[1:])
    if argv[:1] == ["bench"] and len(argv) > 1 and argv[1] in BENCHES:
        return _delegate(f"bench.{argv[1]}", argv[2:])

    parser = argparse.ArgumentParser(prog="archimede", description="Archimede rover teleoperation")
    subparsers = parser.add_subparsers(dest="command", required=True)
    _serve_parser(subparsers)
    subparsers.add_parser("scenario", help="run a simulated scenario (see: archimede scenario --help)")
    bench = subparsers.add_parser("bench", help="run a benchmark; prints one JSON line (--json PATH also writes a file)")
    bench.add_argument("name", choices=BENCHES)
    subparsers.add_parser("campaign", help="sweep simulated scenarios over a parameter grid (see: archimede campaign --help)")
    subparsers.add_parser("report", help="reports of a recording (see: archimede report --help)")
    args = parser.parse_args(argv)
    return serve(args)


if __name__ == "__main__":
    sys.exit(main())
