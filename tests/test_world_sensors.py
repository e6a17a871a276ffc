"""Physics, ray casts, LiDAR, odometry and the landmark detector."""

from __future__ import annotations

import numpy as np
import pytest

from trustnav_core.checks import CheckResult
from trustnav_core.slam.models import observe, unicycle_increment
from trustnav_core.world.env import TurtleBotEnv
from trustnav_core.world.geometry import Scene, cast_pymunk
from trustnav_core.world.lidar import RANGE_MAX, RANGE_MIN, Lidar
from trustnav_core.world.maps import MAPS, make_map
from trustnav_core.world.robot import ACTIONS, DT, RADIUS, Physics
from trustnav_core.world.sensors import LandmarkDetector, odometry_cov, true_increment


@pytest.mark.parametrize("name", sorted(MAPS))
def test_numpy_cast_agrees_with_pymunk_segment_queries(name):
    env = TurtleBotEnv(map=name)
    n_hits = 0
    for seed in range(8):
        env.reset(seed=seed)
        pose = env.physics.pose
        dirs = env.lidar.directions(pose[2]).copy()
        ours = env.scene.cast(pose[:2], dirs, RANGE_MAX)
        theirs = cast_pymunk(env.physics.space, pose[:2], dirs, RANGE_MAX, env.physics.ray_filter)
        np.testing.assert_array_equal(np.isfinite(ours), np.isfinite(theirs))
        hit = np.isfinite(ours)
        np.testing.assert_allclose(ours[hit], theirs[hit], atol=1e-9, rtol=0)
        n_hits += hit.sum()
    assert n_hits > 1000


def test_rays_start_at_the_centre_and_ignore_the_robot():
    import pymunk

    m = make_map("circuit", None)
    ph = Physics(m.segments, m.poles, np.array([2.0, 0.0, 0.0]))
    d = np.array([[0.0, -1.0]])  # straight at the wall y = -0.5
    mine = cast_pymunk(ph.space, [2.0, 0.0], d, RANGE_MAX, ph.ray_filter)
    unfiltered = cast_pymunk(ph.space, [2.0, 0.0], d, RANGE_MAX, pymunk.ShapeFilter())
    assert mine[0] == pytest.approx(0.5) and unfiltered[0] < RADIUS + 1e-9  # the filter is what skips the body
    assert m.scene().cast(np.array([2.0, 0.0]), d)[0] == pytest.approx(0.5)


def test_cast_handles_poles_parallel_rays_and_misses():
    scene = Scene(np.array([[[1.0, -1.0], [1.0, 1.0]], [[0.0, 2.0], [3.0, 2.0]]]), np.array([[-2.0, 0.0, 0.5]]))
    d = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    r = scene.cast(np.zeros(2), d)
    np.testing.assert_allclose(r, [1.0, 1.5, np.inf, 2.0])  # wall, pole surface, miss, a wall's end point
    inside = scene.cast(np.array([-2.0, 0.1]), np.array([[1.0, 0.0]]))
    assert inside[0] == pytest.approx(3.0)  # a sensor inside a pole does not see it
    assert scene.clearance(np.zeros(2)) == pytest.approx(1.0)
    assert scene.cast(np.zeros(2), d, max_range=1.2)[1] == np.inf


def test_lidar_noise_is_unbiased_with_sigma_one_centimetre():
    m = make_map("circuit", None)
    scene, lidar = m.scene(), Lidar()
    pose = np.array([2.0, 0.1, 0.3])
    true = lidar.true_ranges(scene, pose)
    inside = np.isfinite(true) & (true > RANGE_MIN + 0.05) & (true < RANGE_MAX - 0.05)
    rng = np.random.default_rng(0)
    res = np.concatenate([(lidar.scan(scene, pose, rng) - true)[inside] for _ in range(200)])
    n = res.size
    mean_check = CheckResult("lidar noise mean", 0.0, res.mean(), res.std(ddof=1) / np.sqrt(n))
    var_se = np.std(res**2, ddof=1) / np.sqrt(n)
    var_check = CheckResult("lidar noise variance", 0.01**2, np.mean(res**2), var_se)
    assert mean_check.passed and var_check.passed
    assert not CheckResult("wrong sigma", 0.02**2, np.mean(res**2), var_se).passed
    scan = lidar.scan(scene, pose, rng)
    assert scan.min() >= RANGE_MIN and scan.max() <= RANGE_MAX
    assert np.all(scan[~np.isfinite(true)] == RANGE_MAX)  # no return reads the maximum exactly


def test_robot_cannot_tunnel_through_a_thin_wall():
    wall = np.array([[[1.0, -1.0], [1.0, 1.0]]])
    ph = Physics(wall, np.zeros((0, 3)), np.array([0.5, 0.0, 0.0]))
    for _ in range(200):  # keep pushing at full speed for 40 s
        ph.step(ACTIONS[0][0], 0.0)
        assert ph.pose[0] < 1.0 - RADIUS + 5e-3  # a few mm of contact softness, never through


