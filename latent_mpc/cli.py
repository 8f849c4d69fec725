"""Command line: ``python -m latent_mpc <command> [options]``; ``--help`` on each lists every field.

The options are generated from the typed configuration (``cliargs``) and the configuration is made
in one place, ``config.make_config``, from the fields the user gave over a command's defaults and,
for ``train``, the method's training preset. A CLI library that builds the dataclasses itself (tyro)
was weighed and left: it returns a complete configuration, so the presets could no longer tell a
value the user gave from a default, and its own error output would replace the one-line
``config error: <field>: ...`` messages (exit 2) that scripts and tests read.
"""

from __future__ import annotations

import argparse
import logging
import sys

from latent_mpc.cliargs import add_config_args, flag, given_fields
from latent_mpc.config import SOLVERS, TRAFFIC_MODES, TRAINABLE, Config, ConfigError, make_config

#: Shortcut options and the config field each one sets: ``--traffic full`` is ``--traffic.mode full``.
SHORTCUTS = {"traffic": "env.traffic.mode", "method": "train.method", "solver": "mpc.solver", "trials": "eval.trials",
             "seed": "eval.seed", "split": "eval.split", "workers": "eval.workers", "backend": "eval.backend",
             "ray_address": "eval.ray_address"}


def _given(ns: argparse.Namespace) -> dict[str, object]:
    """Config fields the user set explicitly (by their own option or a shortcut), dotted path -> value."""
    out = given_fields(ns)
    for name, path in SHORTCUTS.items():
        value = getattr(ns, name, None)
        if value is None:
            continue
        if path in out and out[path] != value:
            raise ConfigError(f"{path}: --{name} {value} contradicts {flag(path)} {out[path]}; give one of them")
        out[path] = value
    return out


def _config(ns: argparse.Namespace, defaults: dict[str, object] | None = None, train: bool = False) -> Config:
    """The config of the options given over a command's own ``defaults`` (and, for ``train``, the
    method's training preset)."""
    return make_config(_given(ns), defaults, train=train)


def _resume_check(ns: argparse.Namespace, may_change: tuple[str, ...], also: tuple[str, ...] = ()) -> None:
    """--resume continues a run's stored configuration: any other option given with it is refused."""
    others = sorted(set(_given(ns)) - set(may_change)) + (["--out"] if ns.out else [])
    others += [f"--{k.replace('_', '-')}" for k in also if getattr(ns, k)]
    if others:
        allowed = ", ".join(flag(p) for p in may_change)
        raise ConfigError(f"{others[0]}: --resume continues the run's stored configuration; only {allowed} may be "
                          f"given with it (got {', '.join(others)})")


