"""Property-based tests (hypothesis): inputs from outside either run or raise the documented error."""

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from latent_mpc.config import (Config, ConfigError, EnvConfig, EpisodeConfig, MPCConfig, RoadConfig, TrafficConfig)
from latent_mpc.control import HardMPC, MPCInputError, ReferenceMPC, SoftMPC
from latent_mpc.sim.env import REASONS

def fuzz(n: int) -> settings:
    """Seeded (derandomized) hypothesis settings: the same examples every run, no deadline (SUMO, IPOPT)."""
    return settings(max_examples=n, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True,
                    database=None)
odd = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, -1e308, 1e-300])
number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), odd)


@pytest.fixture
def env(make_env):
    """One env for all examples of a test (hypothesis reuses a function-scoped fixture; libsumo: one per process)."""
    e = make_env(EnvConfig(episode=EpisodeConfig(max_steps=30)))
    e.reset(seed=0)
    return e


actions = st.one_of(
    st.tuples(number, number).map(np.array),
    st.lists(number, min_size=0, max_size=4).map(np.array),  # wrong shapes
    st.tuples(st.integers(-10**6, 10**6), st.integers(-10**6, 10**6)).map(lambda t: np.array(t, dtype=np.int64)),
    st.tuples(st.floats(width=32), st.floats(width=32)).map(lambda t: np.array(t, dtype=np.float32)),
    st.sampled_from([None, "a", ("x", "y"), {"a": 1}, np.zeros((2, 2))]),
)


@fuzz(300)
@given(action=actions, seed=st.integers(0, 2**31 - 1))
def test_env_steps_or_refuses_any_action(env, action, seed):
    try:
        obs, r, term, trunc, info = env.step(action)
    except ValueError:  # documented: non-finite or malformed action, nothing sent to SUMO
        return
    assert env.observation_space.contains(obs.astype(np.float32)) and np.all(np.isfinite(obs))
    assert np.isfinite(r) and info["reason"] in REASONS
    if term or trunc:
        env.reset(seed=seed)


configs = st.fixed_dictionaries({  # mostly valid, with every boundary and a few invalid values
    "lanes": st.integers(0, 6), "lane_width_m": st.floats(1.5, 6.5), "circumference_m": st.floats(80.0, 1200.0),
    "count": st.integers(-2, 16), "mode": st.sampled_from(["full", "simplified", "full", "simplified", "dense"]),
    "speed_scale": st.floats(0.05, 3.5),
})


@fuzz(12)
@given(c=configs, seed=st.integers(0, 10_000))
def test_random_configurations_run_or_raise_config_error(c, seed):
    from latent_mpc.sim import RingRoadEnv, TrafficError

    try:
        cfg = EnvConfig(road=RoadConfig(lanes=c["lanes"], lane_width_m=c["lane_width_m"],
                                        circumference_m=c["circumference_m"]),
                        traffic=TrafficConfig(mode=c["mode"], count=c["count"], speed_scale=c["speed_scale"],
                                              spawn_max_ahead_m=min(135.0, c["circumference_m"] - 25.0)),
                        episode=EpisodeConfig(max_steps=5))
    except ConfigError:
        return
    env = RingRoadEnv(cfg)
    try:
        try:
            obs, info = env.reset(seed=seed)
        except TrafficError:  # documented: SUMO could not insert every participant
            return
        for _ in range(5):
            obs, r, term, trunc, info = env.step(np.array([1.0, 0.0]))
            assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs.astype(np.float32))
            assert info["reason"] in REASONS
            if term or trunc:
                break
    finally:
        env.close()


vec = lambda n: st.lists(number, min_size=n, max_size=n).map(np.array)  # noqa: E731


def _check_solution(sol, cfg: MPCConfig) -> None:
    e = cfg.ego
    if sol.success:
        assert np.all(np.isfinite(sol.u)) and np.all(np.isfinite(sol.x))
        assert np.all(sol.u[:, 0] >= e.a_min_mps2 - 1e-6) and np.all(sol.u[:, 0] <= e.a_max_mps2 + 1e-6)
        assert np.all(np.abs(sol.u[:, 1]) <= e.delta_max_rad + 1e-6)
    else:
        assert sol.status != "Solve_Succeeded" and np.isnan(sol.cost)
        assert np.isnan(sol.u).all() and np.isnan(sol.x).all()


@pytest.fixture(scope="module")
def planners():
    return ReferenceMPC(MPCConfig()), HardMPC(MPCConfig()), SoftMPC(MPCConfig())


