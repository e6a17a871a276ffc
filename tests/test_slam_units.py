"""The EKF-SLAM models of book chapter 6 on hand-computed geometry: values, not only the Jacobians'
consistency with finite differences (a constant offset passes those)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trustnav_core.slam.models import (inverse_observe, motion, observe, observe_jacobians, observe_stacked,
                                       unicycle_increment, wrap_angle)


def test_wrap_angle_maps_onto_minus_pi_to_pi():
    a = np.array([0.0, 3.0, 3 * math.pi / 2, -3 * math.pi / 2, 2 * math.pi + 0.25, -math.pi])
    np.testing.assert_allclose(wrap_angle(a), [0.0, 3.0, -math.pi / 2, math.pi / 2, 0.25, -math.pi], atol=1e-12)
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)  # [−π, π): π itself wraps to −π


def test_unicycle_increment_is_the_chord_of_the_arc():
    np.testing.assert_allclose(unicycle_increment(0.2, 0.0, 0.5), [0.1, 0.0, 0.0], atol=1e-15)
    v, w, dt = 0.3, 1.2, 0.4  # turning: the end point of the arc of radius v/ω through Δθ = ω dt
    rad, dth = v / w, w * dt
    np.testing.assert_allclose(unicycle_increment(v, w, dt), [rad * math.sin(dth), rad * (1 - math.cos(dth)), dth],
                               atol=1e-14)


def test_motion_composes_the_increment_in_the_robot_frame():
    pose = np.array([1.0, 2.0, math.pi / 2])  # facing +y: forward is +y, left is −x
    np.testing.assert_allclose(motion(pose, np.array([0.5, 0.1, 0.2])), [1.0 - 0.1, 2.5, math.pi / 2 + 0.2],
                               atol=1e-15)
    np.testing.assert_allclose(motion([0.0, 0.0, 0.0], [0.5, 0.1, -0.3]), [0.5, 0.1, -0.3])  # lists are poses too


def test_observe_reads_range_and_relative_bearing_and_inverts():
    pose = np.array([1.0, 1.0, math.pi / 4])
    marks = np.array([[2.0, 2.0], [1.0, 3.0], [-1.0, 1.0]])
    z = observe(pose, marks)
    np.testing.assert_allclose(z, [[math.sqrt(2), 0.0], [2.0, math.pi / 4], [2.0, 3 * math.pi / 4]], atol=1e-12)
    np.testing.assert_allclose(inverse_observe(pose, z), marks, atol=1e-12)
    behind = observe(np.array([0.0, 0.0, math.pi - 0.1]), np.array([[1.0, -0.2]]))[0, 1]
    assert -math.pi <= behind < math.pi and behind == pytest.approx(math.atan2(-0.2, 1.0) - math.pi + 0.1 + 2 * math.pi)


def test_stacked_readings_are_the_rows_of_observe_and_its_jacobians():
    pose = np.array([0.3, -0.2, 0.4])
    marks = np.array([[1.0, 0.5], [-0.5, 2.0]])
    state = np.concatenate([pose, np.array([9.0, 9.0]), marks.ravel()])  # entries 3, 4: a landmark not read
    hx, H = observe_stacked(state, np.array([5, 7]))
    z = observe(pose, marks)
    np.testing.assert_allclose(hx[0::2], z[:, 0], atol=1e-14)
    np.testing.assert_allclose(wrap_angle(hx[1::2]), z[:, 1], atol=1e-14)
    Hx, Hm = observe_jacobians(pose, marks)
    expected = np.zeros((4, 9))
    for j, slot in enumerate((5, 7)):
        expected[2 * j:2 * j + 2, :3] = Hx[j]
        expected[2 * j:2 * j + 2, slot:slot + 2] = Hm[j]
    np.testing.assert_allclose(H, expected, atol=1e-14)
    hx_list, _ = observe_stacked(state, [5])  # slots as a list
    np.testing.assert_allclose(hx_list, hx[:2])


def test_motion_jacobians_written_into_reused_buffers_equal_fresh_ones():
    """The filter's in-place predict (``out=``: identity buffers rewritten every step) gives the same
    F and G as fresh arrays, step after step: every pose-dependent entry is rewritten."""
    from trustnav_core.slam.models import motion_jacobians

    buffers = (np.eye(3), np.eye(3))
    for pose, delta in ((np.array([0.0, 0.0, 0.3]), np.array([0.1, 0.02, 0.1])),
                        (np.array([1.0, -1.0, 2.5]), np.array([0.05, -0.01, -0.2]))):
        F, G = motion_jacobians(pose, delta, out=buffers)
        F0, G0 = motion_jacobians(pose, delta)
        assert F is buffers[0] and G is buffers[1]
        np.testing.assert_array_equal(F, F0)
        np.testing.assert_array_equal(G, G0)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        np.testing.assert_allclose(G, [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)


def test_ekf_residual_wraps_bearings_exactly_as_wrap_angle_does():
    """The update's in-place residual: ranges subtracted, bearings (odd entries) wrapped to [−π, π)
    by the same arithmetic as ``wrap_angle`` — bit for bit (a rewrite such as (b − π) mod 2π − π is
    equal in exact arithmetic but not in floating point)."""
    from trustnav_core.slam.ekf import _residual

    rng = np.random.default_rng(3)
    z = rng.uniform(-7.0, 7.0, (400, 1))
    hx = rng.uniform(-7.0, 7.0, (400, 1))
    y = _residual(z.copy(), hx)
    np.testing.assert_array_equal(y[0::2], z[0::2] - hx[0::2])
    np.testing.assert_array_equal(y[1::2], wrap_angle(z[1::2] - hx[1::2]))
    assert np.all((-math.pi <= y[1::2]) & (y[1::2] < math.pi))
