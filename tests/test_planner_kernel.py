"""The compiled planner (planner_kernel) against the NumPy reference (planner.planner_update), for every
compiled method of the registry (numerics.methods)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.numerics import planner_kernel
from drake_baxter.numerics.kinematics import BaxterArm, quaternion_from_rotation
from drake_baxter.numerics.methods import COMPILED_METHODS, REGISTRY, planner_method
from drake_baxter.numerics.planner import JOINT_FEEDBACK, PlannerSettings, PlannerState, planner_update
from drake_baxter.numerics.planner_kernel import CompiledPlanner, resolve_compiled
from drake_baxter.numerics.redundancy import RateResolver, RedundancyParams
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE

LIMITS = spec.arm_limits()
ARM = BaxterArm("right", tool="gripper")
DT = 1e-3
TIMEOUT = 0.2
CONTROL_FRAMES = ("base", "end_effector")
PLACES = ("inside", "near", "past")
#: Every compiled method of the registry with a post-filter (the safety conditions, clamped or re-solved).
SAFETY_METHODS = tuple(m.name for m in REGISTRY if m.compiled and m.post_filter != "none")


def _random_angles(rng, where: str) -> np.ndarray:
    """Joint angles all well inside the limits ("inside"), or with about half the joints near a limit
    (within 0.012 rad of it, on either side: the 0.01 rad band and just past) or past one (by up to 0.1 rad)."""
    span = LIMITS.upper - LIMITS.lower
    if where == "inside":
        return rng.uniform(LIMITS.lower + 0.05 * span, LIMITS.upper - 0.05 * span)
    upper = rng.random(7) < 0.5
    offset = rng.uniform(-0.012, 0.012, 7) if where == "near" else rng.uniform(0.0, 0.1, 7)
    q = np.where(upper, LIMITS.upper + offset, LIMITS.lower - offset)  # offset > 0: past the limit
    return np.where(rng.random(7) < 0.5, q, rng.uniform(LIMITS.lower + 0.1 * span, LIMITS.upper - 0.1 * span))


def _random_state(rng, where: str) -> PlannerState:
    q = _random_angles(rng, where)
    state = PlannerState.initial(ARM, q)
    state.q_prev[:] = q + rng.normal(scale=0.01, size=7)
    X = ARM.fk(q + rng.normal(scale=0.02, size=7))  # a target a little off the command
    state.target[:3] = X[:3, 3]
    state.target[3:] = quaternion_from_rotation(X[:3, :3])
    return state


def _copy(state: PlannerState) -> PlannerState:
    return PlannerState(
        *(
            np.array(a, dtype=float)
            for a in (state.q_command, state.q_prev, state.target, state.diagnostics, state.rejected)
        )
    )


def _assert_same(a: PlannerState, b: PlannerState, atol: float):
    for name in ("q_command", "q_prev", "target", "diagnostics", "rejected"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=atol, rtol=0, err_msg=name)


def _reference_run(settings_, state, commands, first_tick, q_measured):
    resolver = RateResolver(LIMITS, settings_.method, settings_.params)
    for i, row in enumerate(commands):
        planner_update(
            ARM,
            LIMITS,
            settings_,
            state,
            twist=row[:6],
            stamp=float(row[6]),
            q_measured=q_measured,
            t=(first_tick + i) * DT,
            dt=DT,
            timeout=TIMEOUT,
            resolver=resolver,
        )


@pytest.mark.parametrize("frame", CONTROL_FRAMES)
@pytest.mark.parametrize("feedback", JOINT_FEEDBACK)
@pytest.mark.parametrize("method", COMPILED_METHODS)
@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), where=st.sampled_from(PLACES), allow_return=st.booleans())
def test_every_compiled_method_equals_reference(method, feedback, frame, seed, where, allow_return):
    """Every compiled method of the registry x both wirings x both control frames: one tick from a random
    state (inside, near or past the limits) equals planner_update to 1e-10."""
    rng = np.random.default_rng(seed)
    s = PlannerSettings(
        method=method,
        joint_feedback=feedback,
        control_frame=frame,
        params=RedundancyParams(safety_allow_return=allow_return),
    )
    state = _random_state(rng, where)
    q_measured = state.q_command + rng.normal(scale=0.005, size=7)
    command = np.concatenate([rng.normal(scale=[0.1, 0.1, 0.1, 0.5, 0.5, 0.5]), [0.0]])[None, :]
    ours, reference = _copy(state), _copy(state)
    CompiledPlanner(ARM, LIMITS, s, dt=DT, command_timeout_s=TIMEOUT).run(ours, command, 0, 1, 1, 3, q_measured)
    _reference_run(s, reference, command, 3, q_measured)
    _assert_same(ours, reference, 1e-10)


def test_the_kernel_re_solves_itself():
    """forecast_new_safety_resolve: the compiled step freezes the offending joints and solves again itself
    (it does not leave those ticks to the reference), its steps equal to RateResolver's to 1e-10 rad."""
    method = planner_method("forecast_new_safety_resolve")
    resolver = RateResolver(LIMITS, method.name)
    params, lo, hi, dt = RedundancyParams(), LIMITS.lower, LIMITS.upper, 0.01
    rng = np.random.default_rng(5)
    re_solved = 0
    for _ in range(300):
        q = _random_angles(rng, "near")
        J, twist = ARM.jacobian(q), rng.normal(scale=[0.2, 0.2, 0.2, 1.0, 1.0, 1.0])
        qdot, weights, codes, q_fore = np.empty(7), np.empty(7), np.empty(7, dtype=np.int64), np.empty(7)
        ok, _, _ = resolve_compiled(
            J,
            twist,
            q,
            q,
            dt,
            *method.kernel_codes,
            lo,
            hi,
            0.25 * (hi - lo) ** 2,
            LIMITS.velocity,
            params.w0,
            params.k0,
            params.band,
            params.equal_eps,
            True,
            qdot,
            weights,
            codes,
            q_fore,
        )
        if not ok:  # an ill-conditioned solve: the reference's
            continue
        reference = resolver(J, twist, q, q, dt)
        np.testing.assert_allclose(qdot * dt, reference.qdot * dt, atol=1e-10, rtol=0)
        np.testing.assert_allclose(weights, reference.weights, rtol=1e-10)
        np.testing.assert_array_equal(codes, reference.conditions)
        re_solved += bool((np.isinf(weights) & ~np.isin(codes, (3, 5))).any())  # frozen by the re-solve
    assert re_solved >= 10  # 16 of these 300 states; 161 are ill-conditioned (several joints frozen, k = 0)


