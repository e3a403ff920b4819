"""MP4 of one episode (OpenCV), from an env created with ``render_mode="rgb_array"``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def record_episode(env, policy, seed: int, path: Path, fps: int = 10) -> int:
    """Run ``policy(obs, step)`` for one episode, writing a frame per policy step to ``path``.

    The file is written next to its final name and renamed when complete. Returns the number of
    frames. Raises ``RenderUnavailable`` (from the engine) when the engine cannot render.
    """
    import cv2
    obs, _ = env.reset(seed=seed)
    frame = env.render()
    h, w = frame.shape[:2]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.mp4")
    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write MP4 to {tmp}")
    n, step, done = 0, 0, False
    try:
        writer.write(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2BGR))
        n += 1
        while not done:
            obs, _, terminated, truncated, _ = env.step(policy(obs, step))
            step += 1
            done = terminated or truncated
            writer.write(cv2.cvtColor(np.ascontiguousarray(env.render()), cv2.COLOR_RGB2BGR))
            n += 1
    finally:
        writer.release()
    os.replace(tmp, path)
    return n
