"""Reference MPC and Hard/Soft-MPC on the real CasADi/IPOPT (no SUMO)."""

import dataclasses
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from latent_mpc.config import ConfigError, EgoConfig, MPCConfig
from latent_mpc.control import HardMPC, MPCInputError, PlanFollower, ReferenceMPC, SoftMPC, decode_z
from latent_mpc.control import mpc as mpc_module
from latent_mpc.control.probe import closed_loop, safety_loop, z_sequence
from latent_mpc.sim.geometry import boxes_overlap
from latent_mpc.sim.vehicle import bicycle_step

GOAL = np.array([275.0, 0.0, 0.0, 10.0])
PAPER_SPEEDS = {"goal_speed_mps": 10.0, "speed_cap_mps": 0.0}  # the paper's, which GOAL and the stored numbers assume
Z0 = np.array([10.0, 0.0, 0.0, 8.0, 0.0, 0.0, 0.0, 0.0])  # zero Q_ref: the goal-only problem


@pytest.fixture(scope="module")
def fast():
    return ReferenceMPC(MPCConfig(solver="fast", **PAPER_SPEEDS))


@pytest.fixture(scope="module")
def paper():
    return ReferenceMPC(MPCConfig(solver="paper", **PAPER_SPEEDS))


def test_dynamics_match_the_simulator(fast):
    ego, dt = fast.cfg.ego, fast.cfg.dt_s
    x, u = np.array([3.0, 0.5, 0.1, 6.0]), np.array([1.2, -0.2])
    assert np.allclose(fast._call["F"](x, u)[0], bicycle_step(x, u, ego, dt), atol=1e-12)
    sol = fast.solve(np.array([0.0, 0.0, 0.0, 5.0]), np.zeros(2), GOAL, Z0)
    sim = [sol.x[0]]
    for k in range(fast.N):
        sim.append(bicycle_step(sim[-1], sol.u[k], ego, dt))
    assert np.allclose(np.array(sim), sol.x, atol=1e-5)


def test_cost_of_the_returned_plan_and_bounds(fast):
    x0 = np.array([12.0, 1.0, 0.05, 4.0])
    z = np.array([5.0, 3.5, 0.0, 9.0, 1.0, 2.0, 0.0, 1.0])
    sol = fast.solve(x0, np.array([0.5, 0.0]), GOAL, z)
    assert sol.success and sol.status == "Solve_Succeeded" and sol.iterations > 0 and sol.solve_time_s > 0
    assert sol.u.shape == (50, 2) and sol.x.shape == (51, 4)
    x_ref, q_ref, _ = decode_z(z, x0, fast.cfg)
    assert sol.cost == pytest.approx(fast.objective(x0, np.array([0.5, 0.0]), GOAL, sol.u, x_ref, q_ref), rel=1e-6)
    e = fast.cfg.ego
    assert np.all(sol.u[:, 0] >= e.a_min_mps2 - 1e-6) and np.all(sol.u[:, 0] <= e.a_max_mps2 + 1e-6)
    assert np.all(np.abs(sol.u[:, 1]) <= e.delta_max_rad + 1e-6)
    assert np.all(sol.x[:, 3] >= -1e-6) and np.all(sol.x[:, 3] <= e.v_max_mps + 1e-6)


def test_z_mapping():
    x_ref, q_ref, clipped = decode_z(np.array([10, 2, 0.1, 7, 1, 0.5, 0, 2]), np.array([100.0, 0, 0, 0]), MPCConfig())
    assert x_ref.tolist() == pytest.approx([110, 2, 0.1, 7], abs=1e-6)  # z on its 2^-20 grid
    assert q_ref.tolist() == pytest.approx([100, 50, 0, 20], abs=1e-4)  # proportions of Q_x
    assert not clipped
    _, _, clipped = decode_z(np.array([99, 0, 0, 0, 0, 0, 0, 60]), np.zeros(4), MPCConfig())
    assert clipped
    with pytest.raises(MPCInputError):
        decode_z(np.array([np.nan] * 8), np.zeros(4), MPCConfig())


