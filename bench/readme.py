"""`python -m bench.readme`: rewrite the README's benchmark tables from docs/bench.json.

Only what lies between a pair of marker comments is replaced,

    <!-- bench:begin NAME -->
    ... generated, do not edit ...
    <!-- bench:end NAME -->

with NAME one of BLOCKS (machine, kinematics, sim, latency, hostile, page); the prose around them is left as it
is. The output depends on the JSON file alone, so a second run changes nothing. `--check` exits 1
if the README is not what the JSON gives (and writes nothing).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from bench import page

BLOCKS = ("machine", "kinematics", "sim", "latency", "hostile", "page")
_MARKER = re.compile(r"<!-- bench:(begin|end) ([A-Za-z0-9_-]+) -->")
_CALIBRATION_LABELS = {
    "python_loop": ("pure-Python integer loop", "iterations/s"),
    "numpy_small": ("numpy call on 4-element arrays", "calls/s"),
    "numpy_matmul": ("256² float64 matmul (BLAS, its own threads)", "GFLOP/s"),
}


def _number(value) -> str:
    """A figure as the README shows it: three significant digits, k / M for large ones."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if not isinstance(value, (int, float)):
        return str(value)
    magnitude = abs(value)
    if magnitude >= 1e6:
        return f"{value / 1e6:.3g} M"
    if magnitude >= 1e4:
        return f"{value / 1e3:.3g} k"
    if magnitude >= 100:
        return f"{value:.0f}"
    return f"{value:.3g}"


def _with_unit(value, unit: str) -> str:
    text = _number(value)
    if value is None or not unit or isinstance(value, bool):
        return text
    if unit.startswith("×"):
        return f"{text}{unit}"
    return f"{text} {unit}"


def _load(load) -> str:
    return " / ".join(f"{v:.2f}" for v in load) if load else "unknown"


def _run_line(name: str, entry: dict) -> str:
    parts = [f"Last run of `archimede bench {name}`: {entry.get('started') or 'unknown'}"]
    if entry.get("duration_s") is not None:
        parts[0] += f", {entry['duration_s']:g} s"
    parts.append(f"load average {_load(entry.get('load_average_start'))} (1 / 5 / 15 min) at its start")
    cpu = entry.get("machine_cpu")
    if cpu:
        parts.append(
            f"all cores {cpu['busy_percent_of_all_cores']:.0f} % busy during it "
            f"(this bench {cpu['this_run_percent']:.0f} %, other work {cpu['others_percent']:.0f} % of all cores)"
        )
    calibration = entry.get("calibration") or {}
    if "python_loop" in calibration:
        parts.append(
            f"calibration just before: {_number(calibration['python_loop'])} loop iterations/s, "
            f"{_number(calibration['numpy_small'])} numpy calls/s"
        )
    settings = entry.get("settings")
    if settings:
        parts.append("settings " + ", ".join(f"{k} {v if not isinstance(v, list) else ','.join(map(str, v))}"
                                             for k, v in settings.items()))
    return "; ".join(parts) + "."


def _cost(item: dict) -> str:
    if "cost" not in item:
        return "–"
    return f"{_number(item['cost'])} {item['cost_unit']}"


def _figure_table(figures: list[dict], skip=()) -> list[str]:
    lines = ["| figure | value | cost in calibration operations |", "|---|---|---|"]
    for item in figures:
        if item["key"] in skip:
            continue
        lines.append(f"| {item['label']} | {_with_unit(item['value'], item['unit'])} | {_cost(item)} |")
    return lines


def _calibration_cell(calibration: dict, key: str, unit: str) -> str:
    text = _with_unit(calibration.get(key), unit)
    if calibration.get(f"{key}_cpu") is not None:
        text += f" ({_number(calibration[f'{key}_cpu'])} per CPU s)"
    return text


