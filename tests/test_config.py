"""Configuration: invalid values are rejected before SUMO starts, naming the field."""

import dataclasses

import pytest

from latent_mpc.cli import build_parser, main
from latent_mpc.config import (Config, ConfigError, EgoConfig, EnvConfig, MPCConfig, RewardConfig, RoadConfig,
                               SACConfig, TrafficConfig, make_config, replace_path)


@pytest.mark.parametrize("make, field", [
    (lambda: RoadConfig(lanes=0), "road.lanes"),
    (lambda: RoadConfig(lane_width_m=-1), "road.lane_width_m"),
    (lambda: TrafficConfig(mode="dense"), "traffic.mode"),
    (lambda: EnvConfig(traffic=TrafficConfig(count=60)), "traffic.count"),
    (lambda: EgoConfig(wheelbase_m=9.0), "ego.wheelbase_m"),
    (lambda: MPCConfig(solver="acados"), "mpc.solver"),
    (lambda: EnvConfig(step_s=0.0), "step_s"),
    (lambda: RewardConfig(headway_weight=-1.0), "reward.headway_weight"),
    (lambda: SACConfig(actor_ema=1.0), "sac.actor_ema"),
    (lambda: SACConfig(alpha_init=0.005, alpha_min=0.01), "sac.alpha_min"),  # a floor above the start
    (lambda: SACConfig(alpha_min=-0.5), "sac.alpha_min"),
    (lambda: RewardConfig(collision=50.0), "reward.collision"),  # a reward for crashing
    (lambda: SACConfig(lr=-1e-4), "sac.lr"),
])
def test_invalid_values_name_the_field(make, field):
    with pytest.raises(ConfigError, match=f"^{field}:"):
        make()


def test_frozen_and_unknown_fields():
    cfg = Config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.env.road.lanes = 2
    with pytest.raises(TypeError):
        RoadConfig(lane=3)
    with pytest.raises(ConfigError, match="unknown field"):
        replace_path(cfg, "env.road.lane", 3)


def test_mpc_step_and_vehicle_come_from_the_env():
    cfg = replace_path(Config(), "env.step_s", 0.05)
    cfg = replace_path(cfg, "env.ego.wheelbase_m", 3.0)
    assert cfg.mpc.dt_s == 0.05 and cfg.mpc.ego.wheelbase_m == 3.0


def test_the_training_presets_resolve_where_the_config_is_made_and_given_values_stay():
    ours, vanilla = (make_config({"train.method": m}, train=True) for m in ("ours", "vanilla-rl"))
    assert (ours.env.reward.collision, ours.sac.lr, ours.sac.lr_final, ours.train.eval_episodes) == (
        -300.0, 1e-4, 0.0, 50)  # ours' recipe
    assert (ours.sac.decision_every, ours.sac.updates_per_round, ours.sac.alpha_min) == (5, 10, ours.sac.alpha_init)
    assert (vanilla.env.reward.collision, vanilla.sac.lr, vanilla.sac.lr_final, vanilla.train.eval_episodes) == (
        -100.0, 3e-4, 1.0, 20)  # the paper's, and 20 validation episodes
    assert vanilla.sac == Config().sac and Config().env.reward.collision == -100.0  # the defaults are the paper's
    plus = make_config({"train.method": "ours-plus"}, train=True)
    assert plus.mpc.speed_cap_mps == 0.0 and ours.mpc.speed_cap_mps == 8.5  # ours-plus plans up to the car's limit
    assert replace_path(plus, "mpc.speed_cap_mps", 8.5) == replace_path(ours, "train.method", "ours-plus")
    assert make_config({"train.method": "ours"}) == replace_path(Config(), "train.method", "ours")  # no preset
    given = make_config({"env.reward.collision": -100.0, "sac.lr": 3e-4, "sac.lr_final": 1.0,
                         "train.eval_episodes": 20, "sac.decision_every": 2, "sac.alpha_init": 0.05}, train=True)
    assert (given.env.reward.collision, given.sac.lr, given.sac.lr_final, given.train.eval_episodes) == (
        -100.0, 3e-4, 1.0, 20)
    assert (given.sac.updates_per_round, given.sac.alpha_min) == (25, 0.05)  # derived from what was given
    with pytest.raises(ConfigError, match="^sac.lr: must be > 0"):  # no sentinel value is left to mean "the method's"
        make_config({"sac.lr": 0.0})


def test_cli_help_documents_every_field_with_units(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["rollout", "--help"])
    out = capsys.readouterr().out
    for flag in ("--road.lanes", "--ego.wheelbase-m", "--lidar.range-m", "--traffic.mode", "--mpc.solver",
                 "--episode.goal-distance-m"):
        assert flag in out
    assert "[m/s]" in out and "[m]" in out and "[rad]" in out


