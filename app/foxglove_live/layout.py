"""The Foxglove layout of the repository (docs/foxglove/archimede_layout.json), built here from the
channels' own names so that it names only topics a live session and a recording have; a test
checks the file against build_layout() and every topic it names against both.
`python -m app.foxglove_live.layout` rewrites the file.

The file is Foxglove's layout export format (what "Import from file…" in the Layouts menu reads):
`configById` (panel id -> panel config), `layout` (the split tree of panel ids),
`globalVariables`, `userNodes`, `playbackConfig`. The panel configs are built with the Foxglove
SDK's layout types (foxglove.layouts), which spell every key as Foxglove's panels do.

Panels: the 3-D panel (the ICR picture /archimede/regions, the rover from /robot_description posed
by /archimede/joint_states, following base_link over a grid in the world frame); odometry against
truth and the odometry error; the per-wheel odometry residuals; the Teleop panel on /cmd_vel at
TELEOP_RATE_HZ (above the watchdog's 1 / 0.3 s); the drive phase, mode and link state over time;
and the latest link state message in full.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from backend.interface import WHEEL_NAMES
from recording.schemas import BODY_FRAME, REGIONS_TOPIC, ROBOT_DESCRIPTION_TOPIC, WORLD_FRAME

from .commands import COMMAND_TOPIC

#: Where the layout lives in the repository, from its root.
LAYOUT_PATH = Path("docs/foxglove/archimede_layout.json")
#: The Teleop panel's publishing rate [Hz]: a Twist holds for the 0.3 s watchdog, so anything
#: above ~4 Hz keeps driving; 20 Hz keeps a held button smooth.
TELEOP_RATE_HZ = 20.0
#: What the Teleop panel's buttons send [m/s, rad/s].
TELEOP_SPEED, TELEOP_YAW_RATE = 0.2, 0.4

ODOMETRY = "/archimede/odom"
TRUTH = "/archimede/pose/truth"
RESIDUALS = "/archimede/odometry_residuals"
JOINT_STATES = "/archimede/joint_states"
DRIVE = "/archimede/drive"
LINK = "/archimede/link"


def _config(model) -> dict:
    """An SDK layout model as the plain dict Foxglove stores (unset fields left out)."""
    return json.loads(model.to_json())


def _three_d() -> dict:
    grid = fl.BaseRendererGridLayerSettings(
        instance_id="grid", layer_id="foxglove.Grid", label="Grid", visible=True, order=1, frame_id=WORLD_FRAME,
        size=10.0, divisions=40,
    )
    urdf = fl.BaseRendererUrdfLayerSettings(
        instance_id="archimede", layer_id="foxglove.Urdf", label="Archimede", visible=True, order=2,
        source_type="topic", topic=ROBOT_DESCRIPTION_TOPIC,
        control_mode="jointStates", joint_states_topic=JOINT_STATES, display_mode="visual",
    )
    return _config(fl.ThreeDeeConfig(
        follow_tf=BODY_FRAME,
        follow_mode="follow-position",
        layers={"grid": grid, "archimede": urdf},
        topics={REGIONS_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
    ))


def _odometry_plot() -> dict:
    series = [
        fl.PlotSeries(value=f"{ODOMETRY}.pose.pose.position.x", label="odometry x [m]", enabled=True),
        fl.PlotSeries(value=f"{TRUTH}.pose.position.x", label="truth x [m]", enabled=True),
        fl.PlotSeries(value=f"{ODOMETRY}.pose.pose.position.y", label="odometry y [m]", enabled=True),
        fl.PlotSeries(value=f"{TRUTH}.pose.position.y", label="truth y [m]", enabled=True),
        fl.PlotSeries(value=f"{RESIDUALS}.odometry_error", label="|odometry - truth| [m]", enabled=True),
    ]
    return _config(fl.PlotConfig(paths=series, show_legend=True, x_axis_val="timestamp"))


def _residual_plot() -> dict:
    series = [
        fl.PlotSeries(value=f"{RESIDUALS}.residual[{i}]", label=f"{wheel.upper()} [m/s]", enabled=True)
        for i, wheel in enumerate(WHEEL_NAMES)
    ]
    return _config(fl.PlotConfig(paths=series, show_legend=True, x_axis_val="timestamp", y_axis_label="residual [m/s]"))


def _teleop() -> dict:
    return _config(fl.TeleopConfig(
        topic=COMMAND_TOPIC,
        publish_rate=TELEOP_RATE_HZ,
        up_button=fl.TeleopButton(field="linear-x", value=TELEOP_SPEED),
        down_button=fl.TeleopButton(field="linear-x", value=-TELEOP_SPEED),
        left_button=fl.TeleopButton(field="angular-z", value=TELEOP_YAW_RATE),
        right_button=fl.TeleopButton(field="angular-z", value=-TELEOP_YAW_RATE),
    ))


def _states() -> dict:
    series = [
        fl.StateTransitionsSeries(value=f"{DRIVE}.phase", label="phase", enabled=True),
        fl.StateTransitionsSeries(value=f"{DRIVE}.mode", label="mode", enabled=True),
        fl.StateTransitionsSeries(value=f"{LINK}.link", label="link", enabled=True),
    ]
    return _config(fl.StateTransitionsConfig(paths=series, is_synced=True))


def _raw_link() -> dict:
    return _config(fl.RawMessagesConfig(topic_path=LINK, expansion="all"))


def build_layout() -> dict:
    """The layout as Foxglove's export format (a JSON-ready dict)."""
    panels = {
        "3D!archimede": _three_d(),
        "Plot!odometry": _odometry_plot(),
        "Plot!residuals": _residual_plot(),
        "Teleop!cmd_vel": _teleop(),
        "StateTransitions!drive": _states(),
        "RawMessages!link": _raw_link(),
    }
    plots = {"first": "Plot!odometry", "second": "Plot!residuals", "direction": "column"}
    status = {
        "first": "Teleop!cmd_vel",
        "second": {"first": "StateTransitions!drive", "second": "RawMessages!link", "direction": "column", "splitPercentage": 40},
        "direction": "column",
        "splitPercentage": 35,
    }
    return {
        "configById": panels,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {
            "first": "3D!archimede",
            "second": {"first": plots, "second": status, "direction": "row", "splitPercentage": 55},
            "direction": "row",
            "splitPercentage": 50,
        },
    }


def layout_text() -> str:
    """The file's text: build_layout() as stable, indented JSON."""
    return json.dumps(build_layout(), indent=2, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write the layout to LAYOUT_PATH under the given repository root (default: here)."""
    root = Path(argv[0] if argv else ".")
    path = root / LAYOUT_PATH
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(layout_text())
    print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
