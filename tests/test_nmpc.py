"""Tests of the NMPC expert: formulation, the QP back ends through their interface,
modes, robustness, ``predict`` and the closed loop (the compile cache: test_codegen)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from jaco_env import HOME_QPOS
from jaco_env import kinematics as kin
from jaco_env.robot import JacoRobot, load_model
from jaco_env.users.joystick import COMMAND_DIM, COMMAND_LAYOUT
from policies.core.references import ApproachConfig, approach_target
from policies.nmpc import ocp
from policies.nmpc.backend import QPBackend
from policies.nmpc_expert import MODE_PRESETS, ModeWeights, NMPCConfig, NMPCExpert

CONTROL_SUBSTEPS = 10  # 50 ms of 5 ms physics steps


@pytest.fixture(scope="module")
def experts() -> dict[str, NMPCExpert]:
    """One compiled expert per model variant (compiled once, then cached on disk)."""
    return {m: NMPCExpert(NMPCConfig(model=m)) for m in ("jacobian", "kinematic")}


@pytest.fixture(scope="module")
def condensed() -> dict[str, NMPCExpert]:
    """The same experts with the condensed QP (C condensing + dense qpOASES)."""
    return {
        m: NMPCExpert(NMPCConfig(model=m, qp_solver="condensed")) for m in ("jacobian", "kinematic")
    }


@pytest.fixture(scope="module")
def uncompiled() -> dict[str, NMPCExpert]:
    """The condensed experts without compiled code (CasADi condensing and feedback)."""
    return {m: NMPCExpert(NMPCConfig(model=m, compile=False)) for m in ("jacobian", "kinematic")}


@pytest.fixture
def sim():
    model = load_model()
    data = mujoco.MjData(model)
    robot = JacoRobot(model, data)
    robot.set_state(HOME_QPOS)
    return model, data, robot


def _pose(robot: JacoRobot) -> np.ndarray:
    return np.concatenate([robot.ee_pos, robot.ee_quat])


def _run(expert, sim, target, steps, twist=None, mode=None):
    """Closed loop on MuJoCo: returns per-step (pos, quat, twist, qvel, command)."""
    model, data, robot = sim
    log = []
    for _ in range(steps):
        u = expert.solve(robot.qpos, target, twist_ref=twist, mode=mode)
        robot.command(u)
        mujoco.mj_step(model, data, nstep=CONTROL_SUBSTEPS)
        log.append((robot.ee_pos, robot.ee_quat, robot.ee_twist, robot.qvel, u))
    return log


# -- formulation ------------------------------------------------------------------------
def test_config_is_frozen_and_validated():
    cfg = NMPCConfig()
    assert (cfg.horizon, cfg.ts_s) == (10, 0.1)
    with pytest.raises(AttributeError):
        cfg.horizon = 20  # type: ignore[misc]
    with pytest.raises(ValueError):
        NMPCConfig(model="dynamic")


def test_joint_boxes_lie_inside_the_model_ranges():
    """The NMPC's joint boxes are the thesis's inside the arm's ranges less the margin
    (the thesis's 0.33 rad box of joint 3 is 1.6 mrad outside the arm's 19 deg)."""
    from policies.nmpc.build import ocp_spec, robot_limits

    for cfg in (NMPCConfig(), NMPCConfig.thesis()):
        lim = robot_limits(cfg)
        spec = ocp_spec(cfg, lim)
        low, high = np.array(spec.joint_low), np.array(spec.joint_high)
        assert np.all(low >= np.array(cfg.joint_low_rad)) and np.all(high <= cfg.joint_high_rad)
        assert np.all(low >= lim.joint_pos_low + cfg.joint_margin_rad - 1e-12)
        assert np.all(high <= lim.joint_pos_high - cfg.joint_margin_rad + 1e-12)
        assert low[2] == lim.joint_pos_low[2] + cfg.joint_margin_rad > cfg.joint_low_rad[2]
    assert NMPCConfig().joint_margin_rad > 0 and NMPCConfig.thesis().joint_margin_rad == 0
    with pytest.raises(ValueError, match="joint_margin_rad"):
        NMPCConfig(joint_margin_rad=-0.1)


def test_fk_quaternion_matches_mujoco(sim):
    _, _, robot = sim
    pose = ocp.ee_pose_function()
    rng = np.random.default_rng(3)
    for q in rng.uniform(0.5, 5.5, size=(30, 6)):
        robot.set_state(q)
        p, quat = (np.asarray(v).ravel() for v in pose(q))
        assert np.linalg.norm(p - robot.ee_pos) < 1e-3
        assert kin.quat_angle(quat, robot.ee_quat) < 2e-3


def test_thesis_weights_are_the_defaults():
    w = MODE_PRESETS["position"]
    assert w.stage[0] == 5e-4 and w.stage[3] == 5e-1 and w.stage[6] == 5e4
    assert w.stage[9] == 1e2 and w.stage[12] == 1e-8 and w.terminal == (1e-6,) * 3 + (1e-3,) * 3
    a = MODE_PRESETS["autonomous"]
    assert a == ModeWeights.from_blocks(5e-4, 5e-4, 1e-3, 5e-3, 1e-8, 1e-6, 1e-6)
    o = MODE_PRESETS["orientation"]
    assert o.stage[0] == 3e4 and o.stage[9] == 5e4 and o.terminal[0] == 1e-3


def test_condensed_qp_matches_finite_differences(condensed):
    """The QP gradient equals the finite-difference gradient of the NLP cost."""
    e = condensed["kinematic"]
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.reset()
    e.solve(HOME_QPOS, target)
    backend, buf = e.backend, e.backend.buffers
    backend.prepare()
    g = backend.qp_arrays["g0"][: 6 * e.config.horizon].copy()
    # Cost of a control trajectory for the kinematic model (exact shooting).
    pose = ocp.ee_pose_function()
    lay = ocp.P_LAYOUT
    p_ref, q_ref = buf.P[lay["p_ref"]], buf.P[lay["q_ref"]]
    w_stage, w_term = buf.P[lay["w_stage"]], buf.P[lay["w_term"]]

    def cost(u_flat):
        u = u_flat.reshape(-1, 6)
        th = buf.X[0].copy()
        total = 0.0
        for k in range(e.config.horizon + 1):
            p, q = (np.asarray(v).ravel() for v in pose(th))
            dq = kin.quat_error(q_ref, q)
            if k < e.config.horizon:
                tw = kin.jacobian(th) @ u[k]
                h = np.concatenate([p - p_ref, dq, tw[:3], tw[3:], u[k]])
                total += 0.5 * float(h @ (w_stage * h))
                th = th + e.config.ts_s * u[k]
            else:
                hn = np.concatenate([p - p_ref, dq])
                total += 0.5 * float(hn @ (w_term * hn))
        return total

    u0 = buf.U.ravel().copy()
    eps = 1e-6
    fd = np.array(
        [(cost(u0 + eps * ei) - cost(u0 - eps * ei)) / (2 * eps) for ei in np.eye(u0.size)]
    )
    assert np.allclose(g, fd, atol=1e-6 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("model", ["kinematic", "jacobian"])
def test_compiled_and_uncompiled_agree(condensed, uncompiled, model):
    """Same QP (condensed): compiled C against the uncompiled CasADi functions."""
    compiled, plain = condensed[model], uncompiled[model]
    assert compiled.build_info["compiled"] and not plain.build_info["compiled"]
    assert plain.build_info["condensing"] == "casadi" and plain.qp_solver == "condensed"
    compiled.reset()
    plain.reset()
    target = np.array([0.25, -0.45, 0.2, 0.0, 1.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    q = HOME_QPOS.copy()
    for _ in range(4):
        u1 = compiled.solve(q, target)
        u2 = plain.solve(q, target)
        assert np.max(np.abs(u1 - u2)) < 1e-6
        assert np.max(np.abs(compiled.last_record.states - plain.last_record.states)) < 1e-6
        q = q + 0.05 * u1 + 1e-3 * rng.standard_normal(6)


def _same_arrays(got: dict, want: dict, names) -> None:
    for name in names:
        g, w = got[name].ravel(), want[name].ravel()
        fin = np.isfinite(w)
        assert np.array_equal(fin, np.isfinite(g)), name
        assert np.allclose(g[fin], w[fin], rtol=1e-6, atol=1e-6), name


@pytest.mark.parametrize(
    ("model", "speed_rows"), [("jacobian", 1), ("kinematic", 1), ("jacobian", None)]
)
def test_c_condensing_matches_casadi(condensed, uncompiled, model, speed_rows):
    """The C condensing and feedback give the uncompiled CasADi (MX) QP to 1e-6, at a
    perturbed linearisation point."""
    if speed_rows == 1:
        e, ref = condensed[model], uncompiled[model]
    else:
        cfg = NMPCConfig(model=model, speed_rows_stages=speed_rows, qp_solver="condensed")
        e, ref = NMPCExpert(cfg), NMPCExpert(dataclasses.replace(cfg, compile=False))
    assert e.build_info["condensing"] == "c"
    target = np.array([0.25, -0.45, 0.2, 0.0, 1.0, 0.0, 0.0])
    e.reset()
    e.solve(HOME_QPOS, target)
    rng = np.random.default_rng(5)
    mine, theirs = e.backend.buffers, ref.backend.buffers
    mine.X[:] += 0.02 * rng.standard_normal(mine.X.shape)
    mine.U[:] += 0.1 * rng.standard_normal(mine.U.shape)
    for name in ("X", "U", "P"):
        getattr(theirs, name)[:] = getattr(mine, name)
    e.backend.prepare()
    ref.backend.prepare()
    prep = ("H", "g0", "Ge", "A", "lbA0", "ubA0", "Ae", "lbz", "ubz", "Gam", "d")
    _same_arrays(e.backend.qp_arrays, ref.backend.qp_arrays, prep)
    mine.qpos[:] = theirs.qpos[:] = HOME_QPOS
    e.backend.embed()
    ref.backend.embed()
    _same_arrays(e.backend.qp_arrays, ref.backend.qp_arrays, ("g", "lbA", "ubA", "e0"))
    assert np.allclose(mine.x_meas, theirs.x_meas, atol=1e-12)


# -- modes and interface ------------------------------------------------------------------
def test_modes_switch_without_rebuild(experts):
    e = experts["jacobian"]
    backend, info = e.backend, dict(e.build_info)
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    twist = np.array([0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    e.reset()
    u_auto = e.solve(HOME_QPOS, target, twist, mode="autonomous")
    e.reset()
    u_pos = e.solve(HOME_QPOS, target, twist, mode="position")
    assert not np.allclose(u_auto, u_pos)
    # In position mode the EE velocity follows the user twist.
    v = (kin.jacobian(HOME_QPOS) @ u_pos)[:3]
    assert np.allclose(v, twist[:3], atol=0.01)
    e.register_mode("slow_user", ModeWeights.from_blocks(1e-3, 1.0, 1e3, 1e3, 1e-2, 0.0, 0.0))
    e.set_mode("slow_user")
    e.reset()
    e.solve(HOME_QPOS, target, twist)
    assert e.last_record.mode == "slow_user" and e.mode == "slow_user"
    e.set_mode("autonomous")
    with pytest.raises(KeyError):
        e.set_mode("nope")
    assert e.backend is backend and e.build_info == info  # parameters only, nothing rebuilt


def test_fingers_mode_holds_the_arm(experts):
    e = experts["kinematic"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    u = e.solve(HOME_QPOS, target, twist_ref=np.full(6, 0.1), mode="fingers")
    assert np.abs(u).max() < 1e-3


def test_nan_inputs_raise(experts):
    e = experts["kinematic"]
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    bad_q = HOME_QPOS.copy()
    bad_q[2] = np.nan
    with pytest.raises(ValueError):
        e.solve(bad_q, target)
    with pytest.raises(ValueError):
        e.solve(HOME_QPOS, np.full(7, np.nan))
    with pytest.raises(ValueError):
        e.solve(HOME_QPOS, target, twist_ref=[np.inf] * 6)
    with pytest.raises(ValueError):
        e.solve(HOME_QPOS, np.zeros(7))


def test_unreachable_targets_give_best_effort(experts, sim):
    e = experts["jacobian"]
    e.reset()
    model, data, robot = sim
    for target in ([2.0, 0.0, 0.5, 1, 0, 0, 0], [0.3, -0.4, -0.3, 0, 1, 0, 0]):
        for _ in range(10):
            u = e.solve(robot.qpos, target)
            assert np.all(np.isfinite(u))
            robot.command(u)
            mujoco.mj_step(model, data, nstep=CONTROL_SUBSTEPS)
        assert e.last_record.status == "target_unreachable"
    assert robot.ee_pos[2] > 0.04  # the ground constraint held for the target below it


def test_solver_failure_decelerates_and_recovers(experts, monkeypatch):
    e = experts["jacobian"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.solve(HOME_QPOS, target)
    u_ok = e.solve(HOME_QPOS, target)
    assert e.last_record.success
    monkeypatch.setattr(e.backend, "solve", lambda: False)  # warm QP and retry fail
    u_fail = e.solve(HOME_QPOS, target)
    rec = e.last_record
    assert rec.status == "solver_failed" and not rec.success and rec.qp_restarted
    assert np.allclose(u_fail, e.config.deceleration_factor * u_ok)
    assert e.backend.fresh  # the failed solver memory is gone
    monkeypatch.undo()
    e.solve(HOME_QPOS, target)  # recovers with a cold start
    assert e.last_record.success and e.last_record.rti_iterations == e.config.cold_start_iterations


def test_qpoases_failure_does_not_persist(condensed, monkeypatch):
    """Regression: a failed qpOASES hot start left its memory unsolved and every later
    hot start failed ("previous QP is not solved") until the process ended."""
    e = condensed["jacobian"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.solve(HOME_QPOS, target)
    e.solve(HOME_QPOS, target)
    prepare = e.backend.prepare

    def broken():  # a QP qpOASES cannot hot-start (NaN data)
        prepare()
        e.backend.qp_arrays["A"][:] = np.nan
        e.backend.qp_arrays["g0"][:] = np.nan

    monkeypatch.setattr(e.backend, "prepare", broken)
    e.solve(HOME_QPOS, target)
    assert e.last_record.qp_restarted
    monkeypatch.undo()
    for _ in range(5):
        e.solve(HOME_QPOS, target)
        assert e.last_record.success and e.last_record.qp_status == 0
        assert not e.last_record.qp_restarted


@pytest.mark.parametrize("solver", ["riccati", "condensed"])
def test_failed_warm_qp_is_retried_from_scratch_in_the_same_call(
    experts, condensed, monkeypatch, solver
):
    """A failing warm-started QP is solved again from scratch in the same call."""
    e = (experts if solver == "riccati" else condensed)["jacobian"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.solve(HOME_QPOS, target)
    solve, fresh = e.backend.solve, []

    def fail_warm():
        fresh.append(e.backend.fresh)
        if len(fresh) == 1:
            e.backend.buffers.dz[:] = np.nan
            return False
        return solve()

    monkeypatch.setattr(e.backend, "solve", fail_warm)
    u = e.solve(HOME_QPOS, target)
    rec = e.last_record
    assert fresh == [False, True]  # warm, then from a fresh solver
    assert rec.success and rec.qp_restarted and rec.status != "solver_failed"
    assert np.all(np.isfinite(u))
    monkeypatch.undo()
    e.solve(HOME_QPOS, target)
    assert e.last_record.success and not e.last_record.qp_restarted


# -- the two QP back ends --------------------------------------------------------------


def test_riccati_is_the_compiled_default_and_falls_back_without_compiler(
    experts, condensed, uncompiled
):
    assert experts["jacobian"].qp_solver == "riccati"
    assert experts["jacobian"].build_info["qp_solver"] == "riccati"
    assert condensed["jacobian"].qp_solver == "condensed"
    assert uncompiled["jacobian"].qp_solver == "condensed"  # "auto" without compiled code
    for e in (experts["jacobian"], condensed["jacobian"], uncompiled["jacobian"]):
        assert isinstance(e.backend, QPBackend) and e.backend.name == e.qp_solver
    with pytest.warns(RuntimeWarning, match="needs the compiled solver"):
        plain = NMPCExpert(NMPCConfig(model="kinematic", compile=False, qp_solver="riccati"))
    assert plain.qp_solver == "condensed"
    with pytest.raises(ValueError, match="qp_solver"):
        NMPCConfig(qp_solver="osqp")


@pytest.mark.parametrize("model", ["jacobian", "kinematic"])
def test_riccati_and_condensed_solve_the_same_qp(experts, condensed, model):
    """Closed loop from random poses to random targets (active joint-velocity, rate and
    speed bounds). The Riccati expert continues from the condensed expert's record
    after every call (``warm_start_from``), so each step compares the solutions of one
    QP: equal wherever no slack is used (there the two QPs are identical)."""
    a, b = condensed[model], experts[model]
    rng = np.random.default_rng(0)
    compared, worst = 0, 0.0
    for _trial in range(4):
        a.reset()
        b.reset()
        target = np.r_[rng.uniform([-0.3, -0.7, 0.1], [0.3, -0.3, 0.45]), rng.standard_normal(4)]
        target[3:] /= np.linalg.norm(target[3:])
        q = HOME_QPOS + 0.3 * rng.standard_normal(6)
        for _ in range(15):
            ua = a.solve(q, target, mode="autonomous_fast")
            ub = b.solve(q, target, mode="autonomous_fast")
            ra, rb = a.last_record, b.last_record
            assert rb.success and rb.qp_status == 0
            if max(ra.slack.values()) > 1e-9 or max(rb.slack.values()) > 1e-9:
                break  # the QPs differ once a soft constraint is violated
            worst = max(
                worst,
                np.abs(ua - ub).max(),
                np.abs(ra.controls - rb.controls).max(),
                np.abs(ra.states - rb.states).max(),
            )
            compared += 1
            b.warm_start_from(ra)
            q = q + 0.05 * ua
    assert compared >= 30 and worst < 1e-6  # qpOASES regularises H (~1e-7)


def test_warm_start_from_a_record_repeats_the_step(experts):
    """An expert continued from another's record gives the same next command."""
    a, b = experts["kinematic"], NMPCExpert(experts["kinematic"].config)
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    a.reset()
    q = HOME_QPOS.copy()
    for _ in range(3):
        q = q + 0.05 * a.solve(q, target)
    b.warm_start_from(a.last_record)
    ub = b.solve(q, target)
    assert b.last_record.rti_iterations == 1  # a warm call, not a cold start
    assert np.allclose(ub, a.solve(q, target), atol=1e-9)
    with pytest.raises(ValueError, match="states"):
        b.warm_start_from(dataclasses.replace(a.last_record, states=np.zeros((3, 6))))


