"""``trustnav/TurtleBot-v0``: the TurtleBot3 world with EKF-SLAM behind the gymnasium API.

Book chapter 5 (the world) and chapter 6 (the SLAM and the reward).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from numba import njit

from trustnav_core.slam.ekf import EKFSLAM
from trustnav_core.slam.optimality import d_optimality
from trustnav_core.world.depth import DEPTH_FOV, DEPTH_MAX, DEPTH_WIDTH, DepthStrip
from trustnav_core.world.lidar import N_BEAMS, RANGE_SIGMA, Lidar
from trustnav_core.world.maps import MAPS, Map, make_map
from trustnav_core.world.reward import (BONUSES, ZETA, exploration_bonus, information_gain, reward,
                                        reward_information_gain)
from trustnav_core.world.robot import ACTIONS, DT, RADIUS, Physics
from trustnav_core.world.sensors import (
    LANDMARK_SIGMA_BEARING,
    LANDMARK_SIGMA_RANGE,
    LandmarkDetector,
    odometry_cov,
    true_increment,
)

__all__ = ["TurtleBotEnv", "COLLISION_MARGIN", "INITIAL_POSE_SIGMA", "START_SPLITS", "start_split_mask"]

COLLISION_MARGIN = 0.02  # a collision is clearance < RADIUS + this [m]
INITIAL_POSE_SIGMA = np.array([0.001, 0.001, 0.001])  # σ of the initial pose estimate (x [m], y [m], θ [rad])


# Candidate start positions are dealt round-robin into disjoint splits: of every five consecutive
# candidates (0.5 m apart on the circuit's centre line) three train, one validates, one tests.
START_SPLIT_CYCLE = ("train", "train", "train", "validation", "test")
START_SPLITS = ("all", "train", "validation", "test")


def start_split_mask(n_starts: int, split: str) -> np.ndarray:
    """Boolean mask ``[n_starts]`` of the candidate start positions in ``split`` (:data:`START_SPLITS`)."""
    if split not in START_SPLITS:
        raise ValueError(f"start_split must be one of {START_SPLITS}, got {split!r}")
    if split == "all":
        return np.ones(n_starts, dtype=bool)
    mask = np.array([START_SPLIT_CYCLE[i % len(START_SPLIT_CYCLE)] == split for i in range(n_starts)])
    if not mask.any():
        raise ValueError(f"this map has {n_starts} start positions: too few for a {split!r} split")
    return mask


RESET_OPTIONS = frozenset({"pose", "start_split"})  # what reset(options=...) reads; others are refused


def _finite_at_least(low: float, pairs: bool = False, **values) -> None:
    """``ValueError`` naming the first of ``values`` that is not a finite number >= ``low`` (each a
    pair of them with ``pairs``): NaN noise or an infinite margin would run silently wrong."""
    for name, v in values.items():
        try:
            xs = [float(x) for x in v] if pairs else [float(v)]
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be {'a pair of numbers' if pairs else 'a number'}, got {v!r}") from None
        if (pairs and len(xs) != 2) or not all(np.isfinite(x) and x >= low for x in xs):
            raise ValueError(f"{name} must be {'two ' if pairs else 'a '}finite number{'s' if pairs else ''} >= {low:g}, "
                             f"got {v!r}")


class TurtleBotEnv(gymnasium.Env):
    """A TurtleBot3 Burger in a 2D map, with a LiDAR, odometry, EKF-SLAM and the reward of Eq. 10.

    **Actions** ``Discrete(3)``: 0 forward (0.20 m/s), 1 turn left, 2 turn right (0.05 m/s,
    ±1 rad/s); one step lasts 0.2 s (see :mod:`trustnav_core.world.robot`).

    **Observation** ``Box(0, 1, (n + 3,), float32)``, laid out as

    ========================  ==================================================================
    ``obs[..., :n]``          the n = ``n_beams`` (default 360) LiDAR ranges / 3.5 m, beam i at
                              i·360°/n counter-clockwise from the heading (``observation="lidar"``);
                              or the ``depth_width`` normalised depths of the depth strip, left
                              to right (``observation="depth"``)
    ``obs[..., n:n+3]``       the EKF pose estimate (x̂, ŷ, θ̂): x̂, ŷ normalised by the map's
                              bounds, θ̂ wrapped to [−π, π) and mapped to (θ̂ + π) / 2π; clipped
    ========================  ==================================================================

    A network splits it as ``obs[..., :n]`` (1D-conv trunk) and ``obs[..., n:]`` (pose, joins before
    the dense head). The paper's state (§4.1) is exactly "LiDAR (360° range readings) and robot pose
    estimates, all normalised to [0, 1]".

    **Reward** Eq. 10: −100 on collision (then ``terminated=True``), else 1 (forward) or −0.1
    (turn) plus ``tanh(ζ / f_D(Σ_s))``, with Σ_s the EKF's pose block (``fd_cov="pose"``, default)
    or its full state covariance (``fd_cov="full"``). The pose block is untouched when a landmark
    is first mapped and shrinks when known landmarks are re-observed; the full-state f_D jumps up
    whenever the map grows (two new eigenvalues of about the initialisation variance) and decays
    between joins (book chapter 6, "Which covariance feeds the reward?"). With the default ζ = 0.01
    the bonus is saturated at 1 for this robot (f_D ~ 1e-5); choose ζ of the order of f_D for an
    informative bonus. ``bonus="info_gain"`` replaces tanh(ζ/f_D) by ζ · IG_t, the entropy of the
    SLAM belief the step removed, with unmapped landmarks at a uniform prior over the map's box
    (:mod:`~trustnav_core.world.reward`; beyond the paper, book chapter 7c); ζ is then in reward
    per nat. Episodes are truncated at 1500 steps by the registered ``TimeLimit``.

    **Info** (every step): ``collision`` (bool), ``pose`` (true x, y, θ), ``pose_estimate`` (EKF),
    ``pose_cov`` (3×3), ``f_d``, ``bonus`` (the exploration term of this step's reward; 0 on a
    collision), ``info_gain`` (IG_t [nats]; only with ``bonus="info_gain"``; 0 at reset),
    ``n_landmarks`` (mapped so far), ``nis`` and ``nis_dof`` (the update's normalised innovation
    squared and its dof; 0 and 0 without update), and, indexed by
    landmark id so that their shapes stay fixed (vector envs stack them): ``visible`` (bool ``[L]``,
    seen this step), ``mapped`` (bool ``[L]``) and ``landmark_estimates`` (``[L, 2]``, zero where
    not mapped). ``reset`` adds ``map`` (the true segments, poles and landmarks).

    **Start poses** ``reset(options=...)``: ``{"pose": (x, y, θ)}`` starts there; otherwise a start
    position is drawn from the map's candidates and a heading uniformly. ``{"start_split": s}``
    restricts the candidates to one of the disjoint sets of :data:`START_SPLITS` (``"train"``,
    ``"validation"``, ``"test"``; default ``"all"``): training, model selection and the final
    test then never share a start position (book chapter 7, "Competence").

    Parameters
    ----------
    map : ``"circuit"`` (default), ``"maze"`` or ``"room"`` (random obstacles from the seed).
    n_beams : LiDAR beams (360 is the contract the agents rely on).
    observation : ``"lidar"`` or ``"depth"``; depth_width, depth_fov [rad] configure the strip.
    zeta : ζ of Eq. 10 (default 0.01, the authors' value). fd_cov : ``"pose"`` or ``"full"``.
    bonus : ``"d_opt"`` (Eq. 10, default) or ``"info_gain"`` (ζ · IG_t, chapter 7c).
    lidar_sigma : LiDAR range noise σ [m]. odometry_scale, landmark_sigma : true noise levels
        (σ multiplier of :func:`~trustnav_core.world.sensors.odometry_cov`; (σ_r [m], σ_b [rad])).
    filter_noise_scale : (odometry, landmark) σ multipliers of the noise the *filter assumes*
        relative to the truth; (1, 1) is an honest filter, anything else a mis-specified one (used
        to show that the NEES/NIS checks can fail).
    collision_margin : [m]. render_mode : ``None`` or ``"rgb_array"``. room_obstacles : (boxes,
        poles) for the room map.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / DT))}

    def __init__(
        self,
        map: str = "circuit",  # noqa: A002  (the issue's public name)
        n_beams: int = N_BEAMS,
        observation: str = "lidar",
        depth_width: int = DEPTH_WIDTH,
        depth_fov: float = DEPTH_FOV,
        zeta: float = ZETA,
        fd_cov: str = "pose",
        bonus: str = "d_opt",
        lidar_sigma: float = RANGE_SIGMA,
        odometry_scale: float = 1.0,
        landmark_sigma: tuple[float, float] = (LANDMARK_SIGMA_RANGE, LANDMARK_SIGMA_BEARING),
        filter_noise_scale: tuple[float, float] = (1.0, 1.0),
        collision_margin: float = COLLISION_MARGIN,
        render_mode: str | None = None,
        room_obstacles: tuple[int, int] = (4, 5),
    ) -> None:
        if map not in MAPS:
            raise ValueError(f"unknown map {map!r}; choose one of {sorted(MAPS)}")
        if observation not in ("lidar", "depth"):
            raise ValueError(f"observation must be 'lidar' or 'depth', got {observation!r}")
        if fd_cov not in ("pose", "full"):
            raise ValueError(f"fd_cov must be 'pose' or 'full', got {fd_cov!r}")
        if bonus not in BONUSES:
            raise ValueError(f"bonus must be one of {BONUSES}, got {bonus!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        _finite_at_least(0.0, zeta=zeta, odometry_scale=odometry_scale, collision_margin=collision_margin,
                         lidar_sigma=lidar_sigma)
        _finite_at_least(0.0, landmark_sigma=landmark_sigma, filter_noise_scale=filter_noise_scale, pairs=True)
        if (len(tuple(room_obstacles)) != 2 or any(isinstance(n, bool) or not float(n).is_integer() or n < 0
                                                   for n in room_obstacles)):
            raise ValueError(f"room_obstacles must be two non-negative ints (boxes, poles), got {room_obstacles!r}")
        self.map_name = map
        self.observation = observation
        self.zeta = float(zeta)
        self.fd_cov = fd_cov
        self.bonus = bonus
        self.collision_margin = float(collision_margin)
        self.odometry_scale = float(odometry_scale)
        self.landmark_sigma = (float(landmark_sigma[0]), float(landmark_sigma[1]))
        self.filter_noise_scale = (float(filter_noise_scale[0]), float(filter_noise_scale[1]))
        self.room_obstacles = tuple(int(n) for n in room_obstacles)
        self.render_mode = render_mode
        self.lidar = Lidar(n_beams=n_beams, sigma=lidar_sigma)
        self.depth = DepthStrip(width=depth_width, fov=depth_fov) if observation == "depth" else None
        n = self.lidar.n_beams if observation == "lidar" else self.depth.width
        self.n_ranges = n
        self.action_space = spaces.Discrete(3)
        self.observation_space = spaces.Box(0.0, 1.0, shape=(n + 3,), dtype=np.float32)
        # Odometry covariances per action: the truth draws with these, the filter assumes a scaled copy.
        self._actions = [(float(v), float(w)) for v, w in ACTIONS]
        self._odom_cov = [odometry_cov(v, w, DT, self.odometry_scale) for v, w in ACTIONS]
        # odometry_cov is diagonal (independent components): the noise is σ_i · N(0, 1) per component
        self._odom_sigma = [np.sqrt(np.diag(m)).tolist() for m in self._odom_cov]
        self._odom_cov_filter = [m * self.filter_noise_scale[0] ** 2 for m in self._odom_cov]
        self.map: Map | None = None
        self._static_map: Map | None = None
        self.physics: Physics | None = None
        self.slam: EKFSLAM | None = None
        self._trajectory: list[np.ndarray] = []
        self._estimates: list[np.ndarray] = []
        self._last_ranges: np.ndarray | None = None

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        if self.map_name == "room":  # a new room from the episode's seed
            self.map = MAPS["room"](rng, *self.room_obstacles)
        else:
            if self._static_map is None:
                self._static_map = make_map(self.map_name, rng)
            self.map = self._static_map
        m = self.map
        self.scene = m.scene()
        self.detector = LandmarkDetector(m.landmarks, m.landmark_slack, *self.landmark_sigma)
        self._rays = np.empty((2, self.lidar.n_beams + len(m.landmarks)))  # reused by every LiDAR step's cast
        options = options or {}
        unknown = sorted(set(options) - RESET_OPTIONS)
        if unknown:
            raise ValueError(f"reset(options=...): unknown option(s) {unknown}; this env reads {sorted(RESET_OPTIONS)}")
        if "pose" in options:
            pose = np.asarray(options["pose"], dtype=np.float64).reshape(3)
            if self.scene.clearance(pose[:2]) <= RADIUS + self.collision_margin:
                raise ValueError(f"start pose {pose.tolist()} is inside or touching an obstacle")
        else:
            starts = m.starts[start_split_mask(len(m.starts), options.get("start_split", "all"))]
            start = starts[rng.integers(len(starts))]
            pose = np.array([start[0], start[1], rng.uniform(-np.pi, np.pi)])
        self.physics = Physics(m.segments, m.poles, pose)
        self._clear_lb = self.scene.clearance(pose[:2])
        estimate = pose + INITIAL_POSE_SIGMA * rng.standard_normal(3)
        obs_cov = self.detector.cov * self.filter_noise_scale[1] ** 2
        self.slam = EKFSLAM(estimate, np.diag(INITIAL_POSE_SIGMA**2), obs_cov)
        ranges, ids, z = self._sense(pose)
        self.slam.add_landmarks(ids, z)
        xmin, ymin, xmax, ymax = m.bounds
        # log det of a landmark's prior: uniform over the map's box, variance side²/12 per axis
        self._prior_logdet = math.log((xmax - xmin) ** 2 / 12.0) + math.log((ymax - ymin) ** 2 / 12.0)
        self._logdet = self._log_det() if self.bonus == "info_gain" else math.nan
        self._visible = ids
        self._mapped_ids = np.zeros(0, dtype=np.intp)
        self._steps = 0
        self._trajectory = [pose.copy()]
        self._estimates = [self.slam.pose]
        obs = self._observation(ranges)
        info = self._info(pose, collision=False, f_d=self._f_d(), bonus=0.0, info_gain=0.0)
        info["map"] = {
            "name": m.name,
            "segments": m.segments.copy(),
            "poles": m.poles.copy(),
            "landmarks": m.landmarks.copy(),
            "bounds": np.array(m.bounds),
        }
        return obs, info

    def step(self, action):
        if self.physics is None:
            raise RuntimeError("TurtleBotEnv.step() called before reset(): call reset() first (gymnasium API)")
        a = self._check_action(action)
        rng = self.np_random
        v, w = self._actions[a]
        physics = self.physics
        pose0 = self._trajectory[-1]  # where the last step (or reset) left the body: physics.pose, already read
        physics.step(v, w)
        pose = physics.pose
        noise = [sd * e for sd, e in zip(self._odom_sigma[a], rng.standard_normal(3).tolist())]
        delta = true_increment(pose0, pose, noise)
        # Clearance is 1-Lipschitz in position: it drops by at most the distance moved, so the
        # exact point-to-wall distances are needed only once this lower bound nears the margin.
        x0, y0, _ = pose0.tolist()
        x, y, _ = pose.tolist()
        self._clear_lb -= math.hypot(x - x0, y - y0)
        limit = RADIUS + self.collision_margin
        if self._clear_lb < limit:
            self._clear_lb = self.scene.clearance(pose[:2])
        collision = bool(self._clear_lb < limit)
        ranges, ids, z = self._sense(pose)
        n_before = self.slam.n_landmarks
        # the env's readings are finite by construction (its noise levels are checked when it is made)
        self.slam.step(delta, self._odom_cov_filter[a], ids, z, validate=False)
        obs = self._observation(ranges)  # after the update: the obs carries this step's estimate
        self._visible = ids
        self._steps += 1
        self._trajectory.append(pose)
        self._estimates.append(self.slam.x[:3, 0].copy())
        f_d = self._f_d()
        ig = math.nan
        if self.bonus == "info_gain":
            logdet, before = self._log_det(f_d if self.fd_cov == "full" else None), self._logdet
            self._logdet = logdet
            ig = information_gain(before, logdet, self.slam.n_landmarks - n_before, self._prior_logdet)
            r = reward_information_gain(collision, a, ig, self.zeta)
            bonus = 0.0 if collision else self.zeta * ig
        else:
            r = reward(collision, a, f_d, self.zeta)
            bonus = 0.0 if collision else exploration_bonus(f_d, self.zeta)
        return obs, r, collision, False, self._info(pose, collision, f_d, bonus, ig)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; create the env with render_mode='rgb_array'")
            return None
        from trustnav_core.world.render import render_frame

        return render_frame(self)

    # ------------------------------------------------------------------ helpers
    def _check_action(self, action) -> int:
        if type(action) is int and 0 <= action <= 2:  # the common case, decided without the checks below
            return action
        if isinstance(action, (bool, np.bool_)):
            raise TypeError(f"action must be an integer 0, 1 or 2, got the bool {action!r}")
        if isinstance(action, np.ndarray):
            if action.shape != () or not np.issubdtype(action.dtype, np.integer):
                raise TypeError(f"action must be a scalar integer 0, 1 or 2, got an array {action.dtype} {action.shape}")
            action = action.item()
        if not isinstance(action, (int, np.integer)):
            raise TypeError(f"action must be an integer 0 (forward), 1 (left) or 2 (right), got {type(action).__name__} {action!r}")
        if not 0 <= int(action) <= 2:
            raise ValueError(f"action must be 0 (forward), 1 (left) or 2 (right), got {int(action)}")
        return int(action)

    def _sense(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sensor sweep from the true ``pose``: the range reading (LiDAR or depth strip) and the
        landmark readings ``(ids, z)``. The landmarks' line-of-sight rays ride along in the LiDAR's
        cast (one numpy pass instead of two). Noise is drawn in a fixed order: ranges, then landmarks."""
        rng = self.np_random
        if self.depth is None:
            lidar = self.lidar
            n = lidar.n_beams
            rays = self._rays  # [2, n + L]: the beams, then the landmark candidates' directions
            cand, dx, dy, dist = self.detector.candidates(pose, rays[:, n:])
            lidar.directions(pose[2], out=rays[:, :n])
            hit = self.scene.cast(pose[:2], rays[:, : n + len(cand)].T)
            ranges = lidar.add_noise(hit[:n], rng)  # beyond range_max: no return, reads range_max
            ids, z = self.detector.select(cand, dx, dy, dist, hit[n:], pose, rng)
        else:  # the strip casts its own rays: the landmarks' lines of sight get a cast of their own
            ranges = self.depth.depths(self.scene, pose, rng)
            ids, z = self.detector.read(self.scene, pose, rng)
        self._last_ranges = ranges
        return ranges, ids, z

    def _observation(self, ranges: np.ndarray) -> np.ndarray:
        """``obs`` = (ranges / max range, normalised EKF pose estimate), float32 ``[n + 3]``."""
        obs = np.empty(self.n_ranges + 3, dtype=np.float32)
        scale = self.lidar.range_max if self.depth is None else DEPTH_MAX
        _fill_observation(ranges, scale, self.slam.x, *self.map.bounds, obs)
        return obs

    def _f_d(self) -> float:
        return d_optimality(self.slam.covariance(self.fd_cov))

    def belief_entropy(self) -> float:
        """½ log det Σ̃ [nats] of the SLAM belief over the pose and *every* landmark of the map — the
        EKF's Σ_s for the mapped ones, the uniform prior over the map's box for the others — up to the
        constant ½ (3 + 2L) log 2πe: H_{t−1} − H_t is the IG_t of ``bonus="info_gain"`` (chapter 7c)."""
        unmapped = len(self.map.landmarks) - self.slam.n_landmarks
        return 0.5 * (self._log_det() + unmapped * self._prior_logdet)

    def _log_det(self, f_d_full: float | None = None) -> float:
        """log det Σ_s of the full EKF covariance, as d · log f_D(Σ_s) (Eq. 1: f_D = det^{1/d});
        ``f_d_full``: that f_D when the step has already computed it (``fd_cov="full"``)."""
        P = self.slam.P
        return P.shape[0] * math.log(d_optimality(P) if f_d_full is None else f_d_full)

    def _info(self, pose: np.ndarray, collision: bool, f_d: float, bonus: float, info_gain: float) -> dict[str, Any]:
        slam = self.slam
        n_lm = len(self.map.landmarks)
        visible = np.zeros(n_lm, dtype=bool)
        mapped = np.zeros(n_lm, dtype=bool)
        estimates = np.zeros((n_lm, 2))
        if len(self._mapped_ids) != slam.n_landmarks:  # the map grew: refresh the id array
            self._mapped_ids = np.array(slam.landmark_ids, dtype=np.intp)
        est, true = np.empty(3), np.empty(3)
        _fill_info(self._visible, self._mapped_ids, slam.x, pose, visible, mapped, estimates, est, true)
        out = {
            "collision": collision,
            "pose": true,
            "pose_estimate": est,
            "pose_cov": slam.P[:3, :3].copy(),
            "f_d": f_d,
            "bonus": bonus,
            "n_landmarks": slam.n_landmarks,
            "nis": slam.nis,
            "nis_dof": slam.nis_dof,
            "visible": visible,
            "mapped": mapped,
            "landmark_estimates": estimates,
        }
        if self.bonus == "info_gain":
            out["info_gain"] = info_gain
        return out


# A step's observation is 363 numbers; numpy's float64 → float32 division into a slice and the
# scalar pose writes cost some 3 µs of call overhead, the loop below a fraction of that. It does the
# same IEEE operations as the expressions in its docstring (the division in float64, then rounding
# to float32), so the observation is the same to the last bit.


@njit(cache=True)
def _fill_observation(ranges, scale, x, xmin, ymin, xmax, ymax, out):
    """Writes the observation into ``out`` float32 ``[n + 3]``: ``ranges [n] / scale``, then the
    pose estimate ``x[:3, 0]`` (x̂, ŷ, θ̂) as ``clip((x̂ − xmin) / (xmax − xmin), 0, 1)``, the same
    for ŷ, and ``((θ̂ + π) mod 2π) / 2π``. Ranges are in [0, 1] by construction; only the pose
    estimate can leave its box, so only it is clipped."""
    n = ranges.shape[0]
    for i in range(n):
        out[i] = ranges[i] / scale
    u = (x[0, 0] - xmin) / (xmax - xmin)
    v = (x[1, 0] - ymin) / (ymax - ymin)
    out[n] = 1.0 if u > 1.0 else (0.0 if u < 0.0 else u)  # min(max(u, 0), 1), NaN passing through
    out[n + 1] = 1.0 if v > 1.0 else (0.0 if v < 0.0 else v)
    out[n + 2] = ((x[2, 0] + math.pi) % (2 * math.pi)) / (2 * math.pi)


# The info's arrays are a dozen small numpy calls (scatters by landmark id above all) that cost
# about 3 µs a step; this loop writes the same values.


@njit(cache=True)
def _fill_info(visible_ids, mapped_ids, x, pose, visible, mapped, estimates, est, true):
    """Writes the info arrays in place: ``visible[visible_ids] = True``, ``mapped[mapped_ids] =
    True``, ``estimates[mapped_ids[j]] = x[3 + 2j : 5 + 2j, 0]`` (the EKF state ``x`` ``[d, 1]``
    holds the mapped landmarks in the order of ``mapped_ids``), and the EKF and true poses ``est``,
    ``true`` ``[3]`` from ``x[:3, 0]`` and ``pose`` with θ wrapped to [−π, π) as ``(θ + π) mod 2π − π``."""
    for i in visible_ids:
        visible[i] = True
    for j in range(mapped_ids.shape[0]):
        mapped[mapped_ids[j]] = True
        estimates[mapped_ids[j], 0] = x[3 + 2 * j, 0]
        estimates[mapped_ids[j], 1] = x[4 + 2 * j, 0]
    est[0], est[1] = x[0, 0], x[1, 0]
    est[2] = (x[2, 0] + math.pi) % (2 * math.pi) - math.pi
    true[0], true[1] = pose[0], pose[1]
    true[2] = (pose[2] + math.pi) % (2 * math.pi) - math.pi
