"""The recorder's CDR readers (act_sim_node.contract.cdr) against rclpy's own deserialization.

A reader may decline (None: the recorder then deserializes as before), but whenever it reads,
rclpy must read the same bytes without error and give the same key and values. Checked on
real serialized messages (the contract's builders and random ones), on every truncation of
them, and on random corruptions that hit lengths and counts; then at the level of a real
EpisodeRecorder: fed the same byte stream with and without the readers, it keeps the same.
"""
import random
from array import array

import numpy as np
import pytest
import rclpy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray, Int32MultiArray, MultiArrayDimension

from act_eval_orchestrator.recorder import EpisodeRecorder
from act_sim_node.contract import cdr, messages, stamps


def _joint_state(msg):
    return (messages.header_key(msg),)


def _image(msg):
    return messages.header_key(msg), bytes(msg.data)


READERS = {  # type -> (the bytes reader, the same values from rclpy's message)
    JointState: (cdr.joint_state_key, _joint_state),
    Image: (lambda b: _as_bytes(cdr.image_key_and_pixels(b)), _image),
    Int32MultiArray: (cdr.int32_multiarray_data, lambda m: m.data),
    Float64MultiArray: (cdr.float64_multiarray_data, lambda m: m.data),
}


def _as_bytes(read):
    return None if read is None else (read[0], bytes(read[1]))


def contract_messages():
    """What the sim and the policy publish, at a few keys and image sizes."""
    out = []
    for episode, step in ((0, 0), (1, 5), (37, 399), (stamps.MAX_EPISODE, 123456)):
        out += [messages.joint_state_msg(episode, step, np.arange(14.0), -np.arange(14.0), np.zeros(14)),
                messages.command_msg(episode, step, np.linspace(-1, 1, 14)),
                messages.reward_msg(episode, step, 3, 4, step == 399),
                messages.sim_state_msg(episode, step, np.arange(32.0)),
                messages.image_msg(episode, step, np.full((3, 5, 3), step % 256, np.uint8)),
                messages.image_msg(episode, step, np.zeros((120, 160, 3), np.uint8))]
    return out


def random_messages(rng: random.Random, n: int):
    """Messages of the four types with random lengths (0 included), strings and values."""
    alphabet = ["", "a", "ab", "abc", "abcd", "episode_", "episode_12", "\u00e9", "left_waist", "x" * 37]
    out = []
    for _ in range(n):
        frame = rng.choice(alphabet + [f"episode_{rng.randrange(10**6)}"])
        header = dict(stamp=messages.stamp_for_step(rng.randrange(1000)), frame_id=frame)
        js = JointState(name=[rng.choice(alphabet) for _ in range(rng.randrange(4))],
                        position=[rng.uniform(-9, 9) for _ in range(rng.randrange(4))],
                        velocity=[rng.uniform(-9, 9) for _ in range(rng.randrange(3))],
                        effort=[rng.uniform(-9, 9) for _ in range(rng.randrange(3))])
        js.header.stamp, js.header.frame_id = header["stamp"], frame
        img = Image(height=rng.randrange(4), width=rng.randrange(4), encoding=rng.choice(alphabet),
                    is_bigendian=rng.randrange(2), step=rng.randrange(10),
                    data=bytes(rng.randrange(256) for _ in range(rng.randrange(13))))
        img.header.stamp, img.header.frame_id = header["stamp"], frame
        dims = [MultiArrayDimension(label=rng.choice(alphabet), size=rng.randrange(9), stride=rng.randrange(9))
                for _ in range(rng.randrange(3))]
        ints = Int32MultiArray(data=[rng.randrange(-2**31, 2**31) for _ in range(rng.randrange(7))])
        floats = Float64MultiArray(data=[rng.uniform(-1e6, 1e6) for _ in range(rng.randrange(7))])
        ints.layout.dim, floats.layout.dim = dims, dims
        ints.layout.data_offset = floats.layout.data_offset = rng.randrange(5)
        out += [js, img, ints, floats]
    return out