def test_riccati_holds_soft_rows_at_their_bounds(experts):
    """A target under the bench: the ground rows are held (not violated) along the
    whole prediction, the joint velocity bounds exactly."""
    e = experts["jacobian"]
    e.reset()
    target = np.array([0.25, -0.45, -0.10, 0.0, 1.0, 0.0, 0.0])
    q = HOME_QPOS.copy()
    held = False
    floor = e.config.ee_height_min_m + e.config.ground_margin_m  # the row's bound
    assert e.config.ground_margin_m > 0
    for _ in range(80):
        u = e.solve(q, target, mode="autonomous_fast")
        rec = e.last_record
        assert rec.success and rec.qp_status in (0, 1)
        z = rec.states[1:, ocp.X_LAYOUT["p_ee"]][:, 2]  # predicted EE heights
        assert z.min() > floor - 1e-6
        assert np.all(rec.controls <= e.joint_vel_high + 1e-9)
        assert np.all(rec.controls >= e.joint_vel_low - 1e-9)
        held |= bool(z.min() < floor + 1e-4)
        q = q + 0.05 * u
    assert held and rec.status == "target_unreachable"


@pytest.mark.parametrize("flag", [1, 2])  # pass limit, not positive definite
def test_riccati_failure_retries_from_a_fresh_active_set(experts, monkeypatch, flag):
    e = experts["kinematic"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.solve(HOME_QPOS, target, mode="autonomous_fast")
    calls = []
    qp_pass = e.backend.qp_pass

    def fail_once():
        calls.append(1)
        if len(calls) == 1:
            e.backend.active_set[:] = 1  # a stale active set must not survive the retry
            return flag
        assert not e.backend.active_set.any()
        return qp_pass()

    monkeypatch.setattr(e.backend, "qp_pass", fail_once)
    u = e.solve(HOME_QPOS, target, mode="autonomous_fast")
    rec = e.last_record
    assert rec.success and rec.qp_restarted and rec.qp_status == 0
    assert len(calls) == 2 and np.all(np.isfinite(u))


def test_reset_gives_a_fresh_solver_over_many_episodes(experts):
    """Regression: after ~18 episodes in one expert every QP failed forever."""
    e = experts["jacobian"]
    rng = np.random.default_rng(11)
    failures = 0
    for _episode in range(25):
        e.reset()
        q = HOME_QPOS + 0.05 * rng.standard_normal(6)
        target = np.concatenate([rng.uniform([-0.3, -0.6, 0.08], [0.35, -0.3, 0.4]), [0, 1, 0, 0]])
        for _ in range(20):
            u = e.solve(q, target, mode="autonomous_fast")
            failures += not e.last_record.success
            q = q + 0.05 * u
    assert failures == 0


def test_record_contents(experts):
    e = experts["jacobian"]
    e.reset()
    target = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    e.solve(HOME_QPOS, target)
    e.solve(HOME_QPOS, target)
    rec = e.last_record
    n = e.config.horizon
    assert rec.states.shape == (n + 1, 13) and rec.controls.shape == (n, 6)
    assert rec.rti_iterations == 1 and rec.qp_status == 0
    assert set(rec.slack) == set(ocp.SLACK_GROUPS)
    assert 0 < rec.preparation_s < 0.05 and 0 < rec.feedback_s < 0.05
    assert np.allclose(rec.states[0, :6], HOME_QPOS, atol=1e-9)
    assert e.qp_iterations() is not None


def test_predict_on_dict_observations_and_batches(experts, sim):
    e = experts["kinematic"]
    _, _, robot = sim
    state = robot.state_vector()
    goal = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    obs = {"observation": state, "desired_goal": goal, "achieved_goal": _pose(robot)}
    e.reset()
    action, st = e.predict(obs, state=None, episode_start=np.array([True]))
    assert action.shape == (7,) and action.dtype == np.float32 and st is None
    assert np.all(action[:6] <= e.joint_vel_high + 1e-6) and action[6] == 0.0
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    actions, _ = e.predict(batch, episode_start=np.array([True, True]))
    assert actions.shape == (2, 7)
    assert np.allclose(actions[0], actions[1], atol=1e-9)
    assert np.allclose(actions[0], action, atol=1e-5)


def test_batched_predict_keeps_one_warm_start_per_row(experts):
    """Each batch row continues its own warm start (guess, QP memory, hold pose): the
    batch equals one fresh expert per row."""
    e = experts["kinematic"]
    singles = [NMPCExpert(e.config) for _ in range(2)]
    rows = [
        (HOME_QPOS, _command([0.05, 0.0, 0.0, 0.0, 0.0, 0.0], mode=1)),
        (HOME_QPOS + 0.2, _command([0.0, 0.0, 0.0, 0.0, 0.0, 0.2], mode=2)),
    ]
    model = load_model()
    sims = [JacoRobot(model, mujoco.MjData(model)) for _ in rows]
    for robot, (q, _) in zip(sims, rows, strict=True):
        robot.set_state(q)
    start = np.array([True, True])
    for _ in range(4):
        obs = [
            {"observation": r.state_vector(), "user_command": c}
            for r, (_, c) in zip(sims, rows, strict=True)
        ]
        batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
        actions, _ = e.predict(batch, episode_start=start)
        for i, single in enumerate(singles):
            one, _ = single.predict(obs[i], episode_start=start[i : i + 1])
            assert np.array_equal(actions[i], one)
        start[:] = False
        for robot, a in zip(sims, actions, strict=True):
            robot.set_state(robot.qpos + 0.05 * a[:6])


def test_predict_rejects_malformed_observations(experts):
    e = experts["kinematic"]
    state = np.zeros(28)
    with pytest.raises(TypeError, match="dict observation"):
        e.predict(state)
    with pytest.raises(KeyError, match=r"missing \['observation'\]"):
        e.predict({"desired_goal": np.zeros(7)})
    with pytest.raises(KeyError, match=r"'desired_goal'.*'user_command'"):
        e.predict({"observation": state})
    with pytest.raises(ValueError, match="'observation' must have shape"):
        e.predict({"observation": np.zeros(5), "desired_goal": np.zeros(7)})
    with pytest.raises(ValueError, match="user_command"):
        e.predict({"observation": state, "user_command": np.zeros(16)})  # no active mode


def _command(twist=(0.0,) * 6, mode=1, finger=0.0, home=False) -> np.ndarray:
    cmd = np.zeros(COMMAND_DIM)
    cmd[COMMAND_LAYOUT["twist"]] = twist
    cmd[COMMAND_LAYOUT["finger_vel"]] = finger
    cmd[COMMAND_LAYOUT["mode_one_hot"].start + mode - 1] = 1.0
    cmd[COMMAND_LAYOUT["home_request"]] = float(home)
    return cmd


def _teleop_run(expert, sim, cmd, steps):
    model, data, robot = sim
    log = []
    for _ in range(steps):
        action, _ = expert.predict({"observation": robot.state_vector(), "user_command": cmd})
        robot.command(action[:6])
        mujoco.mj_step(model, data, nstep=CONTROL_SUBSTEPS)
        log.append((robot.ee_pos, robot.ee_quat, robot.ee_twist, action))
    return log


@pytest.fixture(scope="module")
def teleop_expert() -> NMPCExpert:
    """Joystick mode 1 on the tuned preset (with the thesis ``position`` weights a
    push along base +y from home rotates the hand by up to ~9 degrees once the
    thesis box of joint 2 comes within the horizon)."""
    modes = ("position_fast", "orientation", "fingers")
    return NMPCExpert(NMPCConfig(joystick_modes=modes))


def test_predict_reads_the_joystick_command(teleop_expert, sim):
    """Pure teleoperation: mode 1 tracks the linear twist and holds the orientation
    (latched pose), mode 2 the angular twist holding the position, mode 3 fingers."""
    e = teleop_expert
    e.reset()
    _, _, robot = sim
    q0 = robot.ee_quat
    lin = np.array([0.08, 0.0, -0.04])
    log = _teleop_run(e, sim, _command([*lin, 0, 0, 0], mode=1, finger=0.3), 30)
    assert e.last_record.mode == "position_fast"
    assert np.allclose(log[-1][2][:3], lin, atol=0.01)
    assert max(kin.quat_angle(q0, q) for _, q, *_ in log) < np.radians(3.0)
    assert log[-1][3][6] == pytest.approx(min(0.3, e.finger_vel_limit))
    p0 = robot.ee_pos
    ang = np.array([0.0, 0.0, 0.3])
    log = _teleop_run(e, sim, _command([0, 0, 0, *ang], mode=2), 30)
    assert e.last_record.mode == "orientation"
    assert np.allclose(log[-1][2][3:], ang, atol=0.03)
    assert max(np.linalg.norm(p - p0) for p, *_ in log) < 0.02  # incl. braking from mode 1
    p1, q1 = robot.ee_pos, robot.ee_quat
    log = _teleop_run(e, sim, _command(mode=3, finger=-0.5), 10)
    assert e.last_record.mode == "fingers" and log[-1][3][6] < 0
    assert np.linalg.norm(robot.ee_pos - p1) < 0.005 and kin.quat_angle(q1, robot.ee_quat) < 0.03
    # idle user: the latched pose holds
    p2 = robot.ee_pos
    _teleop_run(e, sim, _command(mode=1), 20)
    assert np.linalg.norm(robot.ee_pos - p2) < 0.01


def test_predict_home_request_and_goal(experts, sim):
    from jaco_env.robot import home_error

    e = experts["kinematic"]
    e.reset()
    robot = sim[2]
    robot.set_state(HOME_QPOS + np.array([0.3, -0.2, 0.2, 0.1, -0.1, 0.2]))
    err0 = np.abs(home_error(robot.qpos, robot.joint_limited)).max()
    _teleop_run(e, sim, _command(mode=1, home=True), 20)
    assert e.last_record.status == "homing"
    assert np.abs(home_error(robot.qpos, robot.joint_limited)).max() < 0.5 * err0
    # with desired_goal the target is the pre-grasp funnel toward it; the mode is the user's
    goal = np.array([0.3, -0.4, 0.25, 0.0, 1.0, 0.0, 0.0])
    obs = {"observation": robot.state_vector(), "user_command": _command(mode=2)}
    obs["desired_goal"] = goal
    e.reset()
    action, _ = e.predict(obs)
    assert e.last_record.mode == "orientation"
    target = approach_target(robot.ee_pos, robot.ee_quat, goal, e.config.approach)
    assert np.linalg.norm(target[:3] - goal[:3]) > 0.05  # far from the grasp: set back
    e.reset()
    u = e.solve(robot.qpos, target, np.zeros(6), mode="orientation")
    assert np.array_equal(action[:6], u.astype(np.float32))


def test_approach_funnel_is_the_former_offset_and_gain():
    """``NMPCConfig.approach`` is the former funnel: depth = min(0.12 m, 1.5 x the
    lateral distance from the grasp's z axis), whatever the orientation."""
    cfg = NMPCConfig().approach
    assert isinstance(cfg, ApproachConfig)
    rng = np.random.default_rng(4)
    for _ in range(50):
        goal = np.r_[rng.uniform(-0.5, 0.5, 3), rng.standard_normal(4)]
        goal[3:] /= np.linalg.norm(goal[3:])
        ee_pos = goal[:3] + rng.uniform(-0.15, 0.15, 3)
        ee_quat = rng.standard_normal(4)
        axis = kin.quat_z_axis(goal[3:])
        rel = ee_pos - goal[:3]
        lateral = np.linalg.norm(rel - (rel @ axis) * axis)
        depth = min(0.12, 1.5 * lateral)
        target = approach_target(ee_pos, ee_quat / np.linalg.norm(ee_quat), goal, cfg)
        assert np.allclose(target[:3], goal[:3] - depth * axis, atol=1e-12)
        assert np.array_equal(target[3:], goal[3:])


def test_predict_in_teleop_environments(experts):
    gym = pytest.importorskip("gymnasium")
    import jaco_env  # noqa: F401 - registers the environments

    e = experts["jacobian"]
    cases = (("JacoTeleop-v0", {"reveal_goal": False}), ("JacoSharedAutonomy-v0", {}))
    for env_id, kwargs in cases:
        env = gym.make(env_id, **kwargs)
        obs, _ = env.reset(seed=1)
        e.reset()
        for _ in range(400):
            action, _ = e.predict(obs)
            assert env.action_space.contains(action)
            obs, _, terminated, truncated, info = env.step(action)
            assert e.last_record.success
            if terminated or truncated:
                break
        assert info["is_success"], env_id


def test_constraints_hold_under_random_twists_and_targets(experts, sim):
    """Commands within the joint-velocity bounds, joints in their boxes, EE above ground."""
    e = experts["jacobian"]
    robot = sim[2]
    rng = np.random.default_rng(7)
    e.reset()
    for episode in range(3):
        target = np.concatenate([rng.uniform([-0.3, -0.6, 0.0], [0.4, -0.2, 0.4]), [0, 1, 0, 0]])
        twist = np.concatenate([rng.uniform(-0.2, 0.2, 3), rng.uniform(-0.4, 0.4, 3)])
        mode = ("position", "orientation", "autonomous_fast")[episode]
        for pos, _, tw, qvel, u in _run(e, sim, target, 40, twist=twist, mode=mode):
            assert np.all(u >= e.joint_vel_low - 1e-12) and np.all(u <= e.joint_vel_high + 1e-12)
            assert np.all(np.abs(qvel) <= 1.02 * e.joint_vel_high + 1e-3)
            assert pos[2] > e.config.ee_height_min_m - 0.01
            assert np.linalg.norm(tw[:3]) < 1.02 * e.config.ee_speed_max_mps
        q = robot.qpos
        assert np.all(q >= np.array(e.config.joint_low_rad) - 0.02)
        assert np.all(q <= np.array(e.config.joint_high_rad) + 0.02)


# -- closed loop -----------------------------------------------------------------------
@pytest.mark.parametrize("model", ["kinematic", "jacobian"])
def test_autonomous_fast_reaches_a_target(experts, sim, model):
    e = experts[model]
    e.reset()
    _, _, robot = sim
    start = _pose(robot)
    target = start.copy()
    target[0:3] += [0.15, -0.1, -0.2]
    log = _run(e, sim, target, 80, mode="autonomous_fast")
    reached = [
        k
        for k, (p, q, *_rest) in enumerate(log)
        if np.linalg.norm(p - target[:3]) < 0.01 and kin.quat_angle(target[3:], q) < np.radians(3)
    ]
    assert reached and reached[0] * 0.05 <= 4.0


@pytest.mark.parametrize("mode", ["position", "position_fast"])
def test_position_mode_tracks_user_twist(experts, sim, mode):
    """EE velocity reaches 90 % of a constant user twist within 150 ms; the tuned
    preset also holds the orientation within 2 degrees (thesis weights: 3)."""
    e = experts["jacobian"]
    e.reset()
    _, _, robot = sim
    hold = _pose(robot)
    twist = np.array([0.1, 0.0, -0.05, 0.0, 0.0, 0.0])
    log = _run(e, sim, hold, 30, twist=twist, mode=mode)
    v_dir = twist[:3] / np.linalg.norm(twist[:3])
    along = np.array([tw[:3] @ v_dir for _, _, tw, _, _ in log])
    first = int(np.argmax(along >= 0.9 * np.linalg.norm(twist[:3])))
    assert along[first] >= 0.9 * np.linalg.norm(twist[:3])
    assert (first + 1) * 0.05 <= 0.15 + 1e-9
    limit_deg = 2.0 if mode == "position_fast" else 3.0
    assert max(kin.quat_angle(hold[3:], q) for _, q, *_ in log) < np.radians(limit_deg)
    assert np.allclose(along[5:], np.linalg.norm(twist[:3]), atol=0.01)


#: Start poses of the push tests: home and two well-conditioned poses (0.08 m/s along
#: any base axis needs < 40 % of the joint-velocity bounds there).
PUSH_POSES = {
    "home": HOME_QPOS,
    "p2": np.array([4.905, 3.41, 1.208, 3.901, 1.544, 1.715]),
    "p3": np.array([4.356, 3.333, 1.079, 3.747, 1.722, 1.145]),
}


def _push(expert, qpos, lin, steps=20):
    """Joystick mode 1 push (predict, latched pose) from ``qpos``; per-step speed along
    the push and orientation error from the start (rad)."""
    model = load_model()
    data = mujoco.MjData(model)
    robot = JacoRobot(model, data)
    robot.set_state(qpos)
    expert.reset()
    q0 = robot.ee_quat
    cmd = _command([*lin, 0, 0, 0], mode=1)
    v_dir = np.asarray(lin) / np.linalg.norm(lin)
    along, ang = [], []
    for _ in range(steps):
        action, _ = expert.predict({"observation": robot.state_vector(), "user_command": cmd})
        robot.command(action[:6])
        mujoco.mj_step(model, data, nstep=CONTROL_SUBSTEPS)
        along.append(float(robot.ee_twist[:3] @ v_dir))
        ang.append(kin.quat_angle(q0, robot.ee_quat))
    return np.array(along), np.array(ang)


@pytest.mark.parametrize("pose", sorted(PUSH_POSES))
def test_position_push_latency_and_orientation_hold(teleop_expert, pose):
    """Pushes of 0.08 m/s along +-x, +-y, +-z for 1 s (``position_fast``): 90 % of the
    speed within 150 ms and the orientation within 2 degrees. From home, +y runs into
    the thesis box of joint 2 (2.50 rad) after ~0.13 m, so there the NMPC slows down
    (speed not checked after the latency) instead of rotating the hand."""
    speed = 0.08
    for axis in range(3):
        for sign in (1.0, -1.0):
            lin = np.zeros(3)
            lin[axis] = sign * speed
            along, ang = _push(teleop_expert, PUSH_POSES[pose], lin)
            label = f"{pose} {'+' if sign > 0 else '-'}{'xyz'[axis]}"
            first = int(np.argmax(along >= 0.9 * speed))
            assert along[first] >= 0.9 * speed, label
            assert (first + 1) * 0.05 <= 0.15 + 1e-9, label
            assert np.degrees(ang.max()) < 2.0, label
            if not (pose == "home" and axis == 1 and sign > 0):
                assert along[first:].min() >= 0.85 * speed, label


def test_thesis_position_weights_hold_orientation_away_from_boxes(experts):
    """The thesis ``position`` weights meet the 2-degree hold too, except where a joint
    box blocks the push (then they rotate the hand: an angular speed of 0.2 rad/s
    costs as much as a 1.1 cm/s speed error)."""
    e = experts["jacobian"]
    for pose in ("p2", "p3"):
        for lin in np.vstack([np.eye(3), -np.eye(3)]) * 0.08:
            along, ang = _push(e, PUSH_POSES[pose], lin, steps=12)
            assert np.degrees(ang.max()) < 2.0 and along[2:].min() >= 0.9 * 0.08


# -- construction -----------------------------------------------------------------------
def test_warm_cache_construction_is_fast(experts):
    e = NMPCExpert(NMPCConfig(model="jacobian"))
    assert e.build_info["cached"] and e.build_info["construct_s"] < 1.0


# -- slow: the closed-loop figures in JacoReach-v0 ------------------------------------
@pytest.mark.slow
def test_reach_50_seeded_targets():
    gym = pytest.importorskip("gymnasium")
    import jaco_env  # noqa: F401 - registers the environments

    e = NMPCExpert(NMPCConfig(default_mode="autonomous_fast"))
    env = gym.make("JacoReach-v0")
    times = []
    for seed in range(50):
        obs, _ = env.reset(seed=seed)
        e.reset()
        hit = None
        for _ in range(int(15.0 / env.unwrapped.control_dt)):
            action, _ = e.predict(obs)
            obs, _, _, _, info = env.step(action)
            assert not info["violation_ground"] and not info["violation_joint_limits"]
            assert info["ee_speed_mps"] <= 1.02 * e.config.ee_speed_max_mps
            if info["is_success"]:
                hit = info["time_s"]
                break
        assert hit is not None, f"seed {seed} not reached in 15 s"
        times.append(hit)
    assert np.median(times) <= 4.0
