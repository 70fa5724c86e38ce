"""The implicit musculotendon: equilibrium, bookkeeping, energy, stiffness, convergence,
stability where explicit schemes fail, and property tests over random inputs."""

import math

import numpy as np
import pytest
from conftest import residuals
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from forearm_sim.muscle import curves
from forearm_sim.muscle.musculotendon import (
    N_OUT,
    OUT_ACT,
    OUT_DLCC_DMTU,
    OUT_DLCC_DPREV,
    OUT_FORCE,
    OUT_LCC,
    OUT_STATUS,
    OUT_STIFFNESS,
    MuscleState,
    Musculotendon,
    extrapolated_step_kernel,
    step_kernel,
)
from forearm_sim.muscle.parameters import ActivationParameters, ForceLengthAxis, fpl

NO_DELAY = ActivationParameters(0.045, 0.090, 0.0)


def variant(which):
    """The muscles the property tests draw from: FPL, ECRB, FPL with the curve tendon and
    FPL with F-L on the CC axis."""
    from forearm_sim.muscle.parameters import TendonModel
    from forearm_sim.muscle.scaling import ecrb

    return {
        "fpl": fpl,
        "ecrb": ecrb,
        "fpl_curve": lambda: fpl(tendon_model=TendonModel.CURVE),
        "fpl_cc": lambda: fpl(force_length_axis=ForceLengthAxis.CC),
    }[which]()


def held(muscle, u, length, duration=1.5, dt=5e-4):
    t = np.arange(0, duration, dt)
    return muscle.simulate(t, np.full_like(t, u), length)


@pytest.mark.parametrize("u", [0.18, 0.54, 0.9, 1.0])
def test_isometric_steady_state_is_act_fl_po(any_muscle, u):
    L = any_muscle.reference_mtu_length()
    tr = held(any_muscle, u, L)
    p = any_muscle.params
    fl = any_muscle.force_length_factor(tr.cc_length[-1], L)
    assert_allclose(tr.activation[-1], u, rtol=1e-6)
    assert_allclose(tr.force[-1], u * fl * p.max_isometric_force, rtol=1e-5)
    assert abs(tr.cc_velocity[-1]) < 1e-6


def test_full_activation_at_reference_length_gives_po(any_muscle):
    """At the reference posture under MVC: the cc axis puts the CC at Lo carrying Po (its
    anchoring); the kinematic axis reads F-L at 1.01 Lo, so the force is FL(1.01) Po and
    the CC sits where the SEC carries that force."""
    p = any_muscle.params
    L = any_muscle.reference_mtu_length()
    tr = held(any_muscle, 1.0, L, duration=2.0)
    if p.force_length_axis is ForceLengthAxis.CC:
        assert_allclose(tr.force[-1], p.max_isometric_force, rtol=1e-5)
        assert_allclose(tr.cc_length[-1], p.optimal_fiber_length, rtol=1e-5)
        return
    fl = curves.force_length(p.fl_reference_length, p.fl_width_short, p.fl_width_long)[0]
    assert 0.998 < fl < 1.0  # 1.01 Lo is 1 % of Lo up the descending limb
    assert_allclose(tr.force[-1], fl * p.max_isometric_force, rtol=1e-5)
    # The SEC carries less than Po, so the CC sits longer than Lo by the SEC's slack-off.
    assert tr.cc_length[-1] > p.optimal_fiber_length


def stretch_trajectory(muscle, dt, *, amp=8.6e-3 * math.radians(10), ramp=0.03, u=0.8):
    t = np.arange(0, 0.6 + dt / 2, dt)
    L0 = muscle.reference_mtu_length()
    L = L0 + amp * np.clip((t - 0.3) / ramp, 0, 1)
    return muscle.simulate(t, np.full_like(t, u), L)


def test_equilibrium_residual_and_bookkeeping_every_step(any_muscle):
    tr = stretch_trajectory(any_muscle, 2e-4)
    r_cc, r_f, r_t = residuals(tr)
    assert r_cc.max() < 1e-6 and r_f.max() < 1e-6 and r_t.max() < 1e-6  # N
    total = tr.cc_length + tr.secf_stretch + tr.tendon_length
    assert np.max(np.abs(total - tr.mtu_length)) < 1e-9  # m


