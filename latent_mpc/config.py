"""The one typed configuration tree of latent-mpc.

Every part receives only its own slice (``Lidar(cfg.env.lidar)``, ``ReferenceMPC(cfg.mpc)``).
All classes are frozen dataclasses: an unknown or misspelled field is a ``TypeError`` and an
invalid value is a :class:`ConfigError` that names the field, raised before any simulator starts.
Each field's ``help`` metadata (with its unit) is what ``python -m latent_mpc ... --help`` shows.

This module imports nothing but the standard library, so ``sim`` and ``control`` can share it.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal


class ConfigError(ValueError):
    """An invalid configuration value; the message starts with the dotted field name."""


def F(default: Any, help: str) -> Any:  # noqa: A002 - mirrors argparse's name
    """A dataclass field with its CLI help text (which carries the unit)."""
    return field(default=default, metadata={"help": help})


def _check(cond: bool, name: str, msg: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{name}: {msg} (got {value!r})")


def _coerce(value: Any, tp: Any, name: str) -> Any:
    """``value`` as the annotated type ``tp`` (int -> float, list -> tuple), or ConfigError naming the field."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is Literal:
        _check(value in args, name, f"must be one of {', '.join(map(str, args))}", value)
        return value
    if origin is tuple:
        _check(isinstance(value, (tuple, list)) and len(value) == len(args), name,
               f"must be {len(args)} comma-separated values", value)
        return tuple(_coerce(v, t, name) for v, t in zip(value, args))
    if tp is bool:
        _check(isinstance(value, bool), name, "must be true or false", value)
    elif tp is int:
        _check(isinstance(value, int) and not isinstance(value, bool), name, "must be an integer", value)
    elif tp is float:
        _check(isinstance(value, (int, float)) and not isinstance(value, bool), name, "must be a number", value)
        return float(value)
    elif tp is str:
        _check(isinstance(value, str), name, "must be a string", value)
    elif dataclasses.is_dataclass(tp):
        _check(isinstance(value, tp), name, f"must be a {tp.__name__}", value)
    return value


def section(prefix: str):
    """Decorator: a frozen config dataclass whose fields are type-checked (and coerced) on construction.

    ``prefix`` is the dotted path of the section in the tree (``road``, ``mpc.safety``), so every
    error names the field as the CLI spells it. The class's own ``__post_init__`` checks values after.
    """
    def wrap(cls):
        own = cls.__dict__.get("__post_init__")
        hints: dict[str, Any] = {}  # resolved on first use (the module's names exist by then), then reused

        def __post_init__(self) -> None:
            if not hints:
                hints.update(typing.get_type_hints(cls))
            for f in dataclasses.fields(self):
                name = f"{prefix}.{f.name}" if prefix else f.name
                object.__setattr__(self, f.name, _coerce(getattr(self, f.name), hints[f.name], name))
            if own is not None:
                own(self)

        cls.__post_init__ = __post_init__
        return dataclass(frozen=True)(cls)
    return wrap


# ----------------------------------------------------------------------------------------- sim


@section("road")
class RoadConfig:
    """The closed multi-lane ring road built by netconvert (see ``latent_mpc.sim.network``)."""

    circumference_m: float = F(600.0, "length of the ring's centerline [m]")
    lanes: int = F(3, "number of lanes, counter-clockwise traffic [-]")
    lane_width_m: float = F(3.5, "width of one lane [m]")
    arc_resolution_m: float = F(3.0, "length of one straight piece of the ring's polyline [m]")
    net_file: str = F("", "use this .net.xml instead of building the ring (must be a single ring)")

    def __post_init__(self) -> None:
        _check(self.lanes >= 1, "road.lanes", "must be at least 1", self.lanes)
        _check(self.lanes <= 8, "road.lanes", "must be at most 8", self.lanes)
        _check(2.0 <= self.lane_width_m <= 6.0, "road.lane_width_m", "must be in [2, 6] m", self.lane_width_m)
        _check(100.0 <= self.circumference_m <= 5000.0, "road.circumference_m", "must be in [100, 5000] m",
               self.circumference_m)
        radius = self.circumference_m / (2 * math.pi)
        _check(radius > self.lanes * self.lane_width_m, "road.circumference_m",
               "ring too small for its lanes (inner boundary radius <= 0)", self.circumference_m)
        _check(0.5 <= self.arc_resolution_m <= 10.0, "road.arc_resolution_m", "must be in [0.5, 10] m",
               self.arc_resolution_m)

    @property
    def half_width_m(self) -> float:
        """Half the drivable width: the road boundary in the centerline frame is |y| = this [m]."""
        return self.lanes * self.lane_width_m / 2.0


@section("ego")
class EgoConfig:
    """The externally simulated ego vehicle: kinematic bicycle (paper eq. 1) + command converter.

    Defaults are a Tesla Model 3. The converter f_c maps (a, delta) to (throttle, brake, steer) in
    [0,1]x[0,1]x[-1,1] like the paper; the actuator maps those back with the gains below, so a
    different vehicle is a different EgoConfig.
    """

    length_m: float = F(4.69, "ego body length [m]")
    width_m: float = F(1.85, "ego body width [m]")
    wheelbase_m: float = F(2.875, "inter-axle distance L of the bicycle model [m]")
    v_min_mps: float = F(0.0, "minimum speed [m/s]")
    v_max_mps: float = F(10.0, "maximum speed [m/s]")
    a_min_mps2: float = F(-9.0, "minimum commanded acceleration [m/s^2]")
    a_max_mps2: float = F(4.5, "maximum commanded acceleration [m/s^2]")
    delta_max_rad: float = F(0.75, "steering limit |delta| [rad]")
    throttle_gain_mps2: float = F(3.0, "acceleration at full throttle; f_c uses throttle = a / gain [m/s^2]")
    brake_gain_mps2: float = F(8.0, "deceleration at full brake; f_c uses brake = -a / gain [m/s^2]")
    steer_gain_rad: float = F(1.0, "steering angle at full steer command [rad]")

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "wheelbase_m", "throttle_gain_mps2", "brake_gain_mps2",
                     "steer_gain_rad", "delta_max_rad"):
            _check(getattr(self, name) > 0, f"ego.{name}", "must be positive", getattr(self, name))
        _check(self.wheelbase_m <= self.length_m, "ego.wheelbase_m", "must not exceed ego.length_m",
               self.wheelbase_m)
        _check(0.0 <= self.v_min_mps < self.v_max_mps, "ego.v_max_mps", "need 0 <= v_min < v_max",
               (self.v_min_mps, self.v_max_mps))
        _check(self.a_min_mps2 < 0 < self.a_max_mps2, "ego.a_max_mps2", "need a_min < 0 < a_max",
               (self.a_min_mps2, self.a_max_mps2))

    @property
    def safe_stop(self) -> tuple[float, float]:
        """The platform's one safe stop, from the vehicle's limits: full brake, straight wheels (a [m/s^2],
        delta [rad])."""
        return (self.a_min_mps2, 0.0)