@pytest.mark.parametrize("method", COMPILED_METHODS)
@pytest.mark.parametrize("feedback", JOINT_FEEDBACK)
def test_two_thousand_ticks_equal_reference(method, feedback):
    """A 2 s run of smooth commands, a stale stretch and a NaN twist: the same to 1e-9 at the end."""
    n = 2000
    commands = np.zeros((n, 7))
    t = np.arange(n) * DT
    commands[:, :6] = 0.05 * np.sin(t[:, None] * np.arange(1, 7))
    commands[:, 6] = t
    commands[500:800, 6] = commands[499, 6]  # stamps stop: stale from tick 700 on
    commands[1000, 0] = np.nan  # rejected and counted
    s = PlannerSettings(method=method, joint_feedback=feedback)
    q0 = READY_POSE["right"]
    ours, reference = PlannerState.initial(ARM, q0), PlannerState.initial(ARM, q0)
    q_measured = q0 + 0.01
    CompiledPlanner(ARM, LIMITS, s, dt=DT, command_timeout_s=TIMEOUT).run(ours, commands, 0, 1, n, 0, q_measured)
    _reference_run(s, reference, commands, 0, q_measured)
    _assert_same(ours, reference, 1e-9)
    assert ours.rejected[0] == 1.0


def test_strided_rows_and_first_tick():
    """Tick i reads row row0 + i row_step and runs at t = (first_tick + i) dt (so stamps age by it)."""
    s = PlannerSettings()
    q0 = READY_POSE["right"]
    commands = np.zeros((30, 7))
    commands[:, 0] = np.arange(30) * 0.001  # a distinct twist per row
    commands[:, 6] = 1.0  # sampled at 1 s: fresh until 1.2 s
    picked = commands[4:30:3][:8]
    for first_tick in (1000, 1195):  # 1.195 s: the last three ticks are stale
        ours, reference = PlannerState.initial(ARM, q0), PlannerState.initial(ARM, q0)
        CompiledPlanner(ARM, LIMITS, s, dt=DT, command_timeout_s=TIMEOUT).run(ours, commands, 4, 3, 8, first_tick, q0)
        _reference_run(s, reference, picked, first_tick, q0)
        _assert_same(ours, reference, 1e-12)


