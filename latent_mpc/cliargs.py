"""argparse options generated from the config dataclasses: every field is a flag with its help.

``Config.env.road.lanes`` is ``--road.lanes``: the ``env`` level is transparent, other levels keep
their names (``--mpc.solver``). Values are parsed by the field's type; tuples are comma separated.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any

from latent_mpc.config import DERIVED_FIELDS, ConfigError


def flag(path: str) -> str:
    """The CLI option of a dotted config path (``env.road.lanes`` -> ``--road.lanes``)."""
    return "--" + (path[len("env."):] if path.startswith("env.") else path).replace("_", "-")


def _parser_for(tp: Any):
    """A string -> value parser for a field's annotated type (the config re-checks the value)."""
    origin = typing.get_origin(tp)
    if origin is tuple:
        (inner, *_) = typing.get_args(tp)
        return lambda s: tuple(inner(v) for v in s.split(","))
    if origin is typing.Literal:
        return str
    if tp is bool:
        def parse_bool(s: str) -> bool:
            if s.lower() in ("1", "true", "yes", "on"):
                return True
            if s.lower() in ("0", "false", "no", "off"):
                return False
            raise argparse.ArgumentTypeError(f"expected true/false, got {s!r}")
        return parse_bool
    return tp


def _walk(cls: type, prefix: str = ""):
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


def add_config_args(parser: argparse.ArgumentParser, cls: type) -> None:
    """Add one option per leaf field of ``cls`` (grouped by sub-config), defaulting to 'unset'."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    for path, f, tp in _walk(cls):
        group_name = path.rsplit(".", 1)[0] if "." in path else "general"
        group = groups.setdefault(group_name, parser.add_argument_group(f"config: {group_name}"))
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = ",".join(map(str, default)) if isinstance(default, tuple) else default
        choices = typing.get_args(tp) if typing.get_origin(tp) is typing.Literal else None
        metavar = "{" + ",".join(choices) + "}" if choices else tp.__name__ if isinstance(tp, type) else "V,V,..."
        group.add_argument(flag(path), dest="cfg:" + path, type=_parser_for(tp), default=None, choices=choices,
                           metavar=metavar,
                           help=f"{f.metadata.get('help', '')} (default: {shown})".replace("%", "%%"))


def config_from_args(cls: type, ns: argparse.Namespace, base: Any = None) -> Any:
    """Build ``cls`` from parsed options (only the ones given override ``base``'s values)."""
    overrides: dict[str, Any] = {k[4:]: v for k, v in vars(ns).items() if k.startswith("cfg:") and v is not None}
    return build(cls, overrides, base)


def parse_value(cls: type, path: str, text: str) -> Any:
    """The value of the field ``path`` of ``cls`` written as on the command line (a tuple's parts
    separated by ':' here, since ',' separates a sweep's values); ConfigError for an unknown path."""
    for p, _, tp in _walk(cls):
        if p == path:
            return _parser_for(tp)(text.replace(":", ",") if typing.get_origin(tp) is tuple else text)
    raise ConfigError(f"{path}: unknown configuration field")


def leaf_paths(cls: type) -> list[str]:
    """Dotted paths of every settable leaf field of ``cls`` (derived fields excluded)."""
    return [path for path, _, _ in _walk(cls)]


def build(cls: type, overrides: dict[str, Any], base: Any = None, prefix: str = "") -> Any:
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
