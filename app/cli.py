"""The `archimede` command line: serve, scenario, bench, campaign, report, soil, calibrate.

    archimede serve [--backend sim|rover] [--host 127.0.0.1] [--port 8000] [--token T] [--config FILE]
                    [--allowed-host HOST[:PORT]]... [--allowed-origin SCHEME://HOST[:PORT]]...
                    [--rover-url ws://...] [--rover-config FILE] [--shadow-sim] [--recordings DIR] ...
                    (the options are built from the app.settings fields marked with a Flag)
    archimede scenario ...      -> experiments.scenario_cli.main(argv)
    archimede bench NAME ...    -> bench.NAME.main(argv) (kinematics, sim, latency, hostile, page; all runs them all;
                                   --json PATH merges results, machine and calibration into a file)
    archimede campaign ...      -> experiments.campaign.main(argv) (SPEC [--workers N] [--ray ADDRESS] ...)
    archimede report ...        -> experiments.report_cli.main(argv) (recording PATH | gap PATH ...)
    archimede soil ...          -> experiments.soil_cli.main(argv) (show NAME | check FILE | list)
    archimede calibrate ...     -> experiments.calibration_cli.main(argv) (RECORDING... --start SOIL --fit ...)
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import logging
import sys
import types
import typing
from typing import Any, Literal

import annotated_types
from pydantic import ValidationError
from pydantic.fields import FieldInfo

from app.settings import ENV_PREFIX, GROUPS, Flag, Settings, flag_of
from app.settings import fields as settings_fields

BENCHES = ("kinematics", "sim", "latency", "hostile", "page", "all")
#: Commands that hand the rest of the line to another package's main(argv).
DELEGATED = {"scenario": "experiments.scenario_cli", "campaign": "experiments.campaign", "report": "experiments.report_cli",
             "soil": "experiments.soil_cli", "calibrate": "experiments.calibration_cli"}
#: Exit status for a refused configuration or an unknown command.
USAGE_ERROR = 2
#: The bounds pydantic keeps as field metadata, and how the help writes them.
_BOUNDS = {annotated_types.Ge: ">=", annotated_types.Gt: ">", annotated_types.Le: "<=", annotated_types.Lt: "<"}


def _serve_parser(subparsers) -> argparse.ArgumentParser:
    """The `serve` subcommand: one option per settings field marked with a Flag, in argument
    groups named as the settings groups; `settings_names` lists the fields the options set."""
    serve = subparsers.add_parser("serve", help="run the teleop server (simulation by default)")
    sections: dict[str, Any] = {}
    names = []
    for group, name, field in settings_fields():
        flag = flag_of(name, field)
        if flag is None:
            continue
        if group is not None and group not in sections:
            sections[group] = serve.add_argument_group(group, inspect.cleandoc(GROUPS[group].__doc__ or ""))
        (serve if group is None else sections[group]).add_argument(flag.name, **_option(name, field, flag))
        names.append(name)
    serve.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))
    serve.set_defaults(settings_names=tuple(names))
    return serve


def _option(name: str, field: FieldInfo, flag: Flag) -> dict[str, Any]:
    """add_argument keywords for a settings field. The default stays None (not given), so the
    environment and the config file can set what the command line leaves out."""
    kind = _without_none(field.annotation)
    option: dict[str, Any] = {"dest": name, "help": _help(name, field, kind)}
    if kind is bool:
        option.update(action="store_true", default=None)
    elif typing.get_origin(kind) is list:
        option["action"] = "append"
    elif typing.get_origin(kind) is Literal:
        option["choices"] = typing.get_args(kind)
    elif kind in (int, float):
        option["type"] = kind
    if flag.metavar is not None:
        option["metavar"] = flag.metavar
    return option


def _without_none(annotation: Any) -> Any:
    """X for `X | None`; any other annotation as it is."""
    args = [arg for arg in typing.get_args(annotation) if arg is not type(None)]
    optional = typing.get_origin(annotation) in (types.UnionType, typing.Union) and len(args) == 1
    return args[0] if optional else annotation


def _help(name: str, field: FieldInfo, kind: Any) -> str:
    """The field's description, then its limits, default and variable (argparse %-formats it)."""
    notes = []
    bounds = {
        symbol: getattr(item, bound.__name__.lower())
        for item in field.metadata
        for bound, symbol in _BOUNDS.items()
        if isinstance(item, bound)
    }
    if bounds.keys() == {">=", "<="}:
        notes.append(f"{bounds['>=']:g}..{bounds['<=']:g}")
    else:
        notes.extend(f"{symbol} {value:g}" for symbol, value in bounds.items())
    if typing.get_origin(kind) is list:
        notes.append(f"repeatable; or set {ENV_PREFIX}{name.upper()}, comma-separated")
    else:
        if field.default is not None and kind is not bool and not field.default_factory:
            notes.append(f"default {field.default}")
        notes.append(f"or set {ENV_PREFIX}{name.upper()}")
    return f"{field.description} ({'; '.join(notes)})".replace("%", "%%")


def _settings_error(error: ValidationError) -> str:
    lines = []
    for item in error.errors():
        field = ".".join(str(p) for p in item["loc"]) or "settings"
        message = item["msg"].removeprefix("Value error, ")
        lines.append(f"  {field}: {message}")
    return "archimede serve: refusing to start:\n" + "\n".join(lines)


def serve(args: argparse.Namespace) -> int:
    from app.backends import BackendUnavailable, check_backend

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    overrides = {name: getattr(args, name) for name in args.settings_names if getattr(args, name) is not None}
    try:
        settings = Settings(**overrides)
        check_backend(settings)
    except ValidationError as error:
        print(_settings_error(error), file=sys.stderr)
        return USAGE_ERROR
    except (ValueError, BackendUnavailable) as error:
        print(f"archimede serve: refusing to start: {error}", file=sys.stderr)
        return USAGE_ERROR
    # Only now the server's stack (FastAPI, viser, the scene): a refused configuration is told
    # at once, without loading it.
    from app.server import serve as run_server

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
    subparsers.add_parser("soil", help="the simulated soils as soil files (see: archimede soil --help)")
    subparsers.add_parser("calibrate", help="fit a soil to recorded drives (see: archimede calibrate --help)")
    args = parser.parse_args(argv)
    return serve(args)


if __name__ == "__main__":
    sys.exit(main())