def test_z_is_rounded_to_its_grid_so_last_bits_do_not_reach_the_plan():
    """Two actors' outputs that differ in their last bits (ONNX and torch sum in other orders) decode alike;
    the rounding moves z by at most half a grid step and never past the ranges."""
    from latent_mpc.control.mpc import Z_GRID

    cfg, x0 = MPCConfig(), np.array([100.0, 0.5, 0.0, 6.0])
    low, high = (np.array(b) for b in cfg.ranges.low_high())
    rng = np.random.default_rng(3)
    for _ in range(200):
        z = rng.uniform(low, high)
        a, b = decode_z(z, x0, cfg), decode_z(z * (1 + 4e-15), x0, cfg)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
        assert np.all(np.abs(a[0][1:] - z[1:4]) <= Z_GRID / 2) and abs(a[0][0] - x0[0] - z[0]) <= Z_GRID
    x_ref, q_ref, clipped = decode_z(high + 1.0, x0, cfg)  # past the ranges: on their edge, and said so
    assert clipped and np.all(x_ref[1:] <= high[1:4]) and np.all(np.abs(x_ref[1:] - high[1:4]) <= Z_GRID / 2)


def test_lateral_reference_moves_the_plan_and_zero_q_recovers_goal_only(fast, paper):
    x0 = np.array([0.0, 0.0, 0.0, 8.0])
    base = paper.solve(x0, np.zeros(2), GOAL, Z0)
    left = paper.solve(x0, np.zeros(2), GOAL, np.array([10.0, 3.5, 0.0, 8.0, 0.0, 5.0, 0.0, 0.0]))
    assert base.success and left.success
    assert np.max(np.abs(base.x[:, 1])) < 1e-3  # goal on the centerline: the plan stays there
    assert left.x[10:, 1].mean() > 1.0  # pulled towards y_ref = 3.5
    other_ref = paper.solve(x0, np.zeros(2), GOAL, np.array([-30.0, -9.0, 1.0, -5.0, 0.0, 0.0, 0.0, 0.0]))
    assert other_ref.cost == pytest.approx(base.cost, rel=1e-9)  # with Q_ref = 0 x_ref is irrelevant


@pytest.mark.parametrize("regime, within, steps", [("slow", 0.95, 100), ("jump", 0.80, 100)])
def test_fast_converges_in_closed_loop_and_agrees_with_paper(fast, paper, regime, within, steps):
    """Issue targets on a seeded closed loop: >= 99 % converged; the optimum within 0.1 % of the
    paper preset's (cold IPOPT, tol 1e-6) on >= 95 % (slow z) / >= 80 % (jumping z) of the steps,
    and no worse on average (mean relative gap <= 0.5 %)."""
    r = closed_loop(fast, z_sequence(np.random.default_rng(0), steps, regime), paper)
    assert r["ok"].mean() >= 0.99 and r["ok_paper"].all()
    assert len(r["gap"]) >= 0.99 * steps
    assert np.mean(np.abs(r["gap"]) <= 1e-3) >= within
    assert r["gap"].mean() <= 5e-3


@pytest.mark.parametrize("cls", [HardMPC, SoftMPC])
def test_safety_mpcs_converge_in_closed_loop_among_cars(cls):
    r = safety_loop(cls(MPCConfig()), 100)
    assert r["ok"].mean() >= 0.97


def test_a_failed_first_start_is_retried_and_reported():
    m = ReferenceMPC(MPCConfig(max_iter=2))
    x0 = np.array([0.0, 0.0, 0.0, 5.0])
    sol = m.solve(x0, np.zeros(2), GOAL, Z0)
    assert not sol.success and sol.status != "Solve_Succeeded" and np.isnan(sol.cost)
    assert sol.starts == 1 and 2 <= sol.iterations <= 3  # no previous plan: one start (fatrop counts iterate 0)
    first = sol.iterations
    ok = ReferenceMPC(MPCConfig()).solve(x0, np.zeros(2), GOAL, Z0)
    m._warm_u = ok.u  # a previous plan: the warm start and the cold start are both tried
    sol = m.solve(x0, np.zeros(2), GOAL, Z0)
    assert not sol.success and sol.starts == 2 and sol.iterations == 2 * first


