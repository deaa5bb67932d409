"""The URDF's joint frames, posed in closed form from the joint angles [rad]."""

from __future__ import annotations

import math

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from kinematics.rotations import quat_from_matrix, quat_multiply

#: Joint angles that moved less than this are not re-sent [rad].
JOINT_EPS = 1e-4


class JointPoser:
    """Poses the URDF's joint frames straight from the joint angles.

    ViserUrdf.update_cfg re-solves the whole tree through trimesh and re-sends every joint
    frame (~2 ms a call, most of the scene tick). Every joint of the rover is revolute or
    continuous, so each frame's rotation is origin * rot(axis, q) in closed form, its position
    is the fixed joint origin, and only the joints that moved by JOINT_EPS need a message.

    model: the yourdfpy URDF shown; urdf: its ViserUrdf (already posed once, at q = 0, so the
    frame positions are in place); scene: where its frames live; root: its root node name.
    """

    def __init__(self, model: yourdfpy.URDF, urdf: ViserUrdf, scene: viser.SceneApi, root: str) -> None:
        parent_of = {joint.child: joint.parent for joint in model.joint_map.values()}
        index = {name: i for i, name in enumerate(urdf.get_actuated_joint_names())}
        self._handles: list = []
        self._cfg_index: list[int] = []
        self._origin_wxyz: list[tuple[float, ...]] = []
        self._axis: list[tuple[float, float, float]] = []
        for joint in model.joint_map.values():
            if joint.type == "fixed":
                continue  # posed once by ViserUrdf; never moves
            if joint.type not in ("revolute", "continuous") or joint.mimic is not None:
                raise ValueError(
                    f"joint {joint.name!r} is {joint.type!r}{' (mimic)' if joint.mimic else ''}; the scene poses "
                    "only revolute and continuous joints: make it one of those in the URDF"
                )
            # ViserUrdf names a joint's frame by its child link's chain below the root link.
            chain, link = [], joint.child
            while link in parent_of:
                chain.append(link)
                link = parent_of[link]
            name = f"{root}/visual/" + "/".join(reversed(chain))
            handle = scene.get_handle_by_name(name)
            if handle is None:
                raise RuntimeError(f"no URDF frame {name!r} in the scene; is viser the pinned version?")
            origin = np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=float)
            axis = np.asarray(joint.axis, dtype=float)
            axis = axis / np.linalg.norm(axis)
            self._handles.append(handle)
            self._cfg_index.append(index[joint.name])
            self._origin_wxyz.append(quat_from_matrix(origin[:3, :3]))
            self._axis.append((float(axis[0]), float(axis[1]), float(axis[2])))
        self._sent = [0.0] * len(self._handles)

    @property
    def handles(self) -> list:
        """The joint frame handles this poser moves, in URDF joint order."""
        return list(self._handles)

    def update(self, cfg) -> int:
        """Re-pose the frames whose joint angle [rad] moved JOINT_EPS since it was last sent;
        cfg in actuated-joint order. Returns how many frames were sent."""
        # Plain floats: ten joints are cheaper in a loop than in numpy's per-call overhead.
        sent = 0
        for j, index in enumerate(self._cfg_index):
            q = float(cfg[index])
            if not math.isfinite(q) or abs(q - self._sent[j]) < JOINT_EPS:
                continue  # a non-finite angle keeps the last drawn pose
            s = math.sin(0.5 * q)
            ax, ay, az = self._axis[j]
            self._handles[j].wxyz = quat_multiply(self._origin_wxyz[j], (math.cos(0.5 * q), s * ax, s * ay, s * az))
            self._sent[j] = q
            sent += 1
        return sent
