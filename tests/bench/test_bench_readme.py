"""The bench JSON file and the README generator (bench/machine.py, bench/readme.py).

Fast and without timing assertions: the bench results are synthetic, shaped like the real
ones; only the calibration runs for real, once, at one repeat.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import kinematics, latency, machine, page, readme, sim

ROOT = Path(__file__).resolve().parents[2]

CALIBRATION = {
    "python_loop": 10_000_000, "python_loop_cpu": 11_000_000, "numpy_small": 2_000_000,
    "numpy_small_cpu": 2_100_000, "numpy_matmul": 10.0, "numpy_matmul_cpu": 9.0,
    "units": dict(machine.CALIBRATION_UNITS), "repeat": 5, "seconds": 0.5,
}


def _kinematics_result() -> dict:
    return {
        "bench": "kinematics", "mode": "general_ackermann", "policy": "paper", "python": "3.11.7",
        "single_call_us": 25.0, "single_call_batched_path_us": 250.0, "single_path_speedup": 10.0,
        "single_call_admissible_us": 17.0, "twists_per_s_N1000": 700_000, "twists_per_s_N100000": 800_000,
        "projected_share": 0.724, "compare_mode": "outer_ackermann", "compare_twists_per_s_N1000": 1_000_000,
        "compare_twists_per_s_N100000": 1_050_000, "compare_projected_share": 0.868, "odometry_updates_per_s": 50_000,
    }


def _sim_result() -> dict:
    result = {"bench": "sim", "python": "3.11.7", "sim_seconds_per_run": 10.0}
    for key, _ in sim.CASES:
        result[key], result[f"{key}_cpu"] = 30.0, 33.0
    result.update(heightfield_build_s=0.18, rtf_backend_flat=20.0, backend_wake_delay_ms_p50=1.0,
                  backend_wake_delay_ms_max=4.0, scenario_all_wall_s=12.0, targets=sim.TARGETS, meets_targets=True)
    return result


def _window(p99: float) -> dict:
    return {"window_s": 8.0, "loop_lateness_ms": {"p50": 0.1, "p99": p99, "max": 9.0},
            "loop_compute_ms": {"p50": 0.3, "p99": 0.9, "max": 2.0}, "loop_overruns": 0, "loop_ticks": 800,
            "server_process_cpu_percent": 20.0, "worker_process_cpu_percent": 50.0,
            "timer_baseline_ms": {"p50": 0.1, "p99": 2.0}}


def _latency_result() -> dict:
    cases = [
        {"case": name, "teleop_viewers": teleop, "viser_viewers": viewers, "drive_hz": 50.0, "window_s": 20.0,
         "latency_ms": {"p50": 6.0, "p99": 12.0, "max": 14.0, "n": 1000}, "commands_sent": 1000,
         "commands_superseded": 0, "driver_send_late_ms": {"p50": 0.1, "p99": 1.0, "max": 2.0, "n": 1000},
         "state_frames_per_s": 50.0, "loop_lateness_ms": {"p50": 0.12, "p99": 2.5, "max": 5.0},
         "loop_compute_ms": {"p50": 0.3, "p99": 0.9, "max": 2.0}, "loop_overruns": 0, "server_cpu_percent": 20.0,
         "viewers_cpu_percent": 5.0 if teleop else 0.0, "driver_cpu_percent": 1.0,
         "timer_baseline_ms": {"p50": 0.15, "p99": 2.0}}
        for name, teleop, viewers in (("driver_only", 0, 0), ("loaded", 30, 5))
    ]
    analysis = {"recording_s": 60.0, "recording_mb": 3.0, "first_analysis_s": 2.0, "analyses_alongside": 2,
                "analysis_s": {"p50": 4.0, "max": 5.0}, "worker_pid": 1234, "same_worker_throughout": True,
                "loop_lateness_p99_ms": {"idle": 2.0, "alongside": 3.0}, "idle": _window(2.0), "alongside": _window(3.0)}
    return {"bench": "latency", "control_rate_hz": 100.0, "control_period_ms": 10.0, "state_rate_hz": 30.0,
            "seconds_per_case": 20.0, "target_p99_ms": 33.0, "meets_target": True, "cpu_count": 2, "startup_s": 5.0,
            "shutdown_s": 1.0, "shutdown_exit_code": 0, "cases": cases, "analysis": analysis}


def _load_result(state: float, panel: float, rover: float, http_bytes: int) -> dict:
    return {"state_s": {"p50": state, "max": state + 0.1, "all": [state]},
            "panel_s": {"p50": panel, "max": panel + 0.2, "all": [panel]},
            "rover_s": {"p50": rover, "max": rover + 0.3, "all": [rover]},
            "http_bytes": http_bytes, "viewer_html_bytes": http_bytes - 70_000, "viewer_ws_bytes": 27_000,
            "breakdown_s": {key: 0.1 * i for i, (key, _what) in enumerate(page.BREAKDOWN)}}


def _page_result() -> dict:
    return {"bench": "page", "python": "3.11.7", "repeat": 5, "server_startup_s": 1.0,
            "cold": _load_result(0.25, 1.0, 1.5, 760_000), "warm": _load_result(0.15, 0.8, 1.2, 5_000),
            "idle": {"browser_cpu_percent": 34.0, "server_cpu_percent": 20.0, "viewer_ws_kb_per_s": 1.3}, "idle_s": 4.0,
            "target_panel_s": page.TARGET_PANEL_S, "meets_target": True}


@pytest.fixture
def bench_json(tmp_path, monkeypatch) -> Path:
    """A docs/bench.json-like file written by the real run()/merge() with synthetic results."""
    monkeypatch.setattr(machine, "calibration", lambda repeat=machine.CALIBRATION_REPEAT: dict(CALIBRATION))
    path = tmp_path / "bench.json"
    entries = {
        "kinematics": machine.run("kinematics", _kinematics_result, kinematics.figures, {"mode": "general_ackermann"}),
        "sim": machine.run("sim", _sim_result, sim.figures, {"sim_seconds_per_run": 10.0}),
        "latency": machine.run("latency", _latency_result, latency.figures, {"teleop_viewers": 30, "viser_viewers": 5}),
        "page": machine.run("page", _page_result, page.figures, {"repeat": 5}),
    }
    machine.merge(path, entries)
    return path


README = """# Title

