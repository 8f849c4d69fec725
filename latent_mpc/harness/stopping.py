"""SIGTERM (a scheduler stopping a job) unwinds a command like Ctrl-C, so worker pools and SUMOs are
closed on the way out; exit status 143.

Raised from a signal handler, SystemExit can land inside a library's context manager and come out
as another error; code with such a loop (training) marks its body :func:`deferred`, and the
request is honoured at the loop's next :func:`checkpoint` instead.
"""

from __future__ import annotations

import contextlib
import signal

_state = {"deferred": 0, "requested": False}


def _handler(signum, frame) -> None:
    _state["requested"] = True
    if not _state["deferred"]:
        raise SystemExit(128 + signum)


def install() -> None:
    """Route SIGTERM through this module (the CLI does it once)."""
    signal.signal(signal.SIGTERM, _handler)


@contextlib.contextmanager
def deferred():
    """Inside, a SIGTERM only records the request; :func:`checkpoint` acts on it."""
    _state["deferred"] += 1
    try:
        yield
    finally:
        _state["deferred"] -= 1


def checkpoint() -> None:
    """Exit (143) if a SIGTERM arrived; call it where stopping is safe."""
    if _state["requested"]:
        raise SystemExit(128 + signal.SIGTERM)