def _bits(value):
    """Arrays by type and bits (a corrupted float can be a NaN, which equals nothing)."""
    return (value.typecode, value.tobytes()) if isinstance(value, array) else value


def _agree(data: bytes, msg_type, require_read: bool = False) -> bool:
    """The reader declines, or reads what rclpy reads. Returns whether it read."""
    from_bytes, from_msg = READERS[msg_type]
    read = from_bytes(data)
    assert not (require_read and read is None), f"the reader declined a well-formed {msg_type.__name__}"
    try:
        want = from_msg(deserialize_message(data, msg_type))
    except Exception:
        assert read is None, f"read {read!r} from bytes rclpy refuses ({msg_type.__name__})"
        return False
    if read is not None:
        assert _bits(read) == _bits(want), (msg_type.__name__, read, want)
    return read is not None


def test_the_readers_read_the_contracts_messages_as_rclpy_does():
    for msg in contract_messages():
        assert _agree(serialize_message(msg), type(msg), require_read=True)


def test_the_readers_agree_with_rclpy_on_random_messages():
    rng = random.Random(0)
    read = 0
    for msg in random_messages(rng, 150):
        read += _agree(serialize_message(msg), type(msg))
    # They decline only what they do not verify (e.g. the non-ASCII frame id): most are read.
    assert read > 400, read


def test_every_truncation_and_random_corruptions_are_declined_or_read_alike():
    rng = random.Random(1)
    msgs = contract_messages()[:5] + random_messages(rng, 40)
    for msg in msgs:
        data = serialize_message(msg)
        for cut in range(len(data)):
            _agree(data[:cut], type(msg))
        for pos in range(4, min(len(data), 400), 4):   # every length or count: small, huge, negative-looking
            for value in (0, 1, 2, 7, 2**16, 2**31 - 1, 2**32 - 1):
                bad = bytearray(data)
                bad[pos:pos + 4] = value.to_bytes(4, "little")[:len(bad) - pos]
                _agree(bytes(bad), type(msg))
        for _ in range(40):
            bad = bytearray(data)
            bad[rng.randrange(len(bad))] = rng.randrange(256)
            _agree(bytes(bad), type(msg))
        _agree(data + bytes(rng.randrange(256) for _ in range(9)), type(msg))   # trailing bytes


def test_a_foreign_encapsulation_is_left_to_rclpy():
    data = bytearray(serialize_message(messages.command_msg(1, 2, np.zeros(14))))
    data[1] = 0x00                               # CDR big-endian
    assert cdr.joint_state_key(bytes(data)) is None
    data[1] = 0x03                               # parameter-list CDR
    assert cdr.joint_state_key(bytes(data)) is None


@pytest.fixture
def recorder_pair():
    context = rclpy.Context()
    rclpy.init(context=context)
    pair = [EpisodeRecorder(["top"], image_mode="every_k", every_k=2, name=f"cdr_recorder_{i}",
                            context=context, max_step=10, read_bytes=read) for i, read in enumerate((True, False))]
    yield pair
    for rec in pair:
        rec.destroy_node()
    rclpy.shutdown(context=context)


