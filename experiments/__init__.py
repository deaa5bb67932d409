"""The experiments: the paper's scenarios in simulation, their figures of merit, the reports of
recorded and simulated runs, the reality gap, and campaigns of many runs.

- experiments.metrics: pure numpy figures of merit (end-point relative error, path deviation,
  slip per slope, per-wheel residual and tracking statistics);
- experiments.runs: a run, recorded or simulated, normalised (RunSeries) and its metrics;
- experiments.output: JSON, CSV and PNG files (matplotlib's Agg canvas);
- experiments.report: the report of one run (the app's analysis worker makes it per recording);
- experiments.gap: the reality gap (a recorded session's commands replayed into the simulation);
- experiments.report_cli: `archimede report` (recording PATH | gap PATH);
- experiments.scenarios, experiments.scenario_report, experiments.scenario_cli: the paper's
  experiments in simulation, their files, `archimede scenario`;
- experiments.scenario_recording: a scenario run as an MCAP recording in the app's format;
- experiments.calibration, experiments.calibration_report, experiments.calibration_cli: the soil
  fitted to recorded drives, its files, `archimede calibrate`;
- experiments.soil_cli: `archimede soil` (the soils as soil files, sim.soil_file);
- experiments.executor: batches of runs in this process, on local worker processes or on Ray;
- experiments.campaign: parameter sweeps over scenarios on local worker processes or a Ray
  cluster; `main(argv)` is `archimede campaign` (specs in experiments/specs/*.toml).

Imports kinematics, backend, sim and recording, never app. Importing `experiments` loads none of
its modules; the scenarios, the gap and the campaigns load PyBullet, the rest does not.
Conventions: REP-103 frames, wheel order FL, FR, RL, RR, SI units and radians in data (degrees
and percent only in names ending _deg / _pct and on plots).
"""
