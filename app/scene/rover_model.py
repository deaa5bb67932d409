"""RoverModel: the rover's URDF under /rover, posed from a RoverState (truth, else odometry).

The model is loaded and drawn once (viser's ViserUrdf); each update moves the /rover frame when
the pose changed by more than POSE_TOLERANCE and poses the joint frames in closed form
(app.scene.joints). Frames and units: see app.scene.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from backend.interface import WHEEL_NAMES
from backend.state import RoverState
from kinematics.rotations import body_up, quat_from_rpy

from .joints import JointPoser
from .lighting import matte_materials
from .sent import Sent

ROOT = "/rover"


def joint_sources(names: tuple[str, ...]) -> list[tuple[str, int] | None]:
    """For each actuated URDF joint, which WheelState field and wheel index drives it (None:
    a bogie joint, not in RoverState, kept at zero)."""
    sources: list[tuple[str, int] | None] = []
    for name in names:
        source = None
        for index, wheel in enumerate(WHEEL_NAMES):
            if name == f"{wheel}_steer_joint":
                source = ("steer", index)
            elif name == f"{wheel}_wheel_joint":
                source = ("angle", index)
        sources.append(source)
    return sources


class RoverModel:
    """The URDF at `urdf_path` drawn under /rover on `server`.

    base_height [m]: base_link above the model's lowest point at the zero configuration.
    urdf (its ViserUrdf) and joints (its JointPoser) are public so the closed-form joint poses
    can be checked against ViserUrdf's own solve.
    """

    def __init__(self, server: viser.ViserServer, urdf_path: Path | str) -> None:
        urdf_path = Path(urdf_path)
        if not urdf_path.is_file():
            raise ValueError(f"urdf_path {str(urdf_path)!r} is not a file; pass description.robot.urdf_path()")
        self._scene = server.scene
        self._frame = server.scene.add_frame(ROOT, show_axes=False)
        model = yourdfpy.URDF.load(
            urdf_path,
            build_scene_graph=True,
            load_meshes=True,
            filename_handler=functools.partial(yourdfpy.filename_handler_magic, dir=urdf_path.parent),
        )
        self.base_height = float(-model.scene.bounds[0][2]) if model.scene is not None else 0.0
        matte_materials(model)
        self.urdf = ViserUrdf(server, model, root_node_name=ROOT)
        self._sources = joint_sources(self.urdf.get_actuated_joint_names())
        self._cfg = [0.0] * len(self._sources)
        self.urdf.update_cfg(np.zeros(len(self._sources)))
        self.joints = JointPoser(model, self.urdf, server.scene, ROOT)
        self._sent = Sent()

    def poses(self, state: RoverState) -> tuple[tuple, tuple, tuple]:
        """base_link's world position [m] and wxyz, and the rover ground plane's origin [m]
        (base_link moved down its own z axis by the base height), from truth or odometry."""
        h = self.base_height
        if state.truth_pose is not None:
            x, y, z, roll, pitch, yaw = (float(v) for v in state.truth_pose)
            ux, uy, uz = body_up(roll, pitch, yaw)
            return (x, y, z), quat_from_rpy(roll, pitch, yaw), (x - h * ux, y - h * uy, z - h * uz)
        x, y, yaw = (float(v) for v in state.odometry_pose)
        return (x, y, h), quat_from_rpy(0.0, 0.0, yaw), (x, y, 0.0)

    def update(self, state: RoverState, position: tuple, wxyz: tuple) -> None:
        """Place base_link at `position` [m] / `wxyz` (from poses()) and pose the joints."""
        if self._sent.moved("rover", position, wxyz):
            self._frame.position = position
            self._frame.wxyz = wxyz
        wheels = state.wheels
        if len(wheels) != 4:
            return
        cfg = self._cfg
        for i, source in enumerate(self._sources):
            if source is not None:
                cfg[i] = getattr(wheels[source[1]], source[0])
        self.joints.update(cfg)

    def remove(self) -> None:
        self._scene.remove_by_name(ROOT)
