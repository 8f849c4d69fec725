"""``python -m latent_mpc train``: SAC for ours (z -> MPC) or Vanilla-RL, with checkpoints and resume.

Algorithm 2 of the paper: uniformly random actions for the first ``sac.init_random_steps``, then the
policy; ``sac.updates_per_round`` gradient steps per ``sac.update_every`` env steps, spread evenly and
run while the workers compute the next step (collection and learning overlap; the policy that acts
has seen every update owed before that step). The learner sees rewards clipped at
``sac.reward_clip`` and scaled by ``sac.reward_scale``, and a terminal flag only for
``sac.terminal_reasons``. Collection always runs ``train.workers`` worker processes (one SUMO each);
validations run the deterministic policy on the seeds ``train.eval_seed`` + i, spread over
``train.workers`` processes like a comparison's trials. At a checkpoint the episodes in flight are
abandoned and the next ones started (seeded from the run seed and their index), so a resumed run
continues exactly as an uninterrupted one would.

``train()`` is the algorithm; its parts are small factories and objects: :class:`EnvFactory` (a worker's
env), :class:`Collector` (the worker processes behind the decision hold,
``latent_mpc.learning.hold.DecisionHold``, which emits one SMDP transition per held decision),
:func:`new_agent` (TorchRL's SAC with its replay buffer), :class:`Selection` (validations, best_policy
and the end-of-run tie-break), :class:`TrainLogs` (the CSVs and the ``train.logger``) and the
checkpoint helpers.

Why not TorchRL's collectors: their policy acts inside the collection loop and they hand back whole
batches of frames, while here each gradient step overlaps one env step of the workers
(``step_async`` / ``step_wait``) and the acting policy has seen every update owed before that step;
each worker keeps its own decision clock; and an exact resume needs episodes that restart, seeded by
their index, at every checkpoint, since a SUMO simulation cannot be saved in a collector's state.
Moving to them would reorder the data (a 3,000-step run's policy.pt would no longer be the same).

Outputs in the run directory: config.json, run.json (with the sha256 of every checkpoint file a resume
read), metrics.csv (one row per training episode), logs/ (with ``train.logger`` other than csv),
evals.csv (one row per periodic evaluation), checkpoints/step_*/, policy.pt (+ .json), best_policy.pt
(the best validation; it and the validations that tie it, or come within ``train.finalist_margin`` of
it, wait in tied/ and, at the end, face ``train.tiebreak_episodes`` further validation seeds:
tiebreaks.csv; then in finalists/), validation_policy.pt (the one
last validated); with ``sac.actor_ema`` these hold the averaged actor and online_policy.pt the online
one at the end.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import shutil
import time
from pathlib import Path
from typing import NamedTuple

import gymnasium as gym
import numpy as np
import torch

from latent_mpc.atomic import replacing
from latent_mpc.config import Config, ConfigError, replace_path
from latent_mpc import faults
from latent_mpc.harness import stopping
from latent_mpc.harness.compare import evaluate_methods
from latent_mpc.harness.episodes import rates
from latent_mpc.harness.progress import Progress
from latent_mpc.harness.rundir import new_run_dir, record_inputs, stored_config, write_run_info
from latent_mpc.harness.selection import is_finalist, tiebreak_winner
from latent_mpc.learning import checkpoint
from latent_mpc.learning.hold import DecisionHold
from latent_mpc.learning.policy import copy_policy, save_policy
from latent_mpc.learning.sac import SACAgent
from latent_mpc.methods.registry import USES_ORACLE, method_env
from latent_mpc.sim import RingRoadEnv

log = logging.getLogger(__name__)
WORKER_ERRORS = (EOFError, BrokenPipeError, ConnectionResetError, RuntimeError)
MAX_WORKER_RESTARTS = 5  # like compare's pool: more deaths than this in one run end it with an error


def episode_seed(seed: int, episode: int) -> int:
    """Seed of training episode ``episode`` of a run seeded ``seed`` (disjoint from evaluation seeds)."""
    return seed * 1_000_003 + episode


class CsvLog:
    """Append-only CSV with a fixed header (survives resume)."""

    def __init__(self, path: Path, fields: list[str]):
        self.path, self.fields = path, fields
        if not path.exists():
            with open(path, "w", newline="") as f:
                csv.DictWriter(f, fields).writeheader()

    def write(self, row: dict) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.fields, extrasaction="ignore").writerow(row)

    def keep(self, wanted) -> int:
        """Atomically drop the rows for which ``wanted(row)`` is false, and any row a kill cut short
        (a resume rewinds the log to its checkpoint); returns how many rows were dropped."""
        with open(self.path, newline="") as f:
            rows = list(csv.DictReader(f))
        good = [r for r in rows if None not in r and None not in r.values() and wanted(r)]
        with replacing(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, self.fields)
            w.writeheader()
            w.writerows(good)
        return len(rows) - len(good)


METRICS = ["step", "episode", "seed", "return", "reason", "success", "collision", "timeout", "off_road", "steps",
           "mean_speed_mps", "fallbacks", "converged_pct", "fallback_pct", "solve_time_mean_s", "env_steps_per_s",
           "updates", "updates_per_s",
           "loss_q", "loss_actor", "loss_alpha", "alpha", "entropy", "lr", "wall_s"]
EVALS = ["step", "updates", "wall_s", "episodes", "success_rate", "collision_rate", "timeout_rate", "off_road_rate",
         "mean_speed_mps", "mean_return"]
TIEBREAKS = ["round", "step", "episodes", "seed", "validation_success_rate", "success_rate", "collision_rate",
             "mean_speed_mps", "selected"]


def validation_config(cfg: Config, seed: int, episodes: int) -> Config:
    """``cfg`` evaluating ``episodes`` validation seeds from ``seed`` on ``train.workers`` local processes,
    without noise or step logs, and never on the test block, whatever ``eval`` says."""
    ev = dataclasses.replace(cfg.eval, trials=episodes, seed=seed, split="dev", workers=cfg.train.workers,
                             noise_pct=0.0, log_steps=False, backend="local")
    return replace_path(cfg, "eval", ev)


def validate(cfg: Config, policy: Path, seed: int, episodes: int, label: str = "validation episodes") -> dict:
    """The deterministic ``policy`` on the validation seeds ``seed`` + i, spread over ``train.workers``
    processes as a comparison's trials are: rates and means."""
    tc = cfg.train
    rows, _, _ = evaluate_methods(validation_config(cfg, seed, episodes), [tc.method], {tc.method: str(policy)},
                                  label=label)
    rate = lambda key: float(np.mean([r[key] for r in rows]))  # noqa: E731
    return {"episodes": len(rows), "success_rate": rate("success"), "collision_rate": rate("collision"),
            "timeout_rate": rate("timeout"), "off_road_rate": rate("off_road"),
            "mean_speed_mps": rate("mean_speed_mps"), "mean_return": rate("return")}


