"""Reading the ICR picture (foxglove.SceneUpdate, protobuf) and the robot description back with
nothing but what a channel declares: the FileDescriptorSet of its schema, and the URDF text."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest


def protobuf_class(schema_name: str, descriptor_set: bytes):
    """The message class of a protobuf schema, from its serialised FileDescriptorSet alone."""
    descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2")
    from google.protobuf import descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def mode_of(entity) -> str | None:
    return {kv.key: kv.value for kv in entity.metadata}.get("mode")


def axle_ends(entity) -> np.ndarray:
    """The "axles" entity's four segments as (4, 2, 2) [m], ground-plane x and y."""
    (line,) = entity.lines
    return np.array([[p.x, p.y] for p in line.points]).reshape(4, 2, 2)


def urdf_frames(urdf: str) -> tuple[str, set[str], set[str]]:
    """The URDF's root link, its links, and its movable (non-fixed) joints."""
    robot = ET.fromstring(urdf)
    links = {link.get("name") for link in robot.iter("link")}
    children = {joint.find("child").get("link") for joint in robot.iter("joint")}
    (root,) = links - children
    movable = {joint.get("name") for joint in robot.iter("joint") if joint.get("type") != "fixed"}
    return root, links, movable