def test_ill_conditioned_solves_are_left_to_the_reference():
    """A rank-deficient Jacobian: the compiled step declines (the reference's SVD path takes it)."""
    params = RedundancyParams()
    lo, hi = LIMITS.lower, LIMITS.upper
    J = ARM.jacobian(READY_POSE["right"])
    J[:, 1] = J[:, 0]  # two equal columns and ...
    J[:, 2:] = 0.0  # ... nothing else: rank 1
    out = [np.empty(7), np.empty(7), np.empty(7, dtype=np.int64), np.empty(7)]
    ok, _, _ = resolve_compiled(
        J,
        np.ones(6),
        READY_POSE["right"],
        READY_POSE["right"],
        DT,
        *planner_method("pinv").kernel_codes,
        lo,
        hi,
        0.25 * (hi - lo) ** 2,
        LIMITS.velocity,
        params.w0,
        params.k0,
        params.band,
        params.equal_eps,
        True,
        *out,
    )
    assert not ok


def test_a_declined_tick_is_taken_by_the_reference(monkeypatch):
    """CompiledPlanner.run: when the kernel stops at a tick, the reference takes it and the kernel resumes."""
    n, q0, s = 12, READY_POSE["right"], PlannerSettings()
    planner = CompiledPlanner(ARM, LIMITS, s, dt=DT, command_timeout_s=TIMEOUT)  # before patching: it warms up
    real = planner_kernel._run_ticks
    calls = []

    def declining(*args):
        start = args[8]
        calls.append(start)
        if start <= 5:  # decline tick 5 the first time round, as for an ill-conditioned solve
            return real(*args[:9], min(args[9], 5), *args[10:])
        return real(*args)

    monkeypatch.setattr(planner_kernel, "_run_ticks", declining)
    commands = np.zeros((n, 7))
    commands[:, 2] = 0.05
    ours, reference = PlannerState.initial(ARM, q0), PlannerState.initial(ARM, q0)
    planner.run(ours, commands, 0, 1, n, 0, q0)
    _reference_run(s, reference, commands, 0, q0)
    assert calls == [0, 6]  # ticks 0-4 compiled, 5 by the reference, 6-11 compiled
    _assert_same(ours, reference, 1e-12)


@pytest.mark.parametrize("method", SAFETY_METHODS)
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), where=st.sampled_from(PLACES))
def test_compiled_safety_steps_stay_within_speed_limits(method, seed, where):
    """The safety methods, compiled, from random states and large twists: finite, |step| <= limit x dt;
    with the re-solve no joint steps past a limit, nor further past one."""
    rng = np.random.default_rng(seed)
    s = PlannerSettings(method=method, correction_rate=0.0)
    state = _random_state(rng, where)
    before = state.q_command.copy()
    command = np.concatenate([rng.normal(scale=[1, 1, 1, 3, 3, 3]), [0.0]])[None, :]
    CompiledPlanner(ARM, LIMITS, s, dt=DT, command_timeout_s=TIMEOUT).run(state, command, 0, 1, 1, 0, before)
    after = state.q_command
    assert np.all(np.isfinite(after)) and np.all(np.isfinite(state.diagnostics))
    assert np.all(np.abs(after - before) <= LIMITS.velocity * DT * (1 + 1e-12))
    if planner_method(method).post_filter == "safety_resolve":
        outside_before = np.maximum(LIMITS.lower - before, before - LIMITS.upper)  # > 0 past a limit
        outside_after = np.maximum(LIMITS.lower - after, after - LIMITS.upper)
        assert np.all(outside_after <= np.maximum(outside_before, 0.0) + 1e-12)