@fuzz(60)
@given(x0=vec(4), u=vec(2), goal=vec(4), z=vec(8), n_obs=st.integers(0, 8), obs=st.data())
def test_every_mpc_returns_a_bounded_plan_or_a_documented_error(planners, x0, u, goal, z, n_obs, obs):
    ours, hard, soft = planners
    for m, extra in ((ours, z), (hard, None), (soft, None)):
        if extra is None:
            extra = obs.draw(st.lists(vec(6), min_size=n_obs, max_size=n_obs).map(
                lambda rows: np.array(rows).reshape(-1, 6)))
        try:
            sol = m.solve(x0, u, goal, extra)
        except MPCInputError:
            continue
        _check_solution(sol, m.cfg)


@fuzz(40)
@given(x0=st.tuples(st.floats(-1e4, 1e4), st.floats(-20, 20), st.floats(-4, 4), st.floats(-5, 30)).map(np.array),
       z=st.lists(st.floats(-1e3, 1e3), min_size=8, max_size=8).map(np.array))
def test_finite_but_extreme_states_and_z_solve_or_fall_back(planners, x0, z):
    ours = planners[0]
    sol = ours.solve(x0, np.zeros(2), np.array([x0[0] + 275.0, 0.0, 0.0, 10.0]), z)
    _check_solution(sol, ours.cfg)


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    from latent_mpc.learning.policy import save_policy
    from latent_mpc.learning.sac import SACAgent

    cfg = Config()
    agent = SACAgent(77, np.array([-9.0, -0.75]), np.array([4.5, 0.75]), cfg.sac, seed=0)
    path = tmp_path_factory.mktemp("pol") / "vanilla-rl.pt"
    return save_policy(path, agent, "vanilla-rl", cfg, {})


@fuzz(40)
@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), max_size=4),
       sidecar=st.booleans())
def test_damaged_policy_files_raise_policy_error(policy_file, tmp_path_factory, cut, flips, sidecar):
    from latent_mpc.learning.policy import PolicyError, load_policy

    data = bytearray(policy_file.read_bytes())
    data = data[: max(1, int(len(data) * cut))] if cut < 1.0 else data
    for pos, x in flips:
        data[min(int(pos * len(data)), len(data) - 1)] ^= x
    d = tmp_path_factory.mktemp("bad")
    bad = d / "vanilla-rl.pt"
    bad.write_bytes(bytes(data))
    if sidecar:
        (d / "vanilla-rl.json").write_bytes(policy_file.with_suffix(".json").read_bytes())
    changed = bytes(data) != policy_file.read_bytes()
    try:
        agent = load_policy(bad, "vanilla-rl", 77, Config())
    except PolicyError:
        return
    assert not (changed and sidecar)  # the sidecar's sha256 catches every change
    assert agent.act(np.zeros(77), True).shape == (2,)  # without it, a file that loads must act


def test_wrong_format_method_or_size_raise_policy_error(policy_file, tmp_path):
    from latent_mpc.learning.policy import PolicyError, load_policy

    cfg = Config()
    with pytest.raises(PolicyError, match="trained for method"):
        load_policy(policy_file, "ours", 77, cfg)
    with pytest.raises(PolicyError, match="observations of size"):
        load_policy(policy_file, "vanilla-rl", 50, cfg)
    incomplete = {"format": "latent-mpc-policy/1", "method": "vanilla-rl"}
    for i, blob in enumerate([{"format": "other"}, [1, 2, 3], incomplete]):
        p = tmp_path / f"x{i}.pt"
        torch.save(blob, p)
        with pytest.raises(PolicyError):
            load_policy(p, "vanilla-rl", 77, cfg)


@fuzz(30)
@given(victim=st.sampled_from(["parts.pt", "meta.json", "manifest.json"]), which=st.sampled_from([0, 1]),
       cut=st.floats(0.0, 1.0), flip=st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)))
def test_damaged_checkpoints_fall_back_or_raise_checkpoint_error(tmp_path_factory, victim, which, cut, flip):
    from latent_mpc.learning import checkpoint

    root = tmp_path_factory.mktemp("ck")
    for step in (1, 2):
        checkpoint.save(root, step, {"parts": {"w": torch.arange(1000.0) * step}}, {"step": step}, keep=3)
    target = sorted(root.glob("step_*"))[which] / victim
    data = bytearray(target.read_bytes())
    data = data[: int(len(data) * cut)] if cut < 1.0 else data
    if data:
        data[min(int(flip[0] * len(data)), len(data) - 1)] ^= flip[1]
    target.write_bytes(bytes(data))
    try:
        ck = checkpoint.latest(root)
    except checkpoint.CheckpointError:
        return
    parts, meta = checkpoint.load(ck)  # whatever verifies loads
    assert torch.equal(parts["parts"]["w"], torch.arange(1000.0) * meta["step"])
