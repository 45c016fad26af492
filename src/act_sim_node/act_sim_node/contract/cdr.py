"""Messages as serialized CDR bytes: the recorder's readers, and writers for what the nodes publish.

A raw subscription (`raw=True`) hands over the bytes DDS delivered. Deserializing them with
rclpy only to learn an (episode, step) builds the whole message - for an image, a copy of its
pixels - and cost the recorder ~0.3 ms of its ~0.8 ms per step (scripts/bench_recorder.py).
The readers here walk the bytes instead: plain CDR, little-endian, the layout rmw_fastrtps
writes for ROS 2 (a 4-byte encapsulation header, then every primitive aligned to its size
counted from the end of that header, 8-byte values too; a string is a uint32 length counting a
trailing NUL, then the characters; a sequence is a uint32 count, then its elements, aligned
only when there is at least one).

Each reader is total and conservative: it returns None for anything it does not verify in
full, and the caller then deserializes with rclpy as before. So the readers can only take the
fast path for bytes rclpy reads the same way; they never accept what rclpy refuses. None is
returned for:
- another encapsulation than CDR little-endian (0x0001), or a big-endian host;
- any length or count running past the end of the bytes (trailing bytes are allowed, as rclpy
  allows them: rmw_fastrtps's own buffers carry unused bytes after the message);
- a string of length 0 (rclpy refuses it) or not ending in its NUL;
- a header's frame id that is not plain ASCII without an inner NUL (rclpy would decode
  replacement characters or cut it at the NUL; the contract's frame ids are ASCII).

Writers (`*_cdr`) build the bytes of the messages the sim and the policy publish, with the same
fields as the builders in messages.py, for `publisher.publish(bytes)`: without the message
objects for rclpy to convert and serialize, the sim's five messages of a step cost 123 us
instead of 256, the policy's command 32 instead of 61 (scripts/bench_publish.py, publishing
without subscribers: a reader's delivery costs both paths alike). Padding bytes are zeros (rclpy leaves
whatever its buffer held), so the same step gives the same bytes.

`tests/test_cdr.py` checks the readers against rclpy's deserialization on real serialized
messages, every truncation of them, and random byte corruptions, and that rclpy (and rosbags,
through the recorded bags of the end-to-end tests) reads every writer's bytes as the message
the matching builder makes.
"""
from __future__ import annotations

import struct
import sys
from array import array
from typing import Optional, Tuple

import numpy as np

from ..core.constants import JOINT_NAMES
from .stamps import (REWARD_FIELDS, REWARD_LABEL, SIM_STATE_LABEL, Key, episode_frame_id, key_from_header,
                     stamp_of_step)

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")           # builtin_interfaces/Time: sec (int32), nanosec (uint32)
_HEADER = struct.Struct("<iII")         # a Header's stamp, then its frame_id's length
_IMAGE_SIZE = struct.Struct("<II")      # height, width
_ENCAPSULATION = b"\x00\x01\x00\x00"   # CDR_LE, options 0
#: The pixel / int32 / float64 arrays are read as native arrays, so only where those match CDR.
_NATIVE_LITTLE = sys.byteorder == "little" and array("i").itemsize == 4 and array("d").itemsize == 8
_OFFSET = 4                              # alignment counts from the end of the encapsulation


class _Unverified(Exception):
    """The bytes are not something this module verifies; the caller deserializes instead."""


