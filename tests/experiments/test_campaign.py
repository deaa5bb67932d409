"""Campaigns: spec parsing, the shipped slope sweep, a real campaign on two local workers."""

from __future__ import annotations

import csv
import json
import os
import sys

import pytest

from experiments import campaign


def _spec(tmp_path, text: str):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_the_shipped_slope_sweep_is_the_papers():
    spec = campaign.load_spec("slope_sweep")  # a bare name finds experiments/specs/slope_sweep.toml
    points = spec.points()
    assert len(points) == 16 and spec.fixed["scenario"] == "uphill"
    assert sorted({p["slope_deg"] for p in points}) == [5.0, 10.0, 15.0, 20.0]
    assert len({p["wheel_speed"] for p in points}) == 2
    assert sorted({p["soil"] for p in points}) == ["A", "B"]
    assert [p["run"] for p in points] == list(range(16))
    assert campaign.load_spec(campaign.SPECS_DIR / "slope_sweep.toml").points() == points


def test_points_are_the_product_times_repeats(tmp_path):
    spec = campaign.load_spec(_spec(tmp_path, """
        [campaign]
        scenario = "quarter_circle"
        repeats = 2
        [fixed]
        length_scale = 0.2
        [axes]
        soil = ["hard", "tephra"]
        wheel_speed = [1, 2.5]
    """))
    points = spec.points()
    assert len(points) == 8
    assert [(p["soil"], p["wheel_speed"], p["repeat"]) for p in points[:3]] == [("hard", 1.0, 0), ("hard", 1.0, 1), ("hard", 2.5, 0)]
    assert isinstance(points[0]["wheel_speed"], float) and spec.name == "spec"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[axes]\nslope = [5]\n[campaign]\nscenario='uphill'", "unknown parameter 'slope'"),
        ("[campaign]\nscenario='uphill'\n[axes]\nslope_deg = []", "non-empty list"),
        ("[campaign]\nscenario='uphill'\n[axes]\nslope_deg = ['steep']", "incline slope"),
        ("[campaign]\nscenario='uphill'\n[axes]\nsoil = ['sand']", "soil 'sand'"),
        ("[campaign]\nscenario='moon_walk'", "unknown scenario"),
        ("[axes]\nslope_deg = [5]", "names no scenario"),
        ("[campaign]\nscenario='uphill'\n[fixed]\nsoil='A'\n[axes]\nsoil=['B']", "both fixed and swept"),
        ("[campaign]\nscenario='uphill'\n[axes]\nslope_deg = [5, 5]", "repeats a value"),
        ("[campaign]\nscenario='uphill'\n[axes]\nmode = ['sideways']", "unknown drive mode"),
        ("[campaign]\nscenario='uphill'\nrepeats = 0", "repeats"),
        ("[campaign]\nscenario='uphill'\n[sweep]\nx=1", "unknown table"),
        ("[campaign\n", "not valid TOML"),
    ],
)
def test_bad_specs_are_refused_with_the_reason(tmp_path, text, message):
    with pytest.raises(campaign.SpecError, match=message):
        campaign.load_spec(_spec(tmp_path, text))


def test_missing_spec_lists_the_shipped_ones(tmp_path, capsys):
    assert campaign.main([str(tmp_path / "nope.toml")]) == campaign.EXIT_BAD_INPUT
    assert "slope_sweep" in capsys.readouterr().err


def test_mode_and_wheel_set_axes_follow_what_the_simulator_takes(tmp_path):
    """Swept as far as experiments.scenarios.run_scenario takes them; refused by name otherwise."""
    from experiments.campaign import _scenario_parameters

    accepted = _scenario_parameters()
    for name, value in (("mode", "parallel"), ("wheel_set", "high_grousers")):
        path = _spec(tmp_path, f"[campaign]\nscenario='crab_line'\n[axes]\n{name} = ['{value}']")
        if name in accepted:
            assert [p[name] for p in campaign.load_spec(path).points()] == [value]
        else:
            with pytest.raises(campaign.SpecError, match=f"takes no '{name}'"):
                campaign.load_spec(path)


def test_ray_without_ray_says_so_and_fails(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails as if not installed
    spec = _spec(tmp_path, "[campaign]\nscenario='uphill'\n[fixed]\nslope_deg=5.0\nduration=1.5")
    code = campaign.main([str(spec), "--ray", "127.0.0.1:6379", "--out", str(tmp_path / "out"), "--quiet"])
    assert code == campaign.EXIT_NO_RAY
    err = capsys.readouterr().err
    assert "'ray' package" in err and "not installed" in err
    assert not (tmp_path / "out" / "results.csv").exists()


def test_dry_run_lists_the_runs(tmp_path, capsys):
    spec = _spec(tmp_path, "[campaign]\nscenario='uphill'\n[axes]\nslope_deg=[5, 10]")
    assert campaign.main([str(spec), "--dry-run"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [line["slope_deg"] for line in lines] == [5.0, 10.0]


def test_campaign_on_two_local_workers(tmp_path, capsys):
    spec = _spec(tmp_path, """
        [campaign]
        name = "tiny"
        scenario = "uphill"
        [fixed]
        duration = 1.5
        soil = "A"
        solver_iterations = 20
        [axes]
        wheel_speed = [3.0, 9.0]     # 9 rad/s is beyond the servos: those runs fail
        slope_deg = [5.0, 15.0]
    """)
    out = tmp_path / "out"
    code = campaign.main([str(spec), "--workers", "2", "--out", str(out), "--quiet"])

    assert code == campaign.EXIT_FAILED_RUNS  # some runs failed; the campaign still finished
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["runs"] == 4 and summary["failed"] == 2 and summary["workers"] == 2
    with (out / "results.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(float(r["wheel_speed"]), float(r["slope_deg"])) for r in rows] == [(3.0, 5.0), (3.0, 15.0), (9.0, 5.0), (9.0, 15.0)]
    ok, failed = rows[:2], rows[2:]
    assert all("wheel_speed" in r["error"] for r in failed) and not any(r["error"] for r in ok)
    # Steeper is slippier (the paper's finding), and every run ran in a worker process.
    assert float(ok[1]["slip_median_pct"]) > float(ok[0]["slip_median_pct"]) > 0.0
    assert {int(r["worker_pid"]) for r in rows} - {os.getpid()} == {int(r["worker_pid"]) for r in rows}
    assert len({int(r["worker_pid"]) for r in rows}) <= 2
    saved = json.loads((out / "results.json").read_text())
    assert saved["campaign"]["name"] == "tiny" and saved["failed"] == 2
    assert saved["rows"][1]["slip_median_pct"] == pytest.approx(float(ok[1]["slip_median_pct"]), rel=1e-9)
    assert (out / "slip.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
