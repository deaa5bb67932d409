"""rover_link: the real Archimede over rosbridge v2, behind backend.interface.Backend.

    from rover_link import RoverLinkBackend, load_config
    backend = RoverLinkBackend(load_config("rover.toml", url="ws://HOST:9090"))
    backend.start(); ...; backend.arm(); backend.send(command); ...; backend.close()

Modules: config (RoverLinkConfig, load_config), backend (RoverLinkBackend: the thread-safe
API), state (what the caller's threads and the loop thread share), link (connect, sessions,
the watchdog's link states, reconnect), telemetry (what comes in and how old it is), sender
(what goes out each tick), mode_switch (the twist path's kinematic_mode handshake), paths (what
each command path publishes: the body twist, or the app's own servo / per-joint goals), status
(the health report), rosbridge (the asyncio protocol client), messages (ROS message conversion).

The tests' rosbridge stand-in is not here: it is a development tool of the checkout,
devtools/rover_emulator (`python -m devtools.rover_emulator --port N`).

Conventions: REP-103 body frame, wheel order FL, FR, RL, RR, SI units and radians. The rover's
own joint names, order and signs are converted in rover_link.config / messages and nowhere else.
"""

from rover_link.backend import ArmRefused, RoverLinkBackend
from rover_link.config import EXAMPLE_CONFIG_PATH, RoverLinkConfig, load_config

__all__ = ["ArmRefused", "EXAMPLE_CONFIG_PATH", "RoverLinkBackend", "RoverLinkConfig", "load_config"]
