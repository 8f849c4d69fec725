"""Training, checkpoints, resume and policy files with real SUMO, CasADi and TorchRL (tiny budgets)."""

import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

from latent_mpc.cli import main
from latent_mpc.config import Config, make_config, replace_path
from latent_mpc.learning.policy import PolicyError, load_policy, policy_config
from latent_mpc.harness.train import train
from latent_mpc.learning import checkpoint

TINY = {"train.total_steps": 160, "sac.init_random_steps": 60, "sac.update_every": 20, "sac.updates_per_round": 4,
        "sac.batch_size": 32, "train.eval_every": 120, "train.eval_episodes": 1, "train.checkpoint_every": 60,
        "env.episode.max_steps": 40, "train.threads": 1}


def tiny(method="vanilla-rl", **kw):
    return make_config({**TINY, "train.method": method, **kw}, train=True)


def params(run):
    blob = torch.load(run / "policy.pt", weights_only=False)
    return blob["actor"]


@pytest.fixture(scope="module")
def vanilla_run(tmp_path_factory):
    return train(tiny(), tmp_path_factory.mktemp("runs") / "vanilla")


def test_training_writes_a_self_describing_run(vanilla_run):
    run = vanilla_run
    for f in ("config.json", "run.json", "metrics.csv", "evals.csv", "policy.pt", "policy.json", "best_policy.pt"):
        assert (run / f).exists(), f
    import pandas as pd

    m = pd.read_csv(run / "metrics.csv")
    assert m.step.iloc[-1] >= 160 and (m.updates.iloc[-1] > 0)
    assert {"return", "success", "collision", "timeout", "mean_speed_mps", "env_steps_per_s", "loss_q",
            "alpha"} <= set(m.columns)
    assert len(pd.read_csv(run / "evals.csv")) >= 1
    cks = sorted((run / "checkpoints").glob("step_*"))
    assert 1 <= len(cks) <= 3 and not checkpoint.verify(cks[-1])
    assert json.loads((run / "run.json").read_text())["method"] == "vanilla-rl"


def test_resume_continues_exactly_like_an_uninterrupted_run(vanilla_run, tmp_path):
    half = train(tiny(**{"train.total_steps": 120}), tmp_path / "half")  # ends on the checkpoint grid (60)
    resumed = train(resume=half, total_steps=TINY["train.total_steps"])
    a, b = params(vanilla_run), params(resumed)
    assert all(torch.equal(a[k], b[k]) for k in a)
    ck_a = checkpoint.load(checkpoint.latest(vanilla_run / "checkpoints"))[1]
    ck_b = checkpoint.load(checkpoint.latest(resumed / "checkpoints"))[1]
    assert ck_a["step"] == ck_b["step"] and ck_a["updates"] == ck_b["updates"]


def test_missing_and_corrupt_checkpoints_are_clear_errors(vanilla_run, tmp_path):
    run = tmp_path / "copy"
    shutil.copytree(vanilla_run, run)
    cks = sorted((run / "checkpoints").glob("step_*"))
    newest = cks[-1] / "policy.pt"
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # truncated: torch would load garbage or fail later
    assert checkpoint.latest(run / "checkpoints") == cks[-2]  # falls back to the previous rotation
    for ck in cks:
        (ck / "critics.pt").write_bytes(b"\0" * 16)
    with pytest.raises(checkpoint.CheckpointError, match="critics.pt"):
        checkpoint.latest(run / "checkpoints")
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["train", "--resume", str(empty)]) == 1


def test_policy_file_checks(vanilla_run, tmp_path):
    cfg = Config()
    agent = load_policy(vanilla_run / "policy.pt", "vanilla-rl", 77, cfg)
    assert agent.act(np.zeros(77), True).shape == (2,)
    with pytest.raises(PolicyError, match="trained for method 'vanilla-rl', not 'ours'"):
        load_policy(vanilla_run / "policy.pt", "ours", 77, cfg)
    with pytest.raises(PolicyError, match="observations of size 77"):
        load_policy(vanilla_run / "policy.pt", "vanilla-rl", 40, cfg)
    with pytest.raises(PolicyError, match="does not exist"):
        load_policy(tmp_path / "none.pt", "vanilla-rl", 77, cfg)
    # Vanilla-RL's file sets only its observation, never the MPCs' goal (Hard/Soft-MPC keep theirs)
    other = replace_path(Config(), "mpc.goal_speed_mps", 9.0)
    assert policy_config(other, "vanilla-rl", vanilla_run / "policy.pt").mpc == other.mpc
    bad = tmp_path / "bad.pt"
    shutil.copy(vanilla_run / "policy.pt", bad)
    shutil.copy(vanilla_run / "policy.json", tmp_path / "bad.json")
    bad.write_bytes(bad.read_bytes()[:100])
    with pytest.raises(PolicyError, match="sha256"):
        load_policy(bad, "vanilla-rl", 77, cfg)


