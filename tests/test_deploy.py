"""Deployment: the shipped policies exported (ONNX actor, serialized MPC, manifest) and run by
``latent_mpc.deploy`` as the platform runs them; bad input and damaged exports refused."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from latent_mpc.cli import main
from latent_mpc.config import Config, make_config
from latent_mpc.deploy import Controller, ExportError, ObservationError
from latent_mpc.harness.compare import default_policy

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    root = tmp_path_factory.mktemp("exports")
    for method in ("ours", "vanilla-rl", "ours-plus"):
        assert main(["export", "--policy", str(default_policy(method)), "--method", method,
                     "--out", str(root / method)]) == 0
    return root


def _obs(c: Controller, rng: np.random.Generator) -> np.ndarray:
    low, high = (np.array(c.manifest["observation"][k]) for k in ("low", "high"))
    return rng.uniform(low, high).astype(np.float32)


def test_the_manifest_describes_the_export(exports):
    man = json.loads((exports / "ours" / "manifest.json").read_text())
    assert man["observation"]["size"] == len(man["observation"]["names"]) == 77
    assert man["decision_every"] == 5 and man["step_s"] == 0.1 and man["mpc"]["horizon"] == 50
    assert set(man["files"]) >= {"actor.onnx", "mpc/solver.casadi", "mpc/problem.json"}
    assert man["source"]["policy_sha256"] == json.loads(default_policy("ours").with_suffix(".json").read_text())[
        "sha256"]


@pytest.mark.parametrize("method", ["ours", "ours-plus"])
def test_the_exported_controller_drives_as_the_platform_on_its_observations(exports, method):
    """In lockstep on a seeded Table I episode: the decisions agree to float64 rounding (ONNX and torch sum
    in other orders) and the commands exactly, warm starts and (ours-plus) perception included: the MPC inside
    the export is the platform's (bit for bit given the same z: test_mpc's save/load test), and both round z to
    the tracker's grid, on which the two actors' last bits do not show."""
    from latent_mpc.harness.deployed import lockstep

    steps = list(lockstep(make_config({"env.traffic.mode": "simplified"}), default_policy(method), exports / method,
                          [1000], max_steps=60))
    low, high = (np.array(b) for b in Config().mpc.ranges.low_high())
    assert len(steps) == 60
    assert max(np.max(np.abs(z - zd) / (high - low)) for _, _, z, _, zd, _, _, _ in steps) < 1e-12
    assert max(np.max(np.abs(u - ud)) for _, k, _, u, _, ud, _, _ in steps) < 1e-6


def test_ours_plus_perceives_from_the_pose_on_its_map(exports):
    """Ours-plus' export reads its road from map.json (the platform's, bit for bit), refuses to act without the
    ego's pose, and without the frenet state takes the pose's own in the map's frame."""
    from latent_mpc.harness.deployed import inputs
    from latent_mpc.sim import RingRoadEnv

    c = Controller.load(exports / "ours-plus")
    env = RingRoadEnv(make_config({"env.traffic.mode": "simplified"}).env)
    try:
        obs, info = env.reset(seed=1000)
        line = env.road.centerline
        assert np.array_equal(c.road.line.points, line.points) and c.road.half_width_m == env.road.half_width_m
        with pytest.raises(ObservationError, match="pose"):
            c.act(obs)
        o, frenet, x_goal, pose = inputs(obs, info)
        c.act(o, pose=pose)
        state = c.solution.x[0]  # the plan starts at the state the controller derived
        assert np.allclose(state[1:3], frenet[1:3], atol=1e-9) and abs(state[3] - frenet[3]) < 1e-5
        assert c.status.source == "mpc" and c.status.objects >= 0
    finally:
        env.close()


def test_the_exported_vanilla_actor_is_the_policy(exports):
    from latent_mpc.learning.policy import load_policy

    from latent_mpc.learning.sac import DeterministicPolicy

    c = Controller.load(exports / "vanilla-rl")
    agent = load_policy(default_policy("vanilla-rl"), "vanilla-rl", 77, Config())
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = _obs(c, rng)
        c.reset()
        a = c.act(obs)
        assert np.allclose(a, DeterministicPolicy(agent).act(obs), atol=1e-12, rtol=0)
        assert np.allclose(a, agent.act(obs, deterministic=True), atol=1e-5)  # the float32 learner's own
        assert c.status.source == "policy" and c.status.decided