class _Walk:
    """A cursor over one message's bytes. Every read raises _Unverified past the end."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, data):
        if not _NATIVE_LITTLE or len(data) < _OFFSET or bytes(data[:2]) != _ENCAPSULATION[:2]:
            raise _Unverified
        self.buf, self.pos, self.end = data, _OFFSET, len(data)

    def _align(self, size: int) -> None:
        self.pos += -(self.pos - _OFFSET) % size

    def _take(self, n: int) -> int:
        start = self.pos
        if n < 0 or start + n > self.end:
            raise _Unverified
        self.pos = start + n
        return start

    def u32(self) -> int:
        self._align(4)
        return _U32.unpack_from(self.buf, self._take(4))[0]

    def header(self) -> Optional[Key]:
        """std_msgs/Header -> its (episode, step) (None when the contract's key does not parse)."""
        self._align(4)
        sec, nanosec, n = _HEADER.unpack_from(self.buf, self._take(12))
        if n < 1:
            raise _Unverified
        start = self._take(n)
        raw = bytes(self.buf[start:start + n])
        if raw[-1] != 0 or 0 in raw[:-1] or not raw.isascii():
            raise _Unverified
        return key_from_header(raw[:-1].decode("ascii"), sec, nanosec)

    def string(self) -> None:
        n = self.u32()
        if n < 1:
            raise _Unverified
        start = self._take(n)
        if self.buf[start + n - 1] != 0:
            raise _Unverified

    def strings(self) -> None:
        for _ in range(self.u32()):
            self.string()

    def primitives(self, size: int) -> Tuple[int, int]:
        """A sequence of `size`-byte primitives -> (start, count) of its elements."""
        count = self.u32()
        if count:
            self._align(size)
        return self._take(count * size), count

    def u8(self) -> None:
        self._take(1)

    def layout(self) -> None:
        """std_msgs/MultiArrayLayout: dim[] (label, size, stride), data_offset."""
        for _ in range(self.u32()):
            self.string()
            self.u32()
            self.u32()
        self.u32()


def joint_state_key(data) -> Optional[Tuple[Optional[Key]]]:
    """sensor_msgs/JointState bytes -> (key,) with key as messages.header_key gives it (None
    when it does not parse), or None when the bytes are not verified (deserialize instead)."""
    try:
        walk = _Walk(data)
        key = walk.header()
        walk.strings()                 # name
        for _ in range(3):             # position, velocity, effort (float64)
            walk.primitives(8)
    except (_Unverified, struct.error):
        return None
    return (key,)


def image_key_and_pixels(data) -> Optional[Tuple[Optional[Key], memoryview]]:
    """sensor_msgs/Image bytes -> (key, a view of `data`'s pixel bytes: what `bytes(msg.data)`
    holds), or None when the bytes are not verified (deserialize instead)."""
    try:
        walk = _Walk(data)
        key = walk.header()
        walk._align(4)
        walk._take(_IMAGE_SIZE.size)   # height, width
        walk.string()                  # encoding
        walk.u8()                      # is_bigendian
        walk.u32()                     # step
        start, count = walk.primitives(1)
    except (_Unverified, struct.error):
        return None
    return key, memoryview(data)[start:start + count]


def _multiarray(data, typecode: str, size: int) -> Optional[array]:
    try:
        walk = _Walk(data)
        walk.layout()
        start, count = walk.primitives(size)
    except (_Unverified, struct.error):
        return None
    values = array(typecode)
    values.frombytes(data[start:start + count * size])
    return values


def int32_multiarray_data(data) -> Optional[array]:
    """std_msgs/Int32MultiArray bytes -> its `data` as rclpy gives it (array('i')), or None
    when the bytes are not verified (deserialize instead)."""
    return _multiarray(data, "i", 4)


def float64_multiarray_data(data) -> Optional[array]:
    """std_msgs/Float64MultiArray bytes -> its `data` as rclpy gives it (array('d')), or None
    when the bytes are not verified (deserialize instead)."""
    return _multiarray(data, "d", 8)


# ------------------------------------------------------------------------------ writers
class _Out:
    """A message's bytes under construction: the CDR_LE encapsulation, then aligned fields."""

    __slots__ = ("buf",)

    def __init__(self):
        self.buf = bytearray(_ENCAPSULATION)

    def _align(self, size: int) -> None:
        pad = -(len(self.buf) - _OFFSET) % size
        if pad:
            self.buf += bytes(pad)

    def u32(self, value: int) -> None:
        self._align(4)
        self.buf += _U32.pack(value)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.u32(len(raw) + 1)
        self.buf += raw
        self.buf.append(0)

    def header(self, episode: int, step: int) -> None:
        self._align(4)
        self.buf += _STAMP.pack(*stamp_of_step(step))
        self.string(episode_frame_id(episode))

    def block(self, raw: bytes) -> None:
        """Bytes written by another _Out from a 4-aligned start (their padding holds at any
        4-aligned position): the constant parts, e.g. the joint names."""
        self._align(4)
        self.buf += raw

    def primitives(self, values: np.ndarray) -> None:
        """A sequence of one numpy dtype's values (little-endian, C order)."""
        self.u32(values.size)
        if values.size:
            self._align(values.dtype.itemsize)
            self.buf += values.tobytes()

    def layout(self, label: str, size: int) -> None:
        """A MultiArrayLayout of one dimension (size = stride), data_offset 0."""
        self.u32(1)
        self.string(label)
        self.u32(size)
        self.u32(size)
        self.u32(0)

    def bytes(self) -> bytes:
        return bytes(self.buf)


def _names_block() -> bytes:
    out = _Out()
    out.u32(len(JOINT_NAMES))
    for name in JOINT_NAMES:
        out.string(name)
    return bytes(out.buf[_OFFSET:])


_NAMES = _names_block()


def _f64(values) -> np.ndarray:
    return np.ascontiguousarray(values, dtype="<f8").reshape(-1)


def joint_state_cdr(episode: int, step: int, position, velocity, effort) -> bytes:
    """messages.joint_state_msg(...) as bytes."""
    out = _Out()
    out.header(episode, step)
    out.block(_NAMES)
    for values in (position, velocity, effort):
        out.primitives(_f64(values))
    return out.bytes()


def command_cdr(episode: int, step: int, command) -> bytes:
    """messages.command_msg(...) as bytes (velocity and effort zeros of the same length)."""
    position = _f64(command)
    zeros = np.zeros(position.size, "<f8")
    return joint_state_cdr(episode, step, position, zeros, zeros)


def image_cdr(episode: int, step: int, image: np.ndarray) -> bytes:
    """messages.image_msg(...) as bytes: (H, W, 3) uint8 RGB, encoding rgb8."""
    pixels = np.ascontiguousarray(image, dtype=np.uint8)
    out = _Out()
    out.header(episode, step)
    out._align(4)
    out.buf += _IMAGE_SIZE.pack(int(pixels.shape[0]), int(pixels.shape[1]))
    out.string("rgb8")
    out.buf.append(0)                            # is_bigendian
    out.u32(int(pixels.shape[1]) * 3)            # step (bytes per row)
    out.u32(pixels.size)
    out.buf += pixels.data.cast("B") if pixels.size else b""
    return out.bytes()


def reward_cdr(episode: int, step: int, reward: int, max_reward: int, done: bool) -> bytes:
    """messages.reward_msg(...) as bytes."""
    out = _Out()
    out.layout(REWARD_LABEL, len(REWARD_FIELDS))
    out.primitives(np.array([int(episode), int(step), int(reward), int(max_reward), int(bool(done))], "<i4"))
    return out.bytes()


def sim_state_cdr(episode: int, step: int, state: np.ndarray) -> bytes:
    """messages.sim_state_msg(...) as bytes: [episode, step, state...] float64."""
    values = np.concatenate([[episode, step], _f64(state)]).astype("<f8")
    out = _Out()
    out.layout(SIM_STATE_LABEL, values.size)
    out.primitives(values)
    return out.bytes()


def clock_cdr(step: int) -> bytes:
    """messages.clock_msg(step) as bytes (rosgraph_msgs/Clock)."""
    return _ENCAPSULATION + _STAMP.pack(*stamp_of_step(step))