def test_ours_trains_through_the_mpc_and_its_policy_carries_its_z_ranges_and_goal(tmp_path):
    narrow = {"mpc.ranges.y_ref_m": (-4.0, 4.0), "mpc.ranges.psi_ref_rad": (-0.5, 0.5), "mpc.goal_speed_mps": 8.0,
              "mpc.speed_cap_mps": 9.0}
    run = train(tiny("ours", **{"train.total_steps": 400, "sac.init_random_steps": 300, "train.checkpoint_every": 200,
                                **narrow}), tmp_path / "ours")
    import pandas as pd

    m = pd.read_csv(run / "metrics.csv")
    assert m.solve_time_mean_s.notna().all() and len(m) >= 1
    assert checkpoint.load(checkpoint.latest(run / "checkpoints"))[1]["updates"] > 0
    # the converged MPC under uniformly random, then learned, z: >= 99 % of ~400 solves converged
    assert (m.converged_pct * m.steps).sum() / m.steps.sum() >= 99.0
    blob = torch.load(run / "policy.pt", weights_only=False)
    assert blob["method"] == "ours" and len(blob["action_low"]) == 8 and blob["action_space"] == "unit"
    cfg = policy_config(Config(), "ours", run / "policy.pt")
    assert cfg.mpc.ranges.y_ref_m == (-4.0, 4.0) and cfg.mpc.ranges.psi_ref_rad == (-0.5, 0.5)
    assert cfg.mpc.ranges.x_ref_m == Config().mpc.ranges.x_ref_m
    assert cfg.mpc.goal_speed_mps == 8.0 and cfg.mpc.goal_lookahead_m == Config().mpc.goal_lookahead_m
    assert cfg.mpc.speed_cap_mps == 9.0
    # the policy's goal speed and cap replace the command line's, both together
    low_cap = replace_path(replace_path(Config(), "mpc.goal_speed_mps", 7.0), "mpc.speed_cap_mps", 7.0)
    cfg = policy_config(low_cap, "ours", run / "policy.pt")
    assert (cfg.mpc.goal_speed_mps, cfg.mpc.speed_cap_mps) == (8.0, 9.0)
    # a file from before the goal speed and the cap were recorded was trained at 10 m/s without a cap,
    # not under today's default cap (8.5 m/s)
    old = {k: v for k, v in blob.items() if k not in ("goal_speed_mps", "speed_cap_mps")}
    torch.save(old, tmp_path / "old.pt")
    cfg = policy_config(Config(), "ours", tmp_path / "old.pt")
    assert (cfg.mpc.goal_speed_mps, cfg.mpc.speed_cap_mps) == (10.0, 0.0) != (Config().mpc.goal_speed_mps,
                                                                             Config().mpc.speed_cap_mps)
    paper_box = gym.spaces.Box(*(np.array(b, dtype=np.float32) for b in Config().mpc.ranges.low_high()))
    with pytest.raises(PolicyError, match="other mpc.ranges"):
        load_policy(run / "policy.pt", "ours", 77, Config(), paper_box)


def test_a_dying_collection_worker_is_restarted(tmp_path, monkeypatch, caplog):
    from latent_mpc import faults as F

    monkeypatch.setenv(F.KILL_STEP_ENV, "25")
    monkeypatch.setenv(F.MARKER_ENV, str(tmp_path / "killed"))
    run = train(tiny(**{"train.workers": 2, "train.total_steps": 240, "train.checkpoint_every": 1000}), tmp_path / "par")
    assert (tmp_path / "killed").exists()
    assert "collection worker died" in caplog.text
    assert (run / "policy.pt").exists()
    import pandas as pd

    assert pd.read_csv(run / "metrics.csv").step.iloc[-1] >= 100  # episodes finished after the restart


