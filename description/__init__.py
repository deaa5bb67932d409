"""What the rover and its ground are, with no simulator: the robot description and the terrains.

description.robot: the Archimede URDF generated from kinematics.RoverGeometry, one checked-in
file per wheel set (`urdf_path`), which PyBullet (sim.world) and the viser scene (app.scene)
both load. description.terrain: flat ground, an inclined plane and a seeded heightfield, with
their heights, normals and a plain-dict description the viewer rebuilds them from; sim.terrain
builds their PyBullet bodies.

Conventions: REP-103 (x forward, y left, z up), wheel order FL, FR, RL, RR, SI units, radians.
Nothing here imports PyBullet, so the real rover's backend and the viewer can use it.
"""
