"""``make docs``: docs/cli.md, the command line's reference, generated from ``--help`` (tested up to date).

Run: ``.venv/bin/python -m analysis.cli_doc`` (writes), ``--check`` (exit 1 when docs/cli.md is stale).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from latent_mpc.cli import build_parser

PAGE = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def render() -> str:
    """The page: the top-level help, then each command's own help."""
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal: fix the width so the page is reproducible
    parser = build_parser()
    parser.prog = "python -m latent_mpc"
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    parts = ["# Command line\n", "Generated from `--help` by `make docs` (`analysis/cli_doc.py`); do not edit.\n",
             "```text\n" + parser.format_help().rstrip() + "\n```\n"]
    for name, p in sub.choices.items():
        parts.append(f"## `{name}`\n\n```text\n{p.format_help().rstrip()}\n```\n")
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    check = "--check" in (sys.argv[1:] if argv is None else argv)
    text = render()
    if check:
        stale = not PAGE.exists() or PAGE.read_text() != text
        if stale:
            print(f"{PAGE} is stale: run make docs", file=sys.stderr)
        return int(stale)
    PAGE.write_text(text)
    print(f"wrote {PAGE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
