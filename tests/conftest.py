"""Shared fixtures. libsumo allows one simulation per process, so SUMO-backed envs are closed
after each test (the module-scoped fixture is closed at module end)."""

from __future__ import annotations

import os
import warnings

import pytest

warnings.filterwarnings("ignore", message=".*pyarrow.*")
# Solvers stay interpreted (the same bits as compiled, tested in test_mpc.py): a suite on a fresh machine
# would otherwise spend minutes compiling each problem it builds once.
os.environ.setdefault("LATENT_MPC_DISABLE_COMPILE", "1")

from latent_mpc.config import EnvConfig  # noqa: E402


@pytest.fixture
def make_env():
    """Factory for RingRoadEnv instances that are closed at teardown."""
    from latent_mpc.sim import RingRoadEnv

    envs = []

    def _make(cfg: EnvConfig | None = None):
        env = RingRoadEnv(cfg or EnvConfig())
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


@pytest.fixture(autouse=True)
def no_leaked_simulation():
    """Every test must close the SUMO it started (libsumo: one per process, or the next test fails)."""
    yield
    from latent_mpc.sim.sumo import SumoSim

    live = SumoSim._live
    if live is not None:
        live.close()
        pytest.fail("a test left a SUMO simulation open")
