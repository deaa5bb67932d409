"""The files of a soil calibration (experiments.calibration): the fitted soil file, the JSON
report and the plot of slip against slope (recorded, before and after the fit).

    fitted_soil.toml       the fitted soil (sim.soil_file), for --soil-file
    calibration.json       each parameter's start, fitted value and uncertainty, the correlation,
                           the gap per run before and after, the optimiser's account
    slip_vs_slope.png      mean slip [%] against slope [deg]: recorded, simulated before, after
Units: SI in the soil file, degrees and percent on the plot.
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from experiments.output import figure, save, write_json
from sim.soil_file import soil_toml

if TYPE_CHECKING:  # the calibration loads PyBullet; the server reads this module's file names
    from experiments.calibration import CalibrationResult

SOIL_FILE = "fitted_soil.toml"
REPORT_FILE = "calibration.json"
PLOT_FILE = "slip_vs_slope.png"
#: Written while a fit runs (app.calibration_run): the progress event as JSON.
PROGRESS_FILE = "progress.json"


def write_calibration(result: CalibrationResult, out_dir: Path) -> list[Path]:
    """The three files in out_dir (made if missing); their paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    lines = [f"Calibrated by archimede calibrate at {stamp} from {result.start.name}, on "
             f"{len(result.runs)} recording(s): {', '.join(run['recording'] for run in result.runs)}"]
    for p in result.parameters:
        sigma = "n/a" if p["uncertainty"] is None else f"{p['uncertainty']:.4g}"
        lines.append(f"{p['name']}: {p['start']:.6g} -> {p['fitted']:.6g} +- {sigma} [{p['unit']}]")
    soil_path = out_dir / SOIL_FILE
    soil_path.write_text(soil_toml(result.fitted, header="\n".join(lines)))
    report = {**result.as_dict(), "files": [SOIL_FILE, REPORT_FILE, PLOT_FILE], "made": stamp}
    return [soil_path, write_json(out_dir / REPORT_FILE, report), plot_slip(out_dir / PLOT_FILE, result)]


def plot_slip(path: Path, result: CalibrationResult) -> Path:
    """Mean slip against slope for every run: recorded, the start soil's and the fitted soil's."""
    runs = sorted(result.runs, key=lambda run: run["slope_deg"])
    slope = np.array([run["slope_deg"] for run in runs])
    fig = figure(7.0, 4.8)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(slope, [run["recorded"]["slip_pct"] for run in runs], "ko", ms=7, label="recorded")
    ax.plot(slope, [run["before"]["slip_pct"] for run in runs], "x--", color="tab:red", lw=1.2,
            label=f"simulated, {result.start.name} (before)")
    ax.plot(slope, [run["after"]["slip_pct"] for run in runs], "s-", color="tab:green", lw=1.4, mfc="none",
            label=f"simulated, {result.fitted.name} (after)")
    ax.set_xlabel("slope [deg]")
    ax.set_ylabel("mean slip [%]")
    rms = result.optimizer
    ax.set_title(f"slip against slope: rms gap {rms['rms_before_pp']:.2f} -> {rms['rms_after_pp']:.2f} pp "
                 f"(fit: {', '.join(result.fit)})", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return save(fig, path)