def test_authors_preset_integrates_with_rk4():
    """Its plan is an RK4 (4 sub-steps) roll-out of its controls, not an Euler one."""
    from latent_mpc.control.model import discrete_step

    m = ReferenceMPC(MPCConfig(solver="authors"))
    sol = m.solve(np.array([0.0, 0.0, 0.0, 5.0]), np.zeros(2), GOAL, np.array([10.0, 2.0, 0.0, 8.0, 0, 2, 0, 0]))
    assert sol.success
    for method, substeps, close in (("rk4", 4, True), ("euler", 1, False)):
        F = discrete_step(m.cfg.ego.wheelbase_m, m.cfg.dt_s, method, substeps)
        x = [sol.x[0]]
        for k in range(m.N):
            x.append(np.array(F(x[-1], sol.u[k])).reshape(-1))
        assert np.allclose(np.array(x), sol.x, atol=1e-6) == close


def test_speed_above_the_bound_stays_feasible(fast):
    sol = fast.solve(np.array([0.0, 0.0, 0.0, 10.4]), np.zeros(2), GOAL, Z0)
    assert sol.success and sol.inputs_clipped


def test_speed_cap_bounds_ours_plans_below_the_cars_limit_and_not_hard_mpcs():
    """mpc.speed_cap_mps: toward a goal 275 m ahead ours' plan runs past 8 m/s without a cap, and stays at
    <= 7 m/s with one, for single (fast) and multiple (paper) shooting; Hard-MPC's plan ignores the cap
    (it is part of ours' recipe); a cap past the car's limit is refused."""
    goal, x0 = np.array([275.0, 0.0, 0.0, 7.0]), np.array([0.0, 0.0, 0.0, 5.0])
    z = np.array([20.0, 0.0, 0.0, 10.0, 1.0, 0.0, 0.0, 1.0])  # ours: a reference 20 m ahead at 10 m/s
    for solver in ("fast", "paper"):
        plans = [ReferenceMPC(MPCConfig(solver=solver, speed_cap_mps=cap)).solve(x0, np.zeros(2), goal, z)
                 for cap in (0.0, 7.0)]
        assert all(p.success for p in plans)
        assert plans[0].x[:, 3].max() > 8.0 and 6.9 < plans[1].x[:, 3].max() <= 7.0 + 1e-6
        hard = [HardMPC(MPCConfig(solver=solver, speed_cap_mps=cap)).solve(x0, np.zeros(2), np.r_[goal[:3], 10.0],
                                                                            None) for cap in (0.0, 7.0)]
        assert all(p.success for p in hard) and hard[1].x[:, 3].max() > 8.0
        assert np.allclose(hard[0].x, hard[1].x)
    with pytest.raises(ConfigError, match="speed_cap_mps"):
        MPCConfig(speed_cap_mps=12.0)
    with pytest.raises(ConfigError, match="goal_speed_mps"):
        MPCConfig(goal_speed_mps=12.0)


def test_non_finite_inputs_never_reach_casadi(fast):
    for args in [(np.array([0, np.nan, 0, 1.0]), np.zeros(2), GOAL, Z0),
                 (np.zeros(4), np.array([np.inf, 0]), GOAL, Z0),
                 (np.zeros(4), np.zeros(2), GOAL, np.r_[Z0[:7], np.nan])]:
        with pytest.raises(MPCInputError):
            fast.solve(*args)
    with pytest.raises(MPCInputError):
        HardMPC(MPCConfig()).solve(np.zeros(4), np.zeros(2), GOAL, np.array([[10, 0, 0, np.nan, 4, 2]]))


STATIC_CAR = np.array([[30.0, 0.3, 0.0, 0.0, 4.69, 1.85]])


def _cuts_obstacle(sol, obstacles):
    ob = obstacles[:, [0, 1, 2, 4, 5]]
    return any(boxes_overlap(np.array([sol.x[k, 0], sol.x[k, 1], sol.x[k, 2], 4.69, 1.85]), ob).any()
               for k in range(1, len(sol.x)))


def _closed_loop(planner, steps=12):
    """Successful plans of a short closed loop towards a parked car (warm-started after the first)."""
    x0, u, plans = np.array([0.0, 0.0, 0.0, 8.0]), np.zeros(2), []
    for _ in range(steps):
        sol = planner.solve(x0, u, GOAL, STATIC_CAR)
        if sol.success:
            plans.append(sol)
            x0, u = sol.x[1], sol.u[0]
    return plans


