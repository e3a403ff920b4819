"""The geometry helpers' fast paths give numpy's own bits (they sit on the engines' per-step
reads, so a changed bit would change every trajectory)."""

import numpy as np

from resbench.tasks.geometry import cross3, quat_mul, quat_normalize, quat_to_matrix


def test_cross3_is_np_cross_bit_for_bit():
    g = np.random.default_rng(0)
    for _ in range(2000):
        a, b = g.normal(size=(2, 3)) * 10.0 ** g.integers(-6, 6, size=(2, 1))
        assert np.array_equal(cross3(a, b), np.cross(a, b))
    assert np.array_equal(cross3([1, 0, 0], (0, 1, 0)), [0.0, 0.0, 1.0])


def test_quaternion_helpers_match_their_numpy_formulas():
    g = np.random.default_rng(1)
    for _ in range(500):
        q = g.normal(size=4)
        n = np.linalg.norm(q)
        want = q / n
        assert np.array_equal(quat_normalize(q), -want if want[0] < 0 else want)
        w, x, y, z = (np.float64(v) for v in q)       # numpy scalars: the reference form
        m = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        assert np.array_equal(quat_to_matrix(q), m)
        r = g.normal(size=4)
        aw, ax, ay, az = (np.float64(v) for v in q)
        bw, bx, by, bz = (np.float64(v) for v in r)
        assert np.array_equal(quat_mul(q, r), [aw * bw - ax * bx - ay * by - az * bz,
                                               aw * bx + ax * bw + ay * bz - az * by,
                                               aw * by - ax * bz + ay * bw + az * bx,
                                               aw * bz + ax * by - ay * bx + az * bw])
    # float32 input keeps float32 arithmetic, as before
    q32 = np.array([0.9, 0.1, -0.3, 0.2], np.float32)
    w, x, y, z = q32
    assert quat_to_matrix(q32)[0, 1] == 2 * (x * y - w * z)
