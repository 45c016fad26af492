"""Stamps, frame ids and (episode, step) keys of the contract; pure Python (no rclpy, no numpy).

The observation of control step k of episode n carries header.stamp = k * 0.02 s exactly
(integer nanoseconds) and header.frame_id = "episode_<n>"; `reward` and `sim_state` carry
[episode, step, ...] as their first values. A command echoes its observation's stamp and frame id.

Every parser here is total and bounded: for any input (any type, any length, any value) it
returns the parsed value or None, never raises, and looks at no more than a few dozen
characters - "episode_" + 5000 digits, non-ASCII digits, a sign, a leading zero, a negative or
out-of-range stamp are all None. Cores (e.g. the orchestrator's bag checks) use these directly.
"""
from __future__ import annotations

import math
from typing import Any, Dict, Optional, Sequence, Tuple

#: One control step (0.02 s) in integer nanoseconds: the stamp of step k is k * CONTROL_PERIOD_NS.
CONTROL_PERIOD_NS = 20_000_000
NS_PER_S = 1_000_000_000
#: Largest episode id and step index (both travel as int32 in `reward`).
MAX_EPISODE = 2**31 - 1
MAX_STEP = 2**31 - 1
FRAME_ID_PREFIX = "episode_"
#: Longest frame id the contract produces ("episode_" + the 10 digits of MAX_EPISODE).
MAX_FRAME_ID_CHARS = len(FRAME_ID_PREFIX) + len(str(MAX_EPISODE))
#: Field names of the `reward` values, in order.
REWARD_FIELDS = ("episode", "step", "reward", "max_reward", "done")
#: The one dimension label of the `reward` and the `sim_state` messages' layouts.
REWARD_LABEL = ",".join(REWARD_FIELDS)
SIM_STATE_LABEL = "episode,step,mjSTATE_INTEGRATION"
_ASCII_DIGITS = frozenset("0123456789")

Key = Tuple[int, int]


def episode_frame_id(episode: int) -> str:
    """The frame id of episode `episode`: "episode_<n>" (n without sign or leading zeros)."""
    return f"{FRAME_ID_PREFIX}{int(episode)}"


def episode_from_frame_id(frame_id: Any) -> Optional[int]:
    """n of a canonical "episode_<n>" with 0 <= n <= MAX_EPISODE, else None (never raises)."""
    if not isinstance(frame_id, str) or not len(FRAME_ID_PREFIX) < len(frame_id) <= MAX_FRAME_ID_CHARS:
        return None
    digits = frame_id[len(FRAME_ID_PREFIX):]
    if not frame_id.startswith(FRAME_ID_PREFIX) or not set(digits) <= _ASCII_DIGITS:
        return None
    if len(digits) > 1 and digits[0] == "0":
        return None  # one spelling per episode: "episode_07" is not episode 7
    episode = int(digits)  # at most 10 ASCII digits: cannot fail
    return episode if episode <= MAX_EPISODE else None


def stamp_of_step(step: int) -> Tuple[int, int]:
    """(sec, nanosec) of control step `step` (k * 20 ms, exact)."""
    return divmod(int(step) * CONTROL_PERIOD_NS, NS_PER_S)


def step_from_stamp(sec: Any, nanosec: Any) -> Optional[int]:
    """The control step whose stamp is exactly (sec, nanosec), or None when the stamp is not a
    non-negative multiple of 20 ms up to MAX_STEP, or the fields are not integers (never raises)."""
    if type(sec) is not int or type(nanosec) is not int or not 0 <= nanosec < NS_PER_S or sec < 0:
        return None
    if sec > MAX_STEP * CONTROL_PERIOD_NS // NS_PER_S + 1:
        return None
    step, remainder = divmod(sec * NS_PER_S + nanosec, CONTROL_PERIOD_NS)
    return step if remainder == 0 and step <= MAX_STEP else None


def key_from_header(frame_id: Any, sec: Any, nanosec: Any) -> Optional[Key]:
    """(episode, step) of a header's frame id and stamp, or None if either does not parse."""
    episode, step = episode_from_frame_id(frame_id), step_from_stamp(sec, nanosec)
    return None if episode is None or step is None else (episode, step)


def _bounded_int(value: Any, top: int) -> Optional[int]:
    """`value` as an int when it is an integral number in 0..top (int or finite float)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value if 0 <= value <= top else None
    if isinstance(value, float) and math.isfinite(value) and value.is_integer() and 0 <= value <= top:
        return int(value)
    return None


def key_from_values(values: Sequence[Any]) -> Optional[Key]:
    """(episode, step) from the first two values of `reward` / `sim_state` data: both integral
    and in range, else None (also for fewer than two values; never raises)."""
    try:
        if len(values) < 2:
            return None
        first, second = values[0], values[1]
    except Exception:  # not a sequence
        return None
    episode, step = _bounded_int(_plain(first), MAX_EPISODE), _bounded_int(_plain(second), MAX_STEP)
    return None if episode is None or step is None else (episode, step)


def reward_from_values(values: Sequence[Any]) -> Optional[Dict[str, int]]:
    """{episode, step, reward, max_reward, done} from `reward` data: exactly 5 integers, episode
    and step in range, reward and max_reward in 0..2**31-1, done 0 or 1; else None."""
    try:
        if len(values) != len(REWARD_FIELDS):
            return None
        items = [_plain(v) for v in values]
    except Exception:
        return None
    key = key_from_values(items)
    rest = [_bounded_int(v, 2**31 - 1) for v in items[2:]]
    if key is None or None in rest or rest[2] not in (0, 1):
        return None
    return dict(zip(REWARD_FIELDS, (key[0], key[1], *rest), strict=True))


def _plain(value: Any) -> Any:
    """numpy scalars -> Python int/float (without importing numpy); others unchanged."""
    if isinstance(value, (bool, int, float)) or not hasattr(value, "item"):
        return value
    try:
        return value.item()
    except Exception:
        return None