def evaluate(cfg: Config, run: Path, agent: SACAgent, step: int) -> dict:
    """The periodic validation (``train.eval_episodes`` from ``train.eval_seed``) of the agent's policy,
    which travels as ``run/validation_policy.pt``; the workers' training episodes wait meanwhile."""
    tc = cfg.train
    path = save_policy(run / "validation_policy.pt", agent, tc.method, cfg, {"step": step, "seed": tc.seed})
    return validate(cfg, path, tc.eval_seed, tc.eval_episodes)


def tied_policies(run: Path) -> list[Path]:
    """The finalists waiting in ``run/tied/`` for the end-of-run tie-break, in step order (those whose
    sidecar, written after the policy, is there)."""
    return sorted(p.with_suffix(".pt") for p in (run / "tied").glob("step_*.json"))


def keep_finalist(run: Path, res: dict, best: float, margin: float) -> None:
    """If ``run/validation_policy.pt``'s validation ``res`` succeeded at all and is the best so far
    (``best``, which includes it) or within ``margin`` of it, copy it into ``run/tied/``; drop the
    finalists a new best left more than ``margin`` behind. The tie-break reads only these copies, so a
    killed one decides the same when rerun."""
    if not is_finalist(res["success_rate"], best, margin):
        return
    side = {**json.loads((run / "validation_policy.json").read_text()), "eval": res}
    copy_policy(run / "validation_policy.pt", run / "tied" / f"step_{side['step']:09d}.pt", side)
    for p in tied_policies(run):
        if not is_finalist(json.loads(p.with_suffix(".json").read_text())["eval"]["success_rate"], best, margin):
            p.with_suffix(".json").unlink()  # the sidecar first: a policy without one is no finalist
            p.unlink()