@section("lidar")
class LidarConfig:
    """Geometric 2-D lidar: beams evenly spread over the field of view around the ego heading."""

    beams: int = F(73, "number of beams n [-]")
    fov_deg: float = F(180.0, "field of view, centred on the heading (-fov/2 .. +fov/2) [deg]")
    range_m: float = F(50.0, "maximum range; a beam that hits nothing reads this [m]")
    mount_x_m: float = F(0.0, "beam origin ahead of the ego's centre along its heading [m]")
    rate: bool = F(False, "append each beam's range rate (d_t - d_{t-1}) / dt to the observation (the paper: ranges "
                          "only; one scan cannot tell a stopped car from one driving away)")
    rate_max_mps: float = F(20.0, "range rates are clipped to +- this (a car entering a beam jumps) [m/s]")

    def __post_init__(self) -> None:
        _check(self.beams >= 1, "lidar.beams", "must be at least 1", self.beams)
        _check(self.rate_max_mps > 0, "lidar.rate_max_mps", "must be positive", self.rate_max_mps)
        _check(0.0 < self.fov_deg <= 360.0, "lidar.fov_deg", "must be in (0, 360] deg", self.fov_deg)
        _check(self.range_m > 0, "lidar.range_m", "must be positive", self.range_m)


TrafficMode = Literal["full", "simplified"]
TRAFFIC_MODES = typing.get_args(TrafficMode)
#: Why an episode is (still) running or ended; ``info['reason']`` of the environment.
REASONS = ("running", "success", "collision", "off_road", "timeout", "ego_lost")
PAPER_COLLISION = -100.0  # r_coll of Table IV [-]


@dataclass(frozen=True)
class VehicleType:
    """A SUMO vehicle type of the traffic mix (realistic dimensions and speeds)."""

    name: str
    vclass: str
    length_m: float
    width_m: float
    max_speed_mps: float  # desired free-flow speed, below the ego's v_max
    accel_mps2: float
    decel_mps2: float
    color: str  # "r,g,b" for sumo-gui


PASSENGER = VehicleType("passenger", "passenger", 4.69, 1.85, 7.0, 2.6, 4.5, "40,160,40")
VAN = VehicleType("van", "delivery", 5.9, 2.05, 6.0, 2.0, 4.0, "30,120,160")
MOTORCYCLE = VehicleType("motorcycle", "motorcycle", 2.2, 0.9, 7.5, 3.5, 6.0, "200,160,20")
BICYCLE = VehicleType("bicycle", "bicycle", 1.7, 0.65, 4.5, 1.2, 3.0, "150,60,170")
FULL_MIX = (PASSENGER, PASSENGER, PASSENGER, PASSENGER, VAN, VAN, MOTORCYCLE, MOTORCYCLE, BICYCLE)


def participant_types(traffic: "TrafficConfig") -> tuple[VehicleType, ...]:
    """Types of the participants, in spawn order: the full mix cycles, simplified is all cars."""
    n = traffic.n_vehicles
    if traffic.mode == "simplified":
        return (PASSENGER,) * n
    return tuple(FULL_MIX[i % len(FULL_MIX)] for i in range(n))


@section("traffic")
class TrafficConfig:
    """Participants driven by SUMO's own car-following and lane-change models."""

    mode: TrafficMode = F("full", "'full' = 9 mixed participants, 'simplified' = 6 identical cars (Table I)")
    count: int = F(-1, "number of participants; -1 takes the mode's default (9 or 6) [-]")
    spawn_min_ahead_m: float = F(15.0, "nearest spawn distance ahead of the ego along the ring [m]")
    spawn_max_ahead_m: float = F(135.0, "farthest spawn distance ahead of the ego along the ring [m]")
    min_gap_m: float = F(4.0, "minimum bumper gap between spawned vehicles in one lane [m]")
    speed_scale: float = F(1.0, "multiplies every type's desired speed [-]")
    ramp_count: int = F(0, "a road with an on-ramp: this many of the participants (the last ones) start on the "
                           "ramp and merge in ahead of the ego [-]")

    def __post_init__(self) -> None:
        _check(self.count >= -1, "traffic.count", "must be >= 0, or -1 for the mode default", self.count)
        _check(0 <= self.ramp_count <= self.n_vehicles, "traffic.ramp_count", "must be in [0, the participants]",
               self.ramp_count)
        _check(0.0 <= self.spawn_min_ahead_m < self.spawn_max_ahead_m, "traffic.spawn_max_ahead_m",
               "need 0 <= spawn_min_ahead_m < spawn_max_ahead_m", (self.spawn_min_ahead_m, self.spawn_max_ahead_m))
        _check(self.min_gap_m >= 0, "traffic.min_gap_m", "must be >= 0", self.min_gap_m)
        _check(0.1 <= self.speed_scale <= 3.0, "traffic.speed_scale", "must be in [0.1, 3]", self.speed_scale)

    @property
    def n_vehicles(self) -> int:
        """Participants actually spawned."""
        if self.count >= 0:
            return self.count
        return 9 if self.mode == "full" else 6


@section("episode")
class EpisodeConfig:
    """Start, goal and limits of one episode."""

    max_steps: int = F(500, "time limit in steps (500 x 0.1 s = 50 s) [-]")
    goal_distance_m: float = F(275.0, "goal distance ahead of the start along the centerline [m]")
    start_speed_mps: float = F(0.0, "ego speed at reset [m/s]")
    start_lane: int = F(-1, "ego lane at reset (0 = outermost); -1 draws one at random [-]")
    start_x_m: tuple[float, float] = F((0.0, 0.0), "an open route's start: x drawn in this range (a ring's: "
                                                   "anywhere on the lap) [m]")
    offroad_end_m: float = F(2.0, "episode ends 'off_road' once the footprint is this far past the boundary [m]")

    def __post_init__(self) -> None:
        _check(self.max_steps >= 1, "episode.max_steps", "must be at least 1", self.max_steps)
        _check(self.goal_distance_m > 0, "episode.goal_distance_m", "must be positive", self.goal_distance_m)
        _check(self.start_speed_mps >= 0, "episode.start_speed_mps", "must be >= 0", self.start_speed_mps)
        _check(self.start_lane >= -1, "episode.start_lane", "must be >= 0, or -1 for random", self.start_lane)
        _check(self.offroad_end_m >= 0, "episode.offroad_end_m", "must be >= 0", self.offroad_end_m)