def test_work_balance_over_stretch_shorten_cycle():
    """Work on the musculotendon = CC work + change of elastic energy (constant activation).

    With linear SEC laws the trapezoid rule integrates spring energy exactly, so the
    balance holds to the solver tolerance; the CC absorbs net work over the cycle.
    """
    m = Musculotendon(fpl(), NO_DELAY)
    dt = 2e-4
    L0 = m.reference_mtu_length()
    start = m.equilibrium(L0, 0.7)
    t = np.arange(0, 0.5 + dt / 2, dt)
    L = L0 + 3e-3 * np.sin(2 * np.pi * 2 * t)
    tr = m.simulate(t, np.full_like(t, 0.7), L, initial_state=MuscleState(0.7, start.cc_length))
    f_mid = 0.5 * (tr.force[1:] + tr.force[:-1])
    w_mtu = np.sum(f_mid * np.diff(tr.mtu_length))
    w_cc = np.sum(f_mid * np.diff(tr.cc_length))
    p = m.params
    kf = curves.secf_stiffness(
        0.7, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
    )
    kt = p.tendon_stiffness_line
    energy = (
        0.5 * kf * tr.secf_stretch**2 + 0.5 * kt * (tr.tendon_length - p.tendon_slack_length) ** 2
    )
    d_energy = energy[-1] - energy[0]
    assert_allclose(w_mtu, w_cc + d_energy, rtol=0, atol=1e-6 * abs(w_cc))
    assert w_cc > 0  # eccentric-concentric hysteresis: the CC dissipates


@pytest.mark.parametrize("u", [0.2, 0.5, 0.9])
def test_series_stiffness_identity_from_small_length_steps(u):
    """kf = kt kT / (kt - kT) recovered from the model's response to a quick length step."""
    m = Musculotendon(fpl(), NO_DELAY)
    L0 = m.reference_mtu_length()
    s = m.equilibrium(L0, u)
    f0 = m.force(s, L0)
    dl, dt = 1e-6, 1e-7  # so quick that the CC barely moves
    _, out = m.step(s, u, L0 + dl, dt)
    k_total = (out.force - f0) / dl
    kt = m.params.tendon_stiffness_line
    kf_recovered = kt * k_total / (kt - k_total)
    p = m.params
    kf = curves.secf_stiffness(
        u, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
    )
    assert_allclose(kf_recovered, kf, rtol=5e-3)


CONVERGENCE_STEPS = [2e-3, 1e-3, 5e-4, 2.5e-4]


def varying_contraction(m, dt):
    """0.8 s of varying stimulation and length, sampled every ``dt``: (t, u, L)."""
    t = np.arange(0, 0.8 + dt / 2, dt)
    u = 0.5 - 0.4 * np.cos(2 * np.pi * 1.5 * t)
    L = m.reference_mtu_length() + 2e-3 * np.sin(2 * np.pi * 2 * t)
    return t, u, L


def backward_euler_forces(m, dt):
    """Force of ``Musculotendon.simulate`` on :func:`varying_contraction`, 0.2-0.8 s."""
    t, u, L = varying_contraction(m, dt)
    tr = m.simulate(t, u, L, initial_state=m.equilibrium(L[0], 0.0))
    return np.interp(np.linspace(0.2, 0.8, 61), t, tr.force)


def errors_and_orders(run, ref):
    """Largest force error (N) of ``run(dt)`` against ``ref`` per step of
    CONVERGENCE_STEPS, and the observed order between consecutive steps."""
    err = [np.max(np.abs(run(dt) - ref)) for dt in CONVERGENCE_STEPS]
    order = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    print("max force error (N) per dt:", dict(zip(CONVERGENCE_STEPS, err)), "order:", order)
    return err, order


def test_convergence_order_as_dt_halves():
    m = Musculotendon(fpl(), "methods")
    err, order = errors_and_orders(
        lambda dt: backward_euler_forces(m, dt), backward_euler_forces(m, 1e-5)
    )
    assert np.all(np.diff(err) < 0)
    assert np.all((order > 0.8) & (order < 1.3))  # backward Euler: first order
    assert err[-1] < 0.5  # N at 0.25 ms


def extrapolated_run(m, t, u, L, start):
    """Forces of :func:`extrapolated_step_kernel` over samples (u(t) interpolated to each
    step's middle, as the MuJoCo run loop holds it)."""
    out = np.empty(N_OUT)
    a, lcc = start.activation, start.cc_length
    force = [m.force(start, L[0])]
    for i in range(1, t.size):
        u_mid = np.interp(0.5 * (t[i - 1] + t[i]), t, u)
        extrapolated_step_kernel(m.packed, a, lcc, u_mid, L[i - 1], L[i], t[i] - t[i - 1], out)
        assert out[OUT_STATUS] == 0, i
        a, lcc = out[OUT_ACT], out[OUT_LCC]
        force.append(out[OUT_FORCE])
    return np.array(force)


