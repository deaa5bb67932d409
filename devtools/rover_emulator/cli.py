"""The emulator's command line: `python -m devtools.rover_emulator [options]` from a checkout.

    python -m devtools.rover_emulator --port 9090 --control-port 9091 [--ros-version 2]
        [--cmd-vel-type geometry_msgs/TwistStamped] [--mocap-topic T] [--estop-topic T]
        [--no-onboard-kinematics] [--steer-rate RAD_S] [--wheel-accel RAD_S2]

Prints one JSON line {"url", "port", "control_port"} once both ports listen, then serves until
SIGINT or SIGTERM. The control port takes one JSON object per line (emulator.serve_control).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal

from devtools.rover_emulator import emulator as _emulator
from devtools.rover_emulator.body import SERVO_SPEED
from devtools.rover_emulator.emulator import EmulatorConfig, RosbridgeEmulator, serve_control

#: --help's summary: the first line of the emulator's own docstring.
DESCRIPTION = (_emulator.__doc__ or "").split("\n")[0]


def main(argv: list[str] | None = None) -> int:
    """Parse argv (None: sys.argv[1:]), run the emulator until a signal; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m devtools.rover_emulator", description=DESCRIPTION)
    parser.add_argument("--port", type=int, default=9090, help="rosbridge WebSocket port (0: any free port)")
    parser.add_argument("--control-port", type=int, default=0, help="JSON-lines fault control port (0: any)")
    parser.add_argument("--ros-version", type=int, choices=(1, 2), default=1)
    parser.add_argument("--cmd-vel-type", default="geometry_msgs/Twist")
    parser.add_argument("--mocap-topic", default=None, help="publish ground truth (PoseStamped) here")
    parser.add_argument("--estop-topic", default=None, help="accept std_msgs/Bool e-stop here")
    parser.add_argument(
        "--no-onboard-kinematics",
        action="store_true",
        help="stop the authors' kinematics node: only servo goals on cmd_vel_motors move the rover "
        "(the link's command.path = \"servos\")",
    )
    parser.add_argument("--steer-rate", type=float, default=SERVO_SPEED, help="steering slew limit [rad/s]")
    parser.add_argument(
        "--wheel-accel", type=float, default=None, help="drive-wheel acceleration limit [rad/s^2] (default: instant)"
    )
    args = parser.parse_args(argv)
    config = EmulatorConfig(
        port=args.port,
        ros_version=args.ros_version,
        cmd_vel_type=args.cmd_vel_type,
        mocap_topic=args.mocap_topic,
        estop_topic=args.estop_topic,
        onboard_kinematics=not args.no_onboard_kinematics,
        steer_rate=args.steer_rate,
        wheel_accel=args.wheel_accel,
    )

    async def run() -> None:
        emulator = RosbridgeEmulator(config)
        port = await emulator.start_async()
        control = await serve_control(emulator, args.control_port)
        control_port = control.sockets[0].getsockname()[1]
        print(json.dumps({"url": f"ws://127.0.0.1:{port}", "port": port, "control_port": control_port}), flush=True)
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await stop.wait()
        control.close()
        await emulator.stop_async()

    asyncio.run(run())
    return 0