@section("reward")
class RewardConfig:
    """Reward of Table IV; each term is reported separately in ``info['reward_terms']``."""

    collision: float = F(-100.0, "r_coll, once on collision (the paper's -100; the training preset of ours: -300, "
                                  "three times the paper's, docs/training.md; its validations pay it too) [-]")
    timeout: float = F(-100.0, "r_time, once when the time limit is reached [-]")
    offroad_end: float = F(-100.0, "added to r_road once when the episode ends off the road (off_road or ego_lost); "
                                   "the paper's car could keep driving off-road, ours cannot [-]")
    steer_weight: float = F(1.0, "r_steer = -weight * |delta| each step [1/rad]")
    road_weight: float = F(1.0, "r_road = -weight * |y - y_bound| while the footprint is off the road [1/m]")
    speed_bonus: bool = F(True, "r_speed: add the episode's mean speed on reaching the goal")
    headway_weight: float = F(0.0, "r_head = -weight * (fraction of the headway envelopes a participant reaches "
                                   "into) each step; 0 = none, as the paper (see docs/training.md) [-]")
    headway_s: float = F(1.0, "r_head: the envelope reaches speed x this ahead of the ego's body [s]")
    headway_margin_m: float = F(0.3, "r_head: the envelope's clearance around the ego's body on every side [m]")

    def __post_init__(self) -> None:
        _check(self.collision <= 0, "reward.collision", "must be <= 0 (a cost)", self.collision)
        _check(self.headway_weight >= 0, "reward.headway_weight", "must be >= 0", self.headway_weight)
        _check(self.headway_s >= 0 and self.headway_margin_m >= 0, "reward.headway_s",
               "headway_s and headway_margin_m must be >= 0", (self.headway_s, self.headway_margin_m))


@section("sumo")
class SumoConfig:
    """Options handed to SUMO."""

    collision_action: Literal["none", "warn", "teleport", "remove"] = F(
        "warn", "SUMO --collision.action; 'warn' lets getCollisions() report the ego")
    extra_args: str = F("", "further SUMO options, space separated")
    fcd_output: str = F("", "write SUMO fcd-output (sumo-gui replay) here; '{reset}' in the name is replaced by "
                              "the episode's reset count (1, 2, ...) so each episode gets its own file")