def test_cli_rejects_bad_value_before_sumo(capsys):
    assert main(["rollout", "--road.lanes", "0", "--out", "/nonexistent/never-created"]) == 2
    assert "road.lanes" in capsys.readouterr().err


@pytest.mark.parametrize("make, field", [
    (lambda: RoadConfig(lanes=2.5), "road.lanes"),  # types are checked in the tree, not only by the CLI parser
    (lambda: EgoConfig(length_m="4.7"), "ego.length_m"),
    (lambda: MPCConfig(q_x=(1.0, 2.0)), "mpc.q_x"),
    (lambda: MPCConfig(warm_start=1), "mpc.warm_start"),
    (lambda: MPCConfig(backend="sqp"), "mpc.backend"),
    (lambda: SACConfig(terminal_reasons="colision"), "sac.terminal_reasons"),
    (lambda: MPCConfig(solver="authors", q_du=(0.5, 0.5)), "mpc.q_u"),  # the preset fixes its weights
])
def test_wrong_types_typos_and_ignored_settings_are_refused(make, field):
    with pytest.raises(ConfigError, match=f"^{field}:"):
        make()


def test_numbers_are_coerced_and_lists_become_tuples():
    assert RoadConfig(circumference_m=600).circumference_m == 600.0
    assert isinstance(MPCConfig(q_u=[2, 3]).q_u, tuple) and MPCConfig(q_u=[2, 3]).q_u == (2.0, 3.0)


def _eval_cfg(argv):
    from latent_mpc.cli import _eval_config

    return _eval_config(build_parser().parse_args(argv))


def test_shortcuts_apply_only_when_given_and_never_contradict():
    assert _eval_cfg(["compare"]).env.traffic.mode == "simplified"  # the command's own default (Table I)
    assert _eval_cfg(["compare", "--traffic.mode", "full"]).env.traffic.mode == "full"
    assert _eval_cfg(["compare", "--traffic", "full"]).env.traffic.mode == "full"
    assert _eval_cfg(["compare", "--trials", "7"]).eval.trials == 7
    with pytest.raises(ConfigError, match="^env.traffic.mode:"):
        _eval_cfg(["compare", "--traffic", "simplified", "--traffic.mode", "full"])
    with pytest.raises(ConfigError, match="^eval.trials:"):
        _eval_cfg(["compare", "--trials", "7", "--eval.trials", "8"])


def test_cli_exits_2_on_typos_and_lists_choices(capsys):
    assert main(["compare", "--trials", "1", "--sac.terminal-reasons", "colision"]) == 2
    assert "sac.terminal_reasons" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--mpc.solver", "fst"])
    assert exc.value.code == 2 and "paper" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        build_parser().parse_args(["compare", "--help"])
    assert "{paper,fast,authors}" in capsys.readouterr().out


def test_stored_configs_are_loaded_strictly(tmp_path):
    import json

    from latent_mpc.config import to_dict
    from latent_mpc.harness.rundir import stored_config

    d = to_dict(Config())
    (tmp_path / "config.json").write_text(json.dumps(d))
    assert stored_config(tmp_path) == Config()
    d["mpc"]["actuate_suboptimal"] = True  # a key this version does not know is never dropped silently
    (tmp_path / "config.json").write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="^mpc.actuate_suboptimal: unknown field"):
        stored_config(tmp_path)
    d = to_dict(Config())
    d["sac"].update(lr=0.0, alpha_min=-1.0)  # a file written before the presets: 0 / -1 meant "the method's"
    (tmp_path / "config.json").write_text(json.dumps(d))
    assert stored_config(tmp_path) == Config()
    d = to_dict(Config())
    d["env"]["road"]["lanes"] = 2.5
    (tmp_path / "config.json").write_text(json.dumps(d))
    with pytest.raises(ConfigError, match="^road.lanes:"):
        stored_config(tmp_path)


@pytest.mark.parametrize("module, forbidden", [
    ("latent_mpc.sim", ("torch", "casadi", "latent_mpc.control", "latent_mpc.learning")),
    ("latent_mpc.control", ("torch", "libsumo", "latent_mpc.sim", "latent_mpc.learning")),
    ("latent_mpc.harness.selection", ("torch", "libsumo", "casadi")),
    ("analysis.runs", ("torch", "libsumo", "casadi")),
])
def test_the_layers_import_one_way(module, forbidden):
    """sim and control know nothing of each other and never import torch; the notebooks' reader
    stays light. Each in a fresh interpreter, so what this session imported does not count."""
    import subprocess
    import sys
    from pathlib import Path

    code = f"import sys, {module}; print(' '.join(m for m in {forbidden!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout
    assert out.strip() == "", f"{module} imports {out.strip()}"
