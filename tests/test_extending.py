"""docs/extending.md's worked examples (add a method, add a metric) run as written."""

import re
from pathlib import Path

import numpy as np

PAGE = Path(__file__).resolve().parents[1] / "docs" / "extending.md"


def _example(heading: str) -> str:
    """The python block under ``## heading`` in docs/extending.md."""
    section = PAGE.read_text().split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, f"{heading}: one python example expected"
    return blocks[0]


def test_the_add_a_method_example_drives_its_own_controller_on_the_comparison_trials(capsys):
    scope: dict = {}
    exec(compile(_example("Add a method"), str(PAGE), "exec"), scope)
    rows = scope["rows"]
    assert list(rows.seed) == scope["cfg"].eval.trial_seeds() and len(rows) == 3
    assert (rows.steps > 10).all() and rows.mean_speed_mps.between(3.0, 10.0).all()  # it drove
    assert "keep-lane:" in capsys.readouterr().out


def test_the_add_a_metric_example_measures_comfort_per_method():
    scope: dict = {}
    exec(compile(_example("Add a metric"), str(PAGE), "exec"), scope)
    comfort = scope["comfort"]
    assert set(comfort.index) == {"hard-mpc", "vanilla-rl"}
    assert np.isfinite(comfort.to_numpy()).all() and (comfort >= 0).all()
    steps = scope["steps"]
    per_episode = steps.groupby(["method", "episode"]).size()
    assert steps.jerk_mps3.notna().sum() == (per_episode - 1).sum() > 50  # one difference per logged step pair
