"""The one owner of the libsumo connection, and SUMO's conventions.

libsumo holds a single simulation per process, and a second ``libsumo.start`` silently replaces
the first; :class:`SumoSim` therefore refuses a second live instance in the same process (run
parallel environments in worker processes). Everything that knows SUMO's conventions lives here:
a vehicle's SUMO position is its front-bumper centre and its angle is degrees clockwise from north;
the rest of the platform uses box centres and radians counter-clockwise from east.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import ClassVar

import libsumo
import numpy as np

from latent_mpc.config import EgoConfig, SumoConfig, VehicleType
from latent_mpc.sim.network import Road

EGO_ID = "ego"
EGO_TYPE = "ego"
_VARS = (libsumo.VAR_POSITION, libsumo.VAR_ANGLE, libsumo.VAR_SPEED, libsumo.VAR_LANE_INDEX, libsumo.VAR_LANE_ID)


class SumoError(RuntimeError):
    """A SUMO failure, wrapped with what the platform was doing when it happened."""


# ------------------------------------------------------------------------------- conventions


def sumo_angle_to_yaw(angle_deg: np.ndarray | float) -> np.ndarray | float:
    """SUMO angle (deg, clockwise from north) -> yaw (rad, counter-clockwise from east)."""
    return np.deg2rad(90.0 - np.asarray(angle_deg))


def yaw_to_sumo_angle(yaw_rad: float) -> float:
    """Yaw (rad, counter-clockwise from east) -> SUMO angle (deg, clockwise from north) in [0, 360)."""
    return (90.0 - math.degrees(yaw_rad)) % 360.0


def front_to_center(x: np.ndarray, y: np.ndarray, yaw_rad: np.ndarray, length_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SUMO front-bumper position -> box centre [m]."""
    return x - 0.5 * length_m * np.cos(yaw_rad), y - 0.5 * length_m * np.sin(yaw_rad)


def center_to_front(X: float, Y: float, yaw_rad: float, length_m: float) -> tuple[float, float]:
    """Box centre -> SUMO front-bumper position [m]."""
    return X + 0.5 * length_m * math.cos(yaw_rad), Y + 0.5 * length_m * math.sin(yaw_rad)


# ------------------------------------------------------------------------------------ routes


def write_routes(path: Path, road: Road, ego: EgoConfig, types: tuple[VehicleType, ...], repeats: int,
                 lane_speed_mps: float, speed_scale: float) -> Path:
    """Route file: vehicle types, one participants' route (around the ring, or to an open route's end) and one
    one-edge ego route starting on each edge.

    The ego's route is deliberately short: ``moveToXY`` searches the whole route and costs ~70 ms
    a call on a long repeated one, ~10 us on a short one.
    """
    root = ET.Element("routes")
    ET.SubElement(root, "vType", id=EGO_TYPE, vClass="passenger", length=f"{ego.length_m}", width=f"{ego.width_m}",
                  maxSpeed=f"{ego.v_max_mps}", color="220,30,30", minGap="0.5")
    for t in dict.fromkeys(types):
        mean = min(t.max_speed_mps * speed_scale / lane_speed_mps, 1.5)
        ET.SubElement(root, "vType", id=t.name, vClass=t.vclass, length=f"{t.length_m}", width=f"{t.width_m}",
                      maxSpeed=f"{lane_speed_mps * 1.5}", accel=f"{t.accel_mps2}", decel=f"{t.decel_mps2}",
                      speedFactor=f"normc({mean:.4f},{0.1 * mean:.4f},{0.7 * mean:.4f},{1.3 * mean:.4f})",
                      lcSpeedGain="2.0", lcKeepRight="0.5", color=t.color, minGap="2.0")
    n = len(road.edges)
    for k in range(n):  # a ring's participants circle it; an open route's drive to its end and leave
        if road.closed:
            ET.SubElement(root, "route", id=f"ring_{k}", edges=" ".join(road.edges[(k + i) % n] for i in range(n)),
                          repeat=str(repeats))
        else:
            ET.SubElement(root, "route", id=f"ring_{k}", edges=" ".join(road.edges[k:]))
    for k in range(n):
        ET.SubElement(root, "route", id=f"ego_{k}", edges=road.edges[k])
    if road.ramp_route:
        ET.SubElement(root, "route", id="ramp", edges=" ".join(road.ramp_route))
    ET.ElementTree(root).write(path, xml_declaration=True, encoding="UTF-8")
    return path


# -------------------------------------------------------------------------------- connection


