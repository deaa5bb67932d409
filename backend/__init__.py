"""What every rover backend is and publishes, shared by the control loop, the simulator, the
real rover's link and the app:

- backend.interface: the Backend interface (simulation and the real rover both implement it) and
  its commands, samples and refusals; a reset pose is checked by kinematics.pose;
- backend.state: the control loop's published RoverState, its Phase and its WheelStates;
- backend.report: a backend's status in its published form and back;
- backend.delay: DelayedBackend, any backend behind a link that delays both ways;
- backend.jsonable: the one JSON sanitiser for what the project writes.

Imports kinematics only. Conventions: REP-103, wheel order FL, FR, RL, RR, SI units, radians.
"""