@pytest.mark.parametrize("method", ["ours", "ours-plus", "vanilla-rl"])
def test_the_shipped_policies_load_in_the_environment_compare_builds(method):
    from latent_mpc.harness.compare import default_policy
    from latent_mpc.methods.registry import method_env
    from latent_mpc.sim import RingRoadEnv

    path = default_policy(method)
    cfg = policy_config(Config(), method, path)
    env = method_env(method, RingRoadEnv(cfg.env), cfg.mpc)
    try:
        agent = load_policy(path, method, env.observation_space.shape[0], cfg, env.action_space)
        obs, _ = env.reset(seed=0)
        act = agent.act(obs, True)
        assert env.action_space.contains(act.astype(np.float32))
        side = json.loads(path.with_suffix(".json").read_text())
        assert side["method"] == method and side["command"] and side["git_revision"]
    finally:
        env.close()


def test_tied_validations_are_decided_on_further_validation_seeds(vanilla_run, tmp_path):
    """The shipped (trained) policy and an untrained one, tied on the periodic validation: the further
    episodes pick the trained one whether it came first or later, and the earlier of equal ones."""
    from latent_mpc.harness.compare import default_policy
    from latent_mpc.harness.train import break_ties

    trained, untrained = default_policy("vanilla-rl"), vanilla_run / "best_policy.pt"
    cfg = tiny(**{"env.episode.max_steps": 500, "train.tiebreak_episodes": 2})
    cfg = policy_config(cfg, "vanilla-rl", trained)

    def tie(name, *entrants):
        run = tmp_path / name
        (run / "tied").mkdir(parents=True)
        for k, src in enumerate(entrants):  # the first is the incumbent, which the first tie copied there
            dst = run / "tied" / f"step_{10 * (k + 1):09d}.pt"
            shutil.copyfile(src, dst)
            dst.with_suffix(".json").write_text(json.dumps({"method": "vanilla-rl", "step": 10 * (k + 1),
                                                            "eval": {"success_rate": 0.5}}))
        return run, break_ties(cfg, run, 100)

    run, rows = tie("later", untrained, trained, trained)
    assert [r["step"] for r in rows] == [10, 20, 30] and [r["selected"] for r in rows] == [False, True, False]
    assert rows[1]["success_rate"] == rows[2]["success_rate"] > rows[0]["success_rate"]
    assert all(r["episodes"] == 2 and r["seed"] == cfg.train.eval_seed + 1 and r["round"] == 100 for r in rows)
    assert (run / "best_policy.pt").read_bytes() == trained.read_bytes()
    side = json.loads((run / "best_policy.json").read_text())
    assert side["step"] == 20 and side["tiebreak_eval"]["success_rate"] == rows[1]["success_rate"]
    # killed after best_policy.pt was replaced and before its sidecar: the rerun reads only tied/ and agrees
    (run / "best_policy.json").write_text((run / "tied" / f"step_{10:09d}.json").read_text())
    assert break_ties(cfg, run, 100) == rows
    assert json.loads((run / "best_policy.json").read_text()) == side
    assert (run / "best_policy.pt").read_bytes() == trained.read_bytes()

    run, rows = tie("earlier", trained, untrained)
    assert [r["selected"] for r in rows] == [True, False]
    assert (run / "best_policy.pt").read_bytes() == trained.read_bytes()
    assert json.loads((run / "best_policy.json").read_text())["step"] == 10