def test_a_recorder_keeps_the_same_with_and_without_the_readers(recorder_pair):
    """The same stream - an episode's messages, hostile ones (bad keys, truncated, corrupted,
    steps beyond the episode, foreign episodes) - into a recorder reading bytes and one
    deserializing everything: identical messages kept, rewards, frame hashes, steps seen, drops."""
    rng = random.Random(2)
    stream = []
    for step in range(12):
        for msg, topic in ((messages.joint_state_msg(1, step, np.arange(14.0), np.zeros(14), np.zeros(14)),
                            "/joint_states"),
                           (messages.command_msg(1, step, np.ones(14)), "/joint_command"),
                           (messages.reward_msg(1, step, 1, 4, step == 10), "/reward"),
                           (messages.sim_state_msg(1, step, np.arange(32.0)), "/sim_state"),
                           (messages.image_msg(1, step, np.full((6, 8, 3), step, np.uint8)), "/camera/top/image_raw")):
            data = serialize_message(msg)
            stream.append((topic, data))
            if rng.random() < 0.3:
                stream.append((topic, data[:rng.randrange(len(data))]))
            if rng.random() < 0.3:
                bad = bytearray(data)
                bad[rng.randrange(len(bad))] = rng.randrange(256)
                stream.append((topic, bytes(bad)))
    for episode in (2, 3, 4, 9):                 # more episodes than are kept
        stream.append(("/joint_states", serialize_message(
            messages.joint_state_msg(episode, 0, np.zeros(14), np.zeros(14), np.zeros(14)))))
    stream.append(("/reward", serialize_message(Int32MultiArray(data=[1, 2, 3]))))
    hostile = messages.image_msg(1, 3, np.zeros((2, 2, 3), np.uint8))
    hostile.header.frame_id = "episode_\u0663"
    stream.append(("/camera/top/image_raw", serialize_message(hostile)))
    for rec in recorder_pair:
        for topic, data in stream:
            rec.subscriptions_by_topic[topic].callback(data)
    fast, slow = recorder_pair
    strip = [(e, [(t, n, d) for (t, n, _time, d) in msgs]) for e, msgs in sorted(fast.messages.items())]
    assert strip == [(e, [(t, n, d) for (t, n, _time, d) in msgs]) for e, msgs in sorted(slow.messages.items())]
    assert dict(fast.rewards) == dict(slow.rewards) and fast.rewards[1][10]["done"] == 1
    assert {e: dict(c) for e, c in fast.frame_sha256.items()} == {e: dict(c) for e, c in slow.frame_sha256.items()}
    assert {e: dict(t) for e, t in fast.seen.items()} == {e: dict(t) for e, t in slow.seen.items()}
    assert fast.drops.counts == slow.drops.counts and sum(fast.drops.counts.values()) > 0
    assert fast.finished(1, 10)


WRITERS = [  # (writer bytes, the builder's message) for the messages the sim and the policy publish
    (lambda ep, k, r: cdr.joint_state_cdr(ep, k, *r.standard_normal((3, 14))),
     lambda ep, k, r: messages.joint_state_msg(ep, k, *r.standard_normal((3, 14)))),
    (lambda ep, k, r: cdr.command_cdr(ep, k, r.standard_normal(14)),
     lambda ep, k, r: messages.command_msg(ep, k, r.standard_normal(14))),
    (lambda ep, k, r: cdr.image_cdr(ep, k, r.integers(0, 256, (1 + k % 7, 1 + ep % 5, 3), np.uint8)),
     lambda ep, k, r: messages.image_msg(ep, k, r.integers(0, 256, (1 + k % 7, 1 + ep % 5, 3), np.uint8))),
    (lambda ep, k, r: cdr.reward_cdr(ep, k, k % 5, 4, k % 2 == 1),
     lambda ep, k, r: messages.reward_msg(ep, k, k % 5, 4, k % 2 == 1)),
    (lambda ep, k, r: cdr.sim_state_cdr(ep, k, r.standard_normal(k % 40)),
     lambda ep, k, r: messages.sim_state_msg(ep, k, r.standard_normal(k % 40))),
    (lambda ep, k, r: cdr.clock_cdr(k), lambda ep, k, r: messages.clock_msg(k)),
]


@pytest.mark.parametrize("index", range(len(WRITERS)))
def test_the_writers_bytes_are_the_builders_messages(index):
    """rclpy reads each writer's bytes as exactly the message its builder makes (same length as
    rclpy's own serialization too), the same step gives the same bytes, and the recorder's
    readers read them without falling back."""
    write, build = WRITERS[index]
    for ep, k in ((0, 0), (1, 1), (3, 17), (12, 399), (stamps.MAX_EPISODE, 123457)):
        data = write(ep, k, np.random.default_rng(k))
        msg = build(ep, k, np.random.default_rng(k))
        assert deserialize_message(data, type(msg)) == msg
        assert len(data) == len(serialize_message(msg))
        assert data == write(ep, k, np.random.default_rng(k))   # padding is zeros, not leftovers
        if type(msg) in READERS:
            assert _agree(data, type(msg), require_read=True)