def break_ties(cfg: Config, run: Path, round_step: int) -> list[dict]:
    """The finalists in ``run/tied/`` (best_policy and the validations that tied its success rate or came
    within ``train.finalist_margin`` of it) face ``train.tiebreak_episodes`` further validation seeds (those
    after the periodic ones): the highest success there becomes best_policy, the earliest of equals, so
    the choice rests on more validation data instead of on which came first or on 20 noisy episodes;
    Table I's seeds are never involved. Run once, at the end of training, so finalists a later validation
    beats cost nothing. Returns tiebreaks.csv's rows."""
    tc = cfg.train
    seed, n = tc.eval_seed + tc.eval_episodes, tc.tiebreak_episodes
    entrants = tied_policies(run)
    sides = [json.loads(p.with_suffix(".json").read_text()) for p in entrants]
    results = [validate(cfg, p, seed, n, f"tie-break episodes ({i + 1}/{len(entrants)})")
               for i, p in enumerate(entrants)]
    win = tiebreak_winner([r["success_rate"] for r in results])
    copy_policy(entrants[win], run / "best_policy.pt", {**sides[win], "tiebreak_eval": results[win]})
    log.info(f"[eval] {len(entrants)} finalists on {n} further validation episodes: "
             + ", ".join(f"step {d['step']} {r['success_rate']:.0%} (validation {d['eval']['success_rate']:.0%})"
                         for d, r in zip(sides, results))
             + f"; best_policy is step {sides[win]['step']}")
    return [{"round": round_step, "step": d["step"], "episodes": n, "seed": seed,
             "validation_success_rate": d["eval"]["success_rate"], "success_rate": r["success_rate"],
             "collision_rate": r["collision_rate"], "mean_speed_mps": r["mean_speed_mps"], "selected": i == win}
            for i, (d, r) in enumerate(zip(sides, results))]


def _new_stats(seed: int, episode: int) -> dict:
    """Running totals of one episode in collection."""
    return {"return": 0.0, "steps": 0, "fallbacks": 0, "converged": 0, "seed": seed, "episode": episode, "solve": []}


def _account(st: dict, reward: float, mlog: dict, i: int) -> None:
    """Add one step of vector entry ``i`` to an episode's running totals (``mlog``: the step's MPC log)."""
    st["return"] += reward
    st["steps"] += 1
    st["fallbacks"] += int(bool(mlog["fallback"][i])) if "fallback" in mlog else 0
    solve_time_s = float(mlog["solve_time_s"][i]) if "solve_time_s" in mlog else np.nan
    if np.isfinite(solve_time_s):
        st["solve"].append(solve_time_s)
        st["converged"] += int(bool(mlog["mpc_success"][i]))


class Batch(NamedTuple):
    """What one collection step gives the learner and the logs."""

    transitions: tuple  # (observations, actions, discounted returns, next observations, terminal flags)
    rows: list[dict]  # metrics.csv rows of the episodes that ended