def test_hard_mpc_keeps_clear_of_a_static_obstacle_soft_may_trade():
    import dataclasses

    from latent_mpc.config import SafetyConfig

    hard = _closed_loop(HardMPC(MPCConfig(solver="fast")))
    assert len(hard) >= 6
    assert not any(_cuts_obstacle(s, STATIC_CAR) for s in hard)
    y_max = 5.25 - 1.85 / 2 - 0.2
    assert all(np.all(np.abs(s.x[1:, 1]) <= y_max + 1e-6) for s in hard)  # hard road bounds
    cheap_cfg = MPCConfig(solver="fast", safety=dataclasses.replace(SafetyConfig(), soft_weight=10.0,
                                                                    soft_l1_weight=10.0))
    cheap = _closed_loop(SoftMPC(cheap_cfg))
    assert len(cheap) >= 6 and any(_cuts_obstacle(s, STATIC_CAR) for s in cheap)  # cheap penalties trade safety
    soft = _closed_loop(SoftMPC(MPCConfig(solver="fast")))
    assert len(soft) >= 6 and not any(_cuts_obstacle(s, STATIC_CAR) for s in soft)  # the shipped weights do not


def test_fallback_on_infeasible_problem():
    hard = HardMPC(MPCConfig(solver="fast"))
    x0 = np.array([0.0, 0.0, 0.0, 10.0])
    wall = np.array([[8.0, y, 0.0, 0.0, 2.0, 3.6] for y in (-3.5, 0.0, 3.5)])  # all lanes blocked, too close
    bad = hard.solve(x0, np.zeros(2), GOAL, wall)
    assert not bad.success and bad.status != "Solve_Succeeded"
    assert np.isnan(bad.u).all() and np.isnan(bad.x).all() and np.isnan(bad.cost)  # nothing to actuate by mistake
    follower = PlanFollower(EgoConfig())
    good = ReferenceMPC(MPCConfig()).solve(x0, np.zeros(2), GOAL, Z0)
    u, src = follower.control(good)
    assert src == "mpc" and np.allclose(u, good.u[0])
    u, src = follower.control(bad)
    assert src == "shifted" and np.allclose(u, good.u[1])  # never the failed plan
    for _ in range(60):
        u, src = follower.control(bad)
    assert src == "stop" and u.tolist() == [EgoConfig().a_min_mps2, 0.0]
    assert follower.counts["shifted"] == 49 and follower.counts["stop"] == 12


def test_an_acceptable_level_exit_of_ipopt_is_not_convergence():
    """IPOPT stopping at its 'acceptable' tolerances (asked to here, after one acceptable iterate) is
    reported with its status and never actuated."""
    cfg = MPCConfig(solver="paper", tol=1e-30, ipopt_extra=";".join(
        f"{k}=1e20" for k in ("acceptable_tol", "acceptable_constr_viol_tol", "acceptable_dual_inf_tol",
                               "acceptable_compl_inf_tol", "acceptable_obj_change_tol")) + ";acceptable_iter=1")
    sol = ReferenceMPC(cfg).solve(np.array([0.0, 0.5, 0.0, 4.0]), np.zeros(2), GOAL, Z0)
    assert sol.status == "ipopt: Solved_To_Acceptable_Level" and not sol.success
    assert np.isnan(sol.u).all() and PlanFollower(EgoConfig()).control(sol)[1] == "stop"


def test_a_saved_problem_solves_exactly_as_the_built_one(tmp_path):
    """ReferenceMPC.save / load (what an export carries): the same plans, bit for bit, over a closed loop with
    jumping z (warm starts and cold starts both exercised); another horizon is refused."""
    cfg = MPCConfig()
    built = ReferenceMPC(cfg)
    loaded = ReferenceMPC.load(cfg, built.save(tmp_path / "mpc"))
    zs = z_sequence(np.random.default_rng(3), 25, "jump")
    a, b = (closed_loop(m, zs, None) for m in (built, loaded))
    assert a["ok"].all() and np.array_equal(a["t"] > 0, b["t"] > 0) and np.array_equal(a["it"], b["it"])
    x0, z = np.array([0.0, 0.4, 0.02, 5.0]), zs[0]
    built.reset()
    loaded.reset()
    assert np.array_equal(built.solve(x0, np.zeros(2), GOAL, z).u, loaded.solve(x0, np.zeros(2), GOAL, z).u)
    with pytest.raises(ValueError, match="horizon"):
        ReferenceMPC.load(MPCConfig(horizon=30), tmp_path / "mpc")