Prose before, with a table that is not generated:

| a | b |
|---|---|
| 1 | 2 |

## Performance

Hand-written introduction.

<!-- bench:begin machine -->
stale machine line
<!-- bench:end machine -->

Prose between the blocks stays. 77x is hand-written here and stays too.

<!-- bench:begin kinematics -->
<!-- bench:end kinematics -->

<!-- bench:begin sim -->
| old | table |
<!-- bench:end sim -->

<!-- bench:begin latency -->
old
<!-- bench:end latency -->

<!-- bench:begin page -->
<!-- bench:end page -->

## After

The end.
"""


def _outside(text: str) -> list[str]:
    """The parts of `text` outside the generated blocks, markers included."""
    parts, rest = [], text
    while "<!-- bench:begin" in rest:
        head, _, tail = rest.partition("<!-- bench:begin")
        parts.append(head)
        marker, _, tail = tail.partition("-->")
        parts.append("<!-- bench:begin" + marker + "-->")
        _, _, rest = tail.partition("<!-- bench:end")
        end_marker, _, rest = rest.partition("-->")
        parts.append("<!-- bench:end" + end_marker + "-->")
    parts.append(rest)
    return parts


def test_the_json_has_the_machine_the_calibration_and_each_bench(bench_json):
    data = json.loads(bench_json.read_text())
    assert data["schema"] == machine.SCHEMA
    assert {"generated", "machine", "calibration", "benches"} <= data.keys()
    m = data["machine"]
    for key in ("cpu_model", "cores", "python", "numpy", "pybullet", "platform", "load_average_start"):
        assert key in m
    assert m["cores"]["os_cpu_count"] >= 1 and m["cores"]["affinity"] >= 1
    assert m["numpy"] and m["pybullet"]
    for key in ("python_loop", "numpy_small", "numpy_matmul"):
        assert data["calibration"][key] > 0
    assert list(data["benches"]) == ["kinematics", "sim", "latency", "page"]
    for name, entry in data["benches"].items():
        assert {"started", "duration_s", "load_average_start", "load_average_end", "machine_cpu", "calibration",
                "settings", "figures", "result"} <= entry.keys(), name
        assert entry["result"]["bench"] == name
        for item in entry["figures"]:
            assert {"key", "label", "value", "unit"} <= item.keys()
            if "reference" in item:
                assert item["reference"] in machine.CALIBRATION_UNITS and item["cost"] > 0 and item["cost_unit"]
    costs = {item["key"]: item for item in data["benches"]["kinematics"]["figures"]}
    # a time multiplies its reference, a rate divides it
    assert costs["single_call_us"]["cost"] == pytest.approx(25e-6 * CALIBRATION["python_loop"], rel=1e-2)
    assert costs["twists_per_s_N1000"]["cost"] == pytest.approx(CALIBRATION["numpy_small"] / 700_000, rel=1e-2)
    assert not any("cost" in item for item in data["benches"]["latency"]["figures"])
    assert not any("cost" in item for item in data["benches"]["page"]["figures"])


def test_the_real_calibration_and_machine_have_their_fields():
    calibration = machine.calibration(repeat=1)
    for key in ("python_loop", "numpy_small", "numpy_matmul"):
        assert calibration[key] > 0 and calibration[f"{key}_cpu"] > 0
    assert calibration["units"] == machine.CALIBRATION_UNITS
    info = machine.machine()
    assert info["cpu_model"] and info["python"] and isinstance(info["cores"]["os_cpu_count"], int)


def test_merge_keeps_other_benches_of_the_same_machine_only(bench_json, monkeypatch):
    entry = json.loads(bench_json.read_text())["benches"]["sim"]
    same = machine.merge(bench_json, {"sim": entry})
    assert list(same["benches"]) == ["kinematics", "sim", "latency", "page"]
    other = dict(machine.machine(), cpu_model="another CPU")
    fresh = machine.merge(bench_json, {"sim": entry}, other)
    assert list(fresh["benches"]) == ["sim"] and fresh["machine"]["cpu_model"] == "another CPU"


def test_the_generator_replaces_only_between_markers_and_is_idempotent(bench_json):
    data = json.loads(bench_json.read_text())
    once = readme.rewrite(README, data)
    assert _outside(once) == _outside(README)
    assert readme.rewrite(once, data) == once
    assert "stale machine line" not in once and "| old | table |" not in once
    assert data["machine"]["cpu_model"] in once and data["machine"]["pybullet"] in once
    for name in ("kinematics", "sim", "latency", "page"):
        assert f"Last run of `archimede bench {name}`" in once
    assert "77x is hand-written here and stays too." in once


def test_the_page_block_has_both_loads_the_steps_and_the_target(bench_json):
    block = readme.render_block("page", json.loads(bench_json.read_text()))
    assert "| cold | 0.25 / 0.35 s | 1 / 1.2 s | 1.5 / 1.8 s | 760 kB | 27 kB |" in block
    assert "| warm reload | 0.15 / 0.25 s | 0.8 / 1 s | 1.2 / 1.5 s | 5 kB | 27 kB |" in block
    for _key, what in page.BREAKDOWN:
        assert what in block
    assert f"within {page.TARGET_PANEL_S:g} s of page open (cold p50): met" in block
    assert "browser 34 % of a core, server 20 % of a core, viewer socket 1.3 kB/s" in block


def test_missing_and_failed_benches_say_so(bench_json):
    data = json.loads(bench_json.read_text())
    del data["benches"]["latency"]
    data["benches"]["sim"] = {"started": None, "error": "RuntimeError: boom", "settings": {}, "calibration": CALIBRATION,
                              "figures": [], "result": None}
    text = readme.rewrite(README, data)
    assert "No `latency` figures in docs/bench.json yet" in text
    assert "The last run of `archimede bench sim` failed" in text and "boom" in text


@pytest.mark.parametrize("bad", [
    "<!-- bench:begin sim -->\nx\n",  # no end
    "<!-- bench:end sim -->\n",  # no begin
    "<!-- bench:begin sim -->\n<!-- bench:end latency -->\n",  # mismatched
    "<!-- bench:begin warp -->\n<!-- bench:end warp -->\n",  # unknown block
    "<!-- bench:begin sim -->\n<!-- bench:end sim -->\n<!-- bench:begin sim -->\n<!-- bench:end sim -->\n",  # twice
])
def test_bad_markers_are_refused(bench_json, bad):
    with pytest.raises(ValueError):
        readme.rewrite(bad, json.loads(bench_json.read_text()))


def test_main_writes_once_and_check_agrees(bench_json, tmp_path):
    target = tmp_path / "README.md"
    target.write_text(README)
    args = ["--json", str(bench_json), "--readme", str(target)]
    assert readme.main([*args, "--check"]) == 1
    assert target.read_text() == README  # --check writes nothing
    assert readme.main(args) == 0
    written = target.read_text()
    assert readme.main(args) == 0 and target.read_text() == written
    assert readme.main([*args, "--check"]) == 0


def test_the_committed_readme_is_what_the_committed_bench_json_gives():
    path = ROOT / "docs" / "bench.json"
    if not path.exists():
        pytest.skip("no docs/bench.json")
    text = (ROOT / "README.md").read_text()
    assert readme.rewrite(text, json.loads(path.read_text())) == text, "run `make bench` (or python -m bench.readme)"


def test_bench_all_skips_the_page_bench_without_chromium_and_keeps_the_file(tmp_path, monkeypatch, capsys):
    from bench import all as bench_all

    monkeypatch.setattr(machine, "calibration", lambda repeat=machine.CALIBRATION_REPEAT: dict(CALIBRATION))
    monkeypatch.setattr(page, "CHROMIUM", tmp_path / "no-chromium")
    path = tmp_path / "bench.json"
    assert bench_all.main(["--only", "page", "--json", str(path)]) == 0
    assert "bench page: skipped:" in capsys.readouterr().err
    assert not path.exists()


def test_the_foxglove_pair_is_a_row_a_sentence_and_four_figures():
    """The latency bench's with/without-a-Foxglove-subscriber lateness, as the README and
    docs/bench.json show it (a result from before the pair existed shows neither)."""
    result = _latency_result()
    assert not any(key.startswith("foxglove.") for key in (item["key"] for item in latency.figures(result)))
    assert not any("Foxglove" in line for line in readme._latency_table({"result": result}))
    fox_case = {**result["cases"][0], "case": "foxglove", "loop_lateness_ms": {"p50": 0.2, "p99": 3.1, "max": 6.0},
                "foxglove_subscriber": {"channels": 19, "messages_per_s": 580.0, "kbytes_per_s": 95.0}}
    result["cases"].insert(1, fox_case)
    result["foxglove"] = {
        "loop_lateness_ms": {"without_subscriber": {"p50": 0.12, "p99": 2.5}, "with_subscriber": {"p50": 0.2, "p99": 3.1}},
        "subscriber": fox_case["foxglove_subscriber"],
    }
    figures = {item["key"]: item["value"] for item in latency.figures(result)}
    assert (figures["foxglove.loop_lateness_p99_without_subscriber_ms"], figures["foxglove.loop_lateness_p99_with_subscriber_ms"]) == (2.5, 3.1)
    assert figures["foxglove.loop_lateness_p50_with_subscriber_ms"] == 0.2
    lines = readme._latency_table({"result": result})
    assert any(line.startswith("| driver at 50 Hz, a Foxglove subscriber to every channel | ") for line in lines)
    assert any("0.12 / 2.5 ms without a Foxglove subscriber, 0.2 / 3.1 ms with one subscribed to all 19 channels" in line
               for line in lines)
