"""`act-eval replay BAG --video out.mp4`: an episode bag rendered to a video (no rclpy).

Each control step k = 0..T becomes one frame: the cameras side by side, from the bag where
the image was stored, otherwise re-rendered from the recorded `/sim_state` (MuJoCo's
mjSTATE_INTEGRATION state set on the sim core's model with `mj_setState`, then `mj_forward`,
then the same renderer as the sim node), upscaled to at least 240 px high, under a text bar
with arm, seed, pose, step and reward stage. Every frame of every step is also re-rendered and
checked against the frame hashes in episode.json (rendering is deterministic, so they match),
and every stored image against both its recorded hash and the re-rendered frame, so a bag
with a painted-over image is reported, not shown as if it were the episode.
`check_publishable` and `playback_wait_s` are the ROS-free parts of `--publish` (republish.py).
"""
from __future__ import annotations

import dataclasses
import pathlib
from typing import Any, Callable, Dict, Optional

import numpy as np

from .bagcheck import BagReadError, check_storage, read_episode_bag, sha256_hex
from .episode_record import read_episode_record

MIN_HEIGHT_PX = 240   # frames are upscaled (nearest, integer factor) to at least this height
BAR_HEIGHT_PX = 16    # text bar above the images
BLOCK_PX = 16         # video sides are padded to multiples of this (H.264 macroblocks)


def load_episode(bag_dir) -> Dict[str, Any]:
    """The validated episode record of a bag folder (core/episode_record.py); ValueError (one
    line) if missing or malformed, or if its storage is not what the harness writes."""
    episode = read_episode_record(bag_dir)
    _, problems = check_storage(bag_dir, episode["bag"])
    if problems:
        raise ValueError(f"{bag_dir}: {problems[0][1]}")
    return episode


def check_publishable(bag_dir) -> Dict[str, Any]:
    """The episode record of a bag folder that `act-eval replay --publish` may republish: the
    audit's storage checks pass (`load_episode`: regular files, uncompressed MCAP, metadata as
    the harness writes it) and every message deserializes and carries a step of the contract
    (`read_episode_bag`, the audit's reader). ValueError (one line) otherwise."""
    episode = load_episode(bag_dir)
    try:
        rec = read_episode_bag(bag_dir)
    except BagReadError as exc:
        raise ValueError(f"{bag_dir}: {exc}") from None
    if rec["bad"]:
        more = f" (and {len(rec['bad']) - 1} more)" if len(rec["bad"]) > 1 else ""
        raise ValueError(f"{bag_dir}: corrupt message {rec['bad'][0]}{more}; nothing republished")
    return episode


def playback_wait_s(gap_ns: int, rate: float, max_gap_s: float) -> float:
    """Seconds to wait between two messages logged `gap_ns` ns apart, played at `rate` (2.0 =
    twice as fast): gap / 1e9 / rate, clamped to [0, max_gap_s]."""
    return min(max(gap_ns, 0) / 1e9 / rate, max_gap_s)


class StateRenderer:
    """Renders cameras for a recorded MuJoCo integration state.

    Args:
        sim_config: the episode's SimConfig dict; cameras [] falls back to ["top"].
    """

    def __init__(self, sim_config: Dict[str, Any]):
        from act_sim_node.core.config import SimConfig
        from act_sim_node.core.sim import AlohaSim

        cfg = SimConfig(**sim_config)
        if not cfg.cameras:
            cfg = dataclasses.replace(cfg, cameras=["top"])
        self.cameras = list(cfg.cameras)
        self.sim = AlohaSim(cfg)

    def render(self, state: np.ndarray) -> Dict[str, np.ndarray]:
        """{camera: (H, W, 3) uint8} of the (n,) float64 mjSTATE_INTEGRATION `state`."""
        import mujoco

        from act_sim_node.core.sim import FULL_STATE_SPEC

        model, data = self.sim.model, self.sim.data
        if state.size != mujoco.mj_stateSize(model, FULL_STATE_SPEC):
            raise ValueError(f"recorded sim_state has {state.size} values, the model needs "
                             f"{mujoco.mj_stateSize(model, FULL_STATE_SPEC)}")
        mujoco.mj_setState(model, data, np.ascontiguousarray(state, np.float64), FULL_STATE_SPEC)
        mujoco.mj_forward(model, data)
        return self.sim.render()

    def close(self) -> None:
        self.sim.close()


