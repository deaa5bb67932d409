"""What every bench result carries: the machine, a calibration measured in the same run, and
the merge of results into one JSON file (`--json PATH`, `make bench` writes docs/bench.json).

The calibration is a short, fixed, CPU-bound reference workload timed right before each bench,
so a reader on another machine can run it there and scale the figures (docs/bench.json keeps
each figure's cost in calibration units, see `cost`):

- `python_loop`: a fixed pure-Python integer loop, iterations/s (one core, the interpreter);
- `numpy_small`: numpy calls on 4-element arrays (the size of the rover's wheel vectors),
  calls/s (one core, numpy's per-call overhead);
- `numpy_matmul`: 256 x 256 float64 matrix products, GFLOP/s (BLAS, with as many threads as
  it takes; not used to scale any figure, it says what the machine's vector units do).

Each is the best of CALIBRATION_REPEAT runs, so other load on the machine inflates it least,
like the benches' own figures; KEY is per wall-clock second (what the figures are measured in,
and what their costs use), KEY_cpu per CPU second of this process (the machine's speed with the
load taken out: KEY / KEY_cpu is the share of a core the run got).

A figure's `cost` is its work in calibration operations: a rate r [things/s] costs
C / r operations of its reference C per thing, a time t [s] per thing costs t * C. On a
machine whose reference runs k times faster the figure should be about k times better, if the
code scales like the reference, which it does only roughly (PyBullet is C++, memory behaves
differently): that is what the cost is for, not a promise.

The file:

    {"schema": 1, "generated": ISO time, "machine": {...}, "calibration": {...},
     "benches": {NAME: {"started", "duration_s", "load_average_start", "load_average_end",
                        "machine_cpu", "calibration", "settings", "figures": [...], "result"}}}

`figures` are the headline numbers, each {"key", "label", "value", "unit"} and, where scaling
by the calibration is meaningful, "reference" (a calibration key) and "cost" (in the
reference's operations per unit of work); `result` is the bench's whole output as it prints it.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import math
import os
import platform
import resource
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

SCHEMA = 1
CALIBRATION_REPEAT = 5
#: Calibration workloads' fixed sizes: loop iterations, numpy calls, matrix side.
PYTHON_LOOP_N = 200_000
NUMPY_SMALL_N = 20_000
MATMUL_SIDE = 256
MATMUL_N = 10
#: Calibration keys a figure may name as its reference, with their units.
CALIBRATION_UNITS = {"python_loop": "iterations/s", "numpy_small": "calls/s", "numpy_matmul": "GFLOP/s"}
#: The machine fields that must match for results of separate runs to share one file.
FINGERPRINT = ("cpu_model", "cores", "python", "numpy", "pybullet", "platform")


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).astimezone().isoformat(timespec="seconds")


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpuinfo() -> dict:
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("model name", "cpu MHz", "cache size") and key not in fields:
                    fields[key] = value.strip()
    except OSError:
        pass
    mhz = fields.get("cpu MHz")
    return {
        "cpu_model": fields.get("model name") or platform.processor() or platform.machine(),
        "cpu_mhz": round(float(mhz)) if mhz else None,
        "cache": fields.get("cache size"),
    }


def load_average() -> list[float] | None:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def machine() -> dict:
    """The machine and software the figures were measured on, and its load right now."""
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    info = _cpuinfo()
    return {
        "cpu_model": info["cpu_model"],
        "cpu_mhz": info["cpu_mhz"],
        "cache": info["cache"],
        "cores": {"os_cpu_count": os.cpu_count(), "affinity": usable},
        "python": platform.python_version(),
        "python_implementation": platform.python_implementation(),
        "numpy": _version("numpy"),
        "pybullet": _version("pybullet"),
        "platform": platform.platform(),
        "load_average_start": load_average(),
    }


def _best_rates(fn: Callable[[], object], operations: float, repeat: int) -> tuple[float, float]:
    """(operations per wall second, per CPU second of this process), each the best of `repeat`."""
    wall, cpu = math.inf, math.inf
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall, cpu = min(wall, time.perf_counter() - w0), min(cpu, time.process_time() - c0)
    return operations / wall, operations / max(cpu, 1e-9)


def _python_loop() -> int:
    acc = 0
    for i in range(PYTHON_LOOP_N):
        acc = (acc * 31 + i) & 0xFFFFF
    return acc


def calibration(repeat: int = CALIBRATION_REPEAT) -> dict:
    """The reference workloads' speeds, best of `repeat` (about a second in all)."""
    import numpy as np

    a, b, out = np.arange(4.0), np.full(4, 0.5), np.empty(4)

    def small() -> None:
        for _ in range(NUMPY_SMALL_N):
            np.multiply(a, b, out=out)

    rng = np.random.default_rng(0)
    x, y = rng.random((MATMUL_SIDE, MATMUL_SIDE)), rng.random((MATMUL_SIDE, MATMUL_SIDE))

    def matmul() -> None:
        for _ in range(MATMUL_N):
            x @ y

    started = time.perf_counter()
    result: dict = {}
    for key, fn, operations, scale, digits in (
        ("python_loop", _python_loop, PYTHON_LOOP_N, 1.0, None),
        ("numpy_small", small, NUMPY_SMALL_N, 1.0, None),
        ("numpy_matmul", matmul, 2.0 * MATMUL_SIDE**3 * MATMUL_N, 1e-9, 2),
    ):
        wall, cpu = _best_rates(fn, operations, repeat)
        result[key], result[f"{key}_cpu"] = round(wall * scale, digits), round(cpu * scale, digits)
    result["units"] = dict(CALIBRATION_UNITS)
    result["repeat"] = repeat
    result["seconds"] = round(time.perf_counter() - started, 2)
    return result


