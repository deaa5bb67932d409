"""The paper's experiments: flat paths on hard ground, the uphill slip test, the CLI."""

import json
import math

import numpy as np
import pytest

from experiments import scenario_cli
from experiments.scenarios import (
    FLAT_PATHS,
    nominal_path,
    path_modes,
    path_segments,
    run_scenario,
    run_slip_sweep,
    slip_samples,
)
from sim.sensors import SensorConfig

#: Uphill runs in the tests are shortened to this driving time [s].
SHORT_UPHILL = 3.0


@pytest.fixture(scope="module")
def flat_results():
    return {name: run_scenario(name, soil="hard") for name in FLAT_PATHS}


@pytest.mark.parametrize("name", FLAT_PATHS)
def test_flat_path_on_hard_ground_odometry_end_error_under_one_percent(flat_results, name):
    m = flat_results[name].metrics
    assert not m["timed_out"]
    assert m["path_length"] == pytest.approx(m["nominal_length"], rel=0.05)
    assert m["end_error_pct"] < 1.0
    assert m["deviation_max"] < 0.02  # the truth follows the commanded path
    assert abs(m["slip_median_pct"]) < 2.0


def test_nominal_paths_end_where_the_geometry_says():
    speed = 0.2
    np.testing.assert_allclose(nominal_path(path_segments("quarter_circle"), speed)[-1], [1.5, 1.5], atol=1e-6)
    np.testing.assert_allclose(nominal_path(path_segments("s_path"), speed)[-1], [3.0, 3.0], atol=1e-6)
    np.testing.assert_allclose(nominal_path(path_segments("square"), speed)[-1], [0.0, 0.0], atol=1e-6)
    crab = nominal_path(path_segments("crab_line"), speed)[-1]
    assert math.degrees(math.atan2(crab[1], crab[0])) == pytest.approx(20.0)


def test_s_path_and_square_go_through_stop_resteer_confirm_drive(flat_results):
    for name, resteers in (("s_path", 1), ("square", 3)):
        result = flat_results[name]
        assert result.metrics["resteers"] == resteers
        phases = result.series["phase"]
        # Order of phase changes: ... drive -> stopping -> resteer -> confirm -> drive ...
        changes = [phases[0]] + [b for a, b in zip(phases[:-1], phases[1:], strict=False) if a != b]
        text = " ".join(changes)
        assert text.count("stopping resteer confirm drive") + text.count("idle resteer confirm drive") >= resteers
        # While re-steering, no wheel is commanded to roll.
        resteering = (phases == "resteer") | (phases == "confirm")
        commanded = np.abs(np.column_stack([result.series[k] for k in ("cmd_vx", "cmd_vy", "cmd_wz")]))
        assert np.all(commanded[resteering] == 0.0)


@pytest.mark.parametrize("slope", [5.0, 10.0, 15.0])
def test_hard_ground_uphill_slip_under_two_percent(slope):
    result = run_scenario("uphill", soil="hard", slope_deg=slope, duration=SHORT_UPHILL)
    assert result.metrics["slip_samples"] >= 5
    assert abs(result.metrics["slip_median_pct"]) < 2.0


@pytest.fixture(scope="module")
def loose_sweep():
    return run_slip_sweep(("A", "B"), (5.0, 10.0, 15.0, 20.0), (1.5,), duration=SHORT_UPHILL)


def test_loose_soil_slip_rises_with_slope_and_is_large_at_20_deg(loose_sweep):
    for setup in ("A", "B"):
        rows = sorted((r for r in loose_sweep.table if r["setup"] == setup), key=lambda r: r["slope_deg"])
        medians = [r["slip_median_pct"] for r in rows]
        assert all(b > a + 1.0 for a, b in zip(medians, medians[1:], strict=False)), medians
        assert medians[-1] > 20.0


def test_setups_a_and_b_slip_differently(loose_sweep):
    by_setup = {(r["setup"], r["slope_deg"]): r["slip_median_pct"] for r in loose_sweep.table}
    for slope in (10.0, 15.0, 20.0):
        assert abs(by_setup[("A", slope)] - by_setup[("B", slope)]) > 3.0


def test_odometry_is_fed_from_the_sensors_not_the_truth():
    # A steering calibration error the rover does not know about bends the odometry only.
    biased = SensorConfig(steer_offset=(0.05, 0.05, 0.05, 0.05))
    result = run_scenario("crab_line", soil="hard", sensors=biased, length_scale=0.5)
    assert not result.metrics["timed_out"]
    s = result.series
    odo_heading = math.degrees(math.atan2(s["odo_y"][-1], s["odo_x"][-1]))
    truth_heading = math.degrees(math.atan2(s["truth_y"][-1], s["truth_x"][-1]))
    assert odo_heading - truth_heading == pytest.approx(math.degrees(0.05), abs=0.3)
    # On loose soil the encoders overstate the distance: odometry runs ahead of the truth.
    uphill = run_scenario("uphill", soil="A", slope_deg=15.0, duration=SHORT_UPHILL).series
    assert uphill["odo_x"][-1] > 1.3 * uphill["truth_x"][-1]