def test_golden_closed_loop(paper):
    """A short closed loop (paper solver, Euler) against stored numbers."""
    x, u = np.array([0.0, 0.5, 0.02, 4.0]), np.zeros(2)
    z = np.array([8.0, 2.0, 0.0, 9.0, 0.5, 1.0, 0.0, 0.5])
    traj = []
    for _ in range(5):
        sol = paper.solve(x, u, GOAL, z)
        assert sol.success  # only a converged plan is actuated
        u = sol.u[0]
        x = bicycle_step(x, u, paper.cfg.ego, paper.cfg.dt_s)
        traj.append(np.r_[x, u])
    golden = np.array(GOLDEN)
    assert np.allclose(np.array(traj), golden, atol=1e-6, rtol=0)


GOLDEN = [  # (x, y, psi, v, a, delta) after each step; regenerate only for an intended change of the MPC
    [0.399997718, 0.501351094, 0.015374889, 4.450000004, 4.500000045, -0.016622259],
    [0.84499519, 0.502851126, 0.01165895, 4.900000009, 4.500000045, -0.012004024],
    [1.33499242, 0.50449925, 0.008831325, 5.350000013, 4.500000045, -0.008295424],
    [1.869989409, 0.506294577, 0.006793471, 5.800000018, 4.500000045, -0.005475567],
    [2.449986161, 0.508236176, 0.005403136, 6.250000022, 4.500000045, -0.00344588],
]


def _plans(m, zs):
    """Every plan of a closed loop over ``zs`` (the model driven by each first control)."""
    m.reset()
    x, u, out = np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(2), []
    for z in zs:
        s = m.solve(x, u, GOAL, z)
        assert s.success
        out.append(s.x)
        u = s.u[0]
        x = m.model_step(x, u)
    return np.array(out)