class SumoSim:
    """Start, reload, step and close the process's one SUMO simulation, and read vehicle poses."""

    _live: ClassVar["SumoSim | None"] = None

    def __init__(self, net: Path, routes: Path, cfg: SumoConfig, step_s: float):
        self.net, self.routes, self.cfg, self.step_s = Path(net), Path(routes), cfg, step_s
        self.started = False
        self._healthy = True
        self.resets = 0  # simulations started or reloaded so far

    def _args(self, seed: int) -> list[str]:
        args = ["-n", str(self.net), "-r", str(self.routes), "--step-length", f"{self.step_s}",
                "--seed", str(int(seed)), "--no-step-log", "true", "--no-warnings", "true",
                "--collision.action", self.cfg.collision_action, "--collision.check-junctions", "true",
                "--collision.mingap-factor", "0", "--time-to-teleport", "-1", "--lanechange.duration", "2.0",
                "--default.action-step-length", f"{self.step_s}"]
        if self.cfg.fcd_output:  # '{reset}' in the name gives every episode its own file
            args += ["--fcd-output", self.cfg.fcd_output.replace("{reset}", str(self.resets + 1))]
        return args + self.cfg.extra_args.split()

    def start(self, seed: int) -> None:
        """Start SUMO (first call) or reload it (later calls) with a fresh seed."""
        live = SumoSim._live
        if live is not None and live is not self:
            raise SumoError("libsumo already runs a simulation in this process (one per process): close the "
                            "other environment first, or run parallel environments in separate processes")
        try:
            if self.started and self._healthy:
                libsumo.load(self._args(seed))
            else:
                if self.started:
                    self._close_quietly()
                libsumo.start(["sumo"] + self._args(seed))
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as exc:
            self.started, SumoSim._live = False, None
            raise SumoError(f"starting SUMO with {self.net} / {self.routes} failed: {exc}") from exc
        self.started, self._healthy = True, True
        self.resets += 1
        SumoSim._live = self

    def _close_quietly(self) -> None:
        try:
            libsumo.close()
        except (libsumo.TraCIException, libsumo.FatalTraCIError):
            pass

    def close(self) -> None:
        """Close the simulation if this object started it."""
        if self.started:
            self._close_quietly()
        self.started = False
        if SumoSim._live is self:
            SumoSim._live = None

    def call(self, what: str, fn, *args, **kwargs):
        """Run a libsumo call; wrap its two unrelated exception classes into :class:`SumoError`."""
        try:
            return fn(*args, **kwargs)
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as exc:
            self._healthy = False
            raise SumoError(f"SUMO failed while {what}: {exc}") from exc

    # --------------------------------------------------------------------------- vehicles

    def add_vehicle(self, vid: str, route: str, vtype: str, lane: int, lane_pos_m: float, speed_mps: float) -> None:
        """Insert a vehicle now at a lane position (front bumper) [m] and speed [m/s]."""
        self.call(f"adding {vid}", libsumo.vehicle.add, vid, route, typeID=vtype, depart="now",
                  departLane=str(lane), departPos=f"{lane_pos_m:.3f}", departSpeed=f"{speed_mps:.3f}")

    def prepare_ego(self) -> None:
        """The ego follows only our commands: no SUMO speed or lane-change logic."""
        self.call("configuring the ego", libsumo.vehicle.setSpeedMode, EGO_ID, 0)
        self.call("configuring the ego", libsumo.vehicle.setLaneChangeMode, EGO_ID, 0)

    def subscribe(self, ids: list[str]) -> None:
        """Subscribe to pose, speed and lane of the given vehicles (read once per step)."""
        for vid in ids:
            self.call(f"subscribing {vid}", libsumo.vehicle.subscribe, vid, _VARS)

    def step(self) -> None:
        """Advance SUMO by one step."""
        self.call("stepping the simulation", libsumo.simulationStep)

    def move_ego(self, X: float, Y: float, yaw_rad: float, length_m: float) -> None:
        """Place the ego's box centre at (X, Y) with heading yaw (keepRoute=2: any edge)."""
        xf, yf = center_to_front(X, Y, yaw_rad, length_m)
        self.call("moving the ego", libsumo.vehicle.moveToXY, EGO_ID, "", -1, xf, yf,
                  yaw_to_sumo_angle(yaw_rad), 2)

    def read(self) -> dict[str, dict[int, object]]:
        """Subscription results of this step: vehicle id -> {variable: value}."""
        return self.call("reading vehicles", libsumo.vehicle.getAllSubscriptionResults)

    def pending(self) -> int:
        """Vehicles SUMO could not insert yet."""
        return len(self.call("reading pending vehicles", libsumo.simulation.getPendingVehicles))

    def ego_collisions(self) -> list[str]:
        """Ids of vehicles SUMO reports in a collision with the ego this step."""
        cols = self.call("reading collisions", libsumo.simulation.getCollisions)
        return [c.victim if c.collider == EGO_ID else c.collider for c in cols if EGO_ID in (c.collider, c.victim)]

    @staticmethod
    def on_lane(results: dict[str, dict[int, object]], vid: str) -> bool:
        """Whether the vehicle is in the simulation and mapped onto a lane (SUMO gives '' when not)."""
        r = results.get(vid)
        return r is not None and r.get(libsumo.VAR_LANE_ID, "") != ""

    @staticmethod
    def poses(results: dict[str, dict[int, object]], ids: list[str], lengths_m: np.ndarray) -> tuple[list[int], np.ndarray]:
        """(present indices, (k, 5) array of centre X, Y, yaw, speed, lane index) for the given ids."""
        raw, present = [], []
        for i, vid in enumerate(ids):
            r = results.get(vid)
            if r is not None:
                x, y = r[libsumo.VAR_POSITION]
                raw.append((x, y, r[libsumo.VAR_ANGLE], r[libsumo.VAR_SPEED], r[libsumo.VAR_LANE_INDEX]))
                present.append(i)
        if not present:
            return present, np.zeros((0, 5))
        a = np.array(raw, dtype=float)
        yaw = sumo_angle_to_yaw(a[:, 2])
        cx, cy = front_to_center(a[:, 0], a[:, 1], yaw, lengths_m[present])
        return present, np.column_stack([cx, cy, yaw, a[:, 3], a[:, 4]])
