"""Foxglove, live (`archimede serve --foxglove-port PORT`): the recording's channels streamed from
the control loop, and driving from Foxglove's Teleop panel under the web page's rules.

- app.foxglove_live.feed: the private Foxglove SDK server on 127.0.0.1 and the publishing thread;
- app.foxglove_live.relay: the public port, behind the app's Host/Origin guard and the token;
- app.foxglove_live.commands: /cmd_vel Twists from a client -> ControlLoop.drive;
- app.foxglove_live.bridge: FoxgloveBridge, the three started and stopped together;
- app.foxglove_live.layout: the repository's Foxglove layout, built from the channels' names.

The ICR picture (/archimede/regions) and the URDF (/robot_description) come from
recording.scene, the recorder's own builder, so live and recorded sessions show the same.

Units: SI, radians; REP-103 body frame (x forward, y left, z up), wz counter-clockwise +.
"""

from __future__ import annotations

from .bridge import FoxgloveBridge
from .commands import COMMAND_TOPIC
from .relay import bind_socket

__all__ = ["COMMAND_TOPIC", "FoxgloveBridge", "bind_socket"]