def compose_frame(images, caption: str, caption_chars: int = 0) -> np.ndarray:
    """Cameras side by side ((H, W, 3) uint8 each, same H), upscaled, under a caption bar at
    least `caption_chars` characters wide (so every frame of a video has one size); padded to
    multiples of BLOCK_PX. Returns (H', W', 3) uint8."""
    from PIL import Image, ImageDraw

    tiled = np.concatenate(list(images), axis=1)
    scale = max(1, -(-MIN_HEIGHT_PX // tiled.shape[0]))
    tiled = tiled.repeat(scale, axis=0).repeat(scale, axis=1)
    height = -(-(tiled.shape[0] + BAR_HEIGHT_PX) // BLOCK_PX) * BLOCK_PX
    width = -(-max(tiled.shape[1], 7 * max(len(caption), caption_chars)) // BLOCK_PX) * BLOCK_PX
    frame = np.zeros((height, width, 3), np.uint8)
    frame[BAR_HEIGHT_PX:BAR_HEIGHT_PX + tiled.shape[0], :tiled.shape[1]] = tiled
    canvas = Image.fromarray(frame)
    ImageDraw.Draw(canvas).text((3, 2), caption, fill=(255, 255, 255))
    return np.asarray(canvas)


def render_episode_video(bag_dir, out_path, rate: float = 1.0,
                         progress: Optional[Callable[[int, int], None]] = None) -> Dict[str, Any]:
    """Write the episode in `bag_dir` as an mp4 at 50 * `rate` frames per second.

    Returns {"frames", "stored", "rerendered", "hash_mismatches", "stored_mismatches", "path"}:
    camera images taken from the bag, re-rendered from /sim_state (where none is stored),
    re-rendered frames (all steps) whose sha256 differs from episode.json, and stored images
    whose sha256 differs from episode.json's or whose pixels differ from the re-rendered frame.
    Raises ValueError for a bag that is not a readable episode.
    """
    import imageio.v2 as imageio

    if not rate > 0:
        raise ValueError(f"--rate must be > 0, got {rate}")
    episode = load_episode(bag_dir)
    try:
        rec = read_episode_bag(bag_dir, keep_images=True)
    except BagReadError as exc:
        raise ValueError(f"{bag_dir}: {exc}") from None
    steps = int(episode["episode_length_steps"])
    sim_config = dict(episode["sim_config"], episode_length_steps=steps)
    arm = f"{episode.get('arm')} seed {episode.get('seed')} pose {episode.get('pose_index')}"
    caption_chars = len(f"{arm}  step {steps}/{steps}  reward 4 (max 4)")
    renderer = None
    counts = {"frames": 0, "stored": 0, "rerendered": 0, "hash_mismatches": 0, "stored_mismatches": 0}
    out_path = pathlib.Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio.get_writer(out_path, fps=50.0 * rate, codec="libx264", macro_block_size=1,
                                ffmpeg_log_level="error")
    cams = list(sim_config.get("cameras") or []) or ["top"]
    want = {c: (episode["frame_sha256"].get(c) or []) for c in cams}
    try:
        for k in range(steps + 1):
            stored = {c: rec["images"].get(c, {}).get(k) for c in cams}
            if k not in rec["sim_state"]:
                raise ValueError(f"{bag_dir}: step {k} has no /sim_state to re-render")
            if renderer is None:
                renderer = StateRenderer(sim_config)
            rendered = renderer.render(rec["sim_state"][k])
            for c in cams:
                digest = sha256_hex(rendered[c].tobytes())
                if k < len(want[c]) and want[c][k] and want[c][k] != digest:
                    counts["hash_mismatches"] += 1
                if stored[c] is None:
                    stored[c] = rendered[c]
                    counts["rerendered"] += 1
                    continue
                counts["stored"] += 1
                recorded = want[c][k] if k < len(want[c]) else None
                if rec["frame_sha256"][c][k] != recorded or not np.array_equal(stored[c], rendered[c]):
                    counts["stored_mismatches"] += 1
            reward, max_reward, _ = rec["rewards"].get(k, (0, 0, 0))
            caption = f"{arm}  step {k}/{steps}  reward {reward} (max {max_reward})"
            writer.append_data(compose_frame([stored[c] for c in cams], caption, caption_chars))
            counts["frames"] += 1
            if progress:
                progress(k, steps)
    finally:
        writer.close()
        if renderer is not None:
            renderer.close()
    return dict(counts, path=str(out_path))
