"""Every method in every shipped scenario (issue "Any SUMO road"): a few closed-loop steps through the
comparison harness with converged MPCs, and TorchRL's own check of the environment's specs."""

import pytest

from latent_mpc.config import ConfigError, make_config, scenario_names
from latent_mpc.sim.env import road_env


@pytest.mark.parametrize("scenario", scenario_names())
def test_every_method_drives_a_few_converged_steps_in_every_scenario_and_torchrl_accepts_it(scenario, tmp_path):
    import pandas as pd
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    from latent_mpc.harness.compare import compare, release_env

    cfg = make_config({"env.scenario": scenario, "env.traffic.mode": "simplified", "env.episode.max_steps": 25,
                       "eval.trials": 1, "eval.workers": 1, "eval.log_steps": False})
    out = compare(cfg, ["ours", "vanilla-rl", "hard-mpc", "soft-mpc"], {}, tmp_path / scenario)
    release_env()
    t = pd.read_csv(out / "table.csv").set_index("method")
    assert (t.trials == 1).all()
    assert t.converged_pct.loc[["ours", "hard-mpc", "soft-mpc"]].min() >= 90.0
    env = road_env(scenario, oracle=False)
    try:
        check_env_specs(GymWrapper(env), seed=0)
    finally:
        env.close()
    with pytest.raises(ConfigError, match="road.lane_width_m: lanes must be at least"):
        make_config({"env.scenario": scenario, "env.road.lane_width_m": 2.0})