def test_slip_samples_follow_the_definition():
    t = np.arange(0, 2.0, 0.01)
    series = {
        "t": t,
        "phase": np.full(t.size, "drive"),
        "world_x": 0.1 * t, "world_y": np.zeros(t.size), "world_z": np.zeros(t.size),
        "odo_x": 0.125 * t, "odo_y": np.zeros(t.size),
    }
    np.testing.assert_allclose(slip_samples(series), 0.2, atol=1e-9)  # 1 - 0.1 / 0.125


def test_scenario_arguments_are_checked():
    with pytest.raises(ValueError, match="unknown scenario"):
        run_scenario("figure_eight")
    with pytest.raises(ValueError, match="slope_deg"):
        run_scenario("uphill")
    with pytest.raises(ValueError, match="wheel_speed"):
        run_scenario("crab_line", wheel_speed=9.0)
    with pytest.raises(ValueError, match="flat-ground"):
        run_scenario("square", slope_deg=10.0)


def test_paths_can_be_driven_in_the_modes_that_admit_them():
    assert {"symmetric_ackermann", "general_ackermann"} <= set(path_modes("quarter_circle"))
    assert not {"car_like", "in_place", "lateral", "parallel"} & set(path_modes("quarter_circle"))
    assert {"parallel", "general_ackermann"} <= set(path_modes("square"))
    assert "symmetric_ackermann" not in path_modes("square")  # no sideways legs in it
    assert {"parallel", "symmetric_ackermann"} <= set(path_modes("uphill"))
    own = run_scenario("quarter_circle", length_scale=0.3)
    general = run_scenario("quarter_circle", mode="general_ackermann", length_scale=0.3)
    assert own.config["mode"] == "symmetric_ackermann" and general.config["mode"] == "general_ackermann"
    assert not general.metrics["timed_out"] and general.metrics["end_error_pct"] < 1.0
    # Both modes realise the same ICR, so the rover drives the same arc.
    np.testing.assert_allclose(general.series["truth_x"][-1], own.series["truth_x"][-1], atol=0.005)
    np.testing.assert_allclose(general.series["truth_y"][-1], own.series["truth_y"][-1], atol=0.005)
    with pytest.raises(ValueError, match="cannot be driven in mode 'car_like'.*symmetric_ackermann"):
        run_scenario("quarter_circle", mode="car_like")
    with pytest.raises(ValueError, match="cannot be driven in mode 'symmetric_ackermann'.*parallel"):
        run_scenario("square", mode="symmetric_ackermann")
    with pytest.raises(ValueError, match="mode must be one of"):
        run_scenario("uphill", slope_deg=5.0, mode="sideways")


def test_the_wheel_set_reaches_the_geometry_and_the_soil():
    low = run_scenario("uphill", soil="tephra", slope_deg=15.0, duration=SHORT_UPHILL)
    high = run_scenario("uphill", soil="tephra", wheel_set="high_grousers", slope_deg=15.0, duration=SHORT_UPHILL)
    assert (low.config["wheel_set"], high.config["wheel_set"]) == ("low_grousers", "high_grousers")
    # Same wheel speed, bigger wheels: a faster body.
    assert high.config["body_speed"] > low.config["body_speed"]
    # Taller grousers shear the tephra deeper: less slip on the same slope.
    assert high.metrics["slip_median_pct"] < low.metrics["slip_median_pct"] - 3.0
    with pytest.raises(ValueError, match="wheel_set must be one of"):
        run_scenario("crab_line", wheel_set="medium_grousers")
    with pytest.raises(ValueError, match="setup A uses low_grousers"):
        run_scenario("crab_line", soil="A", wheel_set="high_grousers")


def test_cli_writes_csv_json_and_png(tmp_path):
    code = scenario_cli.main(["quarter_circle", "--length-scale", "0.3", "--out", str(tmp_path), "--quiet"])
    assert code == 0
    summary = json.loads((tmp_path / "quarter_circle_hard.json").read_text())
    assert summary["metrics"]["end_error_pct"] < 1.0
    header = (tmp_path / "quarter_circle_hard.csv").read_text().splitlines()[0].split(",")
    assert {"t", "truth_x", "odo_x", "phase"} <= set(header)
    assert (tmp_path / "quarter_circle_hard.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "summary.json").read_text())["runs"][0]["name"] == "quarter_circle"


def test_cli_slip_sweep_writes_its_table_and_plot(tmp_path):
    code = scenario_cli.main(
        ["slip", "--soil", "B", "--slope", "10", "--wheel-speed", "2", "--duration", "2", "--out", str(tmp_path), "--quiet"]
    )
    assert code == 0
    rows = (tmp_path / "slip.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[0].startswith("setup,")
    assert (tmp_path / "slip.png").stat().st_size > 1000


def test_cli_bad_arguments_exit_2_with_a_message(tmp_path, capsys):
    assert scenario_cli.main(["uphill", "--out", str(tmp_path), "--quiet"]) == 2
    assert "uphill needs --slope" in capsys.readouterr().err
    assert scenario_cli.main(["crab_line", "--soil", "mud", "--out", str(tmp_path), "--quiet"]) == 2
    assert "soil must be one of" in capsys.readouterr().err
    assert scenario_cli.main(["quarter_circle", "--mode", "lateral", "--out", str(tmp_path), "--quiet"]) == 2
    assert "cannot be driven in mode 'lateral'" in capsys.readouterr().err