def _machine_block(data: dict) -> list[str]:
    m = data.get("machine") or {}
    cores = m.get("cores") or {}
    mhz = f" ({m['cpu_mhz']} MHz)" if m.get("cpu_mhz") else ""
    lines = [
        f"Machine of the last run (docs/bench.json written {data.get('generated', 'unknown')}): "
        f"{m.get('cpu_model', 'unknown')}{mhz}, "
        f"{cores.get('os_cpu_count', '?')} cores ({cores.get('affinity', '?')} usable by the bench), "
        f"{m.get('platform', 'unknown')}; Python {m.get('python', '?')}, numpy {m.get('numpy', '?')}, "
        f"PyBullet {m.get('pybullet', '?')}; load average {_load(m.get('load_average_start'))} (1 / 5 / 15 min) "
        "when that run started.",
        "",
    ]
    benches = [(name, entry) for name, entry in (data.get("benches") or {}).items() if entry.get("calibration")]
    if benches:
        lines += [
            "| calibration (best of 5, per wall-clock second and per CPU second), just before each bench | " + " | ".join(n for n, _ in benches) + " |",
            "|---" * (len(benches) + 1) + "|",
        ]
        for key, (label, unit) in _CALIBRATION_LABELS.items():
            values = [_calibration_cell(entry["calibration"], key, unit) for _, entry in benches]
            lines.append(f"| {label} | " + " | ".join(values) + " |")
    return lines


def _sim_table(entry: dict) -> list[str]:
    result, figures = entry["result"], {item["key"]: item for item in entry["figures"]}
    lines = ["| case | real-time factor (wall clock) | per CPU second | cost in calibration operations |",
             "|---|---|---|---|"]
    shown = set()
    for key, item in figures.items():
        if key.startswith("rtf_") and not key.endswith("_cpu") and f"{key}_cpu" in figures:
            label = item["label"].removeprefix("SimWorld.step, ")
            lines.append(f"| {label} | {_with_unit(item['value'], item['unit'])} | "
                         f"{_with_unit(result[f'{key}_cpu'], '×')} | {_cost(item)} |")
            shown |= {key, f"{key}_cpu"}
    lines += ["", *_figure_table(entry["figures"], skip=shown)]
    return lines


