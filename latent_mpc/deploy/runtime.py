"""The deployed controller: an exported policy (ONNX) and its MPC (serialized CasADi functions), run with
numpy, onnxruntime and casadi alone (and the platform's pure array modules: ``sim.perception``, ``sim.geometry``,
``sim.lidar``, which import numpy only).

``Controller.load(DIR)`` checks the export against its ``manifest.json`` before anything runs: the
format, every file's sha256, the CasADi version the functions were serialized with, the actor's input
and output sizes and the MPC's problem sizes; whatever differs is named in the :class:`ExportError`.
``act(obs)`` then does what the platform does each step: the policy decides every ``decision_every``
steps (held in between), ours' reference MPC plans from the current state with the decision in force,
warm-started from its last converged plan, and only a converged plan is actuated (else the shifted
previous plan, then the vehicle's safe stop). The step's :class:`StepStatus` says which.

The MPC reads its state from the observation (distance to the goal, lateral offset, heading, speed:
its first four entries) unless the caller passes the state it has in double precision (``frenet``,
``x_goal_m``), as the platform's environment does. Ours-plus also perceives: each step its lidar scan (in the
observation) is placed on the export's map (``map.json``) from the ego's pose on it (``pose``: X, Y, yaw, which
a vehicle's localization gives), grouped into objects and tracked from the scan before (``sim.perception``, as
the platform does), and its MPC keeps clear of them; without ``frenet`` its state is the pose's in the map's
frame.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from latent_mpc.atomic import sha256_file
from latent_mpc.config import EgoConfig, LidarConfig, MPCConfig, build, flatten
from latent_mpc.control import GuardedMPC, ReferenceMPC, ReferenceTracker
from latent_mpc.sim.geometry import LaneMap, to_frenet
from latent_mpc.sim.lidar import beam_angles
from latent_mpc.sim.perception import COLUMNS, perceive

EXPORT_FORMAT = "latent-mpc-export/3"  # /2: the MPC carries its cold-start law and solver options; /3: ours-plus
READS = ("latent-mpc-export/2", EXPORT_FORMAT)  # a /2 export (ours, vanilla-rl) is a /3 one without perception
MANIFEST = "manifest.json"
MAP = "map.json"  # ours-plus: the road its perception reads (sim.geometry.LaneMap.to_dict)
#: the MPC each planned method's export carries (``deploy.export`` writes them)
MPCS = {"ours": ReferenceMPC, "ours-plus": GuardedMPC}


class ExportError(RuntimeError):
    """An export that cannot be used; the message names the file and what differs from its manifest."""


class ObservationError(ValueError):
    """An observation that cannot be acted on (wrong length, NaN or inf); no action is returned."""


@dataclass(frozen=True)
class StepStatus:
    """What the last :meth:`Controller.act` did."""

    decided: bool  # the policy was asked this step (else the decision in force was held)
    decision: np.ndarray  # the policy's output in force: z for ours, (a, delta) for vanilla-rl
    source: str  # 'mpc' (a converged plan), 'shifted' (the previous plan), 'stop' or 'policy' (vanilla-rl)
    converged: bool  # the MPC converged this step (False without an MPC)
    solve_time_s: float  # the MPC's solver time this step [s] (NaN without an MPC)
    act_time_s: float  # the whole act() call [s]
    objects: int = 0  # ours-plus: the objects its perception kept clear of this step

    @property
    def fallback(self) -> bool:
        return self.source in ("shifted", "stop")


def read_manifest(root: str | Path) -> dict:
    """The manifest of the export in ``root``, its files checked against their sha256; ExportError otherwise."""
    root = Path(root)
    try:
        man = json.loads((root / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ExportError(f"{root / MANIFEST} is missing or unreadable: {exc}") from exc
    if man.get("format") not in READS:
        raise ExportError(f"{root / MANIFEST}: format {man.get('format')!r}, this runtime reads {' or '.join(READS)}")
    for name, want in man["files"].items():
        path = root / name
        if not path.exists():
            raise ExportError(f"{path}: listed in the manifest but missing")
        got = sha256_file(path)
        if got != want:
            raise ExportError(f"{path}: sha256 {got[:12]}... differs from the manifest's {want[:12]}... (damaged or "
                              "replaced)")
    return man


class Controller:
    """An exported controller; see the module docstring. Build it with :meth:`load`."""

    def __init__(self, root: Path, manifest: dict, actor, tracker: ReferenceTracker | None, mpc_cfg: MPCConfig | None,
                 ego: EgoConfig, road: LaneMap | None = None):
        self.root, self.manifest, self._actor, self._tracker = root, manifest, actor, tracker
        self.mpc_cfg, self.ego, self.road = mpc_cfg, ego, road
        self.lidar = build(LidarConfig, manifest["observation"]["lidar"])
        self._beams = beam_angles(self.lidar)
        self.step_s = float(manifest["step_s"])  # also the time between two scans perception tracks across
        self.obs_size = int(manifest["observation"]["size"])
        self.every = int(manifest["decision_every"])
        self._input = actor.get_inputs()[0].name
        self.status: StepStatus | None = None
        self.solution = None
        self.reset()

    @classmethod
    def load(cls, root: str | Path, threads: int = 1) -> Controller:
        """Load and check the export in ``root`` (ExportError naming what differs); ``threads``: onnxruntime's
        intra-op threads (one core by default, as on a vehicle's computer)."""
        import casadi as ca
        import onnxruntime as ort

        root = Path(root)
        man = read_manifest(root)
        want = man["runtime"]["casadi"]
        if ca.__version__ != want:
            raise ExportError(f"{root}: the MPC was serialized with CasADi {want}, this is CasADi {ca.__version__}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
        try:
            actor = ort.InferenceSession(str(root / "actor.onnx"), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for unreadable models
            raise ExportError(f"{root / 'actor.onnx'} cannot be loaded: {exc}") from exc
        n_obs, n_act = int(man["observation"]["size"]), len(man["action"]["low"])
        shape_in, shape_out = actor.get_inputs()[0].shape, actor.get_outputs()[0].shape
        if shape_in[-1] != n_obs or shape_out[-1] != n_act:
            raise ExportError(f"{root / 'actor.onnx'}: maps {shape_in[-1]} observations to {shape_out[-1]} actions, "
                              f"the manifest says {n_obs} to {n_act}")
        ego = build(EgoConfig, man["vehicle"])
        tracker, mpc_cfg, road = None, None, None
        if man["method"] in MPCS:
            mpc_cfg = build(MPCConfig, flatten(man["mpc"]))
            try:
                mpc = MPCS[man["method"]].load(mpc_cfg, root / "mpc")
            except (OSError, RuntimeError, ValueError) as exc:  # casadi raises RuntimeError for bad files
                raise ExportError(f"{root / 'mpc'}: {exc}") from exc
            tracker = ReferenceTracker(mpc, ego)
        if man.get("perception"):
            try:
                road = LaneMap.from_dict(json.loads((root / man["perception"]["map"]).read_text()))
            except (OSError, KeyError, TypeError, ValueError) as exc:
                raise ExportError(f"{root / MAP}: not a map this runtime reads: {exc}") from exc
        return cls(root, man, actor, tracker, mpc_cfg, ego, road)

    def reset(self) -> None:
        """A new episode: decide at the next step, no warm start, no previous plan, control or objects."""
        self._left, self._decision, self._x_m = 0, None, 0.0
        self._seen = np.zeros((0, len(COLUMNS)))
        if self._tracker is not None:
            self._tracker.reset()

    def act(self, obs, frenet=None, x_goal_m: float | None = None, pose=None) -> tuple[float, float]:
        """(a [m/s^2], delta [rad]) for observation ``obs``; ``frenet`` (x [m], y [m], psi [rad], v [m/s]) and
        ``x_goal_m`` (the goal along the route [m]) give the MPC its state in double precision (else from
        ``obs``, or for ours-plus from ``pose``). ``pose`` (X [m], Y [m], yaw [rad] on the export's map): ours-plus
        needs it to place its lidar's returns. ObservationError for an observation of the wrong length or with
        NaN/inf, or ours-plus without a finite pose; no action is returned then."""
        t0 = time.perf_counter()
        o = np.asarray(obs, dtype=np.float64).reshape(-1)
        if o.shape != (self.obs_size,) or not np.all(np.isfinite(o)):
            raise ObservationError(f"observation must be {self.obs_size} finite numbers (the manifest's layout), got "
                                   f"{o.size} with {int(np.sum(~np.isfinite(o)))} non-finite")
        if self.road is not None:
            pose = None if pose is None else np.asarray(pose, dtype=np.float64).reshape(-1)[:3]
            if pose is None or pose.size != 3 or not np.all(np.isfinite(pose)):
                raise ObservationError("ours-plus perceives on its map: act() needs the ego's pose (X [m], Y [m], "
                                       f"yaw [rad]) on it, got {pose!r}")
        decided = self._left == 0
        if decided:
            self._decision = self._actor.run(None, {self._input: o[None]})[0][0]
            self._left = self.every
        self._left -= 1
        self.solution = None  # the MPC's solve of this step (an MPCSolution), for logs and pictures
        seen = None
        if self._tracker is None:  # vanilla-rl: the decision is the control
            u, source, ok, solve = self._decision, "policy", False, float("nan")
        else:
            if frenet is None:
                frenet, x_goal_m = self._state(o, pose)
            if self.road is not None:
                seen = self._seen = perceive(o[4:4 + self.lidar.beams], self._beams, self.lidar, pose,
                                             np.asarray(frenet, dtype=np.float64)[:2], self.road, self._seen,
                                             self.step_s)
            u, source, self.solution, _ = self._tracker.control(self._decision, frenet, float(x_goal_m), seen)
            sol = self.solution
            ok, solve = bool(sol is not None and sol.success), sol.solve_time_s if sol is not None else float("nan")
        self.status = StepStatus(decided, self._decision.copy(), source, ok, solve, time.perf_counter() - t0,
                                 0 if seen is None else len(seen))
        return float(u[0]), float(u[1])

    def _state(self, o: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, float]:
        """The MPC's state and goal [m] from the observation: x = 0 and the goal at its distance, or on a map the
        pose's (x, y, psi) in its frame (x on the lap nearest the last step's) with the observation's speed."""
        if self.road is None:  # no map (ours): the pose, if given, is not read
            return np.array([0.0, o[1], o[2], o[3]], dtype=np.float64), float(o[0])
        x, y, psi, _ = to_frenet(self.road.line, pose[0], pose[1], pose[2], self._x_m)
        self._x_m = float(x[0])
        return np.array([self._x_m, y[0], psi[0], o[3]], dtype=np.float64), self._x_m + float(o[0])

