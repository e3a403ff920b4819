"""Cameras that follow what a task is about: ``Camera.framing`` keeps points in view, and the
hand tasks name the points (palm and object) their videos follow."""

from __future__ import annotations

import numpy as np
import pytest

from resbench.tasks.env import TaskEnv
from resbench.tasks.sim.base import Camera


def project(cam: Camera, p: np.ndarray) -> tuple[float, float, float]:
    """Normalised image coordinates (x, y in [-1, 1] inside the frame) and depth of ``p``."""
    eye, target = np.asarray(cam.eye), np.asarray(cam.target)
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, cam.up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    v = p - eye
    z = v @ f
    tan_v = np.tan(np.radians(cam.fov_deg) / 2)
    tan_h = tan_v * cam.width / cam.height
    return (v @ r) / (z * tan_h), (v @ u) / (z * tan_v), z


@pytest.mark.parametrize("width,height", [(640, 480), (240, 320)])
def test_framing_keeps_every_point_in_view(width, height):
    g = np.random.default_rng(0)
    cam = Camera("c", eye=(2.0, -1.5, 1.2), target=(0.0, 0.0, 0.0), width=width, height=height,
                 fov_deg=50.0)
    for _ in range(50):
        pts = g.normal([0.4, 0.1, 0.2], 0.08, size=(int(g.integers(1, 5)), 3))
        framed = cam.framing(pts)
        for p in pts:
            x, y, z = project(framed, p)
            assert z > 0 and abs(x) <= 1 and abs(y) <= 1
        # the same viewing direction, closer than the camera stood
        d0 = np.subtract(cam.eye, cam.target)
        d1 = np.subtract(framed.eye, framed.target)
        assert np.allclose(d0 / np.linalg.norm(d0), d1 / np.linalg.norm(d1))
        assert np.linalg.norm(d1) <= np.linalg.norm(d0) + 1e-12
        np.testing.assert_allclose(framed.target, pts.mean(axis=0))


def test_points_far_apart_keep_the_camera_where_it_stands():
    cam = Camera("c", eye=(1.0, 0.0, 0.0), target=(0.0, 0.0, 0.0))
    framed = cam.framing([[0.0, -5.0, 0.0], [0.0, 5.0, 0.0]])
    assert np.linalg.norm(np.subtract(framed.eye, framed.target)) == pytest.approx(1.0)


@pytest.mark.parametrize("task", ["write-on-paper-v1", "trigger-lever-v1", "test-tube-rack-v1"])
def test_hand_tasks_follow_the_palm_and_their_object(task):
    env = TaskEnv(task, "pybullet")
    try:
        env.reset(seed=3)
        pts = env.task.camera_focus(env.engine)
        palm = env.task.wrist_position(env.engine)
    finally:
        env.close()
    assert len(pts) >= 2 and np.allclose(pts[0], palm)
    assert all(np.isfinite(p).all() and np.shape(p) == (3,) for p in pts)
    # the object is not the palm: the frame holds both
    assert min(np.linalg.norm(p - palm) for p in pts[1:]) > 0.01
