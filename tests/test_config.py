"""Configuration: invalid values are rejected before SUMO starts, naming the field."""

import dataclasses

import pytest

from latent_mpc.cli import build_parser, main
from latent_mpc.config import (Config, ConfigError, EgoConfig, EnvConfig, MPCConfig, RoadConfig, TrafficConfig,
                               replace_path)


@pytest.mark.parametrize("make, field", [
    (lambda: RoadConfig(lanes=0), "road.lanes"),
    (lambda: RoadConfig(lane_width_m=-1), "road.lane_width_m"),
    (lambda: TrafficConfig(mode="dense"), "traffic.mode"),
    (lambda: EnvConfig(traffic=TrafficConfig(count=60)), "traffic.count"),
    (lambda: EgoConfig(wheelbase_m=9.0), "ego.wheelbase_m"),
    (lambda: MPCConfig(solver="acados"), "mpc.solver"),
    (lambda: EnvConfig(step_s=0.0), "step_s"),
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
