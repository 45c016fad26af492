#!/usr/bin/env python3
"""Are two recordings of one experiment the same? (refactors must not change what is recorded)

    python scripts/compare_experiments.py bags_before/scripted_transfer_cube bags/scripted_transfer_cube

Compares, for every episode folder <arm>/seed<k>/pose<i> of either side:
- episode.json, key by key, apart from the fields that describe the run rather than the
  episode (VOLATILE_KEYS: wall time, code revision, the sim's episode counter);
- the bag's messages topic by topic: the same number, in the same order, with the same
  serialized CDR bytes (log times are wall-clock and are not compared); `/harness/episode`
  is compared as episode.json is. The sim's episode counter is volatile in messages too (a
  run that restarted its nodes after a stall counts from 1 again): every message must carry
  its side's `sim_episode_id` (header frame id "episode_<n>", or the first value of
  `/reward` / `/sim_state`), which is then set to 0 before the bytes are compared;
- results.json apart from the code revision(s) of its provenance blocks, when both sides have one.
Prints one line per difference and `IDENTICAL (...)` or `DIFFERENT (...)`; exit 0 / 1 / 2 (bad input).
"""
from __future__ import annotations

import argparse
import collections
import json
import pathlib
import sys

from rosbags.rosbag2 import Reader

#: Fields of episode.json that say how and when the episode ran, not what happened in it.
VOLATILE_KEYS = ("wall_time_s", "code_revision", "sim_episode_id", "host")
HARNESS_TOPIC = "/harness/episode"


def episode_folders(exp_dir: pathlib.Path) -> dict:
    """{"arm/seedK/poseI": folder} for the finished episode folders (episode.json present)."""
    return {str(p.parent.relative_to(exp_dir)): p.parent for p in sorted(exp_dir.glob("*/seed*/pose*/episode.json"))}


def _stable(record: dict) -> dict:
    return {k: v for k, v in record.items() if k not in VOLATILE_KEYS}


#: Topics whose data array starts with the episode id (docs/interfaces.md).
EPISODE_FIRST_TOPICS = ("/reward", "/sim_state")


def _without_episode(store, raw: bytes, msgtype: str, topic: str, episode):
    """The CDR bytes with the episode id set to 0, or None when the message does not carry
    `episode` where the contract puts it."""
    msg = store.deserialize_cdr(raw, msgtype)
    header = getattr(msg, "header", None)
    if header is not None:
        if header.frame_id != f"episode_{episode}":
            return None
        header.frame_id = "episode_0"
    elif topic in EPISODE_FIRST_TOPICS:
        if len(msg.data) == 0 or msg.data[0] != episode:
            return None
        msg.data = msg.data.copy()   # deserialized arrays are read-only views of the bytes
        msg.data[0] = 0
    else:
        return bytes(raw)
    return bytes(store.serialize_cdr(msg, msgtype))


def read_topics(folder: pathlib.Path, episode=None) -> dict:
    """{topic: [payload, ...]} in log order; /harness/episode parsed and made stable; with
    `episode` (the sim's episode counter), the other payloads have it zeroed (see the module
    docstring; None marks a message that does not carry it)."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    topics = collections.defaultdict(list)
    with Reader(folder) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == HARNESS_TOPIC:
                text = store.deserialize_cdr(raw, conn.msgtype).data
                topics[conn.topic].append(_stable(json.loads(text)))
            elif episode is None:
                topics[conn.topic].append(bytes(raw))
            else:
                topics[conn.topic].append(_without_episode(store, raw, conn.msgtype, conn.topic, episode))
    return topics


def compare_episode(a: pathlib.Path, b: pathlib.Path) -> list:
    out = []
    ea, eb = (_stable(json.loads((f / "episode.json").read_text())) for f in (a, b))
    for key in sorted(set(ea) | set(eb)):
        if ea.get(key, "<absent>") != eb.get(key, "<absent>"):
            out.append(f"episode.json {key} differs")
    ida, idb = (json.loads((f / "episode.json").read_text()).get("sim_episode_id") for f in (a, b))
    ta, tb = read_topics(a, ida), read_topics(b, idb)
    for side, topics in (("first", ta), ("second", tb)):
        for topic, payloads in topics.items():
            if None in payloads:
                out.append(f"{topic}: message {payloads.index(None)} does not carry the {side} side's "
                           f"sim_episode_id")
    for topic in sorted(set(ta) | set(tb)):
        ma, mb = ta.get(topic, []), tb.get(topic, [])
        if len(ma) != len(mb):
            out.append(f"{topic}: {len(ma)} vs {len(mb)} messages")
            continue
        first = next((i for i, (x, y) in enumerate(zip(ma, mb, strict=True)) if x != y), None)
        if first is not None:
            out.append(f"{topic}: message {first} differs")
    return out


def _drop_code_revisions(node) -> None:
    """Remove code_revision / code_revisions from every provenance block, at any depth."""
    if isinstance(node, dict):
        block = node.get("provenance")
        if isinstance(block, dict):
            block.pop("code_revision", None)
            block.pop("code_revisions", None)
        for value in node.values():
            _drop_code_revisions(value)
    elif isinstance(node, list):
        for value in node:
            _drop_code_revisions(value)


def compare_results(a: pathlib.Path, b: pathlib.Path) -> list:
    ra, rb = a / "results.json", b / "results.json"
    if not (ra.is_file() and rb.is_file()):
        return []
    da, db = json.loads(ra.read_text()), json.loads(rb.read_text())
    for d in (da, db):
        _drop_code_revisions(d)
    return [] if da == db else ["results.json differs (apart from the code revision)"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("a", type=pathlib.Path)
    parser.add_argument("b", type=pathlib.Path)
    args = parser.parse_args(argv)
    for d in (args.a, args.b):
        if not d.is_dir():
            print(f"compare_experiments: error: {d}: no such folder", file=sys.stderr)
            return 2
    fa, fb = episode_folders(args.a), episode_folders(args.b)
    problems = [f"{rel}: only in {args.a if rel in fa else args.b}" for rel in sorted(set(fa) ^ set(fb))]
    for rel in sorted(set(fa) & set(fb)):
        problems += [f"{rel}: {p}" for p in compare_episode(fa[rel], fb[rel])]
    problems += compare_results(args.a, args.b)
    for line in problems:
        print(line)
    both = len(set(fa) & set(fb))
    print(f"{'DIFFERENT' if problems else 'IDENTICAL'} ({both} episodes compared, {len(problems)} differences)")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
