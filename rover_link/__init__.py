"""rover_link: the real Archimede over rosbridge v2, behind backend.interface.Backend.

    from rover_link import RoverLinkBackend, load_config
    backend = RoverLinkBackend(load_config("rover.toml", url="ws://HOST:9090"))
    backend.start(); ...; backend.arm(); backend.send(command); ...; backend.close()

Modules: config (RoverLinkConfig, load_config), backend (RoverLinkBackend), paths (what each
command path publishes: the body twist, or the app's own servo / per-joint goals), rosbridge
(the asyncio protocol client), messages (ROS message conversion), emulator (a rosbridge
stand-in with fault injection, for tests: `python -m rover_link.emulator --port N`) and
emulator_rover (its fake rover: servos, the authors' onboard kinematics node, the body).

Conventions: REP-103 body frame, wheel order FL, FR, RL, RR, SI units and radians. The rover's
own joint names, order and signs are converted in rover_link.config / messages and nowhere else.
"""

from rover_link.backend import ArmRefused, LinkEvent, RoverLinkBackend
from rover_link.config import EXAMPLE_CONFIG_PATH, RoverLinkConfig, load_config

__all__ = ["ArmRefused", "EXAMPLE_CONFIG_PATH", "LinkEvent", "RoverLinkBackend", "RoverLinkConfig", "load_config"]