def test_extrapolated_step_is_second_order_as_dt_halves():
    """The step the MuJoCo coupling takes (backward Euler extrapolated from dt and dt/2)
    on the same varying stimulation and length as the first-order test above: order 2,
    and at 1 ms a smaller error than backward Euler's at 0.25 ms."""
    m = Musculotendon(fpl(), "methods")

    def run(dt):
        t, u, L = varying_contraction(m, dt)
        f = extrapolated_run(m, t, u, L, m.equilibrium(L[0], 0.0))
        return np.interp(np.linspace(0.2, 0.8, 61), t, f)

    ref = run(2e-5)
    err, order = errors_and_orders(run, ref)
    assert np.all((order > 1.7) & (order < 2.5))
    assert err[1] < np.max(np.abs(backward_euler_forces(m, 2.5e-4) - ref))


@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-3, 2e-3, 2e-2])
def test_extrapolated_step_relaxes_a_stretched_tendon_at_low_activation(dt):
    """A stiff case: a stretched SEC against a CC at activation 1e-3 (its F-V damping tiny,
    the relaxation time far below the step). L-stable: the force falls to near the
    isometric a FL Po in one step at any step instead of ringing (a scheme that is only
    A-stable, as the trapezoidal rule, keeps |amplification| -> 1 there and oscillates)."""
    m = Musculotendon(fpl(), NO_DELAY)
    L0 = m.reference_mtu_length()
    stretched = m.equilibrium(L0, 1.0)
    u = 1e-3
    t = np.arange(0, 0.05 + dt / 2, dt)
    f = extrapolated_run(
        m, t, np.full_like(t, u), np.full_like(t, L0), MuscleState(u, stretched.cc_length)
    )
    f_eq = m.steady_force(L0, u)
    assert f[0] > 20.0 and 0.1 < f_eq < 0.2  # the compliant SECf at a = 1e-3: 32 N
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    gap = np.abs(f - f_eq)
    # The stiff mode is gone after one step (amplification 0.003 measured at every dt);
    # what is left is the slow approach of the CC to its isometric length (0.1 N),
    # monotone: no ringing.
    assert gap[1] < 0.01 * gap[0]
    assert np.all(np.diff(gap[1:]) <= 1e-12)


@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-3, 2e-3])
def test_zero_activation_with_stretched_tendon_relaxes_to_zero(dt):
    m = Musculotendon(fpl(), NO_DELAY)
    L0 = m.reference_mtu_length()
    stretched = m.equilibrium(L0, 1.0)  # SEC carries Po
    t = np.arange(0, 0.05, dt)
    tr = m.simulate(t, np.zeros_like(t), L0, initial_state=MuscleState(0.0, stretched.cc_length))
    # The same series length carries less force through the compliant passive SECf
    # (2.79 N/mm at activation 0): about 21 N, still a stretched tendon.
    assert tr.force[0] > 20.0
    assert np.all(np.isfinite(tr.force)) and np.all(tr.force >= 0)
    assert tr.force[1] < 1e-6  # N: no resistance at zero activation, no parallel element


@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-3, 2e-3])
def test_near_zero_activation_fast_stretch_stays_finite(dt):
    m = Musculotendon(fpl(), NO_DELAY)
    tr = stretch_trajectory(m, dt, u=1e-6)
    assert np.all(np.isfinite(tr.force)) and np.all(tr.force >= 0)
    assert tr.force.max() < 1.72 * 1e-6 * 161.3 * 1.0001 + 1e-9