@pytest.fixture
def compiling(monkeypatch, tmp_path):
    """Compiling allowed (the suite disables it), into a fresh cache."""
    monkeypatch.delenv("LATENT_MPC_DISABLE_COMPILE", raising=False)
    monkeypatch.setenv("LATENT_MPC_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_a_compiled_solver_plans_the_same_bits_and_is_cached(compiling):
    """mpc.compile: with gcc the solver is compiled once into the cache and plans bit for bit as the
    interpreted one over a jumping-z closed loop; a second build loads the cached file without compiling;
    a corrupt cache file is dropped with a warning and the interpreted solver plans on."""
    from latent_mpc.control.functions import compiler

    cfg = MPCConfig(horizon=8)
    zs = z_sequence(np.random.default_rng(5), 30, "jump")
    interpreted = _plans(ReferenceMPC(dataclasses.replace(cfg, compile="off")), zs)
    if compiler() is None:  # a machine without a compiler: the fallback, warned once
        with pytest.warns(RuntimeWarning, match="no C compiler"):
            m = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
        assert m._solver.compiled is None and np.array_equal(_plans(m, zs), interpreted)
        return
    m = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
    assert m._solver.compiled is not None and m._call["solver"].f is m._solver.compiled
    assert np.array_equal(_plans(m, zs), interpreted)
    (cached,) = compiling.glob("*.casadi")
    stamp = cached.stat().st_mtime_ns
    mpc_module._BUILT.clear()  # a new process: the problem built again, its solver loaded from the cache file
    again = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
    assert again._solver.compiled is not None and cached.stat().st_mtime_ns == stamp  # loaded, not rebuilt
    # no compile lock, job or oracle left; CasADi's temporary files go to the cache's tmp/
    assert sorted(p.suffix for p in compiling.iterdir() if p.is_file()) == [".casadi", ".load-lock", ".log"]
    work = compiling.parent / "work"  # a process that exits without destructors (a pool worker) ...
    work.mkdir()
    code = ("import os; from latent_mpc.control.mpc import ReferenceMPC; from latent_mpc.config import MPCConfig;"
            "assert ReferenceMPC(MPCConfig(horizon=8, compile='wait'))._solver.compiled is not None; os._exit(0)")
    subprocess.run([sys.executable, "-c", code], cwd=work, check=True, env=dict(os.environ))
    assert list(work.iterdir()) == []  # ... leaves nothing in its working directory
    cached.write_bytes(cached.read_bytes()[:1000])
    mpc_module._BUILT.clear()  # as a new process would: a build, not the problem this process built already
    with pytest.warns(RuntimeWarning, match="unusable"):
        broken = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
    assert broken._solver.compiled is None and not cached.exists()
    assert np.array_equal(_plans(broken, zs), interpreted)


def test_a_background_compile_is_swapped_in_at_an_episode_start(compiling):
    """mpc.compile background: the build returns at once and solves interpreted; once the detached compile
    has written its cache file, the next reset() solves with it."""
    from latent_mpc.control.functions import compiler

    if compiler() is None:
        pytest.skip("no C compiler: the fallback is tested above")
    m = ReferenceMPC(MPCConfig(horizon=6, compile="background"))
    assert m._solver.compiled is None
    deadline = time.monotonic() + 120
    while not list(compiling.glob("*.casadi")) and time.monotonic() < deadline:
        time.sleep(0.2)
    m.reset()
    assert m._call["solver"].f is m._solver.compiled is not None
    assert m.solve(np.array([0.0, 0.0, 0.0, 3.0]), np.zeros(2), GOAL, Z0).success


def test_without_a_compiler_on_path_the_solver_stays_interpreted(compiling, monkeypatch):
    monkeypatch.setenv("PATH", str(compiling))  # no gcc, no cc
    from latent_mpc.control import functions

    functions._warned.clear()
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        m = ReferenceMPC(MPCConfig(horizon=6, compile="wait"))
    assert m._solver.compiled is None and m.solve(np.array([0.0, 0.0, 0.0, 3.0]), np.zeros(2), GOAL, Z0).success


def test_a_dead_compiles_lock_is_taken_over_and_a_failed_compile_is_not_retried(compiling):
    """A lock whose process is gone (a killed compile) does not keep the problem interpreted; a compile that
    failed leaves a .failed file: later builds warn and solve interpreted instead of compiling again."""

    from latent_mpc.control.functions import compiler

    if compiler() is None:
        pytest.skip("no C compiler: the fallback is tested above")
    cfg = MPCConfig(horizon=5, compile="off")
    key_path = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))._solver.path
    key_path.unlink()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    key_path.with_suffix(".lock").write_text(dead.stdout.strip())
    mpc_module._BUILT.clear()  # each build below as a new process's
    m = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
    assert m._solver.compiled is not None and not key_path.with_suffix(".lock").exists()
    key_path.unlink()
    key_path.with_suffix(".failed").write_text("RuntimeError: gcc said no\n")
    mpc_module._BUILT.clear()
    with pytest.warns(RuntimeWarning, match="failed before"):
        m = ReferenceMPC(dataclasses.replace(cfg, compile="wait"))
    assert m._solver.compiled is None and not key_path.exists()
    assert m.solve(np.array([0.0, 0.0, 0.0, 3.0]), np.zeros(2), GOAL, Z0).success


def test_a_problem_is_built_once_per_process_and_planners_keep_their_own_warm_starts():
    """Two planners of one problem share its functions and solver (built once) but not their state."""
    cfg = MPCConfig(horizon=6, compile="off")
    a, b = HardMPC(cfg), HardMPC(cfg)
    assert a._solver is b._solver and a._f is b._f and not a._lbw.flags.writeable
    assert HardMPC(dataclasses.replace(cfg, horizon=7))._solver is not a._solver  # another problem: its own
    x0 = np.array([0.0, 0.0, 0.0, 3.0])
    sol = a.solve(x0, np.zeros(2), GOAL, np.zeros((0, 6)))
    assert sol.success and a._warm_u is not None and b._warm_u is None
    fresh = HardMPC(dataclasses.replace(cfg, horizon=6))
    mpc_module._BUILT.clear()
    rebuilt = HardMPC(cfg)
    assert rebuilt._solver is not fresh._solver
    assert np.array_equal(rebuilt.solve(x0, np.zeros(2), GOAL, np.zeros((0, 6))).u, sol.u)  # the same problem