def test_the_decision_is_held_and_the_status_says_what_acted(exports):
    c = Controller.load(exports / "ours")
    rng = np.random.default_rng(1)
    decided = []
    for k in range(12):
        a, delta = c.act(_obs(c, rng), pose=(1.0, 2.0, 0.3))  # ours has no map: a pose is not read
        decided.append(c.status.decided)
        assert np.isfinite([a, delta]).all() and c.status.source in ("mpc", "shifted", "stop")
        assert c.status.converged == (c.status.source == "mpc") and c.status.act_time_s > 0
    assert decided == [k % 5 == 0 for k in range(12)]  # a decision every decision_every steps
    c.reset()
    c.act(_obs(c, rng))
    assert c.status.decided


@pytest.mark.parametrize("bad", [np.full(77, np.nan), np.r_[np.zeros(76), np.inf], np.zeros(76)])
def test_bad_observations_are_refused_and_no_action_is_returned(exports, bad):
    c = Controller.load(exports / "ours")
    c.act(np.r_[100.0, 0.0, 0.0, 5.0, np.full(73, 50.0)])
    before = c.status
    with pytest.raises(ObservationError, match="77 finite numbers"):
        c.act(bad)
    assert c.status is before  # nothing acted


def test_a_damaged_or_mismatched_export_is_refused_at_load_with_what_differs(exports, tmp_path):
    def copy(name):
        d = tmp_path / name
        shutil.copytree(exports / "ours", d)
        return d

    d = copy("flipped")
    blob = bytearray((d / "mpc" / "solver.casadi").read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (d / "mpc" / "solver.casadi").write_bytes(bytes(blob))
    with pytest.raises(ExportError, match=r"solver.casadi: sha256 .* differs from the manifest"):
        Controller.load(d)
    for name, edit, match in [("version", lambda m: m["runtime"].update(casadi="3.0.0"),
                               "serialized with CasADi 3.0.0"),
                              ("shape", lambda m: m["observation"].update(size=80), "maps 77 observations to 8"),
                              ("format", lambda m: m.update(format="latent-mpc-export/0"), "format"),
                              ("missing", lambda m: m["files"].update({"extra.bin": "0" * 64}), "extra.bin: listed")]:
        d = copy(name)
        man = json.loads((d / "manifest.json").read_text())
        edit(man)
        (d / "manifest.json").write_text(json.dumps(man))
        with pytest.raises(ExportError, match=match):
            Controller.load(d)


def test_the_runtime_imports_neither_torch_nor_the_simulator(exports):
    """In a process where importing torch, TorchRL, tensordict, gymnasium or libsumo fails, an export loads
    and acts (ours-plus perceiving the return it is given)."""
    code = ("import sys\n"
            "for m in ('torch', 'torchrl', 'tensordict', 'gymnasium', 'libsumo', 'sumolib'):\n"
            "    sys.modules[m] = None  # import m now raises ImportError\n"
            "import numpy as np\n"
            "from latent_mpc.deploy import Controller\n"
            "obs = np.r_[100.0, 0.0, 0.0, 5.0, np.full(73, 50.0)]\n"
            f"c = Controller.load({str(exports / 'ours')!r})\n"
            "a, d = c.act(obs)\n"
            "print(c.status.source, np.isfinite([a, d]).all())\n"
            f"c = Controller.load({str(exports / 'ours-plus')!r})\n"
            "obs[4 + 36] = 12.0  # a return straight ahead\n"
            "p = c.road.line.points\n"
            "a, d = c.act(obs, pose=np.r_[p[0], np.arctan2(*(p[1] - p[0])[::-1])])\n"
            "print(c.status.source, c.status.objects, np.isfinite([a, d]).all())\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["mpc", "True", "mpc", "1", "True"]


def test_the_harness_drives_with_an_export(exports, tmp_path):
    """compare --policy-ours DIR: the exported controller in the harness, its MPC columns logged and the
    manifest's sha256 recorded."""
    import pandas as pd

    out = tmp_path / "cmp"
    assert main(["compare", "--methods", "ours", "--policy-ours", str(exports / "ours"), "--trials", "2",
                 "--episode.max-steps", "40", "--out", str(out)]) == 0
    row = pd.read_csv(out / "table.csv").iloc[0]
    assert row.method == "ours" and row.solves > 0 and row.converged_pct >= 99
    info = json.loads((out / "run.json").read_text())
    assert info["policy_interfaces"]["ours"]["export"] == str(exports / "ours") and info["policy_sha256"]["ours"]
    assert info["wall_s"] > 0 and info["finished_utc"] >= info["started_utc"]  # how long the comparison took


@pytest.mark.parametrize("method", ["ours", "ours-plus"])
def test_the_control_loop_example_runs_at_its_rate(exports, method):
    from latent_mpc.deploy.loop import run

    stats = run(exports / method, cycles=6)  # the first cycle may overrun (ours-plus' cold start tries three starts)
    assert stats["cycles"] == 6 and stats["overruns"] <= 1 and 0.45 <= stats["wall_s"] <= 1.5
