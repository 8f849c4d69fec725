"""The driving environment: a SUMO ring road with an externally simulated ego (gymnasium API)."""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from latent_mpc.config import (REASONS, ConfigError, EnvConfig, make_config,  # noqa: F401 (REASONS: re-exported)
                               participant_types)
from latent_mpc.sim.geometry import (box_corners, boxes_overlap, footprint_lateral_extent, headway_intrusion,
                                     to_frenet, to_frenet_point, to_global)
from latent_mpc.sim.lidar import Lidar, range_rate
from latent_mpc.sim.network import check_road, preflight, read_road, road_net
from latent_mpc.sim.sumo import EGO_ID, EGO_TYPE, SumoError, SumoSim, write_routes
from latent_mpc.sim.traffic import TrafficError, ramp_positions, sample_spawns
from latent_mpc.sim.vehicle import bicycle_step, effective_control

#: Columns of ``info['oracle']``: centerline-frame pose, global centre pose, speed, size, lane.
ORACLE_COLUMNS = ("x", "y", "psi", "X", "Y", "yaw", "speed", "length", "width", "lane")
REWARD_TERMS = ("forward", "speed", "coll", "road", "steer", "time", "head")


class RingRoadEnv(gym.Env):
    """Urban self-driving on a SUMO multi-lane ring road.

    ## Action space
    ``Box([a_min, -delta_max], [a_max, delta_max])``: acceleration [m/s^2] and steering [rad] of the
    kinematic bicycle (paper eq. 1). Out-of-range actions are clipped and flagged in
    ``info['action_clipped']``; NaN or inf raises ``ValueError`` and nothing reaches SUMO. The
    command passes the paper's converter f_c and the vehicle's actuators (``info['control']``).

    ## Observation space
    ``o_t = (x~, y, psi, v, d_1..d_n)`` of Table I: distance to the goal along the centerline [m],
    lateral offset [m], heading relative to the centerline [rad], speed [m/s], lidar ranges [m]; with
    ``lidar.rate`` also each beam's range rate [m/s] (zeros on the first step). Unnormalised
    (normalisation belongs to the learner).

    ## Rewards (Table IV; terms in ``info['reward_terms']``)
    forward progress x~_{t-1} - x~_t, mean speed on reaching the goal, ``reward.collision`` on collision
    (the paper's -100 unless a training run of ours resolved it to -300), -|y - y_bound| of the footprint
    while it is off the road, -|delta|, -100 on time-out; with ``reward.headway_weight`` > 0 also -weight
    x how deep a participant reaches into the ego's headway envelope
    (:func:`~latent_mpc.sim.geometry.headway_intrusion`; not in the paper).

    ## Starting state
    Ego at a random point of the ring on a lane centre (random lane unless ``episode.start_lane``),
    aligned with the road, at ``episode.start_speed_mps``; participants 15-135 m ahead in random lanes.

    ## Episode end (``info['reason']``)
    terminated: ``success`` (x~ <= 0), ``collision`` (ego box overlaps a participant's box),
    ``off_road`` (footprint more than ``episode.offroad_end_m`` past the boundary), ``ego_lost`` (SUMO
    dropped the ego). Truncated: ``timeout`` after ``episode.max_steps`` steps.

    ## Arguments
    ``cfg``: :class:`latent_mpc.config.EnvConfig`. ``oracle``: build ``info['oracle']`` (the
    participants in the centerline frame, with ids and types), which Hard/Soft-MPC and the episode
    logs read; training ours and Vanilla-RL skips it. Nothing else depends on it. One instance per
    process (libsumo).
    """

    metadata = {"render_modes": []}

    def __init__(self, cfg: EnvConfig | None = None, oracle: bool = True):
        self.cfg = cfg = cfg or EnvConfig()
        self.oracle = oracle
        self.types = participant_types(cfg.traffic)
        net = road_net(cfg.road, cfg.scenario)
        preflight(net)
        self.road = read_road(net, cfg.scenario)
        check_road(self.road, cfg.road)  # before SUMO starts
        if cfg.traffic.ramp_count and not self.road.ramp_route:
            raise ConfigError(f"traffic.ramp_count: {cfg.traffic.ramp_count} participants on an on-ramp, but scenario "
                              f"{cfg.scenario!r} has none")
        if not self.road.closed:  # an open route: the goal of the farthest start must lie on it
            end = cfg.episode.start_x_m[1] + cfg.episode.goal_distance_m
            if not 0.0 <= cfg.episode.start_x_m[0] <= cfg.episode.start_x_m[1] or end > self.road.centerline.length_m:
                raise ConfigError(f"episode.goal_distance_m: starts in {cfg.episode.start_x_m} m and a goal "
                                  f"{cfg.episode.goal_distance_m:g} m ahead reach {end:g} m, beyond the route's "
                                  f"{self.road.centerline.length_m:.0f} m (or the start range is not in order)")
        self._tmp = tempfile.TemporaryDirectory(prefix="latent_mpc_")
        top_speed = max([t.max_speed_mps for t in self.types] + [1.0]) * cfg.traffic.speed_scale * 1.3
        repeats = math.ceil(cfg.episode.max_steps * cfg.step_s * top_speed / self.road.centerline.length_m) + 2
        routes = write_routes(Path(self._tmp.name) / "ring.rou.xml", self.road, cfg.ego, self.types, repeats,
                              lane_speed_mps=10.0, speed_scale=cfg.traffic.speed_scale)
        preflight(net, routes)
        if cfg.sumo.fcd_output:  # the vehicle types sumo-gui needs to replay the fcd file
            fcd_dir = Path(cfg.sumo.fcd_output).parent
            fcd_dir.mkdir(parents=True, exist_ok=True)
            shutil.copy(routes, fcd_dir / "replay_types.rou.xml")
        outer, inner = self.road.boundaries()
        self.lidar = Lidar(cfg.lidar, np.vstack([outer.segments(), inner.segments()]))
        self.sim = SumoSim(net, routes, cfg.sumo, cfg.step_s)
        self.ids = [f"p{i}" for i in range(len(self.types))]
        self.sizes = np.array([[t.length_m, t.width_m] for t in self.types]).reshape(-1, 2)
        e = cfg.ego
        self.action_space = gym.spaces.Box(np.array([e.a_min_mps2, -e.delta_max_rad], dtype=np.float32),
                                           np.array([e.a_max_mps2, e.delta_max_rad], dtype=np.float32))
        self._act_low, self._act_high = self.action_space.low.astype(float), self.action_space.high.astype(float)
        n, rmax = cfg.lidar.beams, cfg.lidar.rate_max_mps
        rates_low, rates_high = (np.full(n, -rmax), np.full(n, rmax)) if cfg.lidar.rate else (np.zeros(0), np.zeros(0))
        self.observation_space = gym.spaces.Box(
            np.r_[[-np.inf] * 4, np.zeros(n), rates_low].astype(np.float32),
            np.r_[[np.inf] * 4, np.full(n, cfg.lidar.range_m), rates_high].astype(np.float32))
        self._prev_lidar: np.ndarray | None = None  # the previous scan, for the range rates
        self.state = np.zeros(4)  # ego (X, Y, yaw, V) of the box centre [m, m, rad, m/s]
        self.frenet = np.zeros(4)  # ego (x, y, psi, v) in the centerline frame
        self.x_goal_m = 0.0
        self.steps = 0
        self.last_step_s = 0.0  # the last step()'s own wall time (SUMO, lidar, reward; not in info: seeded
        # episodes give identical infos) [s]
        self._seg: int | None = None  # ego's centerline segment, the next search's hint
        self._pseg = np.full(len(self.ids), -1)  # the same for each participant (-1: unknown)
        self._speed_sum = 0.0
        self._done = True

    def feature_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Physical (low, high) of each observation feature: x~ in [0, goal distance], y within the
        road, psi in [-pi/2, pi/2], v in [0, v_max], each beam in [0, range]. Values can leave it
        (off-road, past the goal); it sets scales (noise, the learner's fixed normalisation)."""
        c, n, hw = self.cfg, self.cfg.lidar.beams, self.road.half_width_m
        low = np.r_[0.0, -hw, -np.pi / 2, 0.0, np.zeros(n)]
        high = np.r_[c.episode.goal_distance_m, hw, np.pi / 2, c.ego.v_max_mps, np.full(n, c.lidar.range_m)]
        if c.lidar.rate:  # each range rate in [-rate_max, rate_max]
            low, high = np.r_[low, np.full(n, -c.lidar.rate_max_mps)], np.r_[high, np.full(n, c.lidar.rate_max_mps)]
        return low, high

    # -------------------------------------------------------------------------------- reset

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start a new episode; every random draw (including SUMO's --seed) comes from ``seed``."""
        super().reset(seed=seed)
        cfg, rng = self.cfg, self.np_random
        sumo_seed = int(rng.integers(2**31 - 1))
        road = self.road
        lanes = road.lanes
        lane = cfg.episode.start_lane if cfg.episode.start_lane >= 0 else int(rng.integers(lanes))
        if road.closed:
            s0 = float(rng.uniform(0.0, road.centerline.length_m))
            exists = None
        else:  # lanes counted at the start; a place whose lane has ended is not used
            s0 = float(rng.uniform(*cfg.episode.start_x_m))
            lanes = int(road.lanes_at(s0))
            lane = min(lane, lanes - 1)
            exists = lambda ahead, ln: road.sumo_lane(s0, ln, s0 + ahead) >= 0  # noqa: E731
        placed = len(self.types) - cfg.traffic.ramp_count  # the participants placed on the road; the rest on the ramp
        spawns = sample_spawns(rng, self.types[:placed], cfg.traffic, lanes, lane, cfg.ego.length_m, exists=exists)
        ramp_at = ramp_positions(rng, self.types[placed:], road.ramp_length_m, cfg.traffic.min_gap_m)

        self.sim.start(sumo_seed)
        k, pos = self.road.lane_position(s0 + cfg.ego.length_m / 2, lane)
        self.sim.add_vehicle(EGO_ID, f"ego_{k}", EGO_TYPE, lane, pos, 0.0)
        for vid, t, (ahead, ln) in zip(self.ids, self.types, spawns):
            at = s0 + ahead + t.length_m / 2
            ln = ln if road.closed else road.sumo_lane(s0, ln, at)
            k, pos = self.road.lane_position(at, ln)
            self.sim.add_vehicle(vid, f"ring_{k}", t.name, ln, pos, 0.0)
        for vid, t, pos in zip(self.ids[len(spawns):], self.types[len(spawns):], ramp_at):  # they merge in ahead
            self.sim.add_vehicle(vid, "ramp", t.name, 0, pos, 0.0)
        self.sim.step()
        if self.sim.pending():
            raise TrafficError(f"SUMO could not insert {self.sim.pending()} of {len(self.ids) + 1} vehicles "
                               "(too dense for the road?)")
        self.sim.prepare_ego()
        self.sim.subscribe([EGO_ID] + self.ids)

        y0 = road.lane_center_y(lane) if road.closed else road.lane_center_y(lane, s0)
        X, Y, yaw = to_global(self.road.centerline, np.array([s0]), np.array([y0]), np.zeros(1))
        self.state = np.array([X[0], Y[0], yaw[0], cfg.episode.start_speed_mps])
        self.sim.move_ego(*self.state[:3], cfg.ego.length_m)
        self.sim.step()
        self.frenet = np.array([s0, y0, 0.0, self.state[3]])
        self.x_goal_m = s0 + cfg.episode.goal_distance_m
        self.steps, self._speed_sum, self._done, self._seg = 0, 0.0, False, None
        self._pseg[:] = -1
        self._prev_lidar = None
        obs, info = self._observe(self.sim.read(), np.zeros(2), clipped=False)
        return obs, info

    # --------------------------------------------------------------------------------- step

    def step(self, action):
        """Apply (a, delta), advance ego and SUMO one step, return (obs, reward, terminated, truncated, info)."""
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        t0 = time.perf_counter()
        try:
            act = np.asarray(action, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            act = np.full(0, np.nan)
        if act.shape != (2,) or not np.all(np.isfinite(act)):
            raise ValueError(f"action must be 2 finite numbers (a [m/s^2], delta [rad]), got {action!r}")
        low, high = self._act_low, self._act_high
        clipped = bool(np.any(act < low - 1e-6) or np.any(act > high + 1e-6))
        u = effective_control(np.minimum(np.maximum(act, low), high), self.cfg.ego)
        x_tilde_prev = self.x_goal_m - self.frenet[0]
        self.state = bicycle_step(self.state, u, self.cfg.ego, self.cfg.step_s)
        try:
            self.sim.move_ego(*self.state[:3], self.cfg.ego.length_m)
            self.sim.step()
            results = self.sim.read()
        except SumoError:
            self._done = True
            raise
        self.steps += 1
        self._speed_sum += self.state[3]
        obs, info = self._observe(results, u, clipped)
        terms = dict.fromkeys(REWARD_TERMS, 0.0)
        terms["forward"] = x_tilde_prev - obs[0]
        terms["steer"] = -self.cfg.reward.steer_weight * abs(u[1])
        terms["road"] = -self.cfg.reward.road_weight * info["offroad_excess_m"]
        if self.cfg.reward.headway_weight:  # unweighted, the term stays an exact 0.0 (not -0.0)
            terms["head"] = -self.cfg.reward.headway_weight * info["headway_intrusion"]
        reason = info["reason"]
        if reason == "collision":
            terms["coll"] = self.cfg.reward.collision
        if reason in ("off_road", "ego_lost"):
            terms["road"] += self.cfg.reward.offroad_end
        if reason == "success" and self.cfg.reward.speed_bonus:
            terms["speed"] = info["mean_speed_mps"]
        if reason == "running" and self.steps >= self.cfg.episode.max_steps:
            reason = info["reason"] = "timeout"
            info["timeout"] = True
            terms["time"] = self.cfg.reward.timeout
        info["reward_terms"] = terms
        terminated = reason in ("success", "collision", "off_road", "ego_lost")
        truncated = reason == "timeout"
        self._done = terminated or truncated
        self.last_step_s = time.perf_counter() - t0  # this step's own wall time (SUMO, lidar, reward) [s]
        return obs, float(sum(terms.values())), terminated, truncated, info

    # ------------------------------------------------------------------------------ sensing

    def _observe(self, results: dict, u: np.ndarray, clipped: bool) -> tuple[np.ndarray, dict]:
        cfg, line = self.cfg, self.road.centerline
        X, Y, yaw, v = self.state
        ego_lost = not SumoSim.on_lane(results, EGO_ID)
        if self._seg is None:  # the first projection of an episode searches the whole centerline
            x, y, psi, seg = (a[0] for a in to_frenet(line, X, Y, yaw, x_hint=self.frenet[0]))
        else:
            x, y, psi, seg = to_frenet_point(line, float(X), float(Y), float(yaw), float(self.frenet[0]), int(self._seg))
        self.frenet, self._seg = np.array([x, y, psi, v]), seg
        present, poses = SumoSim.poses(results, self.ids, self.sizes[:, 0])
        sizes = self.sizes[present]
        boxes = np.column_stack([poses[:, :3], sizes]) if len(present) else np.zeros((0, 5))
        corners = box_corners(boxes)
        ego_box = np.array([X, Y, yaw, cfg.ego.length_m, cfg.ego.width_m])
        hits = boxes_overlap(ego_box, boxes, corners)
        collision = bool(hits.any())
        reach = footprint_lateral_extent(psi, cfg.ego.length_m, cfg.ego.width_m)
        if self.road.closed:
            excess = max(abs(y) + reach - self.road.half_width_m, 0.0)
        else:  # the boundaries where the ego is (a lane that ended is off the road)
            right, left = self.road.bounds_at(x)
            excess = max(y + reach - float(left), float(right) - (y - reach), 0.0)
        x_tilde = self.x_goal_m - x
        rc = cfg.reward  # the headway term only when it is weighted: it is not free on this hot path
        headway = (headway_intrusion(ego_box, v, boxes, rc.headway_s, rc.headway_margin_m, others_corners=corners)
                   if rc.headway_weight else 0.0)
        lidar = self.lidar.scan(X, Y, yaw, boxes, corners)
        if cfg.lidar.rate:
            rate = range_rate(lidar, self._prev_lidar, cfg.step_s, cfg.lidar.rate_max_mps)
            self._prev_lidar = lidar
            obs = np.concatenate([[x_tilde, y, psi, v], lidar, rate]).astype(np.float32)
        else:
            obs = np.concatenate([[x_tilde, y, psi, v], lidar]).astype(np.float32)
        if collision:
            reason = "collision"
        elif excess > cfg.episode.offroad_end_m:
            reason = "off_road"
        elif ego_lost:
            reason = "ego_lost"
        elif x_tilde <= 0.0:
            reason = "success"
        else:
            reason = "running"
        info = {
            "reason": reason,
            "success": reason == "success",
            "collision": collision,
            "off_road": excess > 0.0,
            "timeout": False,
            "ego_lost": ego_lost,
            "speed_mps": float(v),
            "mean_speed_mps": self._speed_sum / max(self.steps, 1),
            "ego_global": self.state.copy(),
            "ego_frenet": self.frenet.copy(),
            "x_goal_m": self.x_goal_m,
            "collided_with": [self.ids[present[i]] for i in np.flatnonzero(hits)],
            "sumo_collisions": self.sim.ego_collisions(),
            "offroad_excess_m": float(excess),
            "headway_intrusion": float(headway),
            "control": np.asarray(u, dtype=float).copy(),
            "action_clipped": clipped,
            "lidar": lidar,
            "step": self.steps,
            "t_s": self.steps * cfg.step_s,
        }
        if self.oracle:
            info.update(self._oracle(present, poses, sizes, x))
        return obs, info

    def _oracle(self, present: list[int], poses: np.ndarray, sizes: np.ndarray, ego_x: float) -> dict:
        """``info['oracle']`` (ORACLE_COLUMNS per present participant) with their ids and types."""
        if present:
            hint = self._pseg[present] if (self._pseg[present] >= 0).all() else None
            ox, oy, opsi, pseg = to_frenet(self.road.centerline, poses[:, 0], poses[:, 1], poses[:, 2], x_hint=ego_x,
                                           seg_hint=hint)
            self._pseg[present] = pseg
            oracle = np.column_stack([ox, oy, opsi, poses[:, :4], sizes, poses[:, 4]])
        else:
            oracle = np.zeros((0, len(ORACLE_COLUMNS)))
        return {"oracle": oracle, "oracle_ids": [self.ids[i] for i in present],
                "oracle_types": [self.types[i].name for i in present]}

    def close(self):
        """Close SUMO and remove the temporary route file."""
        self.sim.close()
        self._tmp.cleanup()


def road_env(scenario: str = "ring", oracle: bool = True, **values) -> RingRoadEnv:
    """The environment of a scenario (``gymnasium.make(sim.ROAD_ENV_ID, scenario=..., **{"env.x": v})``): its
    EnvConfig made as every command makes it, dotted ``env.`` values over the scenario's."""
    return RingRoadEnv(make_config({**values, "env.scenario": scenario}).env, oracle=oracle)