@pytest.mark.parametrize("axis", list(ForceLengthAxis))
@pytest.mark.parametrize("dt", [1e-4, 5e-4, 1e-3, 2e-3])
def test_eccentric_force_approaches_but_never_exceeds_ps(dt, axis):
    """A fast stretch under full activation: the force climbs to within 10 % of the
    eccentric plateau Ps = 1.72 act FL Po of each step, never above it.

    8 ms ramps: 4 mm at 0.5 m/s on the kinematic axis (where F-L falls as the muscle is
    stretched, 16 mm would take it to FL = 0.006), 16 mm at 2 m/s on the cc axis (where
    the SEC takes most of the stretch and the CC stays near Lo).
    """
    m = Musculotendon(fpl(force_length_axis=axis), NO_DELAY)
    L0 = m.reference_mtu_length()
    t = np.arange(0, 0.03 + dt / 2, dt)
    speed = 0.5 if axis is ForceLengthAxis.KINEMATIC else 2.0
    L = L0 + speed * np.clip(t - 0.02, 0, 0.008)
    tr = m.simulate(t, np.ones_like(t), L, initial_state=m.equilibrium(L0, 1.0))
    ps = np.array(
        [
            1.72 * tr.activation[i] * 161.3 * m.force_length_factor(tr.cc_length[i], L[i])
            for i in range(len(t))
        ]
    )
    assert np.all(np.isfinite(tr.force))
    assert np.all(tr.force < ps)
    if dt <= 1e-3:  # resolved ramps (>= 8 steps) reach the eccentric plateau
        assert (tr.force / ps).max() > 0.9


def test_fast_stretch_agrees_across_time_steps():
    m = Musculotendon(fpl(), NO_DELAY)
    peaks = [stretch_trajectory(m, dt).force.max() for dt in (1e-4, 5e-4, 1e-3, 2e-3)]
    assert_allclose(peaks, peaks[0], rtol=0.03)


def test_non_finite_inputs_are_named_before_the_step():
    m = Musculotendon(fpl())
    with pytest.raises(ValueError, match=r"mtu_length must be a finite number > 0, got nan"):
        m.step(MuscleState(0.5, 0.027), 0.5, math.nan, 1e-3)
    with pytest.raises(ValueError, match=r"state.cc_length must be a finite number > 0, got nan"):
        m.step(MuscleState(0.5, math.nan), 0.5, 0.166, 1e-3)


def test_bad_simulate_inputs_name_the_argument():
    m = Musculotendon(fpl())
    t = np.arange(0, 0.01, 1e-3)
    with pytest.raises(
        ValueError, match=r"mtu_length must be finite, > 0 and <= 10 m; got nan at index 3"
    ):
        L = np.full_like(t, 0.166)
        L[3] = np.nan
        m.simulate(t, np.zeros_like(t), L)
    with pytest.raises(ValueError, match=r"time must be strictly increasing; time\[2\]"):
        m.simulate([0, 1e-3, 1e-3], [0, 0, 0], 0.166)
    with pytest.raises(ValueError, match=r"stimulation must be finite and within \[0, 1\]"):
        m.simulate(t, np.full_like(t, 2.0), 0.166)


def test_equilibrium_rejects_impossible_lengths():
    m = Musculotendon(fpl())
    with pytest.raises(ValueError, match=r"no equilibrium at mtu_length=0.1 m"):
        m.equilibrium(0.1, 0.5)  # shorter than the 131.7 mm tendon
    with pytest.raises(ValueError, match=r"activation must be within \[0, 1\], got 1.5"):
        m.equilibrium(0.166, 1.5)


@given(
    which=st.sampled_from(["fpl", "ecrb", "fpl_curve"]),
    a0=st.floats(0.0, 1.0),
    u=st.floats(0.0, 1.0),
    cc_offset=st.floats(-3e-3, 3e-3),
    stretch=st.floats(-5e-3, 5e-3),
    dt=st.floats(1e-6, 2e-2),
)
@settings(max_examples=200, deadline=None)
def test_compiled_step_equals_reference_python_step(which, a0, u, cc_offset, stretch, dt):
    """Over activations, stimulations, off-equilibrium CC lengths, stretches and steps from
    1 us to 20 ms (each muscle and tendon law), not at one point: same status, and every
    output within 1e-12 relative (the kernels differ only by compilation)."""
    m = Musculotendon(variant(which))
    length = m.reference_mtu_length()
    s = m.equilibrium(length, a0)
    a, b = np.zeros(N_OUT), np.zeros(N_OUT)
    args = (m.packed, a0, s.cc_length + cc_offset, u, length + stretch, dt)
    step_kernel(*args, a)
    step_kernel.py_func(*args, b)
    assert a[OUT_STATUS] == b[OUT_STATUS]
    assert_allclose(a, b, rtol=1e-12, atol=1e-15)


