"""The standard messages' bytes against the CDR wire format read by hand (struct, the XCDR1 rules:
a 4-byte encapsulation header, then each primitive aligned to its size counted from the end of
the header), independently of the library that encodes them and of the one that decodes them in
test_recording."""

from __future__ import annotations

import struct

import pytest

from recording.cdr import encode_joint_state, encode_pose_stamped, encode_tf

LITTLE_ENDIAN_CDR = b"\x00\x01\x00\x00"


class WireReader:
    def __init__(self, data: bytes) -> None:
        assert data[:4] == LITTLE_ENDIAN_CDR
        self.body, self.at = data[4:], 0

    def _take(self, fmt: str, size: int):
        self.at += -self.at % size
        values = struct.unpack_from("<" + fmt, self.body, self.at)
        self.at += struct.calcsize("<" + fmt)
        return values

    def u32(self) -> int:
        return self._take("I", 4)[0]

    def stamp(self) -> tuple[int, int]:
        return self._take("iI", 4)

    def string(self) -> str:
        length = self.u32()
        raw = self.body[self.at:self.at + length]
        self.at += length
        assert raw.endswith(b"\x00")
        return raw[:-1].decode()

    def f64s(self, count: int) -> tuple[float, ...]:
        return self._take(f"{count}d", 8) if count else ()

    def done(self) -> bool:
        return self.at == len(self.body)


def test_pose_stamped_is_stamp_frame_then_seven_aligned_doubles():
    pose = (1.5, -2.25, 0.285, 0.0, 0.0, 0.38268343236508984, 0.9238795325112867)
    wire = WireReader(encode_pose_stamped(12, 345_000_000, "world", pose))
    assert wire.stamp() == (12, 345_000_000)
    assert wire.string() == "world"
    assert wire.f64s(7) == pose
    assert wire.done()


@pytest.mark.parametrize("frame", ["", "base_link", "odom"])  # three paddings before the doubles
def test_joint_state_is_names_then_three_double_sequences(frame):
    names = ["fl_steer_joint", "fr_steer_joint", "x"]
    wire = WireReader(encode_joint_state(7, 8, frame, names, [0.1, 0.2, 0.3], [1.0, -1.0, 0.5], []))
    assert wire.stamp() == (7, 8) and wire.string() == frame
    assert [wire.string() for _ in range(wire.u32())] == names
    assert wire.f64s(wire.u32()) == (0.1, 0.2, 0.3)
    assert wire.f64s(wire.u32()) == (1.0, -1.0, 0.5)
    assert wire.u32() == 0 and wire.done()


def test_tf_message_holds_one_transform_per_child():
    children = [("base_link", (1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 1.0)), ("base_link_odometry", (1.1, 2.1, 0.3, 0.0, 0.0, 1.0, 0.0))]
    wire = WireReader(encode_tf(3, 4, "world", children))
    assert wire.u32() == 2
    for child, pose in children:
        assert wire.stamp() == (3, 4) and wire.string() == "world" and wire.string() == child
        assert wire.f64s(7) == pose
    assert wire.done()