def _cmd_rollout(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.rollout import rollout

    run = rollout(_config(ns), ns.controller, ns.episodes, ns.rollout_seed, ns.out)
    print(f"wrote {run}")


def _policies(ns: argparse.Namespace) -> dict:
    return {"ours": ns.policy_ours, "vanilla-rl": ns.policy_vanilla, "ours-plus": ns.policy_ours_plus}


#: What the evaluating commands (compare, noise, transfer, sweep) default to: Table I's traffic.
EVAL_DEFAULTS = {"env.traffic.mode": "simplified"}


def _eval_config(ns: argparse.Namespace) -> Config:
    return _config(ns, EVAL_DEFAULTS)


def _cmd_train(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.train import train

    if not ns.resume:
        print(f"wrote {train(_config(ns, train=True), ns.out)}")
        return
    _resume_check(ns, ("train.total_steps",))
    print(f"wrote {train(resume=ns.resume, total_steps=_given(ns).get('train.total_steps'))}")


def _cmd_compare(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.compare import RESUME_MAY_CHANGE, compare, format_table

    cfg = _eval_config(ns)
    if ns.resume:
        _resume_check(ns, RESUME_MAY_CHANGE, ("policy_ours", "policy_vanilla", "policy_ours_plus"))
    run = compare(cfg, ns.methods.split(","), _policies(ns), ns.out, ns.resume)
    print(format_table(__import__("pandas").read_csv(run / "table.csv")))
    print(f"wrote {run}")


def _cmd_sweep(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.sweep import parse_sets, sweep

    seeds = [int(v) for v in ns.seeds.split(",")]
    run = sweep(_given(ns), ns.methods.split(","), seeds, parse_sets(ns.set or []), ns.out, EVAL_DEFAULTS)
    print(__import__("pandas").read_csv(run / "aggregate.csv").to_string(index=False))
    print(f"wrote {run}")


def _cmd_noise(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.compare import noise_study

    run = noise_study(_eval_config(ns), [float(v) for v in ns.levels.split(",")], ns.methods.split(","),
                      _policies(ns), ns.out)
    print(__import__("pandas").read_csv(run / "table.csv")[["method", "noise_pct", "success_pct",
                                                           "collision_pct", "loss_pct_points"]].to_string())
    print(f"wrote {run}")


def _cmd_transfer(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.compare import transfer_study

    run = transfer_study(_eval_config(ns), ns.methods.split(","), _policies(ns), ns.out)
    print(__import__("pandas").read_csv(run / "table.csv")[["method", "vehicle", "success_pct", "collision_pct",
                                                           "timeout_pct", "mean_speed_mps"]].to_string())
    print(f"wrote {run}")


def _cmd_render(ns: argparse.Namespace) -> None:
    from pathlib import Path

    from latent_mpc.harness.render import EpisodeLog, keyframe_sheet, render_animation, render_png

    log = EpisodeLog(ns.run_dir, ns.episode, ns.method)
    stem = Path(ns.run_dir) / f"episode{ns.episode}"
    if ns.keyframes:
        out = keyframe_sheet(log, [float(t) for t in ns.keyframes.split(",")], Path(ns.out or f"{stem}_keyframes.png"))
    elif ns.at is not None:
        out = render_png(log, ns.at, Path(ns.out or f"{stem}_t{ns.at:g}.png"), ns.window)
    else:
        out = render_animation(log, Path(ns.out or f"{stem}.gif"), every=ns.every, window_m=ns.window)
    print(f"wrote {out}")


def _cmd_ship(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.rundir import REPO
    from latent_mpc.learning.policy import ship_policy

    print(f"wrote {ship_policy(ns.run_dir, ns.which, REPO / 'policies')}")


def _cmd_export(ns: argparse.Namespace) -> None:
    from latent_mpc.deploy.export import export

    print(f"wrote {export(ns.policy, ns.out, ns.method, _config(ns))}")


def _cmd_scenarios(ns: argparse.Namespace) -> None:
    from latent_mpc.config import load_scenario, scenario_names

    for name in scenario_names():
        print(f"{name:<12} {load_scenario(name).description}")
    print("(--scenario NAME on any command, or --scenario path/to/file.json: docs/extending.md)")


def _eval_args(p: argparse.ArgumentParser, methods: str | None) -> None:
    p.add_argument("--trials", type=int, default=None, help="trials per method (default eval.trials = 100)")
    p.add_argument("--seed", type=int, default=None, help="seed of trial 0 (default eval.seed)")
    p.add_argument("--split", choices=("dev", "test"), default=None,
                   help="shortcut for --eval.split: the development trials from --seed, or the release's test block")
    p.add_argument("--traffic", choices=TRAFFIC_MODES, default=None,
                   help="shortcut for --traffic.mode (default here: simplified, Table I's)")
    p.add_argument("--solver", choices=SOLVERS, default=None,
                   help="MPC solver preset, applied to every MPC method alike")
    p.add_argument("--workers", type=int, default=None, help="worker processes (one SUMO each)")
    if methods is not None:  # commands that evaluate given policies (not sweep, which trains its own)
        p.add_argument("--methods", default=methods, help="comma-separated methods")
        p.add_argument("--policy-ours", default=None, help="policy file of ours, or an export directory (python -m "
                       "latent_mpc export) whose controller then drives (default policies/ours.pt)")
        p.add_argument("--policy-vanilla", default=None, help="policy of vanilla-rl (default policies/vanilla-rl.pt)")
        p.add_argument("--policy-ours-plus", default=None, help="policy of ours-plus, or an export directory "
                       "(default policies/ours-plus.pt)")
    p.add_argument("--backend", choices=("local", "ray"), default=None,
                   help="shortcut for --eval.backend: local processes (default) or a Ray cluster")
    p.add_argument("--ray-address", default=None, help="shortcut for --eval.ray-address (join this Ray cluster)")
    p.add_argument("--out", default=None, help="run directory")
    add_config_args(p, Config)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with all sub-commands."""
    p = argparse.ArgumentParser(prog="python -m latent_mpc", description=__doc__, allow_abbrev=False)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("rollout", allow_abbrev=False, help="drive with a built-in controller and write steps/vehicles Parquet logs")
    r.add_argument("--controller", default="keep-lane", help="keep-lane | random")
    r.add_argument("--episodes", type=int, default=3, help="number of episodes [-]")
    r.add_argument("--seed", type=int, default=0, dest="rollout_seed", help="seed of the first episode (then +1 each)")
    r.add_argument("--traffic", choices=TRAFFIC_MODES, help="shortcut for --traffic.mode")
    r.add_argument("--out", default=None, help="run directory (default runs/rollout-...)")
    add_config_args(r, Config)
    r.set_defaults(func=_cmd_rollout)

    t = sub.add_parser("train", allow_abbrev=False, help="train ours, ours-plus or vanilla-rl with SAC")
    t.add_argument("--method", choices=TRAINABLE, default=None, help="shortcut for --train.method")
    t.add_argument("--traffic", choices=TRAFFIC_MODES, help="shortcut for --traffic.mode")
    t.add_argument("--resume", default=None, help="continue this run directory from its last verified checkpoint")
    t.add_argument("--out", default=None, help="run directory (default runs/train-...)")
    add_config_args(t, Config)
    t.set_defaults(func=_cmd_train)

    c = sub.add_parser("compare", allow_abbrev=False, help="Table I: all methods on the same seeded trials")
    _eval_args(c, "ours,ours-plus,vanilla-rl,hard-mpc,soft-mpc")
    c.add_argument("--resume", default=None, help="continue this interrupted compare run directory (runs only the "
                                                  "trials it lacks)")
    c.set_defaults(func=_cmd_compare)

    n = sub.add_parser("noise", allow_abbrev=False, help="Table III: success under uniform observation noise")
    _eval_args(n, "ours,ours-plus")
    n.add_argument("--levels", default="0,2,5,10", help="noise levels in percent of each feature's range")
    n.set_defaults(func=_cmd_noise)

    tr = sub.add_parser("transfer", allow_abbrev=False, help="transfer the policies to a larger vehicle")
    _eval_args(tr, "ours,ours-plus,vanilla-rl")
    tr.set_defaults(func=_cmd_transfer)

    sw = sub.add_parser("sweep", allow_abbrev=False, help="train every --set combination x seed, then evaluate "
                                                          "each policy on the same trials (sweep.csv, aggregate.csv)")
    sw.add_argument("--methods", required=True, help=f"comma-separated methods to train ({', '.join(TRAINABLE)})")
    sw.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    sw.add_argument("--set", action="append", metavar="FIELD=V1,V2", help="a config field and the values to sweep "
                    "(repeatable; the grid is their product), e.g. --set sac.lr=1e-4,3e-4")
    _eval_args(sw, None)
    sw.set_defaults(func=_cmd_sweep)

    rd = sub.add_parser("render", allow_abbrev=False, help="bird's-eye GIF/MP4/PNG of a logged episode")
    rd.add_argument("run_dir", help="a rollout or compare run directory (with steps.parquet)")
    rd.add_argument("--episode", type=int, default=0, help="episode index in the logs")
    rd.add_argument("--method", default=None, help="method to show (compare runs hold several)")
    rd.add_argument("--out", default=None, help="file.gif | file.mp4 | frames_dir/ | file.png")
    rd.add_argument("--at", type=float, default=None, help="save one PNG at this time [s]")
    rd.add_argument("--keyframes", default=None, help="comma-separated times [s] for a key-frame sheet")
    rd.add_argument("--every", type=int, default=2, help="animate every n-th step [-]")
    rd.add_argument("--window", type=float, default=60.0, help="camera window width [m]")
    rd.set_defaults(func=_cmd_render)

    ex = sub.add_parser("export", allow_abbrev=False, help="a trained policy as a deployable controller (ONNX actor, "
                                                          "serialized MPC, manifest.json; latent_mpc.deploy runs it)")
    ex.add_argument("--policy", required=True, help="the policy file (e.g. policies/ours.pt)")
    ex.add_argument("--method", choices=TRAINABLE, default="ours", help="the method it was trained for")
    ex.add_argument("--out", required=True, help="the export directory (created)")
    add_config_args(ex, Config)
    ex.set_defaults(func=_cmd_export)

    sh = sub.add_parser("ship", allow_abbrev=False, help="copy a training run's policy to policies/<method>.pt "
                                                         "with its provenance (command, seed, config, revision)")
    sh.add_argument("run_dir", help="a finished training run directory")
    sh.add_argument("--which", choices=("policy", "best_policy"), default="policy",
                    help="the final policy or the best periodic-evaluation policy")
    sh.set_defaults(func=_cmd_ship)

    sc = sub.add_parser("scenarios", allow_abbrev=False, help="list the shipped scenarios (--scenario NAME)")
    sc.set_defaults(func=_cmd_scenarios)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; configuration errors print one line naming the field and exit 2."""
    ns = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    from latent_mpc.learning.policy import PolicyError
    from latent_mpc.learning.checkpoint import CheckpointError
    from latent_mpc.sim import NetError, SumoError, TrafficError

    from latent_mpc.harness import stopping
    from latent_mpc.harness.render import RenderError
    from latent_mpc.harness.rundir import RunDirError

    from latent_mpc.deploy import ExportError

    except_types = (PolicyError, CheckpointError, RunDirError, NetError, TrafficError, SumoError, FileExistsError,
                    RenderError, ExportError)
    stopping.install()  # SIGTERM unwinds like Ctrl-C: worker pools and SUMOs are closed on the way out
    try:
        ns.func(ns)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    except except_types as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0
