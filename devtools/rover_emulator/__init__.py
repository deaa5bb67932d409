"""A protocol-faithful rosbridge v2 emulator of the real Archimede, for tests and demos.

    python -m devtools.rover_emulator --port 9090 --control-port 9091     # from a checkout
    with RosbridgeEmulator(EmulatorConfig(port=0)) as emulator: ... emulator.url ...   # started

It plays the rover side with its own independent model: the authors' joint names, order and
signs, their onboard kinematics node (homing on a zero twist, 10 Hz servo goals), servos that
slew at the XM430's rate, a body that moves by the actual steering and wheel speeds, a 0.5 s
command timeout and an optional e-stop topic. It imports nothing from the product: the message
definitions (schema), the authors' conventions (rover) and the rover's dimensions (body) are
written down here from ROVER_MODEL.md, so a mistake in the code under test cannot be shared.

Modules: emulator (RosbridgeEmulator, EmulatorConfig, the bridge, the records, the control
port), rover (the fake rover), link (the fault-injecting TCP forwarder), schema (rosbridge's
message filling), body (the Archimede's dimensions), cli (the command line; __main__ runs it).

Conventions: REP-103 body frame, wheel order FL, FR, RL, RR inside, SI units and radians; times
are time.monotonic() [s].
"""

from devtools.rover_emulator.emulator import (
    AUTHORS_MODES,
    CORRUPTIONS,
    CommandUse,
    EmulatorConfig,
    ModeCall,
    Received,
    RosbridgeEmulator,
    RoverSnapshot,
    ServoGoals,
)

__all__ = [
    "AUTHORS_MODES",
    "CORRUPTIONS",
    "CommandUse",
    "EmulatorConfig",
    "ModeCall",
    "Received",
    "RosbridgeEmulator",
    "RoverSnapshot",
    "ServoGoals",
]