class Collector:
    """Steps ``train.workers`` envs, each in its own process (one vector env for any number), through the
    decision hold (:class:`~latent_mpc.learning.hold.DecisionHold`), with one policy.

    Episodes are numbered in the order they start and episode ``k`` is seeded ``episode_seed(run
    seed, k)``, so collection depends only on the run seed. :meth:`cut` abandons the episodes in flight
    (their transitions stay in the buffer and bootstrap) and starts the next ones: done at every
    checkpoint, it leaves nothing a checkpoint cannot hold, so a resumed run continues exactly. A dead
    worker process is reported, the pool restarted (bounded) and collection goes on.
    """

    def __init__(self, cfg: Config, make_env, seed: int, next_episode: int):
        self.cfg, self.make_env = cfg, make_env
        self.workers = cfg.train.workers
        self.seed, self.episode = seed, next_episode  # episode: the index the next started episode gets
        self.restarts = 0
        self.vec: DecisionHold | None = None
        self._stats: list[dict] = []
        self._sent: Exception | None = None  # a failure of the last send(), raised by receive()
        self._terminal = set(cfg.sac.terminal_reasons.split(","))
        #: every received step, all envs together: its count, MPC solves and how many converged, MPC solve time
        #: and env.step() time [s]
        self.totals = {"steps": 0, "solves": 0, "converged": 0, "solve_s": 0.0, "env_step_s": 0.0}

    @property
    def obs(self) -> np.ndarray:
        """The latest observation of every env."""
        return self.vec.obs

    def _reset(self, mask: np.ndarray) -> None:
        """Start the next episodes in the envs of ``mask`` (the others keep running)."""
        seeds: list[int | None] = [None] * self.workers
        for i in np.flatnonzero(mask):
            seeds[i] = episode_seed(self.seed, self.episode)
            self._stats[i] = _new_stats(seeds[i], self.episode)
            self.episode += 1
        self.vec.reset(seed=seeds, options={"reset_mask": mask})

    def start(self) -> None:
        """Start the worker processes and one episode in each."""
        fns = [self.make_env] * self.workers
        vec = gym.vector.AsyncVectorEnv(fns, context="spawn", autoreset_mode=gym.vector.AutoresetMode.DISABLED)
        self.vec = DecisionHold(vec, self.cfg.sac.decision_every, self.cfg.sac.gamma)
        self._stats = [{} for _ in range(self.workers)]
        self._reset(np.ones(self.workers, dtype=bool))

    def cut(self) -> None:
        """Abandon the episodes in flight (not logged) and start the next ones."""
        self._reset(np.ones(self.workers, dtype=bool))

    def send(self, decide) -> None:
        """Start one step of every env, ``decide(observations)`` giving the actions of those whose hold ran
        out; the workers run it while this process goes on (the learner updates meanwhile). :meth:`receive`
        collects it. Starts the workers first if needed."""
        if self.vec is None:
            self.start()
        need = self.vec.needs_decision
        actions = self.vec.held.copy()
        if need.any():
            actions[need] = decide(self.obs[need])
        try:
            self.vec.step_async(actions)
            self._sent = None
        except WORKER_ERRORS as exc:  # reported by receive(), which restarts the pool
            self._sent = exc

    def receive(self) -> Batch | None:
        """The step :meth:`send` started, or None when a worker died (the pool is restarted; the episodes in
        flight are lost)."""
        try:
            if self._sent is not None:
                raise self._sent
            _, r, term, trunc, info = self.vec.step_wait()
        except WORKER_ERRORS as exc:
            log.error("[train] a collection worker died (%s: %s); restarting %d workers", type(exc).__name__, exc,
                      self.workers)
            self.close()
            self.restarts += 1
            if self.restarts > MAX_WORKER_RESTARTS:
                raise RuntimeError(f"collection workers keep dying ({self.restarts} restarts, last: "
                                   f"{type(exc).__name__}: {exc}); giving up at episode {self.episode}. The last "
                                   "checkpoint is kept: fix the cause and continue with --resume") from exc
            self.start()
            return None
        done = term | trunc
        terminal = np.zeros(self.workers, dtype=bool)
        rows = []
        mlog = info.get("mpc_log", {})  # vector infos are dicts of per-env arrays
        self.totals["steps"] += self.workers
        self.totals["env_step_s"] += float(np.sum(info.get("step_time_s", 0.0)))
        if "solve_time_s" in mlog:
            solved = np.isfinite(np.asarray(mlog["solve_time_s"], dtype=float))
            self.totals["solve_s"] += float(np.nansum(mlog["solve_time_s"]))
            self.totals["solves"] += int(solved.sum())
            self.totals["converged"] += int(np.sum(np.asarray(mlog["mpc_success"], dtype=bool) & solved))
        for i in range(self.workers):
            st = self._stats[i]
            _account(st, float(r[i]), mlog, i)
            if done[i]:
                reason = str(info["reason"][i])
                terminal[i] = reason in self._terminal
                rows.append(self._row(reason, float(info["mean_speed_mps"][i]), st))
        tr = info["transitions"]
        if done.any():
            self._reset(done)
        return Batch((tr["observation"], tr["action"], tr["return"], tr["next_observation"], terminal[tr["mask"]]),
                     rows)

    @staticmethod
    def _row(reason: str, mean_speed_mps: float, st: dict) -> dict:
        return {"episode": st["episode"], "seed": st["seed"], "return": st["return"], "reason": reason,
                "success": reason == "success", "collision": reason == "collision", "timeout": reason == "timeout",
                "off_road": reason == "off_road", "steps": st["steps"], "mean_speed_mps": mean_speed_mps,
                "fallbacks": st["fallbacks"], **rates(len(st["solve"]), st["converged"], st["steps"], st["fallbacks"]),
                "solve_time_mean_s": float(np.mean(st["solve"])) if st["solve"] else np.nan}

    def close(self) -> None:
        if self.vec is not None:
            try:
                self.vec.close(terminate=True)
            except Exception as exc:  # a pool with a dead worker may fail to close cleanly; it is discarded anyway
                log.warning("closing the collection worker pool failed (%s: %s); it is discarded", type(exc).__name__,
                            exc)
            self.vec = None


