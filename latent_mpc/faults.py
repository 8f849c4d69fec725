"""Test hooks: the one place where faults are injected into real runs, off unless the tests turn them on.

Each hook reads environment variables (forwarded to worker processes like every ``LATENT_MPC_*``).
The kills act once and leave a marker file, so that the restarted worker runs normally; that is how
the tests prove that a dead worker loses nothing:

| variables                                      | effect                                                         |
|------------------------------------------------|----------------------------------------------------------------|
| ``LATENT_MPC_FAULT_KILL_SEED``, ``_MARKER``    | the evaluation worker that reaches this trial seed exits        |
| ``LATENT_MPC_FAULT_KILL_STEP``, ``_MARKER``    | a training collection worker exits after this many steps        |
| ``LATENT_MPC_FAULT_PAUSE_WRITE`` = ``NAME@K``  | the K-th atomic write of a file NAME pauses before its rename,  |
|                                                | after creating ``NAME.paused`` beside it (a test SIGKILLs it)   |

Standard library only (gymnasium on use), so every layer may call it.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

KILL_SEED_ENV, KILL_STEP_ENV, MARKER_ENV = ("LATENT_MPC_FAULT_KILL_SEED", "LATENT_MPC_FAULT_KILL_STEP",
                                            "LATENT_MPC_FAULT_MARKER")
PAUSE_ENV = "LATENT_MPC_FAULT_PAUSE_WRITE"
_writes: dict[str, int] = {}


def pause_if_asked(name: str, where: Path) -> None:
    """Called by every atomic write before its rename: pauses the armed write (a no-op otherwise)."""
    want, _, k = os.environ.get(PAUSE_ENV, "").partition("@")
    if want != name:
        return
    _writes[name] = _writes.get(name, 0) + 1
    if _writes[name] == int(k or 1):
        (where / f"{name}.paused").write_text(str(os.getpid()))
        time.sleep(3600)


def _fire_once() -> bool:
    """Whether an armed fault fires now (its marker is written first, so it fires once)."""
    marker = os.environ.get(MARKER_ENV)
    if not marker or Path(marker).exists():
        return False
    Path(marker).write_text("killed")
    return True


def before_trial(seed: int) -> None:
    """Called before each evaluation trial: the worker exits (status 3) at the armed seed."""
    if os.environ.get(KILL_SEED_ENV) == str(seed) and _fire_once():
        os._exit(3)


def collection_env(env):
    """A training worker's env, wrapped to exit after the armed number of steps when a fault is armed."""
    after = os.environ.get(KILL_STEP_ENV)
    if not (after and os.environ.get(MARKER_ENV)):
        return env
    import gymnasium as gym

    class DieOnce(gym.Wrapper):
        left = int(after)

        def step(self, action):
            self.left -= 1
            if self.left <= 0 and _fire_once():
                os._exit(3)
            return self.env.step(action)

    return DieOnce(env)