@given(
    which=st.sampled_from(["fpl", "ecrb", "fpl_curve", "fpl_cc"]),
    a0=st.floats(0.0, 1.0),
    u=st.floats(0.0, 1.0),
    cc_offset=st.floats(-2e-3, 2e-3),
    stretch=st.floats(-3e-3, 3e-3),
    move=st.floats(-2e-3, 2e-3),
    dt=st.floats(1e-5, 5e-3),
    extrapolated=st.booleans(),
)
@settings(max_examples=200, deadline=None)
def test_step_stiffness_and_sensitivities_equal_finite_differences(
    which, a0, u, cc_offset, stretch, move, dt, extrapolated
):
    """The analytic dF/dl_end (the coupling's implicit stiffness), dL_cc/dl_end and
    dL_cc/dL_cc_prev of both kernels against central differences of 10 nm, wherever the
    SEC is taut on both sides (at the slack kink the derivative is one-sided): within
    1e-4 relative plus 0.5 N/m (the solves' force tolerance over the difference)."""
    from hypothesis import assume

    m = Musculotendon(variant(which))
    length = m.reference_mtu_length()
    l_prev = m.equilibrium(length, a0).cc_length + cc_offset
    l_start, l_end = length + stretch, length + stretch + move

    def step(l_prev, l_end):
        out = np.zeros(N_OUT)
        if extrapolated:
            extrapolated_step_kernel(m.packed, a0, l_prev, u, l_start, l_end, dt, out)
        else:
            step_kernel(m.packed, a0, l_prev, u, l_end, dt, out)
        return out

    h = 1e-8
    out, up, down = step(l_prev, l_end), step(l_prev, l_end + h), step(l_prev, l_end - h)
    prev_up, prev_down = step(l_prev + h, l_end), step(l_prev - h, l_end)
    runs = (out, up, down, prev_up, prev_down)
    assume(all(r[OUT_STATUS] == 0 for r in runs))
    assume(all(r[OUT_FORCE] > 1e-3 for r in runs))  # taut on both sides
    fd_k = (up[OUT_FORCE] - down[OUT_FORCE]) / (2 * h)
    fd_mtu = (up[OUT_LCC] - down[OUT_LCC]) / (2 * h)
    fd_prev = (prev_up[OUT_LCC] - prev_down[OUT_LCC]) / (2 * h)
    # Where a kink (the SEC going slack, the F-V or F-L curve) of any of the step's solves
    # lies inside the difference, the two sides differ: seen in the second differences.
    for f0, f_up, f_down, slope in (
        (out[OUT_FORCE], up[OUT_FORCE], down[OUT_FORCE], fd_k),
        (out[OUT_LCC], up[OUT_LCC], down[OUT_LCC], fd_mtu),
        (out[OUT_LCC], prev_up[OUT_LCC], prev_down[OUT_LCC], fd_prev),
    ):
        assume(abs(f_up - 2.0 * f0 + f_down) < 1e-4 * h * abs(slope) + 1e-12 * abs(f0))
    assert_allclose(out[OUT_STIFFNESS], fd_k, rtol=1e-4, atol=0.5)
    assert_allclose(out[OUT_DLCC_DMTU], fd_mtu, rtol=1e-4, atol=2e-5)
    assert_allclose(out[OUT_DLCC_DPREV], fd_prev, rtol=1e-4, atol=2e-5)


segments = st.lists(st.floats(0.0, 1.0), min_size=2, max_size=8)


@given(
    u_levels=segments,
    amps=st.lists(st.floats(-4e-3, 4e-3), min_size=1, max_size=3),
    freqs=st.lists(st.floats(0.5, 12.0), min_size=3, max_size=3),
    dt=st.floats(1e-4, 2e-3),
    which=st.sampled_from(["fpl", "ecrb", "fpl_curve", "fpl_cc"]),
)
@settings(max_examples=40, deadline=None)
def test_random_trajectories_are_finite_nonnegative_and_balanced(u_levels, amps, freqs, dt, which):
    m = Musculotendon(variant(which))
    t = np.arange(0, 0.4, dt)
    u = np.array(u_levels)[np.minimum((t / 0.4 * len(u_levels)).astype(int), len(u_levels) - 1)]
    L = m.reference_mtu_length() + sum(a * np.sin(2 * np.pi * f * t) for a, f in zip(amps, freqs))
    tr = m.simulate(t, u, L)
    assert np.all(np.isfinite(tr.force)) and np.all(tr.force >= 0)
    assert tr.force.max() <= 1.72 * m.params.max_isometric_force
    total = tr.cc_length + tr.secf_stretch + tr.tendon_length
    assert np.max(np.abs(total - tr.mtu_length)) < 1e-9
    r_cc, r_f, r_t = residuals(tr)
    assert max(r_cc.max(), r_f.max(), r_t.max()) < 1e-6