@section("")
class EnvConfig:
    """Everything the driving environment needs; ``step_s`` is the one step length of the platform."""

    step_s: float = F(0.1, "simulation and MPC step d_t [s]")
    scenario: str = F("ring", "the road and its episodes: a scenario of sumo_nets/scenarios/ by name ('python -m "
                              "latent_mpc scenarios' lists them) or the path of a scenario file (docs/extending.md); "
                              "its settings apply where the command line gives none")
    road: RoadConfig = field(default_factory=RoadConfig)
    ego: EgoConfig = field(default_factory=EgoConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    sumo: SumoConfig = field(default_factory=SumoConfig)

    def __post_init__(self) -> None:
        _check(0.01 <= self.step_s <= 1.0, "step_s", "must be in [0.01, 1] s", self.step_s)
        _check(self.episode.start_lane < self.road.lanes, "episode.start_lane", "must be < road.lanes",
               self.episode.start_lane)
        _check(self.episode.start_speed_mps <= self.ego.v_max_mps, "episode.start_speed_mps",
               "must not exceed ego.v_max_mps", self.episode.start_speed_mps)
        _check(self.road.lane_width_m >= self.ego.width_m + 0.4, "road.lane_width_m",
               f"lanes must be at least the ego's width + 0.4 m ({self.ego.width_m + 0.4:g} m)", self.road.lane_width_m)
        _check(self.traffic.spawn_max_ahead_m < self.road.circumference_m - 20.0, "traffic.spawn_max_ahead_m",
               "must leave 20 m behind the ego on the ring", self.traffic.spawn_max_ahead_m)
        # Density: every participant needs its length plus a gap inside the spawn window.
        types = participant_types(self.traffic)
        need = sum(t.length_m + self.traffic.min_gap_m for t in types)
        window = (self.traffic.spawn_max_ahead_m - self.traffic.spawn_min_ahead_m) * self.road.lanes
        _check(need <= 0.6 * window, "traffic.count",
               f"{len(types)} participants need {need:.0f} m of lane but the spawn window "
               f"holds {window:.0f} m (x0.6 packing); lower the count or widen the window", self.traffic.count)


# ------------------------------------------------------------------------------------- control

Solver = Literal["paper", "fast", "authors"]
SOLVERS = typing.get_args(Solver)


@section("mpc.ranges")
class DecisionRanges:
    """Lower/upper bounds of the decision vector z (Table II)."""

    x_ref_m: tuple[float, float] = F((0.0, 20.0), "x_ref, an offset added to the current x (Table II: -40, 20, "
                                                  "whose lower two thirds all mean 'stop here') [m]")
    y_ref_m: tuple[float, float] = F((-3.5, 3.5), "y_ref, lateral reference: the outer lane centres of the road (made "
                                                  "from road.lanes and road.lane_width_m unless given) "
                                                  "(Table II: -15, 15, mostly off our 10.5 m road) [m]")
    psi_ref_rad: tuple[float, float] = F((-0.2, 0.2), "psi_ref (Table II: -pi/2, pi/2) [rad]")
    v_ref_mps: tuple[float, float] = F((0.0, 10.0), "v_ref: the ego's speed range (Table II: -10, 20) [m/s]")
    q_ref: tuple[float, float] = F((0.0, 50.0), "Q_ref entries, proportions of Q_x (Table II) [-]")

    def low_high(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(low, high) of the 8-D z in the order (x, y, psi, v, Qx, Qy, Qpsi, Qv)."""
        rs = (self.x_ref_m, self.y_ref_m, self.psi_ref_rad, self.v_ref_mps) + (self.q_ref,) * 4
        return tuple(r[0] for r in rs), tuple(r[1] for r in rs)


@section("mpc.safety")
class SafetyConfig:
    """Collision and road-boundary terms of Hard-MPC / Soft-MPC (Section VI-C)."""

    max_obstacles: int = F(6, "participants considered (nearest first); the rest are ignored [-]")
    ego_circles: int = F(3, "covering circles along the ego body [-]")
    margin_m: float = F(0.3, "extra clearance added to every safety distance [m]")
    boundary_margin_m: float = F(0.2, "extra clearance to the road boundary [m]")
    soft_weight: float = F(1e3, "Soft-MPC: quadratic penalty weight on each (dimensionless) slack [-]")
    soft_l1_weight: float = F(1e5, "Soft-MPC: linear (exact-penalty) weight on each slack [-]")
    horizon_check_m: float = F(60.0, "participants farther than this along x are ignored [m]")

    def __post_init__(self) -> None:
        _check(self.max_obstacles >= 0, "mpc.safety.max_obstacles", "must be >= 0", self.max_obstacles)
        _check(self.ego_circles >= 1, "mpc.safety.ego_circles", "must be >= 1", self.ego_circles)


@section("mpc")
class MPCConfig:
    """Reference-tracking MPC of problem (mpc_re); defaults are the paper's (Section VI-A).

    ``dt_s`` and ``ego`` are shared with the environment: inside a :class:`Config` they are taken
    from ``env.step_s`` and ``env.ego`` so the step length and the vehicle are defined once.
    """

    solver: Solver = F("fast", "'paper' (IPOPT single shooting, cold, tol 1e-6), 'fast' (default: fatrop, scaled, "
                    "warm-started) or 'authors' (IPOPT, RK4, warm); all solve the same problem (mpc_re)")
    horizon: int = F(50, "prediction steps N [-]")
    dt_s: float = F(0.1, "step length d_t; in a full Config it equals env.step_s [s]")
    ego: EgoConfig = field(default_factory=EgoConfig)
    goal_speed_mps: float = F(10.0, "speed of the goal state x_g every MPC tracks (the paper: the speed limit, "
                                    "10 m/s; the authors' code: 8); ours' is clipped to its plan cap [m/s]")
    goal_lookahead_m: float = F(5.0, "ours' reference MPC only: its goal state lies at most this far ahead of the "
                                      "ego, so Q_x's position term toward a goal up to 275 m away does not dwarf "
                                      "the learned reference (with the real goal the ego holds ~8.8 m/s whatever "
                                      "v_ref says); 0 = the real goal (paper). Hard/Soft-MPC track the real goal [m]")
    speed_cap_mps: float = F(8.5, "ours' reference MPC only: upper speed bound of its plans, below the car's "
                                  "own limit (10 m/s), and of its goal state's speed; 0 = the ego's v_max (the "
                                  "paper). Hard/Soft-MPC plan up to the car's limit (capped, they time out) [m/s]")
    perceived_obstacles: int = F(3, "ours-plus' guarded MPC only: how many of the objects its lidar shows it keeps "
                                    "clear of, nearest along the road first (Hard/Soft-MPC: safety.max_obstacles); "
                                    "each costs the solve ~1/6 of its time [-]")
    q_x: tuple[float, float, float, float] = F((100.0, 100.0, 100.0, 10.0), "Q_x diagonal (x, y, psi, v) [-]")
    q_u: tuple[float, float] = F((1.0, 1.0), "Q_u diagonal (a, delta) [-]")
    q_du: tuple[float, float] = F((0.1, 0.1), "Q_du diagonal (a, delta) [-]")
    ranges: DecisionRanges = field(default_factory=DecisionRanges)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    max_iter: int = F(0, "solver iteration cap per start; 0 = the preset's (paper 1000, fast 200, authors 100) [-]")
    tol: float = F(0.0, "solver convergence tolerance; 0 = the preset's (paper 1e-6, fast and authors 1e-4 on "
                        "their own, for fast the scaled, objective) [-]")
    mu_init: float = F(0.0, "initial barrier parameter; 0 = the preset's (ours' fast preset with fatrop 1e-3, "
                            "every other problem and preset IPOPT's and fatrop's default 0.1) [-]")
    max_wall_time_s: float = F(0.0, "IPOPT wall-time budget per start, 0 = none (checked between iterations; "
                                    "fatrop has none) [s]")
    warm_start: bool = F(True, "fast solver: start from the previous converged plan, shifted and rolled out from the "
                               "new state (primal only), when it costs less than the cold start")
    all_starts: bool = F(False, "fast solver: solve from the warm and the cold start and keep the better converged "
                                "optimum (the problem is nonconvex); costs a second solve every step")
    backend: Literal["fatrop", "ipopt"] = F(
        "fatrop", "NLP solver of the 'fast' preset: 'fatrop' or 'ipopt' (both multiple shooting)")
    ipopt_extra: str = F("", "extra IPOPT options 'name=value;name=value' (numbers parsed), e.g. 'mu_init=1e-6'")
    compile: Literal["background", "wait", "off"] = F(
        "background", "fast preset with fatrop: compile the solver's functions to C (the same bits; cached in "
                      "$LATENT_MPC_CACHE_DIR or ~/.cache/latent-mpc/casadi): 'background' solves interpreted until "
                      "a detached compile has cached it (swapped in at an episode start), 'wait' compiles first "
                      "(2-150 s once per problem), 'off' never; no compiler on PATH or LATENT_MPC_DISABLE_COMPILE=1: "
                      "interpreted")

    @property
    def v_max_mps(self) -> float:
        """Ours' plans' speed bound: ``speed_cap_mps``, or the ego's v_max without one [m/s]."""
        return self.speed_cap_mps or self.ego.v_max_mps

    def __post_init__(self) -> None:
        if self.solver == "authors":  # its weights are part of what the preset is
            _check(self.q_u == (1.0, 1.0) and self.q_du == (0.1, 0.1), "mpc.q_u",
                   "the 'authors' preset uses its own Q_u = 0.1, Q_du = 1; set weights with --mpc.solver fast or "
                   "paper", (self.q_u, self.q_du))
        _check(2 <= self.horizon <= 200, "mpc.horizon", "must be in [2, 200]", self.horizon)
        _check(self.dt_s > 0, "mpc.dt_s", "must be positive", self.dt_s)
        _check(self.goal_lookahead_m >= 0, "mpc.goal_lookahead_m", "must be >= 0", self.goal_lookahead_m)
        _check(self.perceived_obstacles >= 1, "mpc.perceived_obstacles", "must be >= 1", self.perceived_obstacles)
        _check(self.speed_cap_mps == 0 or self.ego.v_min_mps < self.speed_cap_mps <= self.ego.v_max_mps,
               "mpc.speed_cap_mps", "must be 0 (none) or in (ego.v_min_mps, ego.v_max_mps]", self.speed_cap_mps)
        _check(0 < self.goal_speed_mps <= self.ego.v_max_mps, "mpc.goal_speed_mps", "must be in (0, ego.v_max_mps]",
               self.goal_speed_mps)
        for name in ("q_x", "q_u", "q_du"):
            _check(all(q >= 0 for q in getattr(self, name)), f"mpc.{name}", "weights must be >= 0",
                   getattr(self, name))
        _check(self.max_iter >= 0, "mpc.max_iter", "must be >= 1, or 0 for the preset's", self.max_iter)
        _check(self.tol >= 0, "mpc.tol", "must be > 0, or 0 for the preset's", self.tol)
        _check(self.mu_init >= 0, "mpc.mu_init", "must be > 0, or 0 for the preset's", self.mu_init)
        _check(self.max_wall_time_s >= 0, "mpc.max_wall_time_s", "must be >= 0", self.max_wall_time_s)


# ------------------------------------------------------------------------------------ learning

METHODS = ("ours", "vanilla-rl", "hard-mpc", "soft-mpc", "ours-plus")
Trainable = Literal["ours", "vanilla-rl", "ours-plus"]
#: The methods whose policy decides z for an MPC (ours, and ours-plus: its MPC also keeps clear of what the
#: lidar sees); they share ours' action interface, policy-file fields and training preset.
Z_METHODS = ("ours", "ours-plus")
TRAINABLE = typing.get_args(Trainable)


@section("sac")
class SACConfig:
    """Soft actor-critic (TorchRL SACLoss) as in Sections IV-D and VI-A and the authors' code."""

    hidden: int = F(256, "units per hidden layer of actor and critics [-]")
    layers: int = F(2, "hidden layers (LeakyReLU) [-]")
    critics: int = F(2, "Q networks; the critics' target and the actor's loss take their minimum (paper: 2, the twin "
                        "critics; more makes a more pessimistic ensemble, as in Maxmin Q-learning) [-]")
    lr: float = F(3e-4, "Adam learning rate of actor, critics and temperature (the paper's; ours' training preset: "
                        "1e-4, docs/training.md) [-]")
    lr_final: float = F(1.0, "fraction of sac.lr that the learning rate of actor, critics and temperature reaches "
                             "at the run's last gradient step, linearly from its first (over the gradient steps "
                             "train.total_steps owes; a resume with a new budget re-spans it); 1 = constant, the "
                             "paper's; ours' training preset: 0 (docs/training.md) [-]")
    gamma: float = F(0.99, "discount factor [-]")
    tau: float = F(0.005, "target-network smoothing coefficient [-]")
    alpha_init: float = F(0.012, "initial entropy temperature, tuned automatically (the authors' 0.12 times "
                                 "reward_scale, so entropy and reward keep the authors' proportion) [-]")
    alpha_min: float = F(0.0, "floor of the tuned temperature; 0 = none, the paper's; ours' training preset: "
                              "alpha_init (its tuning only lowers alpha, so it stays there; docs/training.md, the "
                              "floor's ablations) [-]")
    batch_size: int = F(256, "minibatch size [-]")
    buffer_size: int = F(100_000, "FIFO replay buffer capacity [transitions]")
    init_random_steps: int = F(2500, "uniformly random actions before the first update [steps]")
    update_every: int = F(50, "env steps between update rounds [steps]")
    updates_per_round: int = F(50, "gradient steps per update round (the paper's 50, one per env step; the training "
                                    "presets: one per learner transition, update_every / decision_every: ours 10, "
                                    "vanilla-rl 50; see docs/training.md) [-]")
    decision_every: int = F(1, "env steps each policy action is held (the MPC still replans every step with it); "
                               "one learner transition spans them, bootstrapped with gamma^decision_every; a "
                               "policy file keeps it, so evaluation holds alike. The paper's 1; ours' training "
                               "preset: 5 (a reference held 0.5 s) [steps]")
    reward_clip: float = F(-math.inf, "rewards below this are clipped to it for the learner; -inf = none, so a "
                                      "collision costs its reward.collision (the paper clips at -5, Sec. IV-D) [-]")
    reward_scale: float = F(0.1, "the learner's rewards are multiplied by this after the clip (paper: 1) [-]")
    action_space: Literal["unit", "box"] = F(
        "unit", "'unit': the tanh-Gaussian acts in [-1, 1]^n, mapped affinely onto the method's action box; 'box' "
                "(paper): it acts on the box itself, so log-pi carries the box's log half-widths [-]")
    obs_norm: Literal["fixed", "running"] = F(
        "fixed", "'fixed': every feature mapped from its physical range onto [-1, 1]; 'running' (paper code): z-score "
                 "with running statistics over all data seen")
    critic_norm: Literal["none", "layer"] = F(
        "none", "'layer': LayerNorm after each hidden layer of the critics (before the activation), a known "
                "stabiliser of off-policy critics; the actor is unchanged, so a policy file is too (paper: none)")
    actor_ema: float = F(0.0, "rate of an exponential moving average of the actor's weights, updated after every "
                              "gradient step; validations, best_policy and policy.pt hold the average while the "
                              "online actor keeps collecting (Polyak/weight averaging of the policy); 0 = none, the "
                              "paper's [-]")
    terminal_reasons: str = F("collision,off_road,ego_lost,success",
                              "episode ends that zero the bootstrap (comma list); a time-out bootstraps (see "
                              "docs/training.md; the paper: collision only)")

    def __post_init__(self) -> None:
        _check(self.hidden >= 1 and self.layers >= 1, "sac.hidden", "need hidden >= 1 and layers >= 1",
               (self.hidden, self.layers))
        _check(self.critics >= 1, "sac.critics", "must be at least 1", self.critics)
        _check(self.lr > 0, "sac.lr", "must be > 0", self.lr)
        _check(0 <= self.lr_final <= 1, "sac.lr_final", "must be in [0, 1]", self.lr_final)
        _check(0 < self.gamma <= 1, "sac.gamma", "must be in (0, 1]", self.gamma)
        _check(0 < self.tau <= 1, "sac.tau", "must be in (0, 1]", self.tau)
        _check(self.batch_size >= 1, "sac.batch_size", "must be >= 1", self.batch_size)
        _check(self.buffer_size >= self.batch_size, "sac.buffer_size", "must be >= sac.batch_size", self.buffer_size)
        ends = REASONS[1:]
        reasons = self.terminal_reasons.split(",") if self.terminal_reasons else []
        _check(all(r in ends for r in reasons), "sac.terminal_reasons",
               f"must be a comma list of {', '.join(ends)}", self.terminal_reasons)
        _check(self.reward_scale > 0, "sac.reward_scale", "must be > 0", self.reward_scale)
        _check(1 <= self.decision_every <= 100, "sac.decision_every", "must be in [1, 100]", self.decision_every)
        _check(self.alpha_init > 0 and 0 <= self.alpha_min <= self.alpha_init, "sac.alpha_min",
               "need alpha_init > 0 and alpha_min in [0, alpha_init] (0 = no floor)", (self.alpha_init, self.alpha_min))
        _check(0 <= self.actor_ema < 1, "sac.actor_ema", "must be in [0, 1)", self.actor_ema)
        _check(self.update_every >= 1 and self.updates_per_round >= 1, "sac.update_every",
               "need update_every >= 1 and updates_per_round >= 1", (self.update_every, self.updates_per_round))


@section("train")
class TrainConfig:
    """A training run: budget, evaluation, checkpoints, workers."""

    method: Trainable = F("ours", "'ours' (SAC outputs z for the MPC), 'ours-plus' (the same, its MPC keeping clear "
                                  "of the obstacles its lidar sees) or 'vanilla-rl' (SAC outputs (a, delta))")
    total_steps: int = F(35_000, "environment steps to collect [steps]")
    seed: int = F(0, "seed of networks, exploration and training episodes")
    workers: int = F(1, "environment worker processes collecting in parallel (one SUMO each) [-]")
    eval_every: int = F(5_000, "steps between evaluations on fixed seeds [steps]")
    eval_episodes: int = F(20, "episodes per periodic evaluation (validation seeds; they select best_policy); the "
                               "training presets: 50 for ours (docs/training.md), 20 for vanilla-rl [-]")
    eval_seed: int = F(100_000, "first validation seed of the periodic evaluations (never a Table I seed)")
    tiebreak_episodes: int = F(100, "further validation episodes (the seeds after the periodic ones) on which the "
                                    "finalists (validations at the best success rate, above 0, or within "
                                    "train.finalist_margin of it) compete once, at the end of the run: the highest "
                                    "success there is best_policy, the earliest of equals; 0: the earliest best "
                                    "always [-]")
    finalist_margin: float = F(0.0, "validations whose success rate is this close to the best (and above 0) join "
                                    "the best in the end-of-run tie-break; 0: exact ties only [-]")
    checkpoint_every: int = F(5_000, "steps between checkpoints [steps]")
    keep_checkpoints: int = F(3, "rotating checkpoints kept [-]")
    threads: int = F(1, "torch intra-op threads of the learner; it updates while the workers step, so on 2 cores a "
                        "second thread spins against them (benchmarks/collection.py) [-]")
    stop_at_success: float = F(1.01, "stop early once a periodic evaluation reaches this success rate [-]")
    logger: Literal["csv", "tensorboard", "wandb", "mlflow"] = F(
        "csv", "where training metrics go besides metrics.csv and evals.csv (always written): 'csv' nothing more; "
               "'tensorboard' event files under the run's logs/ (watch live with tensorboard --logdir); 'wandb' / "
               "'mlflow' offline runs there (pip install -e '.[wandb]' / '.[mlflow]'), through TorchRL's loggers")

    def __post_init__(self) -> None:
        _check(self.total_steps >= 1, "train.total_steps", "must be >= 1", self.total_steps)
        _check(1 <= self.workers <= 64, "train.workers", "must be in [1, 64]", self.workers)
        _check(self.keep_checkpoints >= 1, "train.keep_checkpoints", "must be >= 1", self.keep_checkpoints)
        _check(self.eval_episodes >= 1, "train.eval_episodes", "must be >= 1", self.eval_episodes)
        _check(self.tiebreak_episodes >= 0, "train.tiebreak_episodes", "must be >= 0", self.tiebreak_episodes)
        _check(0.0 <= self.finalist_margin < 1.0, "train.finalist_margin", "must be in [0, 1)", self.finalist_margin)
        _check(self.eval_every >= 1 and self.checkpoint_every >= 1, "train.eval_every",
               "eval_every and checkpoint_every must be >= 1", (self.eval_every, self.checkpoint_every))


#: This release's test block: 100 trial seeds drawn once from [10^6, 10^9) by TEST_BLOCK_DRAW, never used
#: for development, tuning or selection (validation seeds are 100000+, development trials 1000+). The
#: next release reports on a new draw (docs/reproducibility.md).
TEST_BLOCK_DRAW = "numpy.random.default_rng(20261221).integers(10**6, 10**9, size=100)  # release 0.2, 2026-12-21"
TEST_BLOCK = (
    873193653, 839906907, 477985263, 169223324, 877179296, 774383700, 596683596, 203936717, 670622352, 64853975,
    79648622, 748351554, 48074769, 810495250, 764536449, 337408410, 907032039, 899969476, 743563025, 197009942,
    465236263, 554152877, 366797843, 384875443, 332117298, 580172037, 503899470, 898015466, 97222254, 161273061,
    68352617, 796018870, 879017316, 295662191, 846707250, 143629865, 197866412, 52519714, 468795734, 84962024,
    531970687, 565166937, 259881085, 350541425, 805665815, 59724385, 844548319, 217518788, 222338673, 282446592,
    351112138, 660607651, 264759449, 491468294, 432563325, 847138431, 597316359, 647553528, 550204794, 254975591,
    403701974, 863628483, 414734009, 271483381, 784723856, 6378057, 187621417, 50876954, 604324513, 247558173,
    231206754, 900081668, 193170491, 570789954, 128114708, 191477001, 339185065, 345316922, 999971440, 374836279,
    995219698, 3372490, 558956341, 964962495, 143123065, 638197737, 731719006, 217051605, 834233140, 248616069,
    453684661, 467330477, 380373589, 682407715, 59081236, 857721046, 376709720, 763763031, 229357971, 943757482)


@section("eval")
class EvalConfig:
    """Evaluation and comparison trials."""

    trials: int = F(100, "trials per method [-]")
    split: Literal["dev", "test"] = F("dev", "'dev': trial i uses seed + i (the development table, seeds 1000+); "
                                             "'test': the first `trials` seeds of the release's test block "
                                             "(config.TEST_BLOCK; eval.seed unused)")
    seed: int = F(1000, "seed of the first trial (trial i uses seed + i, identical across methods)")
    allow_dirty: bool = F(False, "let a table on the test block run from a tree with uncommitted changes (refused "
                                 "otherwise: a headline table comes from one committed revision)")
    workers: int = F(1, "worker processes (one SUMO each) [-]")
    noise_pct: float = F(0.0, "uniform observation noise, percent of each feature's range (Table III) [%]")
    log_steps: bool = F(True, "write per-step Parquet logs (steps, vehicles) next to episodes.csv")
    backend: Literal["local", "ray"] = F("local", "where jobs run: 'local' (this process, or eval.workers local "
                                                  "processes) or 'ray' (a Ray cluster; pip install -e '.[ray]')")
    ray_address: str = F("", "Ray cluster to join (e.g. 'auto' or 'HEAD_IP:6379'); '' starts a local Ray instance "
                             "with eval.workers CPUs")
    retries: int = F(3, "times the jobs of a dead worker are run again before the run stops with their names [-]")

    def trial_seeds(self) -> list[int]:
        """The seed of each trial, identical across methods."""
        if self.split == "test":
            return list(TEST_BLOCK[: self.trials])
        return list(range(self.seed, self.seed + self.trials))

    def __post_init__(self) -> None:
        _check(self.trials >= 1, "eval.trials", "must be >= 1", self.trials)
        _check(self.split == "dev" or self.trials <= len(TEST_BLOCK), "eval.trials",
               f"the test block has {len(TEST_BLOCK)} seeds", self.trials)
        _check(1 <= self.workers <= 64, "eval.workers", "must be in [1, 64]", self.workers)
        _check(0.0 <= self.noise_pct <= 100.0, "eval.noise_pct", "must be in [0, 100] %", self.noise_pct)
        _check(self.retries >= 0, "eval.retries", "must be >= 0", self.retries)


# ----------------------------------------------------------------------------------- top level


def replace_path(cfg: Any, path: str, value: Any) -> Any:
    """Return ``cfg`` with the dotted field ``path`` set to ``value`` (re-validating each level)."""
    head, _, rest = path.partition(".")
    names = {f.name for f in dataclasses.fields(cfg)}
    if head not in names:
        raise ConfigError(f"{path}: unknown field of {type(cfg).__name__}")
    if rest:
        value = replace_path(getattr(cfg, head), rest, value)
    return dataclasses.replace(cfg, **{head: value})


def to_dict(cfg: Any) -> dict[str, Any]:
    """Plain nested dict (JSON-ready) of a config."""
    return dataclasses.asdict(cfg)


@section("")
class Config:
    """The whole tree. ``mpc.dt_s`` and ``mpc.ego`` are derived from ``env`` (defined once)."""

    env: EnvConfig = field(default_factory=EnvConfig)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mpc", dataclasses.replace(self.mpc, dt_s=self.env.step_s, ego=self.env.ego))



#: Fields the CLI does not expose because they are derived from others.
DERIVED_FIELDS = ("mpc.dt_s", "mpc.ego")


def training_preset(method: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe a training run of ``method`` uses for the fields ``given`` (dotted path -> value) does not
    set. Ours (docs/training.md): r_coll -300, lr 1e-4 decayed to 0, its temperature floored at alpha_init,
    a reference held 5 steps, 50 validation episodes; vanilla-rl: the paper's (r_coll -100, constant
    3e-4, no floor, a decision every step, 20 validation episodes). Ours-plus: ours' recipe with its plans
    up to the car's limit (``mpc.speed_cap_mps`` 0: its MPC keeps clear of what it sees, so the cap that
    kept ours' unconstrained plans slow is lifted). Either way one gradient step per learner transition
    (``update_every / decision_every``)."""
    ours = method in Z_METHODS
    every = given.get("sac.decision_every", 5 if ours else 1)
    update_every = given.get("sac.update_every", SACConfig.update_every)
    return {"env.reward.collision": 3 * PAPER_COLLISION if ours else PAPER_COLLISION,
            "sac.lr": 1e-4 if ours else 3e-4, "sac.lr_final": 0.0 if ours else 1.0,
            "sac.alpha_min": given.get("sac.alpha_init", SACConfig.alpha_init) if ours else 0.0,
            "sac.decision_every": every, "sac.updates_per_round": max(1, round(update_every / every)),
            "train.eval_episodes": 50 if ours else 20, **({"mpc.speed_cap_mps": 0.0} if method == "ours-plus" else {})}


#: The shipped scenarios, one JSON file each.
SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "sumo_nets" / "scenarios"
_SCENARIO_KEYS = ("description", "course", "route", "net", "edges", "config")


@dataclass(frozen=True)
class Scenario:
    """A road and its episodes as data (a JSON file): a one-line ``description``; the road, either the ring
    built from ``road.*`` (no road key), a ``course`` (the first half of a closed, point-symmetric course
    as [length m, curvature 1/m] pieces, ``sim.network.course_points``), an open ``route`` (``{"pieces":
    [[length m, curvature 1/m, lanes], ...], "ramp": [piece, length m, offset m]}``, the ramp optional:
    ``sim.network.build_route``) or a user's ``net`` (a .net.xml of one closed loop of edges, relative to
    the file; with ``edges``, the open route of those edges through it instead); and ``config``, dotted
    settings (``env.episode.goal_distance_m``, ...) applied where the command line gives none."""

    name: str
    path: Path
    description: str
    course: tuple[tuple[float, float], ...]
    values: Mapping[str, Any]
    route: tuple[tuple[float, float, int], ...] = ()
    ramp: tuple[int, float, float] | None = None
    edges: tuple[str, ...] = ()  # a user's net: the open route's edges, in driving order


def scenario_names() -> list[str]:
    """The shipped scenarios' names, sorted."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.json"))


def load_scenario(name_or_path: str) -> Scenario:
    """The scenario called ``name_or_path`` in :data:`SCENARIOS_DIR`, or in the file at that path; a
    ConfigError naming the file and the key when it is missing or malformed (before any SUMO runs)."""
    import json

    path = Path(name_or_path) if name_or_path.endswith(".json") else SCENARIOS_DIR / f"{name_or_path}.json"
    where = f"scenario {name_or_path!r} ({path})"
    if not path.is_file():
        raise ConfigError(f"scenario: {where} does not exist; shipped: {', '.join(scenario_names())}")
    try:
        data = json.loads(path.read_text())
    except ValueError as exc:
        raise ConfigError(f"scenario: {where} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"scenario: {where} must hold a JSON object")
    unknown = sorted(set(data) - set(_SCENARIO_KEYS))
    _check(not unknown, f"scenario.{unknown[0] if unknown else ''}", f"unknown key in {where} (known: "
           f"{', '.join(_SCENARIO_KEYS)})", unknown)
    _check(isinstance(data.get("description"), str) and data["description"].strip() != "", "scenario.description",
           f"{where} needs a one-line description", data.get("description"))
    values = data.get("config", {})
    _check(isinstance(values, dict) and all(isinstance(k, str) for k in values), "scenario.config",
           f"{where}: must map dotted config paths to values", values)
    _check("env.scenario" not in values, "scenario.config", f"{where} cannot name another scenario", values)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
    course = data.get("course", [])
    _check(isinstance(course, list) and all(isinstance(p, list) and len(p) == 2 and p[0] > 0 for p in course),
           "scenario.course", f"{where}: a list of [length m > 0, curvature 1/m] pieces", course)
    course = tuple((float(a), float(b)) for a, b in course)
    if course:
        turn = sum(a * b for a, b in course)
        _check(abs(turn - math.pi) < 1e-3, "scenario.course", f"{where}: its first half must turn by 180 deg",
               math.degrees(turn))
        values = {"env.road.circumference_m": 2 * sum(a for a, _ in course), **values}
    route, ramp = _route(data.get("route"), where)
    if route:
        _check(not course and "net" not in data, "scenario.route", f"{where}: one of course, route and net", route)
        width = values.get("env.road.lane_width_m", RoadConfig.lane_width_m)
        ref, most = route[0][2], max(n for _, _, n in route)
        length = sum(a * (1 + k * ref * width / 2) for a, k, _ in route)  # the pieces run along the left boundary
        values = {"env.road.lanes": ref, "env.road.circumference_m": length,
                  "mpc.ranges.y_ref_m": ((ref / 2 - most + 0.5) * width, (ref / 2 - 0.5) * width), **values}
    if "net" in data:
        _check(not course, "scenario.net", f"{where}: a course or a net, not both", data["net"])
        net = (path.parent / str(data["net"])).resolve()
        _check(net.is_file(), "scenario.net", f"{where}: the net file does not exist", str(net))
        values = {**values, "env.road.net_file": str(net)}
    edges = data.get("edges", [])
    _check(isinstance(edges, list) and all(isinstance(e, str) and e for e in edges), "scenario.edges",
           f"{where}: a list of edge ids", edges)
    _check(not edges or "net" in data, "scenario.edges", f"{where}: edges name a route through its own 'net'", edges)
    return Scenario(path.stem, path, data["description"].strip(), course, values, route, ramp, tuple(edges))


def _route(data: Any, where: str) -> tuple[tuple[tuple[float, float, int], ...], tuple[int, float, float] | None]:
    """A scenario's ``route``: its pieces and its ramp, checked (ConfigError naming the key)."""
    if data is None:
        return (), None
    _check(isinstance(data, dict) and set(data) <= {"pieces", "ramp"} and "pieces" in data, "scenario.route",
           f"{where}: an object with 'pieces' and an optional 'ramp'", data)
    pieces = data["pieces"]
    _check(isinstance(pieces, list) and pieces and all(
        isinstance(p, list) and len(p) == 3 and p[0] > 0 and isinstance(p[2], int) and 1 <= p[2] <= 8
        for p in pieces), "scenario.route.pieces", f"{where}: a list of [length m > 0, curvature 1/m, lanes 1-8]",
        pieces)
    route = tuple((float(a), float(b), int(n)) for a, b, n in pieces)
    ramp = data.get("ramp")
    if ramp is None:
        return route, None
    _check(isinstance(ramp, list) and len(ramp) == 3 and isinstance(ramp[0], int) and 0 < ramp[0] < len(route)
           and ramp[1] > 0 and ramp[2] > 0 and route[ramp[0]][2] == route[ramp[0] - 1][2] + 1, "scenario.route.ramp",
           f"{where}: [piece, length m > 0, offset m > 0] feeding a piece with one lane more than the one before",
           ramp)
    return route, (int(ramp[0]), float(ramp[1]), float(ramp[2]))


def make_config(given: Mapping[str, Any], defaults: Mapping[str, Any] | None = None, train: bool = False) -> Config:
    """The one place a configuration is made: dotted ``given`` values over the scenario's settings (of
    ``env.scenario``), over a command's ``defaults`` and, for a training run (``train``), over its method's
    :func:`training_preset`; ConfigError otherwise."""
    chosen = given.get("env.scenario", (defaults or {}).get("env.scenario", EnvConfig.scenario))
    values = {**(defaults or {}), **load_scenario(chosen).values, **given}
    lanes = values.get("env.road.lanes", RoadConfig.lanes)
    width = values.get("env.road.lane_width_m", RoadConfig.lane_width_m)
    values.setdefault("mpc.ranges.y_ref_m", (-(lanes - 1) * width / 2, (lanes - 1) * width / 2))  # outer lane centres
    if train:
        values = {**training_preset(values.get("train.method", TrainConfig.method), values), **values}
    return build(Config, values)


#: What a config.json written before the presets held for a value resolved later ("the method's"):
#: such a file was written by an evaluation, whose environment paid the paper's r_coll and whose learner
#: settings were unused, so the paper's values stand in.
LEGACY_SENTINELS = {"env.reward.collision": (0.0, PAPER_COLLISION), "sac.lr": (0.0, 3e-4),
                    "sac.lr_final": (-1.0, 1.0), "sac.alpha_min": (-1.0, 0.0), "sac.decision_every": (0, 1),
                    "sac.updates_per_round": (0, 50), "train.eval_episodes": (0, 20)}


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A nested dict as :func:`to_dict` writes it, as the dotted values :func:`build` takes (lists as tuples)."""
    flat: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, Mapping):
            flat.update(flatten(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = tuple(v) if isinstance(v, list) else v
    return flat


def config_from_dict(tree: Mapping[str, Any]) -> Config:
    """The Config of a nested dict as :func:`to_dict` writes it (a run's config.json), strictly: an unknown
    key or invalid value is a ConfigError. Files from before a field existed read as then: no
    ``sac.lr_final`` = a constant rate; the values of :data:`LEGACY_SENTINELS`."""
    flat = flatten(tree)
    flat.setdefault("sac.lr_final", 1.0)  # a run made before the decay existed learned at a constant rate
    for path, (old, new) in LEGACY_SENTINELS.items():
        if flat.get(path) == old:
            flat[path] = new
    return build(Config, flat)


def _walk(cls: type, prefix: str = ""):
    """(dotted path, field, type) of every settable leaf of ``cls`` (derived fields excluded)."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        if path in DERIVED_FIELDS:
            continue
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _walk(tp, path + ".")
        else:
            yield path, f, tp


def leaf_fields(cls: type) -> list[tuple[str, dataclasses.Field, Any]]:
    """(dotted path, field, annotated type) of every settable leaf field of ``cls``."""
    return list(_walk(cls))


def leaf_paths(cls: type) -> list[str]:
    """Dotted paths of every settable leaf field of ``cls`` (derived fields excluded)."""
    return [path for path, _, _ in _walk(cls)]


def parse_text(tp: Any, text: str) -> Any:
    """A value of the annotated type ``tp`` from its text form (tuples comma separated; booleans
    true/false, yes/no, on/off, 1/0); ConfigError (a ValueError) when the text does not parse. The
    configuration re-checks the value."""
    origin = typing.get_origin(tp)
    try:
        if origin is tuple:
            (inner, *_) = typing.get_args(tp)
            return tuple(inner(v) for v in text.split(","))
        if origin is Literal:
            return text
        if tp is bool:
            if text.lower() in ("1", "true", "yes", "on"):
                return True
            if text.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(f"expected true/false, got {text!r}")
        return tp(text)
    except ValueError as exc:
        raise ConfigError(str(exc)) from exc


def parse_value(cls: type, path: str, text: str) -> Any:
    """The value of the field ``path`` of ``cls`` from its text (a tuple's parts separated by ':' here, since
    ',' separates a sweep's values); ConfigError for an unknown path or text that does not parse."""
    for p, _, tp in _walk(cls):
        if p == path:
            return parse_text(tp, text.replace(":", ",") if typing.get_origin(tp) is tuple else text)
    raise ConfigError(f"{path}: unknown configuration field")


def build(cls: type, overrides: Mapping[str, Any], base: Any = None, prefix: str = "") -> Any:
    """Construct ``cls`` bottom-up from dotted overrides; an unknown key or bad value raises ConfigError."""
    if not prefix:
        unknown = sorted(k for k in overrides if k not in set(leaf_paths(cls))
                         and not any(k == d or k.startswith(d + ".") for d in DERIVED_FIELDS))
        if unknown:
            more = f" (and {len(unknown) - 1} more: {', '.join(unknown[1:])})" if len(unknown) > 1 else ""
            raise ConfigError(f"{unknown[0]}: unknown field of {cls.__name__}{more}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        path = f"{prefix}{f.name}"
        sub_base = getattr(base, f.name) if base is not None else None
        if dataclasses.is_dataclass(hints[f.name]) and path not in DERIVED_FIELDS:
            kwargs[f.name] = build(hints[f.name], overrides, sub_base, path + ".")
        elif path in overrides:
            kwargs[f.name] = overrides[path]
        elif base is not None:
            kwargs[f.name] = sub_base
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix.rstrip('.') or cls.__name__}: {exc}") from exc