def test_the_guarded_mpc_keeps_clear_of_a_supplied_obstacle_that_ours_drives_into():
    """GuardedMPC (ours-plus's problem): ours' reference term plus Soft-MPC's penalised clearance. With
    z asking to keep the lane at speed towards a slow car 15 m ahead, ours' plan closes on it and the
    guarded plan keeps out of the clearance ellipse; with no obstacle it plans as ours does."""
    from latent_mpc.control import GuardedMPC

    cfg = MPCConfig(compile="off")
    ref, guarded = ReferenceMPC(cfg), GuardedMPC(cfg)
    x0, u0 = np.array([0.0, 0.0, 0.0, 8.0]), np.zeros(2)
    z = np.array([10.0, 0.0, 0.0, 8.0, 5.0, 5.0, 0.0, 5.0])  # track the lane centre at 8 m/s
    car = np.array([[15.0, 0.0, 0.0, 2.0, 4.5, 1.8]])  # x, y, psi, v, length, width: 2 m/s
    free = guarded.solve(x0, u0, GOAL, z, np.zeros((0, 6)))
    base = ref.solve(x0, u0, GOAL, z)
    assert free.success and base.success and np.abs(free.x - base.x).max() < 0.05  # no obstacle: ours' plan
    sol = guarded.solve(x0, u0, GOAL, z, car)
    assert sol.success
    with pytest.raises(MPCInputError, match="keeps no clearance"):  # ours' problem has no clearance terms
        ref.solve(x0, u0, GOAL, z, car)
    t = np.arange(len(sol.x)) * cfg.dt_s
    gap_ours = base.x[:, 0] - (car[0, 0] + car[0, 3] * t)  # ego centre to the car's centre along x
    gap_guarded = sol.x[:, 0] - (car[0, 0] + car[0, 3] * t)
    same_lane = lambda x: np.abs(x[:, 1]) < 1.8  # noqa: E731
    assert np.any((np.abs(gap_ours) < 4.5) & same_lane(base.x))  # ours drives through the car's place
    assert not np.any((np.abs(gap_guarded) < 4.5) & same_lane(sol.x))  # guarded: behind it or beside it


@pytest.mark.parametrize("cls,solver", [(HardMPC, "fast"), (HardMPC, "paper"), (SoftMPC, "fast")])
def test_local_road_bounds_equal_the_built_half_width_where_it_holds_and_narrow_the_plan_where_a_lane_ends(cls,
                                                                                                         solver):
    mpc = cls(MPCConfig(solver=solver, horizon=20))
    x0, goal = np.array([0.0, -3.5, 0.0, 8.0]), np.array([200.0, 0.0, 0.0, 8.0])  # in the right lane
    plain = mpc.solve(x0, np.zeros(2), goal, np.zeros((0, 6)))
    mpc.reset()
    same = mpc.solve(x0, np.zeros(2), goal, np.zeros((0, 6)), np.tile([-5.25, 5.25], (20, 1)))
    assert plain.success and same.success and np.array_equal(plain.x, same.x)  # the ring's problem, bit for bit
    mpc.reset()
    narrowed = np.tile([-5.25, 5.25], (20, 1))
    narrowed[10:, 0] = -1.75  # the right lane ends after stage 10
    sol = mpc.solve(x0, np.zeros(2), goal, np.zeros((0, 6)), narrowed)
    margin = MPCConfig().ego.width_m / 2 + MPCConfig().safety.boundary_margin_m
    slack = 1e-3 if cls is HardMPC else 0.2  # Soft-MPC may trade a little of the bound for its cost
    assert sol.success and np.all(sol.x[11:, 1] >= -1.75 + margin - slack)  # out of the ending lane in time
    assert np.all(plain.x[11:, 1] < -1.75 + margin)  # where the built half-width let it stay