def test_finalists_are_the_validations_within_the_margin_of_the_final_best(tmp_path):
    """The validations' success rates in order, as the training loop hands them over: with a margin of
    0.1 the finalists are those within 0.1 of the best at the end (whatever the best was when they came);
    with 0 only the best and its exact ties; a validation that never succeeded is never one."""
    from latent_mpc.harness.train import keep_finalist, tied_policies

    def finalists(margin, rates):
        run, best = tmp_path / f"m{margin}-{len(rates)}", -1.0
        run.mkdir()
        for k, rate in enumerate(rates):
            step = 5000 * (k + 1)
            (run / "validation_policy.pt").write_bytes(f"policy at {step}".encode())
            (run / "validation_policy.json").write_text(json.dumps({"step": step}))
            best = max(best, rate)
            keep_finalist(run, {"success_rate": rate}, best, margin)
        kept = tied_policies(run)
        for p in kept:  # each copy is its own validation's policy, with its validation in the sidecar
            side = json.loads(p.with_suffix(".json").read_text())
            assert p.read_bytes() == f"policy at {side['step']}".encode() and p.name == f"step_{side['step']:09d}.pt"
            assert side["eval"]["success_rate"] == rates[side["step"] // 5000 - 1]
        return [int(p.stem[5:]) // 5000 for p in kept]  # 1-based validation indices

    rates = [0.5, 0.8, 0.7, 0.75, 0.85, 0.9, 0.8]
    assert finalists(0.1, rates) == [2, 5, 6, 7]  # 0.8, 0.85, 0.9, 0.8: 0.7 and 0.75 dropped by later bests
    assert finalists(0.0, rates) == [6]
    assert finalists(0.0, [0.6, 0.9, 0.9, 0.85, 0.9]) == [2, 3, 5]
    assert finalists(0.1, [0.0, 0.0, 0.05]) == [3]
    assert finalists(0.5, [0.0, 0.0]) == []


def test_a_run_with_tied_validations_breaks_the_tie_at_its_end(tmp_path):
    """A 10 m goal: every validation succeeds, so the later ones tie the first and are decided at the end."""
    import pandas as pd

    run = train(tiny("ours", **{"env.episode.goal_distance_m": 10.0, "train.eval_every": 40,
                                "train.tiebreak_episodes": 1}), tmp_path / "ties")
    evals, ties = pd.read_csv(run / "evals.csv"), pd.read_csv(run / "tiebreaks.csv")
    assert (evals.success_rate == 1.0).all() and len(evals) == 4
    assert list(ties.step) == list(evals.step) and ties.selected.sum() == 1 and (ties["round"] == 160).all()
    assert (ties.episodes == 1).all() and (ties.seed == 100_001).all() and not (run / "tied").exists()
    assert sorted(int(p.stem[5:]) for p in (run / "finalists").glob("step_*.pt")) == list(ties.step)
    side = json.loads((run / "best_policy.json").read_text())
    assert side["step"] == int(ties.step[ties.selected].iloc[0]) and side["tiebreak_eval"]["episodes"] == 1


def test_a_held_decision_is_one_transition_and_evaluation_holds_it_too(tmp_path):
    run = train(tiny(**{"sac.decision_every": 4, "train.total_steps": 120, "train.checkpoint_every": 1000}),
                tmp_path / "hold")
    parts, meta = checkpoint.load(checkpoint.latest(run / "checkpoints"))
    m = __import__("pandas").read_csv(run / "metrics.csv")
    stored = len(parts["buffer"]["data"])
    # one transition per 4 held steps; an episode's end closes its last (shorter) decision early
    assert 120 / 4 <= stored <= 120 / 4 + len(m) + 1
    agent = load_policy(run / "policy.pt", "vanilla-rl", 77, Config())
    assert agent.cfg.decision_every == 4
    from latent_mpc.methods.registry import PolicyController

    ctl = PolicyController(agent)
    ctl.reset()
    rng = np.random.default_rng(0)
    actions = [ctl(rng.normal(size=77).astype(np.float32) * 5, {}) for _ in range(8)]
    assert all(np.array_equal(actions[i], actions[i - i % 4]) for i in range(8))
    assert not np.array_equal(actions[0], actions[4])


def test_a_policy_trained_with_range_rates_is_compared_with_them(tmp_path):
    from latent_mpc.harness.compare import compare

    run = train(tiny("vanilla-rl", **{"env.lidar.rate": True}), tmp_path / "rate")
    cfg = replace_path(replace_path(Config(), "eval.trials", 1), "eval.log_steps", False)
    cfg = replace_path(cfg, "env.episode.max_steps", 30)
    out = compare(cfg, ["vanilla-rl"], {"vanilla-rl": str(run / "policy.pt")}, tmp_path / "cmp")
    import pandas as pd

    assert len(pd.read_csv(out / "episodes.csv")) == 1  # the 150-feature policy ran in a 150-feature env


#: The action box (a [m/s²], δ [rad]) of the learner tests that build a SACAgent by hand.
LOW, HIGH = np.array([-9.0, -0.75]), np.array([4.5, 0.75])


def _transitions(rng: np.random.Generator, n: int = 64, obs_dim: int = 5) -> tuple[np.ndarray, ...]:
    """``n`` random transitions for :meth:`SACAgent.store`: observations, actions in the box, rewards, next
    observations, none terminal."""
    return (rng.normal(size=(n, obs_dim)), rng.uniform(LOW, HIGH, size=(n, 2)), rng.normal(size=n),
            rng.normal(size=(n, obs_dim)), np.zeros(n, dtype=bool))


@pytest.mark.parametrize("kw", [{}, {"critic_norm": "layer"}, {"critics": 4}, {"action_space": "box"},
                                {"alpha_min": 0.012, "alpha_init": 0.012}])
def test_the_agents_sac_loss_equals_torchrls_sacloss_on_the_same_batch(kw):
    """The learner's own loss (stacked critics, shared first layer, tanh-Gaussian written out) gives TorchRL's
    SACLoss's losses and gradients on the same minibatch and draws, to float32 rounding: the condition
    under which issue 45 lets training leave SACLoss."""
    from dataclasses import replace

    from latent_mpc.learning.sac import SACAgent, torchrl_reference

    sac = replace(make_config({}, train=True).sac, batch_size=64, lr_final=1.0, hidden=32, **kw)
    low, high = np.array([-2.0, 0.0, 1.0]), np.array([3.0, 5.0, 1.5])
    agent = SACAgent(7, low, high, sac, seed=0)
    rng = np.random.default_rng(0)
    n = 300
    agent.store(rng.normal(size=(n, 7)), rng.uniform(low, high, size=(n, 3)), rng.normal(size=n),
                rng.normal(size=(n, 7)), rng.random(n) < 0.2)  # some terminal: the bootstrap is masked
    agent.update(5)  # critics, targets and temperature away from their initial values
    reference = torchrl_reference(agent)
    batch = agent.buffer.sample()
    for key in ("observation", ("next", "observation")):
        batch.set(key, agent.norm.normalize(batch[key]))
    grads = []
    for run in ("torchrl", "agent"):
        agent.opt.zero_grad()
        torch.manual_seed(3)
        if run == "torchrl":
            out = reference(batch.clone())
            out = {"loss_q": out["loss_qvalue"], **{k: out[k] for k in ("loss_actor", "loss_alpha", "alpha", "entropy")}}
            critic_grads = [reference.qvalue_network_params.flatten_keys()[f"module.{(3 if kw.get('critic_norm') else 2) * i}"
                                                                              ".weight"] for i in range(3)]
        else:
            out = agent.losses(batch["observation"], batch["action"], batch["next", "reward"],
                               batch["next", "observation"], batch["next", "terminated"])
        (out["loss_q"] + out["loss_actor"] + out["loss_alpha"]).backward()
        actor = [p.grad.clone() for p in agent.actor.parameters()]
        alpha = (reference.log_alpha if run == "torchrl" else agent.log_alpha).grad.clone()
        critic = ([g.grad.transpose(1, 2).clone() for g in critic_grads] if run == "torchrl"
                  else [w.grad.clone() for w in agent.critics.weights])
        grads.append(({k: float(v.detach()) for k, v in out.items()}, actor, alpha, critic))
    (want, *want_grads), (got, *got_grads) = grads
    assert got == pytest.approx(want, rel=1e-5, abs=1e-7)
    for w, g in zip(want_grads, got_grads):
        for a, b in zip(w if isinstance(w, list) else [w], g if isinstance(g, list) else [g]):
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6 * float(a.abs().max()))
    assert all(float(a.abs().max()) > 0 for a in want_grads[0])  # the gradients compared are not all zero


def test_critic_layer_norm_trains_the_critics_and_leaves_the_policy_file_alone():
    from dataclasses import replace

    from latent_mpc.learning.sac import SACAgent

    sac = replace(make_config({}, train=True).sac, batch_size=16, critic_norm="layer", lr_final=1.0)
    agent = SACAgent(5, LOW, HIGH, sac, seed=0)
    plain = SACAgent(5, LOW, HIGH, replace(sac, critic_norm="none"), seed=0)
    assert len(agent.critics.gains) == sac.layers and not plain.critics.gains
    assert not any(isinstance(m, torch.nn.LayerNorm) for m in agent.actor.modules())
    assert agent.state()["policy"]["actor"].keys() == plain.state()["policy"]["actor"].keys()
    agent.store(*_transitions(np.random.default_rng(0)))
    before = [g.detach().clone() for g in agent.critics.gains]
    out = agent.update(3)
    assert np.isfinite(out["loss_q"]) and all(not torch.equal(b, g) for b, g in zip(before, agent.critics.gains))


def test_more_critics_are_initialised_and_trained_apart():
    """(That the target is their minimum is the SACLoss equivalence above, with four critics.)"""
    from dataclasses import replace

    from latent_mpc.config import ConfigError
    from latent_mpc.learning.sac import SACAgent

    sac = replace(make_config({}, train=True).sac, batch_size=16, critics=4, lr_final=1.0)
    agent = SACAgent(5, LOW, HIGH, sac, seed=0)
    w = agent.critics.weights[0]
    assert w.shape[0] == 4 and all(not torch.equal(w[0], w[i]) for i in (1, 2, 3))  # four critics, apart
    assert all(torch.equal(p, q) for p, q in zip(agent.critics.parameters(), agent.target.parameters()))
    agent.store(*_transitions(np.random.default_rng(0)))
    before = w.detach().clone()
    assert np.isfinite(agent.update(3)["loss_q"])
    assert all(not torch.equal(before[i], w[i]) for i in range(4))  # every critic learns
    assert not torch.equal(agent.target.weights[0], w)  # the target follows slowly
    with pytest.raises(ConfigError, match="sac.critics"):
        replace(sac, critics=0)


def test_the_temperature_floor_holds_alpha_where_the_tuning_would_lower_it():
    from dataclasses import replace

    from latent_mpc.learning.sac import SACAgent

    rng = np.random.default_rng(0)
    data = _transitions(rng)
    ours, vanilla = (make_config({"train.method": m}, train=True).sac for m in ("ours", "vanilla-rl"))
    assert ours.alpha_min == ours.alpha_init and vanilla.alpha_min == 0  # the methods' presets
    assert vanilla == Config().sac  # the defaults are the paper's, which vanilla-rl's preset keeps
    alphas = {}
    for sac in (ours, vanilla):
        agent = SACAgent(5, LOW, HIGH, replace(sac, batch_size=16, lr_final=1.0), seed=0)
        agent.store(*data)
        alphas[sac.alpha_min] = agent.update(20)["alpha"]
    assert alphas[0.0] < ours.alpha_init  # unfloored, the initial policy's entropy is above target: alpha falls
    assert alphas[ours.alpha_min] == pytest.approx(ours.alpha_min, rel=1e-6)  # floored, it stays where it began


def test_the_averaged_actor_is_validated_and_saved_while_the_online_actor_learns_as_without_it(tmp_path):
    from dataclasses import replace

    from latent_mpc.learning.policy import save_policy
    from latent_mpc.learning.sac import SACAgent

    rate = 0.25
    sac = replace(make_config({}, train=True).sac, batch_size=16, actor_ema=rate, lr_final=1.0)
    agent, plain = SACAgent(5, LOW, HIGH, sac, seed=0), SACAgent(5, LOW, HIGH, replace(sac, actor_ema=0.0), seed=0)
    rng = np.random.default_rng(0)
    data = _transitions(rng)
    for a in (agent, plain):
        a.store(*data)
    expected = [p.clone() for p in agent.policy.parameters()]
    for _ in range(3):  # one gradient step at a time: the average follows (1 - rate) * avg + rate * actor
        torch.manual_seed(1)
        agent.update(1)
        torch.manual_seed(1)
        plain.update(1)
        expected = [(1 - rate) * e + rate * p for e, p in zip(expected, agent.actor.parameters())]
    for e, p in zip(expected, agent.policy.parameters()):
        torch.testing.assert_close(p, e)
    # the learner is the one without the average: same online actor, bit for bit
    assert all(torch.equal(p, q) for p, q in zip(agent.actor.parameters(), plain.actor.parameters()))
    obs = rng.normal(size=(8, 5))
    assert not np.allclose(agent.act(obs, True), plain.act(obs, True))  # the deterministic policy is the average
    # the policy file holds the average, and a resume restores both actors
    cfg = replace_path(Config(), "sac.actor_ema", rate)
    path = save_policy(tmp_path / "p.pt", agent, "vanilla-rl", cfg, {})
    np.testing.assert_allclose(load_policy(path, "vanilla-rl", 5, cfg).act(obs, True), agent.act(obs, True))
    again = SACAgent(5, LOW, HIGH, sac, seed=3)
    again.load_state(agent.state())
    np.testing.assert_array_equal(again.act(obs, True), agent.act(obs, True))
    assert all(torch.equal(p, q) for p, q in zip(again.actor.parameters(), agent.actor.parameters()))


def test_a_run_with_the_averaged_actor_learns_exactly_the_plain_run_and_ships_the_average(vanilla_run, tmp_path):
    run = train(tiny(**{"sac.actor_ema": 0.2}), tmp_path / "ema")
    online = torch.load(run / "online_policy.pt", weights_only=False)["actor"]
    assert online.keys() == params(vanilla_run).keys()
    assert all(torch.equal(online[k], params(vanilla_run)[k]) for k in online)  # the same learner, bit for bit
    assert any(not torch.equal(params(run)[k], online[k]) for k in online)  # policy.pt holds the average
    cfg = replace_path(Config(), "sac.actor_ema", 0.2)
    agent = load_policy(run / "online_policy.pt", "vanilla-rl", 77, cfg)
    assert agent.act(np.zeros(77), True).shape == (2,)


def test_the_learning_rate_decays_linearly_over_its_horizon_and_a_resume_continues_it():
    from dataclasses import replace

    from latent_mpc.learning.sac import SACAgent

    sac = replace(make_config({}, train=True).sac, batch_size=16, lr_final=0.0)
    with pytest.raises(ValueError, match="lr_horizon"):  # a decay without its horizon is refused, not guessed
        SACAgent(5, LOW, HIGH, sac, seed=0).update(1)
    agent = SACAgent(5, LOW, HIGH, sac, seed=0, lr_horizon=4)
    agent.store(*_transitions(np.random.default_rng(0)))
    assert [agent.update(1)["lr"] for _ in range(2)] == pytest.approx([sac.lr, 0.75 * sac.lr])
    again = SACAgent(5, LOW, HIGH, sac, seed=3, lr_horizon=4)
    again.load_state(agent.state())  # in memory: the moments are copied, not shared with the first learner
    for a in (agent, again):
        torch.manual_seed(1)
        assert a.update(2)["lr"] == pytest.approx(0.25 * sac.lr)
    # from the same state and draws, the schedule and the weights go on alike
    assert all(torch.equal(p, q) for p, q in zip(again.actor.parameters(), agent.actor.parameters()))
    critics = [p.detach().clone() for p in agent.critics.parameters()]
    actor = [p.clone() for p in agent.actor.parameters()]
    assert agent.update(3)["lr"] == 0.0  # past its horizon the rate holds at lr * lr_final: here nothing moves
    assert all(torch.equal(p, q) for p, q in zip(actor, agent.actor.parameters()))
    assert all(torch.equal(p, q) for p, q in zip(critics, agent.critics.parameters()))


def test_a_run_decays_its_learning_rate_over_the_gradient_steps_of_its_budget(tmp_path):
    import pandas as pd

    from latent_mpc.harness.train import updates_due

    cfg = tiny(**{"sac.lr_final": 0.5})
    run = train(cfg, tmp_path / "decay")
    m = pd.read_csv(run / "metrics.csv").dropna(subset=["lr"])
    lr, horizon = cfg.sac.lr, updates_due(cfg.sac, TINY["train.total_steps"])
    assert (m.lr.diff().dropna() <= 0).all() and m.lr.iloc[0] < lr  # decaying from the first logged episode on
    last = m.updates.iloc[-1] - 1  # the last gradient step before the last episode's end
    assert m.lr.iloc[-1] == pytest.approx(lr * (1 - 0.5 * last / horizon))


def test_training_metrics_reach_tensorboard_through_torchrl_s_logger(tmp_path):
    """--train.logger tensorboard mirrors metrics.csv and evals.csv into event files (offline), read back
    here with TensorBoard's own reader; a logger whose package is missing is a clear configuration error."""
    import pandas as pd
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from latent_mpc.config import ConfigError
    from latent_mpc.harness.train import live_logger

    run = train(tiny(**{"train.logger": "tensorboard", "train.total_steps": 120}), tmp_path / "tb")
    events = list((run / "logs").rglob("events.out.tfevents.*"))
    assert events
    acc = EventAccumulator(str(events[0].parent)).Reload()
    returns = [e.value for e in acc.Scalars("train/return")]
    assert returns == pytest.approx(list(pd.read_csv(run / "metrics.csv")["return"]), rel=1e-6)
    assert [e.step for e in acc.Scalars("eval/success_rate")] == list(pd.read_csv(run / "evals.csv").step)
    try:
        import mlflow  # noqa: F401  (an optional extra)
    except ImportError:
        with pytest.raises(ConfigError, match="train.logger: mlflow is not installed"):
            live_logger("mlflow", tmp_path)