#: What one operation of each reference is, for the cost's unit.
CALIBRATION_OPS = {"python_loop": "loop iterations", "numpy_small": "numpy calls", "numpy_matmul": "GFLOP"}


def figure(key: str, label: str, value, unit: str, reference: str | None = None, kind: str | None = None,
           per: str | None = None) -> dict:
    """One headline figure. `kind` ("rate" or "time", with `reference`) says how its cost in
    calibration operations follows: a rate divides the reference, a time [in `unit`] multiplies
    it; `per` names the unit of work the cost is for (a twist, a simulated second, a call)."""
    item = {"key": key, "label": label, "value": value, "unit": unit}
    if reference is not None:
        if reference not in CALIBRATION_UNITS or kind not in ("rate", "time") or not per:
            raise ValueError(f"figure {key}: bad reference {reference!r}, kind {kind!r} or per {per!r}")
        item["reference"], item["kind"], item["cost_unit"] = reference, kind, f"{CALIBRATION_OPS[reference]} per {per}"
    return item


_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "µs": 1e-6, "us": 1e-6}


def add_costs(figures: list[dict], calibration_: dict) -> list[dict]:
    """The figures, each with a reference given its cost in that reference's operations."""
    out = []
    for item in figures:
        item = dict(item)
        reference, value = item.get("reference"), item.get("value")
        if reference is not None and isinstance(value, (int, float)) and value > 0:
            speed = calibration_[reference]
            if item["kind"] == "rate":
                item["cost"] = float(f"{speed / value:.3g}")
            else:
                item["cost"] = float(f"{value * _TIME_UNITS[item['unit'].split()[0]] * speed:.3g}")
        out.append(item)
    return out


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all cores, from /proc/stat."""
    try:
        with open("/proc/stat") as stat:
            fields = [int(v) for v in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    return sum(fields) - idle, sum(fields)


def _own_cpu() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def run(name: str, measure: Callable[[], dict], figures: Callable[[dict], list[dict]], settings: dict) -> dict:
    """Run one bench: calibration just before, load and machine-wide CPU around it; the entry
    docs/bench.json keeps for it. `machine_cpu` is over the bench's run: busy % of all cores,
    this process's and its children's share (servers it started), and the rest (others)."""
    load_start = load_average()
    calibration_ = calibration()
    cpu_before, own_before, started_wall, started = _cpu_times(), _own_cpu(), _now(), time.perf_counter()
    result = measure()
    duration = time.perf_counter() - started
    cpu_after, own_after = _cpu_times(), _own_cpu()
    machine_cpu = None
    if cpu_before and cpu_after and cpu_after[1] > cpu_before[1]:
        busy = 100.0 * (cpu_after[0] - cpu_before[0]) / (cpu_after[1] - cpu_before[1])
        cores = os.cpu_count() or 1
        this_run = 100.0 * (own_after - own_before) / duration / cores
        machine_cpu = {
            "busy_percent_of_all_cores": round(busy, 1),
            "this_run_percent": round(this_run, 1),
            "others_percent": round(max(0.0, busy - this_run), 1),
        }
    return {
        "started": started_wall,
        "duration_s": round(duration, 1),
        "load_average_start": load_start,
        "load_average_end": load_average(),
        "machine_cpu": machine_cpu,
        "calibration": calibration_,
        "settings": settings,
        "figures": add_costs(figures(result), calibration_),
        "result": result,
    }


#: The order benches appear in the file (and the README's calibration table): `bench all`'s.
ORDER = ("kinematics", "sim", "latency", "hostile", "page")


class Unavailable(RuntimeError):
    """A bench cannot run on this machine (a browser or package is missing); the message says
    what to install. `bench all` skips it and keeps its last figures."""


def _order(name: str) -> tuple[int, str]:
    return (ORDER.index(name) if name in ORDER else len(ORDER), name)


def _fingerprint(machine_: dict) -> dict:
    return {key: machine_.get(key) for key in FINGERPRINT}


def merge(path: Path, entries: dict[str, dict], machine_: dict | None = None) -> dict:
    """Write `entries` (bench name -> run() entry) into the JSON file at `path`, keeping the
    other benches already there if they were measured on the same machine and software (else
    they are dropped: figures of two machines in one file would read as one). Atomic."""
    path = Path(path)
    machine_ = machine_ if machine_ is not None else machine()
    kept: dict = {}
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            old = {}
        if _fingerprint(old.get("machine", {})) == _fingerprint(machine_):
            kept = dict(old.get("benches", {}))
        elif old.get("benches"):
            print(f"bench: {path} was measured on another machine or software; starting it afresh", file=sys.stderr)
    kept.update(entries)
    first = next(iter(entries.values()))
    data = {
        "schema": SCHEMA,
        "generated": _now(),
        "machine": machine_,
        "calibration": first["calibration"],
        "benches": {name: kept[name] for name in sorted(kept, key=_order)},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=path.name, suffix=".tmp", delete=False) as tmp:
        json.dump(data, tmp, indent=1, ensure_ascii=False)
        tmp.write("\n")
    os.replace(tmp.name, path)
    return data


def main_for(name: str, args, measure: Callable[[], dict], figures: Callable[[dict], list[dict]],
             settings: dict) -> int:
    """A bench's main after parsing: print its result as one JSON line and, with --json PATH,
    merge the entry (machine, calibration, figures) into that file."""
    json_path = getattr(args, "json", None)
    if json_path is None:
        print(json.dumps(measure()))
        return 0
    machine_ = machine()
    entry = run(name, measure, figures, settings)
    print(json.dumps(entry["result"]))
    merge(Path(json_path), {name: entry}, machine_)
    return 0


def add_json_option(parser) -> None:
    parser.add_argument("--json", metavar="PATH",
                        help="also merge the result, the machine and a calibration into this JSON file")