def _latency_table(entry: dict) -> list[str]:
    result = entry["result"]
    verdict = "meets it" if result["meets_target"] else "misses it"
    lines = [
        f"Control loop at {result['control_rate_hz']:g} Hz ({result['control_period_ms']:g} ms), state frames at "
        f"{result['state_rate_hz']:g} Hz, {result['seconds_per_case']:g} s per case; target: loaded command→state p99 "
        f"≤ {result['target_p99_ms']:g} ms (this run {verdict}); server start-up {result['startup_s']:g} s, shutdown "
        f"{result['shutdown_s']:g} s (exit {result['shutdown_exit_code']}).",
        "",
        "| case | command→state p50 / p99 (max) | loop lateness p50 / p99 | overruns | compute per tick p50 | "
        "server CPU | viewers' process CPU | bare 100 Hz sleep loop p99 (the machine) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case in result["cases"]:
        latency, lateness = case["latency_ms"], case["loop_lateness_ms"]
        if case.get("foxglove_subscriber"):
            load = "a Foxglove subscriber to every channel"
        elif case["teleop_viewers"] or case["viser_viewers"]:
            load = f"{case['teleop_viewers']} teleop + {case['viser_viewers']} viser viewers"
        else:
            load = "no viewers"
        lines.append(
            f"| driver at {case['drive_hz']:g} Hz, {load} | {_number(latency['p50'])} / {_number(latency['p99'])} "
            f"({_number(latency['max'])}) ms | {_number(lateness.get('p50'))} / {_number(lateness.get('p99'))} ms | "
            f"{case['loop_overruns']} | {_number(case['loop_compute_ms'].get('p50'))} ms | "
            f"{_number(case['server_cpu_percent'])} % of a core | {_number(case['viewers_cpu_percent'])} % of a core | "
            f"{_number(case['timer_baseline_ms']['p99'])} ms |"
        )
    fox = result.get("foxglove")
    if fox and fox.get("subscriber"):
        without, with_ = fox["loop_lateness_ms"]["without_subscriber"], fox["loop_lateness_ms"]["with_subscriber"]
        sub = fox["subscriber"]
        lines += [
            "",
            f"Foxglove: control-loop lateness p50 / p99 {_number(without['p50'])} / {_number(without['p99'])} ms "
            f"without a Foxglove subscriber, {_number(with_['p50'])} / {_number(with_['p99'])} ms with one subscribed "
            f"to all {sub['channels']} channels ({_number(sub['messages_per_s'])} messages/s, "
            f"{_number(sub['kbytes_per_s'])} kB/s), same server, same driver, back to back.",
        ]
    analysis = result.get("analysis")
    if analysis:
        idle, alongside = analysis["idle"], analysis["alongside"]
        lines += [
            "",
            f"Analysis case: a {analysis['recording_s']:g} s recording ({analysis['recording_mb']:g} MB) analysed "
            f"through the API in {_number(analysis['analysis_s']['p50'])} s (p50; first one, which starts the worker, "
            f"{_number(analysis['first_analysis_s'])} s), {analysis['analyses_alongside']} back to back in the window.",
            "",
            "| window | loop lateness p50 / p99 | server CPU | analysis worker CPU | bare 100 Hz sleep loop p99 |",
            "|---|---|---|---|---|",
        ]
        for label, window in (("nothing else running", idle), ("analyses back to back", alongside)):
            lateness = window["loop_lateness_ms"]
            lines.append(
                f"| {label} | {_number(lateness.get('p50'))} / {_number(lateness.get('p99'))} ms | "
                f"{_number(window['server_process_cpu_percent'])} % | {_number(window['worker_process_cpu_percent'])} % | "
                f"{_number(window['timer_baseline_ms']['p99'])} ms |"
            )
    return lines


def _hostile_table(entry: dict) -> list[str]:
    result = entry["result"]
    targets = result["targets"]
    lines = [
        f"{result['viewers']} state viewers, a driver at {result['drive_hz']:g} Hz, {result['seconds_per_case']:g} s "
        f"per case (longer until {result['presses_per_case']} e-stop presses are made); the flood: "
        f"{result['flood_threads']} threads of GET /api/preview (horizon 30 s), GET and POST /api/regions from a "
        f"foreign Origin; load processes at niceness {result.get('load_nice', 0)}. Targets under the flood: lateness "
        f"p99.9 ≤ {targets['lateness_p999_ms']:g} ms and max ≤ {targets['lateness_max_ms']:g} ms, viewer gap ≤ "
        f"{targets['viewer_gap_ms']:g} ms, e-stop p99 ≤ {targets['estop_p99_ms']:g} ms: "
        f"{'all met' if result['meets_targets'] else 'not all met (' + ', '.join(k for k, v in result['meets'].items() if not v) + ' missed)'}.",
        "",
        "| case | loop lateness p50 / p99 / p99.9 / max | largest viewer gap, loop time (arrival) | "
        "e-stop to zero wheel speeds p50 / p99 (max) | e-stop HTTP answer p99 | flood answered | server CPU | "
        "bare 100 Hz sleep loop p99 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for case in result["cases"]:
        lateness, estop, flood = case["loop_lateness_ms"], case["estop_to_zero_ms"], case.get("flood")
        answered = "–" if not flood else f"{_number(flood['requests_per_s'])} requests/s"
        lines.append(
            f"| {'flood' if case['flood_threads'] else 'no flood'} | {_number(lateness.get('p50'))} / "
            f"{_number(lateness.get('p99'))} / {_number(lateness.get('p999'))} / {_number(lateness.get('max'))} ms | "
            f"{_number(case['viewer_max_loop_time_gap_ms'])} ({_number(case['viewer_max_gap_ms'])}) ms | "
            f"{_number(estop['p50'])} / {_number(estop['p99'])} ({_number(estop['max'])}) ms, {estop['n']} presses | "
            f"{_number(case['estop_answer_ms']['p99'])} ms | {answered} | "
            f"{_number(case['cpu_percent']['server'])} % of a core | {_number(case['timer_baseline_ms']['p99'])} ms |"
        )
    return lines


def _page_table(entry: dict) -> list[str]:
    result = entry["result"]
    lines = [
        f"{result['repeat']} cold loads, each in a freshly launched browser (no caches), each followed by a warm "
        f"reload; times from the navigation's start; server start-up {result['server_startup_s']:g} s.",
        "",
        "| load | first state shown p50 / max | viewer panel drawn p50 / max | rover drawn p50 / max | "
        "received over HTTP | over the viewer's socket |",
        "|---|---|---|---|---|---|",
    ]
    for load, label in (("cold", "cold"), ("warm", "warm reload")):
        figures = result[load]
        cells = [f"{_number(figures[key]['p50'])} / {_number(figures[key]['max'])} s"
                 for key in ("state_s", "panel_s", "rover_s")]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {_number(figures['http_bytes'] / 1e3)} kB | "
                     f"{_number(figures['viewer_ws_bytes'] / 1e3)} kB |")
    breakdown = result["cold"]["breakdown_s"]
    steps = [f"{what} {_number(breakdown[key])} s" for key, what in page.BREAKDOWN if breakdown.get(key) is not None]
    target = result["target_panel_s"]
    idle = result.get("idle")
    lines += [
        "",
        "Cold load, p50 of each step: " + "; ".join(steps) + ".",
        "",
        f"Target: the viewer's panel drawn within {target:g} s of page open (cold p50): "
        f"{'met' if result['meets_target'] else 'not met'}.",
    ]
    if idle:
        lines += [
            "",
            f"The loaded tab standing still ({result['idle_s']:g} s, p50): browser "
            f"{_number(idle['browser_cpu_percent'])} % of a core, server {_number(idle['server_cpu_percent'])} % of a "
            f"core, viewer socket {_number(idle['viewer_ws_kb_per_s'])} kB/s.",
        ]
    return lines


def render_block(name: str, data: dict) -> str:
    """The generated text of block `name` from the bench JSON `data`, without markers."""
    if name not in BLOCKS:
        raise ValueError(f"unknown bench block {name!r}; expected one of {', '.join(BLOCKS)}")
    if name == "machine":
        return "\n".join(_machine_block(data))
    entry = (data.get("benches") or {}).get(name)
    if entry is None:
        return f"_No `{name}` figures in docs/bench.json yet: run `make bench`._"
    if entry.get("error"):
        return f"_The last run of `archimede bench {name}` failed ({entry.get('started') or 'unknown time'}): {entry['error']}._"
    lines = [_run_line(name, entry), ""]
    if name == "sim":
        lines += _sim_table(entry)
    elif name == "latency":
        lines += _latency_table(entry)
    elif name == "hostile":
        lines += _hostile_table(entry)
    elif name == "page":
        lines += _page_table(entry)
    else:
        lines += _figure_table(entry["figures"])
    return "\n".join(lines)


def rewrite(text: str, data: dict) -> str:
    """`text` with every marked block regenerated from `data`. Raises ValueError for an
    unknown block, an unmatched, nested or repeated marker."""
    markers = list(_MARKER.finditer(text))
    out, position, seen = [], 0, set()
    for begin, end in zip(markers[::2], markers[1::2], strict=False):
        kind_b, name = begin.group(1), begin.group(2)
        if kind_b != "begin" or end.group(1) != "end" or end.group(2) != name:
            raise ValueError(f"bench markers out of order near {begin.group(0)!r} / {end.group(0)!r}")
        if name in seen:
            raise ValueError(f"bench block {name!r} appears twice")
        seen.add(name)
        out += [text[position : begin.end()], "\n", render_block(name, data), "\n"]
        position = end.start()
    if len(markers) % 2:
        raise ValueError(f"unmatched bench marker {markers[-1].group(0)!r}")
    out.append(text[position:])
    return "".join(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.readme", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", default="docs/bench.json", help="bench results (default docs/bench.json)")
    parser.add_argument("--readme", default="README.md", help="file to rewrite (default README.md)")
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is out of date; write nothing")
    args = parser.parse_args(argv)
    data = json.loads(Path(args.json).read_text())
    readme = Path(args.readme)
    text = readme.read_text()
    try:
        new = rewrite(text, data)
    except ValueError as error:
        print(f"bench.readme: {readme}: {error}", file=sys.stderr)
        return 2
    if not _MARKER.search(text):
        print(f"bench.readme: {readme} has no bench markers; nothing to do", file=sys.stderr)
    if args.check:
        if new != text:
            print(f"bench.readme: {readme} is not what {args.json} gives; run `make bench` or python -m bench.readme",
                  file=sys.stderr)
            return 1
        return 0
    if new != text:
        readme.write_text(new)
        print(f"bench.readme: rewrote the bench tables of {readme} from {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
