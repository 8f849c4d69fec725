"""argparse options generated from the config dataclasses: every field is a flag with its help.

``Config.env.road.lanes`` is ``--road.lanes``: the ``env`` level is transparent, other levels keep
their names (``--mpc.solver``). Values are parsed by the field's type (``config.parse_text``); tuples
are comma separated.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

from latent_mpc.config import ConfigError, leaf_fields, parse_text


def flag(path: str) -> str:
    """The CLI option of a dotted config path (``env.road.lanes`` -> ``--road.lanes``)."""
    return "--" + (path[len("env."):] if path.startswith("env.") else path).replace("_", "-")


def _parser_for(tp: Any):
    """A string -> value parser for argparse; a text that does not parse is argparse's usage error."""
    def parse(text: str) -> Any:
        try:
            return parse_text(tp, text)
        except ConfigError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from exc
    return parse


def add_config_args(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add one option per leaf field of ``cls`` (grouped by sub-config), defaulting to 'unset'."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, f, tp in leaf_fields(cls):
        group_name = path.rsplit(".", 1)[0] if "." in path else "general"
        group = groups.setdefault(group_name, parser.add_argument_group(f"config: {group_name}"))
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        choices = typing.get_args(tp) if typing.get_origin(tp) is typing.Literal else None
        metavar = "{" + ",".join(choices) + "}" if choices else tp.__name__ if isinstance(tp, type) else "V,V,..."
        group.add_argument(flag(path), dest="cfg:" + path, type=_parser_for(tp), default=None, choices=choices,
                           metavar=metavar,
                           help=f"{f.metadata.get('help', '')} (default: {shown})".replace("%", "%%"))


def given_fields(ns: argparse.Namespace) -> dict[str, Any]:
    """The config fields whose own option was given, dotted path -> value."""
    return {k[4:]: v for k, v in vars(ns).items() if k.startswith("cfg:") and v is not None}
