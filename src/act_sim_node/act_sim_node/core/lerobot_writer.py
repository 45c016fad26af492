"""LeRobot side of `act-sim export-lerobot`: runs INSIDE LeRobot's Python (ACT_LEROBOT_PYTHON).

Imports only the standard library, numpy and lerobot (never the harness). Usage:
    python lerobot_writer.py SPEC.json
SPEC: {"repo_id", "root", "fps", "robot_type", "features", "task"} (see lerobot_export.py).
Then one JSON request a line on stdin, one JSON reply a line on stdout ({"ok": true, ...} or
{"ok": false, "error": "..."}):
    {"op": "hello"}                                  -> {"ok", "lerobot_version"}
    {"op": "episode", "dir": D, "cameras": [...]}    -> D holds state.npy, action.npy (T, 14)
        float32 and image_<camera>.npy (T, H, W, 3) uint8; each step is one add_frame, then
        save_episode                                 -> {"ok", "frames"}
    {"op": "finalize"}                               -> {"ok", "episodes", "frames", ...}
Anything else LeRobot prints goes to stderr.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np


def _reply(**fields) -> None:
    sys.stdout.write(json.dumps(fields) + "\n")
    sys.stdout.flush()


def main(argv) -> int:
    spec = json.loads(Path(argv[1]).read_text())
    real_stdout, sys.stdout = sys.stdout, sys.stderr  # LeRobot's prints stay off the protocol
    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    version = getattr(lerobot, "__version__", "?")
    dataset = LeRobotDataset.create(repo_id=spec["repo_id"], fps=int(spec["fps"]),
                                    features=spec["features"], root=spec["root"],
                                    robot_type=spec.get("robot_type"), use_videos=False)
    episodes = frames = 0
    sys.stdout = real_stdout
    for line in sys.stdin:
        request = json.loads(line)
        op = request.get("op")
        try:
            sys.stdout = sys.stderr
            if op == "hello":
                result = {"lerobot_version": version}
            elif op == "episode":
                folder = Path(request["dir"])
                state = np.load(folder / "state.npy", allow_pickle=False)
                action = np.load(folder / "action.npy", allow_pickle=False)
                images = {c: np.load(folder / f"image_{c}.npy", allow_pickle=False)
                          for c in request["cameras"]}
                for t in range(len(state)):
                    frame = {"observation.state": state[t], "action": action[t], "task": spec["task"]}
                    for cam, stack in images.items():
                        frame[f"observation.images.{cam}"] = stack[t]
                    dataset.add_frame(frame)
                dataset.save_episode()
                episodes += 1
                frames += len(state)
                result = {"frames": int(len(state))}
            elif op == "finalize":
                dataset.finalize()
                result = {"episodes": episodes, "frames": frames, "lerobot_version": version}
            else:
                raise ValueError(f"unknown op {op!r}")
        except Exception as exc:  # reported on the protocol, one line; the parent stops
            sys.stdout = real_stdout
            _reply(ok=False, error=f"{type(exc).__name__}: {' '.join(str(exc).split())}")
            return 1
        sys.stdout = real_stdout
        _reply(ok=True, **result)
        if op == "finalize":
            return 0
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv))
