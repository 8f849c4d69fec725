"""Command line: ``python -m latent_mpc <command> [options]``; ``--help`` on each lists every field."""

from __future__ import annotations

import argparse
import sys

from latent_mpc.cliargs import add_config_args, config_from_args
from latent_mpc.config import Config, ConfigError, replace_path


def _config(ns: argparse.Namespace) -> Config:
    cfg = config_from_args(Config, ns)
    if getattr(ns, "traffic", None):
        cfg = replace_path(cfg, "env.traffic.mode", ns.traffic)
    return cfg


def _cmd_rollout(ns: argparse.Namespace) -> None:
    from latent_mpc.harness.rollout import rollout

    run = rollout(_config(ns), ns.controller, ns.episodes, ns.seed, ns.out)
    print(f"wrote {run}")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with all sub-commands."""
    p = argparse.ArgumentParser(prog="python -m latent_mpc", description=__doc__, allow_abbrev=False)
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("rollout", allow_abbrev=False, help="drive with a built-in controller and write steps/vehicles Parquet logs")
    r.add_argument("--controller", default="keep-lane", help="keep-lane | random")
    r.add_argument("--episodes", type=int, default=3, help="number of episodes [-]")
    r.add_argument("--seed", type=int, default=0, help="seed of the first episode (then +1 each)")
    r.add_argument("--traffic", choices=("full", "simplified"), help="shortcut for --traffic.mode")
    r.add_argument("--out", default=None, help="run directory (default runs/rollout-...)")
    add_config_args(r, Config)
    r.set_defaults(func=_cmd_rollout)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point; configuration errors print one line naming the field and exit 2."""
    ns = build_parser().parse_args(argv)
    try:
        ns.func(ns)
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    return 0