class LeanInfo(gym.Wrapper):
    """A collection worker's env: its steps' info cut to what :class:`Collector` reads, so the rest (lidar,
    plan, reference, ...) is not pickled through the worker's pipe every step (with one worker that took
    ~2 ms of a ~10 ms step of ours)."""

    KEYS = ("reason", "mean_speed_mps")
    MPC_LOG = ("solve_time_s", "fallback", "mpc_success")

    def _lean(self, info: dict) -> dict:
        out = {k: info[k] for k in self.KEYS if k in info}
        out["step_time_s"] = getattr(self.env.unwrapped, "last_step_s", 0.0)  # env.step()'s own wall time [s]
        if "mpc_log" in info:
            out["mpc_log"] = {k: v for k, v in info["mpc_log"].items() if k in self.MPC_LOG}
        return out

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs, self._lean(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._lean(info)


def _make_method_env(cfg: Config):
    """A picklable factory: the method's env in whichever process calls it (no oracle for the learned methods),
    its info cut to what collection reads."""
    method = cfg.train.method
    env = method_env(method, RingRoadEnv(cfg.env, oracle=USES_ORACLE[method]), cfg.mpc, log_plan=False)
    return LeanInfo(faults.collection_env(env))


class EnvFactory:
    """The training env of ``cfg`` for each collection worker (picklable)."""

    def __init__(self, cfg: Config):
        self.cfg = cfg

    def __call__(self):
        return _make_method_env(self.cfg)


class TrainLogs:
    """metrics.csv (one row per training episode), evals.csv and tiebreaks.csv of a run, plus the
    ``train.logger`` that mirrors them live (TorchRL's CSV, TensorBoard, wandb or MLflow logger under
    ``run/logs``). A resume rewinds the CSVs to its checkpoint: rows written after it are collected
    again."""

    def __init__(self, run: Path, cfg: Config, resumed: "Clock | None" = None):
        self.metrics = CsvLog(run / "metrics.csv", METRICS)
        self.evals = CsvLog(run / "evals.csv", EVALS)
        self.ties = CsvLog(run / "tiebreaks.csv", TIEBREAKS)
        self.live = live_logger(cfg.train.logger, run)
        if resumed is not None:
            self._rewind(run, resumed.step, resumed.episode)

    def _rewind(self, run: Path, step: int, episode: int) -> None:
        """Drop what was written after the checkpoint at ``step`` (next episode ``episode``)."""
        dropped = self.metrics.keep(lambda r: int(r["episode"]) < episode)
        dropped += self.evals.keep(lambda r: int(r["step"]) <= step)
        for p in (run / "tied").glob("step_*"):  # ties found after the checkpoint are found again
            if int(p.stem[5:]) > step:
                p.unlink()
        pending = len(tied_policies(run)) > 1  # a tie-break round cut off at this step is run again
        dropped += self.ties.keep(lambda r: int(r["round"]) < step or (int(r["round"]) == step and not pending))
        if dropped:
            log.info(f"[train] dropped {dropped} log row(s) written after the checkpoint")

    def episode(self, row: dict) -> None:
        self.metrics.write(row)
        self._mirror("train", row, METRICS)

    def evaluation(self, row: dict) -> None:
        self.evals.write(row)
        self._mirror("eval", row, EVALS)
        log.info(f"[eval] step {row['step']}: success {row['success_rate']:.0%} collision {row['collision_rate']:.0%} "
                 f"timeout {row['timeout_rate']:.0%} speed {row['mean_speed_mps']:.2f} m/s wall {row['wall_s']:.0f}s")

    def _mirror(self, group: str, row: dict, fields: list[str]) -> None:
        if self.live is None:
            return
        for key in fields:
            value = row.get(key)
            if key != "step" and isinstance(value, (bool, int, float, np.number)) and np.isfinite(value):
                self.live.log_scalar(f"{group}/{key}", float(value), step=int(row["step"]))


def live_logger(kind: str, run: Path):
    """TorchRL's logger of ``kind`` writing under ``run/logs`` (wandb offline, MLflow to a local store), or None
    for 'csv' (metrics.csv and evals.csv are the run's CSV record)."""
    if kind == "csv":
        return None
    from torchrl.record.loggers import get_logger

    try:
        return get_logger(kind, logger_name=str(run / "logs"), experiment_name=run.name,
                          wandb_kwargs={"offline": True})
    except ImportError as exc:
        raise ConfigError(f"train.logger: {kind} is not installed ({exc}); pip install -e '.[{kind}]'") from exc


class Selection:
    """Which policy becomes best_policy: the best periodic validation, its ties and near ties (within
    ``train.finalist_margin``) waiting in ``run/tied/`` for the end-of-run tie-break."""

    def __init__(self, cfg: Config, run: Path, best: float):
        self.cfg, self.run, self.best = cfg, run, best

    def validate(self, agent: SACAgent, step: int, wall_s: float) -> dict:
        """The periodic validation of the agent's policy at ``step``; keeps best_policy and the finalists."""
        tc = self.cfg.train
        res = evaluate(self.cfg, self.run, agent, step)
        res.update(step=step, updates=agent.updates, wall_s=wall_s)
        if res["success_rate"] > self.best:
            self.best = res["success_rate"]
            save_policy(self.run / "best_policy.pt", agent, tc.method, self.cfg,
                        {"step": step, "eval": res, "seed": tc.seed})
        if tc.tiebreak_episodes:
            keep_finalist(self.run, res, self.best, tc.finalist_margin)
        return res

    def finish(self, step: int, ties: CsvLog) -> None:
        """The end-of-run tie-break among the finalists, which then stay in ``run/finalists/``."""
        run = self.run
        if len(tied_policies(run)) > 1:
            stopping.checkpoint()  # a SIGTERM stops before the tie-break; a resume runs it
            for row in break_ties(self.cfg, run, step):
                ties.write(row)
        shutil.rmtree(run / "finalists", ignore_errors=True)
        if (run / "tied").exists():  # kept: the policies the tie-break compared, each with its validation
            (run / "tied").rename(run / "finalists")


class Clock(NamedTuple):
    """Where a run stands: env steps, wall time so far and the next validation and checkpoint steps."""

    step: int
    episode: int
    wall_s: float
    next_eval: int
    next_ckpt: int
    best: float


def _open_run(cfg: Config | None, out, resume, total_steps: int | None):
    """(config, run directory, the checkpoint to continue from or None): a new run, or the stored config
    of ``resume`` with only the budget changed (printed)."""
    if not resume:
        if cfg is None:
            raise ValueError("train() needs a config, or a run directory to resume")
        run = new_run_dir(f"train-{cfg.train.method}", cfg.train.seed, out)
        write_run_info(run, cfg, cfg.train.seed, {"kind": "train", "method": cfg.train.method})
        return cfg, run, None
    run = Path(resume)
    ck = checkpoint.latest(run / "checkpoints")  # raises CheckpointError naming the files
    cfg = stored_config(run)
    log.info(f"[train] --resume uses the configuration stored in {run}/config.json")
    if total_steps is not None and total_steps != cfg.train.total_steps:
        log.info(f"[train] the budget changes from {cfg.train.total_steps} to {total_steps} env steps "
                 "(--train.total-steps)")
        cfg = replace_path(cfg, "train.total_steps", total_steps)
    record_inputs(run, [ck / name for name in sorted(p.name for p in ck.iterdir())], "resumed_from")
    return cfg, run, ck


def _restore(ck: Path | None, agent: SACAgent, rng: np.random.Generator, tc) -> Clock:
    """The learner, RNGs and clock of checkpoint ``ck``, or a fresh clock."""
    if ck is None:
        return Clock(0, 0, 0.0, tc.eval_every, tc.checkpoint_every, -1.0)
    parts, meta = checkpoint.load(ck)
    agent.load_state(parts)
    rng.bit_generator.state = parts["rng"]["numpy"]
    torch.set_rng_state(parts["rng"]["torch"])
    log.info(f"[train] resumed {ck.parent.parent} at step {meta['step']} (episode {meta['episode']}) from {ck.name}")
    return Clock(meta["step"], meta["episode"], meta["wall_s"], meta["next_eval"], meta["next_ckpt"],
                 meta.get("best_success", -1.0))


def train(cfg: Config | None = None, out: str | Path | None = None, resume: str | Path | None = None,
          total_steps: int | None = None) -> Path:
    """Train ``cfg`` (made with its method's preset: ``make_config(..., train=True)``) into ``out``, or continue
    the run ``resume`` from its newest verified checkpoint (its stored config; ``total_steps`` may change)."""
    cfg, run, ck = _open_run(cfg, out, resume, total_steps)
    tc, factory = cfg.train, EnvFactory(cfg)
    torch.set_num_threads(tc.threads)
    spaces = probe_spaces(factory)
    agent, rng = new_agent(cfg, spaces, tc.seed), np.random.default_rng(tc.seed)
    clock = _restore(ck, agent, rng, tc)
    step, next_eval, next_ckpt = clock.step, clock.next_eval, clock.next_ckpt
    collector, select = Collector(cfg, factory, tc.seed, clock.episode), Selection(cfg, run, clock.best)
    logs, meter = TrainLogs(run, cfg, clock if ck else None), Meter(tc.total_steps, step, clock.wall_s, agent)
    saved = step if ck is not None else -1  # step of the newest checkpoint

    def save() -> None:  # a checkpoint of where the run stands
        now = Clock(step, collector.episode, meter.wall_s(), next_eval, next_ckpt, select.best)
        _checkpoint(run, agent, rng, now, tc.keep_checkpoints)

    def decide(obs: np.ndarray) -> np.ndarray:  # uniformly random actions first (Algorithm 2), then the policy
        if step < cfg.sac.init_random_steps:
            return rng.uniform(spaces.low, spaces.high, size=(len(obs), len(spaces.low)))
        return agent.act(obs, deterministic=False)

    with stopping.deferred():  # a SIGTERM waits for the next iteration or, after the last, the final save
        try:
            while step < tc.total_steps:
                stopping.checkpoint()  # a SIGTERM that arrived during the last iteration stops here
                collector.send(decide)
                owed = updates_due(cfg.sac, step) - agent.updates  # on the data so far, while the workers step
                if owed > 0:
                    meter.losses = agent.update(owed) or meter.losses
                batch = collector.receive()
                if batch is None:
                    continue
                if len(batch.transitions[0]):  # decisions whose hold ended (or whose episode did)
                    agent.store(*batch.transitions)
                step += tc.workers
                for row in meter.tick(step, tc.workers, batch.rows, collector.episode):
                    logs.episode(row)
                if step >= next_eval:  # the collection workers keep their episodes meanwhile
                    res = select.validate(agent, step, meter.wall_s())
                    logs.evaluation(res)
                    next_eval += tc.eval_every
                    if res["success_rate"] >= tc.stop_at_success:
                        log.info(f"[train] stopping early: evaluation success {res['success_rate']:.0%}")
                        break
                if step >= next_ckpt:
                    next_ckpt, saved = next_ckpt + tc.checkpoint_every, step
                    save()
                    if step < tc.total_steps:
                        collector.cut()  # what a resume from this checkpoint does first
        finally:
            collector.close()
        if saved != step:  # off the checkpoint grid: a resume with a larger budget continues from here
            save()
        select.finish(step, logs.ties)
        _save_final(run, agent, cfg, step, meter.wall_s())
    stopping.checkpoint()  # a SIGTERM that arrived during the final save stops the command here (143)
    return run


class Meter:
    """Progress, throughput and the latest losses for the metrics rows of finished episodes."""

    def __init__(self, total: int, step: int, wall0: float, agent: SACAgent):
        self.progress = Progress(total, "train steps", every_s=5.0, done=step)
        self.t_start = time.perf_counter() - wall0
        self.agent, self.losses, self.recent = agent, {}, []
        self.ep_steps, self.t_ep, self.upd_ep = 0, time.perf_counter(), agent.updates

    def wall_s(self) -> float:
        return time.perf_counter() - self.t_start

    def tick(self, step: int, n: int, rows: list[dict], episodes: int) -> list[dict]:
        """Count ``n`` env steps; the rows of the episodes that ended, completed with step, rates and losses."""
        self.ep_steps += n
        self.progress.update(n, steps=n, note=f"episodes {episodes}  recent success "
                                              f"{np.mean(self.recent[-20:]) if self.recent else 0:.0%}")
        for row in rows:
            dt = time.perf_counter() - self.t_ep
            self.recent.append(row["success"])
            row.update(step=step, env_steps_per_s=self.ep_steps / max(dt, 1e-9), updates=self.agent.updates,
                       updates_per_s=(self.agent.updates - self.upd_ep) / max(dt, 1e-9), wall_s=self.wall_s(),
                       **self.losses)
            self.ep_steps, self.t_ep, self.upd_ep = 0, time.perf_counter(), self.agent.updates
        return rows


def _save_final(run: Path, agent: SACAgent, cfg: Config, step: int, wall_s: float) -> None:
    """policy.pt (and, with an averaged actor, online_policy.pt)."""
    tc = cfg.train
    save_policy(run / "policy.pt", agent, tc.method, cfg, {"step": step, "seed": tc.seed, "wall_s": wall_s})
    if cfg.sac.actor_ema:
        save_policy(run / "online_policy.pt", agent, tc.method, cfg, {"step": step, "seed": tc.seed, "actor": "online"},
                    online=True)


class Spaces(NamedTuple):
    """A method's environment as the learner sees it."""

    obs_dim: int
    low: np.ndarray  # the action box
    high: np.ndarray
    obs_range: tuple[np.ndarray, np.ndarray]  # each observation feature's physical range


def probe_spaces(factory: EnvFactory) -> Spaces:
    """:class:`Spaces` read from one probe environment, closed again so this process's SUMO is free for
    validation."""
    probe = factory()
    try:
        return Spaces(probe.observation_space.shape[0], probe.action_space.low, probe.action_space.high,
                      probe.unwrapped.feature_ranges())
    finally:
        probe.close()


def new_agent(cfg: Config, spaces: Spaces, seed: int) -> SACAgent:
    """The learner a run trains, its learning rate scheduled over the run's gradient steps."""
    return SACAgent(spaces.obs_dim, spaces.low, spaces.high, cfg.sac, seed, obs_range=spaces.obs_range,
                    lr_horizon=updates_due(cfg.sac, cfg.train.total_steps))


def updates_due(sac, step: int) -> int:
    """Gradient steps a run owes after ``step`` env steps: ``updates_per_round`` per ``update_every``
    steps from ``init_random_steps`` on, spread evenly over the steps (not in bursts), so each one
    overlaps a collection step."""
    if step < sac.init_random_steps:
        return 0
    rate = sac.updates_per_round / sac.update_every
    return math.floor(step * rate) - math.floor(sac.init_random_steps * rate)


def _checkpoint(run: Path, agent: SACAgent, rng: np.random.Generator, clock: Clock, keep: int) -> None:
    parts = agent.state()
    parts["rng"] = {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state()}
    meta = {"step": clock.step, "episode": clock.episode, "wall_s": clock.wall_s, "next_eval": clock.next_eval,
            "next_ckpt": clock.next_ckpt, "best_success": clock.best, "updates": agent.updates}
    checkpoint.save(run / "checkpoints", clock.step, parts, meta, keep)