def test_steady_drive_follows_the_unicycle_arc():
    ph = Physics(np.zeros((0, 2, 2)), np.zeros((0, 3)), np.array([0.0, 0.0, 0.4]))
    for a in (0, 1, 2):
        v, w = ACTIONS[a]
        ph.step(v, w)  # one step to settle the one-substep actuation lag
        p0 = ph.pose
        ph.step(v, w)
        np.testing.assert_allclose(true_increment(p0, ph.pose), unicycle_increment(v, w, DT), atol=1e-12)


def test_odometry_covariance_grows_with_motion():
    still = odometry_cov(0.0, 0.0, DT)
    fwd = odometry_cov(*ACTIONS[0], DT)
    turn = odometry_cov(*ACTIONS[1], DT)
    assert np.all(np.diag(fwd) >= np.diag(still)) and turn[2, 2] > still[2, 2]
    np.testing.assert_allclose(odometry_cov(*ACTIONS[0], DT, scale=2.0), 4 * fwd)


def test_landmark_detector_respects_occlusion_and_range():
    scene = Scene(np.array([[[1.0, -0.5], [1.0, 0.5]]]))
    lms = np.array([[2.0, 0.0], [0.0, 2.0], [0.05, 0.0], [0.0, 5.0], [1.0, 0.5]])
    det = LandmarkDetector(lms, np.full(5, 0.01))
    pose = np.array([0.0, 0.0, 0.3])
    ids, z = det.read(scene, pose, None)
    # 0 behind the wall, 2 closer than 0.12 m, 3 beyond 3.5 m; 4 is the wall's own end point (visible).
    assert ids.tolist() == [1, 4]
    np.testing.assert_allclose(z, observe(pose, lms[ids]), atol=1e-12)


def test_the_networks_and_the_sensor_agree_on_the_scan():
    """The moment library's §4.1 shapes (which cannot import the world) and the LiDAR that produces
    the scan describe the same sensor: one beam per degree, and the range the networks normalise by."""
    from trustnav_core.agents import networks
    from trustnav_core.moments import architectures
    from trustnav_core.world import lidar

    assert architectures.N_BEAMS == lidar.N_BEAMS == networks.N_BEAMS
    assert networks.RANGE_MAX == lidar.RANGE_MAX


def test_lidar_reading_is_the_clipped_noisy_range_and_range_max_beyond_range():
    # The compiled reading against the array expression it replaced, bit for bit: no return and
    # hits beyond range_max read range_max exactly; the rest is clip(r + σ·noise, range_min, range_max).
    lidar = Lidar(n_beams=8)
    r = np.array([0.05, 0.12, 1.0, 2.5, 3.4999, 3.5, 3.6, np.inf])
    noise = np.random.default_rng(7).standard_normal(8)
    expected = np.where(r > RANGE_MAX, RANGE_MAX, np.clip(r + noise * lidar.sigma, RANGE_MIN, RANGE_MAX))
    got = lidar.add_noise(r.copy(), np.random.default_rng(7))
    np.testing.assert_array_equal(got, expected)
    assert got[-2:].tolist() == [RANGE_MAX, RANGE_MAX] and got[0] == RANGE_MIN
    np.testing.assert_array_equal(lidar.add_noise(r.copy(), None), np.clip(r, RANGE_MIN, RANGE_MAX))


def test_landmark_candidates_and_their_ray_directions():
    rng = np.random.default_rng(3)
    lms = rng.uniform(-5, 5, size=(30, 2))
    det = LandmarkDetector(lms, np.full(30, 0.01))
    pose = np.array([0.3, -0.2, 1.0])
    d = lms - pose[:2]
    dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    want = np.flatnonzero((dist >= RANGE_MIN) & (dist <= RANGE_MAX))
    directions = np.full((2, 30), 7.0)
    ids, dx, dy, got_dist = det.candidates(pose, directions)
    k = len(ids)
    assert 0 < k < 30 and ids.tolist() == want.tolist()
    np.testing.assert_array_equal(np.stack([dx, dy, got_dist]), np.stack([d[want, 0], d[want, 1], dist[want]]))
    np.testing.assert_array_equal(directions[:, :k], np.stack([dx / got_dist, dy / got_dist]))
    assert (directions[:, k:] == 7.0).all()  # only the first k columns are written
    assert [a.tolist() for a in det.candidates(pose)] == [a.tolist() for a in (ids, dx, dy, got_dist)]


def test_odometry_noise_is_added_in_the_robot_frame():
    p0, p1 = np.array([1.0, 2.0, 0.7]), np.array([1.03, 2.02, 0.75])
    noise = (1e-3, -2e-3, 5e-4)
    assert true_increment(p0, p1, noise).tolist() == (true_increment(p0, p1) + np.array(noise)).tolist()
