"""The three-element Hill musculotendon and its implicit integrator.

Contractile component (CC), fibre series elasticity (SECf) and tendon (SECt) in series
carry one force F:

    L_mtu = L_cc + x_f(F, act) + L_t(F)

State: activation ``a`` and CC length ``L_cc``. Inputs per step: delayed stimulation
``u`` and musculotendon length ``L_mtu`` at the step's end. (The MuJoCo coupling takes
:func:`extrapolated_step_kernel`, second order, built from this step: u at the step's
middle, L_mtu at its start and end.)

The thesis advanced this explicitly (force from SECf stretch -> CC velocity from F-V ->
integrate; fig. 3.3), which its chapter 5 names as a limitation: explicit updates blow
up where the CC's F-V is stiff (fast stretches, activation near zero, force near Ps).
Here each step is **backward Euler in L_cc**: find L such that

    h(L) = F_sec(L_mtu - L, a) - F_cc(a, L, (L - L_cc_prev) / dt) = 0,

the SEC force (SECf and tendon in series) equal to the CC force at the implied CC
velocity. h is continuous and is bracketed by

* L_lo = L_cc_prev - dt * b a Po / a_hill: the CC shortening at its unloaded speed at
  full force-length, where F_cc <= 0 <= F_sec, so h(L_lo) >= 0;
* L_hi = max(L_cc_prev, L_mtu - L_slack): the SEC slack and the CC not shortening, so
  F_sec = 0 <= F_cc and h(L_hi) <= 0.

A Newton iteration warm-started at the previous CC length falls back to bisection
whenever it would leave the bracket, so it always converges.

Force-length argument (``MuscleParameters.force_length_axis``). On the thesis's
**kinematic** axis F-L is read at the muscle length given by the musculotendon length
alone, x = 1.01 + (L_mtu - L_mtu,ref) / Lo, which is fixed over a step. Then h is strictly
decreasing in L wherever it is not flat — F_sec(L_mtu - L) does not increase with L and
F_cc increases with the implied velocity (L - L_cc_prev) / dt — so the root in the bracket
is unique. On the **cc** axis (FL(L_cc / Lo)) the F-L slope enters h as well; on the
descending limb it can make h locally increasing, and the bracketed iteration still
returns a root (the one Newton reaches from the warm start). At zero activation the CC
offers no resistance (Po_eff = 0), the root is the SEC going slack and the force relaxes
to zero; there is no parallel elastic element (the thesis ignored it).

The kernels are compiled with numba; ``step_kernel.py_func`` is the same code in plain
Python (the reference path, used by the tests to check the compiled one).

References:
    Riek, S. (1996), PhD thesis, SFU, chapter 3 §2.3 (simulation routine), fig. 3.3.
"""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np
from numba import njit

from forearm_sim import (
    _numba_cache,  # noqa: F401  (the cache locators, first)
    budget,
)
from forearm_sim.errors import MuscleStateError
from forearm_sim.muscle import curves
from forearm_sim.muscle.activation import DelayLine, activation_step, check_stimulation
from forearm_sim.muscle.parameters import (
    ActivationParameters,
    ForceLengthAxis,
    MuscleParameters,
    activation_preset,
)

# Layout of the packed parameter vector read by the kernels.
PO, LO, HILL_A, HILL_B, SATURATION, KF0, KF1, KFE, L_SLACK, CSA, TENDON, E_LINE = range(12)
FL_W_SHORT, FL_W_LONG, TAU_RISE, TAU_FALL, FL_AXIS, FL_X_REF, L_MTU_REF = range(12, 19)
N_PARAMS = 19
FL_AXIS_KINEMATIC = int(ForceLengthAxis.KINEMATIC)

# Layout of one step's output vector.
OUT_ACT, OUT_LCC, OUT_VCC, OUT_FORCE, OUT_XF, OUT_LT, OUT_ITER, OUT_STATUS = range(8)
OUT_STIFFNESS, OUT_DLCC_DMTU, OUT_DLCC_DPREV = 8, 9, 10
N_OUT = 11

STATUS_OK, STATUS_NONFINITE, STATUS_NO_CONVERGENCE, STATUS_BAD_LENGTH = 0, 1, 2, 3
_STATUS_TEXT = {
    STATUS_NONFINITE: "non-finite input or state",
    STATUS_NO_CONVERGENCE: "force balance did not converge",
    STATUS_BAD_LENGTH: "musculotendon too short for its tendon (no CC length fits)",
}
_MAX_ITER = 100
_FORCE_TOL = 1e-10  # relative to Po
_LENGTH_TOL = 1e-15  # m


def reference_mtu_length(params: MuscleParameters) -> float:
    """Musculotendon length at the reference posture, m.

    ``params.mtu_reference_length`` where it is set (a muscle changed by
    :func:`forearm_sim.muscle.variation.with_changes` keeps its body's geometry); otherwise the
    anchoring (digest: "anchoring"): the length at which the CC is at Lo carrying Po
    (activation 1) — L_cc = Lo, SECf stretched by Po / k_f(1), tendon at its length under
    Po. A model's reference posture (FPL: 0.52 rad of IP flexion; ECRB: the neutral
    wrist) is where the musculotendon has this length; on the kinematic F-L axis the
    muscle length there is ``fl_reference_length`` x Lo.
    """
    if params.mtu_reference_length is not None:
        return float(params.mtu_reference_length)
    po = params.max_isometric_force
    strain = curves.tendon_strain(
        po / params.tendon_csa, int(params.tendon_model), params.tendon_line_modulus
    )
    return (
        params.optimal_fiber_length
        + po / params.secf_stiffness_max
        + params.tendon_slack_length * (1.0 + strain)
    )


def pack(params: MuscleParameters, activation: ActivationParameters) -> np.ndarray:
    """Packs parameters into the float vector the compiled kernels read, shape (N_PARAMS,)."""
    p = np.empty(N_PARAMS)
    p[PO] = params.max_isometric_force
    p[LO] = params.optimal_fiber_length
    p[HILL_A] = params.hill_a
    p[HILL_B] = params.hill_b
    p[SATURATION] = params.eccentric_saturation
    p[KF0] = params.secf_stiffness_passive
    p[KF1] = params.secf_stiffness_gain
    p[KFE] = params.secf_activation_exponent
    p[L_SLACK] = params.tendon_slack_length
    p[CSA] = params.tendon_csa
    p[TENDON] = int(params.tendon_model)
    p[E_LINE] = params.tendon_line_modulus
    p[FL_W_SHORT] = params.fl_width_short
    p[FL_W_LONG] = params.fl_width_long
    p[TAU_RISE] = activation.tau_rise
    p[TAU_FALL] = activation.tau_fall
    p[FL_AXIS] = int(params.force_length_axis)
    p[FL_X_REF] = params.fl_reference_length
    p[L_MTU_REF] = reference_mtu_length(params)
    return p


@njit(cache=True)
def fl_argument(length, l_mtu, p):
    """Where F-L is read, x = L / Lo, dx/dL_cc and dx/dL_mtu.

    Kinematic axis: the muscle length from the musculotendon length alone,
    x = x_ref + (L_mtu - L_mtu,ref) / Lo, fixed over a step (dx/dL_cc = 0). CC axis:
    x = L_cc / Lo.
    """
    if p[FL_AXIS] == FL_AXIS_KINEMATIC:
        return p[FL_X_REF] + (l_mtu - p[L_MTU_REF]) / p[LO], 0.0, 1.0 / p[LO]
    return length / p[LO], 1.0 / p[LO], 0.0


@njit(cache=True)
def _fl_positions(cc, mtu, p, out):
    for i in range(cc.shape[0]):
        out[i] = fl_argument(cc[i], mtu[i], p)[0]


@njit(cache=True)
def force_length_factor(length, l_mtu, p):
    """FL at a CC length and musculotendon length, on the muscle's F-L axis."""
    x = fl_argument(length, l_mtu, p)[0]
    return curves.force_length(x, p[FL_W_SHORT], p[FL_W_LONG])[0]


@njit(cache=True)
def series_force(x, kf, p):
    """Force of SECf and tendon in series at total series length ``x`` = L_mtu - L_cc.

    Returns:
        (F, dF/dx, x_f, L_t): force N, series stiffness N/m, SECf stretch m, tendon
        length m. A slack series (x <= L_slack) carries no force; its tendon length is x.
    """
    lts, csa, model, e_line = p[L_SLACK], p[CSA], int(p[TENDON]), p[E_LINE]
    if x <= lts:
        return 0.0, 0.0, 0.0, x
    if model == 0:
        compliance = 1.0 / kf + lts / (csa * e_line)
        f = (x - lts) / compliance
        strain = curves.tendon_strain(f / csa, model, e_line)
        return f, 1.0 / compliance, f / kf, lts * (1.0 + strain)
    # Curve tendon: solve A sigma(e) / kf + lts (1 + e) = x for the tendon strain e.
    lo, hi = 0.0, (x - lts) / lts
    e = hi
    sig, dsig = curves.tendon_stress(e, model, e_line)
    for _ in range(_MAX_ITER):
        g = csa * sig / kf + lts * (1.0 + e) - x
        dg = csa * dsig / kf + lts
        if g > 0.0:
            hi = e
        else:
            lo = e
        e_new = e - g / dg
        if not (lo < e_new < hi):
            e_new = 0.5 * (lo + hi)
        if abs(e_new - e) <= 1e-16:
            e = e_new
            break
        e = e_new
        sig, dsig = curves.tendon_stress(e, model, e_line)
    sig, dsig = curves.tendon_stress(e, model, e_line)
    f = csa * sig
    if dsig > 0.0:
        k = 1.0 / (1.0 / kf + lts / (csa * dsig))
    else:
        k = 0.0
    strain = curves.tendon_strain(sig, model, e_line)
    return f, k, f / kf, lts * (1.0 + strain)


@njit(cache=True)
def force_kernel(p, a, l_cc, l_mtu):
    """Series force at a state (activation, CC length m) and musculotendon length m, N."""
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    return series_force(l_mtu - l_cc, kf, p)[0]


# Columns of :func:`elements_kernel`'s output.
EL_FORCE, EL_SECF_STRETCH, EL_TENDON_LENGTH, EL_TENDON_STRAIN = range(4)
N_ELEMENTS = 4


@njit(cache=True)
def elements_kernel(p, a, l_cc, l_mtu, out):
    """What the elements carry at states given as arrays of shape (n,): ``out`` (n, 4) gets
    force N, SECf stretch m, tendon length m and tendon strain (``EL_*`` columns).

    A state of activation 0 and CC length 0 is one a reset zeroed and the muscle has not
    stepped since: no force, the whole musculotendon counted as tendon.
    """
    for i in range(a.shape[0]):
        if a[i] == 0.0 and l_cc[i] == 0.0:
            f, xf, lt = 0.0, 0.0, l_mtu[i]
        else:
            kf = curves.secf_stiffness(a[i], p[KF0], p[KF1], p[KFE])
            f, _, xf, lt = series_force(l_mtu[i] - l_cc[i], kf, p)
        out[i, EL_FORCE] = f
        out[i, EL_SECF_STRETCH] = xf
        out[i, EL_TENDON_LENGTH] = lt
        out[i, EL_TENDON_STRAIN] = lt / p[L_SLACK] - 1.0


@njit(cache=True)
def _balance(length, activation, l_prev, l_mtu, dt, kf, p):
    """h(L) of the module docstring and its partial derivatives with respect to L, L_mtu
    and L_cc_prev (``activation`` over the step; not Hill's a, which is ``p[HILL_A]``)."""
    f_sec, k_sec, _, _ = series_force(l_mtu - length, kf, p)
    x, dx, dx_dmtu = fl_argument(length, l_mtu, p)
    fl, dfl = curves.force_length(x, p[FL_W_SHORT], p[FL_W_LONG])
    po_eff = activation * fl * p[PO]
    f_cc, df_dv, df_dpo = curves.force_velocity(
        (length - l_prev) / dt, po_eff, p[HILL_A], p[HILL_B], p[SATURATION]
    )
    df_dfl = df_dpo * activation * p[PO] * dfl
    dh = -k_sec - df_dv / dt - df_dfl * dx
    return f_sec - f_cc, dh, k_sec - df_dfl * dx_dmtu, df_dv / dt


@njit(cache=True)
def _next_iterate(x, h, dh, lo, hi, dx_old):
    """Safeguarded Newton update (as Numerical Recipes' rtsafe) on a decreasing h.

    Takes the Newton step unless it leaves the bracket [lo, hi] or would not halve the
    previous step, in which case it bisects: convergence is guaranteed and quadratic
    near the root. Returns (next x, step taken).
    """
    if dh < 0.0:
        new = x - h / dh
        if lo < new < hi and abs(2.0 * h) <= abs(dx_old * dh):
            return new, new - x
    new = 0.5 * (lo + hi)
    return new, new - x


@njit(cache=True)
def step_kernel(p, a_prev, l_prev, u, l_mtu, dt, out):
    """Advances the musculotendon by one implicit step.

    Args:
        p: Packed parameters, shape (N_PARAMS,) (see :func:`pack`).
        a_prev: Activation at the step's start.
        l_prev: CC length at the step's start, m.
        u: Delayed stimulation over the step, in [0, 1].
        l_mtu: Musculotendon length at the step's end, m.
        dt: Step, s (> 0).
        out: Output vector, shape (N_OUT,), written with activation, CC length, CC
            velocity, force, SECf stretch, tendon length, iterations, status, the step's
            stiffness dF/dL_mtu (N/m), dL_cc/dL_mtu and dL_cc/dL_cc_prev (see
            :func:`_sensitivities`).
    """
    _step_from(p, a_prev, l_prev, u, l_mtu, dt, l_prev, out)


@njit(cache=True)
def _step_from(p, a_prev, l_prev, u, l_mtu, dt, guess, out):
    """:func:`step_kernel` with the Newton iteration started at ``guess`` (clamped into the
    bracket) instead of ``l_prev``: the same root to the solve's tolerance."""
    if not (
        math.isfinite(a_prev)
        and math.isfinite(l_prev)
        and math.isfinite(u)
        and math.isfinite(l_mtu)
        and math.isfinite(dt)
        and dt > 0.0
    ):
        out[OUT_STATUS] = STATUS_NONFINITE
        return
    a = activation_step(a_prev, u, dt, p[TAU_RISE], p[TAU_FALL])
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    lo = l_prev - dt * p[HILL_B] * a * p[PO] / p[HILL_A]
    hi = max(l_prev, l_mtu - p[L_SLACK])
    length = min(max(guess, lo), hi)
    ftol = _FORCE_TOL * p[PO]
    status = STATUS_NO_CONVERGENCE
    dx = hi - lo
    it = 0
    dh = dh_dmtu = dh_dprev = 0.0
    while it < _MAX_ITER:
        it += 1
        h, dh, dh_dmtu, dh_dprev = _balance(length, a, l_prev, l_mtu, dt, kf, p)
        if h > 0.0:
            lo = length
        else:
            hi = length
        if abs(h) <= ftol or hi - lo <= _LENGTH_TOL:
            status = STATUS_OK
            break
        length, dx = _next_iterate(length, h, dh, lo, hi, dx)
    if length <= 0.0:
        status = STATUS_BAD_LENGTH
    f, k_sec, xf, lt = series_force(l_mtu - length, kf, p)
    d_mtu, d_prev = _sensitivities(dh, dh_dmtu, dh_dprev)
    out[OUT_ACT] = a
    out[OUT_LCC] = length
    out[OUT_VCC] = (length - l_prev) / dt
    out[OUT_FORCE] = f
    out[OUT_XF] = xf
    out[OUT_LT] = lt
    out[OUT_ITER] = it
    out[OUT_STATUS] = status if math.isfinite(f) else STATUS_NONFINITE
    out[OUT_STIFFNESS] = k_sec * (1.0 - d_mtu)
    out[OUT_DLCC_DMTU] = d_mtu
    out[OUT_DLCC_DPREV] = d_prev


@njit(cache=True)
def _sensitivities(dh, dh_dmtu, dh_dprev):
    """dL_cc/dL_mtu and dL_cc/dL_cc_prev of a step's root, from the partials of h there
    (implicit function theorem). Where h is flat or increasing in L (zero activation and
    a slack SEC; the descending limb on the cc axis) the root does not move smoothly:
    (0, 0), which counts the whole SEC stiffness in the step's stiffness."""
    if dh < 0.0:
        return -dh_dmtu / dh, -dh_dprev / dh
    return 0.0, 0.0


@njit(cache=True)
def extrapolated_step_kernel(p, a_prev, l_prev, u, l_start, l_end, dt, out):
    """One second-order step: backward Euler extrapolated (Richardson).

    Two backward-Euler steps of dt/2 (the musculotendon length through the midpoint
    (l_start + l_end) / 2) and one of dt give CC lengths L2 and L1; the step ends at
    2 L2 - L1, whose error is O(dt^3) per step where backward Euler's is O(dt^2). For
    the stiff modes of the CC (the SEC against the F-V damping, fast at low activation)
    it stays L-stable: the amplification of y' = z y / dt is 2 / (1 - z/2)^2 - 1 / (1 - z),
    below 1 in magnitude for every z < 0 and zero as z -> -inf. Activation is exact over
    the step for the held ``u`` (as in :func:`step_kernel`); ``u`` is the stimulation at
    the step's middle for a second-order result when it varies.

    Args:
        l_start, l_end: Musculotendon length at the step's start and end, m; the other
            arguments and ``out`` as for :func:`step_kernel`. ``out[OUT_STIFFNESS]`` is
            dF/dl_end of this step (the chain through both half steps), the iterations
            are those of the three solves.
    """
    half = np.empty(N_OUT)
    full = np.empty(N_OUT)
    # Warm starts: each solve from where the one before points (the iterations per
    # step fell from 16.7 to 10.6 on a moving, varying contraction at 0.5 ms; same roots).
    l_mid = 0.5 * (l_start + l_end)
    _step_from(p, a_prev, l_prev, u, l_mid, 0.5 * dt, l_prev + (l_mid - l_start), half)
    if half[OUT_STATUS] != STATUS_OK:
        out[OUT_STATUS] = half[OUT_STATUS]
        return
    l_half = half[OUT_LCC]
    _step_from(p, half[OUT_ACT], l_half, u, l_end, 0.5 * dt, 2.0 * l_half - l_prev, out)
    if out[OUT_STATUS] != STATUS_OK:
        return
    _step_from(p, a_prev, l_prev, u, l_end, dt, out[OUT_LCC], full)
    if full[OUT_STATUS] != STATUS_OK:
        out[OUT_STATUS] = full[OUT_STATUS]
        return
    a = out[OUT_ACT]
    length = 2.0 * out[OUT_LCC] - full[OUT_LCC]
    # dL/dl_end: the second half step directly and through the midpoint length of the
    # first (dl_mid/dl_end = 1/2), twice, less the full step.
    d_end = (
        2.0 * (out[OUT_DLCC_DMTU] + out[OUT_DLCC_DPREV] * 0.5 * half[OUT_DLCC_DMTU])
        - full[OUT_DLCC_DMTU]
    )
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    f, k_sec, xf, lt = series_force(l_end - length, kf, p)
    out[OUT_LCC] = length
    out[OUT_VCC] = (length - l_prev) / dt
    out[OUT_FORCE] = f
    out[OUT_XF] = xf
    out[OUT_LT] = lt
    out[OUT_ITER] += half[OUT_ITER] + full[OUT_ITER]
    out[OUT_STIFFNESS] = k_sec * (1.0 - d_end)
    out[OUT_DLCC_DMTU] = d_end
    out[OUT_DLCC_DPREV] = 2.0 * out[OUT_DLCC_DPREV] * half[OUT_DLCC_DPREV] - full[OUT_DLCC_DPREV]
    if not length > 0.0:
        out[OUT_STATUS] = STATUS_BAD_LENGTH
    elif not math.isfinite(f):
        out[OUT_STATUS] = STATUS_NONFINITE


@njit(cache=True)
def equilibrium_kernel(p, l_mtu, a):
    """Isometric equilibrium CC length at (L_mtu, act): F_sec = act FL Po.

    Bracketed on (0, L_mtu - L_slack]: at the lower end the SEC force exceeds any CC
    force, at the upper end the SEC is slack. Returns (L_cc, status).
    """
    hi = l_mtu - p[L_SLACK]
    if not (math.isfinite(l_mtu) and math.isfinite(a)):
        return math.nan, STATUS_NONFINITE
    if hi <= 0.0:
        return math.nan, STATUS_BAD_LENGTH
    kf = curves.secf_stiffness(a, p[KF0], p[KF1], p[KFE])
    lo = 0.0
    length = min(p[LO], 0.5 * hi) if a > 0.0 else hi
    step = hi - lo
    for _ in range(200):
        f_sec, k_sec, _, _ = series_force(l_mtu - length, kf, p)
        x, dx, _ = fl_argument(length, l_mtu, p)
        fl, dfl = curves.force_length(x, p[FL_W_SHORT], p[FL_W_LONG])
        h = f_sec - a * fl * p[PO]
        if h > 0.0:
            lo = length
        else:
            hi = length
        if abs(h) <= _FORCE_TOL * p[PO] or hi - lo <= _LENGTH_TOL:
            return length, STATUS_OK
        dh = -k_sec - a * p[PO] * dfl * dx
        length, step = _next_iterate(length, h, dh, lo, hi, step)
    return length, STATUS_NO_CONVERGENCE


@njit(cache=True, nogil=True)  # whole trajectories: threads may run them side by side
def simulate_kernel(p, time, u, l_mtu, a0, l0, out):
    """Runs :func:`step_kernel` over a trajectory; ``out`` has shape (n, N_OUT).

    Row 0 holds the initial state. Stops at the first failing step (its status is set).
    """
    n = time.shape[0]
    out[0, OUT_ACT] = a0
    out[0, OUT_LCC] = l0
    out[0, OUT_VCC] = 0.0
    kf = curves.secf_stiffness(a0, p[KF0], p[KF1], p[KFE])
    f, _, xf, lt = series_force(l_mtu[0] - l0, kf, p)
    out[0, OUT_FORCE] = f
    out[0, OUT_XF] = xf
    out[0, OUT_LT] = lt
    out[0, OUT_ITER] = 0
    out[0, OUT_STATUS] = STATUS_OK
    for i in range(1, n):
        step_kernel(
            p,
            out[i - 1, OUT_ACT],
            out[i - 1, OUT_LCC],
            u[i],
            l_mtu[i],
            time[i] - time[i - 1],
            out[i],
        )
        if out[i, OUT_STATUS] != STATUS_OK:
            return i
    return n


# --- Python API -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class StepOutput:
    """What one implicit step (:meth:`Musculotendon.step`) ends with, SI units.

    Attributes:
        activation: Active state at the step's end.
        cc_length: CC length, m.
        cc_velocity: CC velocity over the step, m/s (lengthening > 0).
        force: Musculotendon force, N.
        secf_stretch: SECf stretch, m.
        tendon_length: m.
        iterations: Newton iterations the force balance took.
    """

    activation: float
    cc_length: float
    cc_velocity: float
    force: float
    secf_stretch: float
    tendon_length: float
    iterations: int

    @classmethod
    def of(cls, out: np.ndarray) -> StepOutput:
        """From the kernel's output vector (``OUT_*`` indices)."""
        return cls(
            float(out[OUT_ACT]),
            float(out[OUT_LCC]),
            float(out[OUT_VCC]),
            float(out[OUT_FORCE]),
            float(out[OUT_XF]),
            float(out[OUT_LT]),
            int(out[OUT_ITER]),
        )


@dataclasses.dataclass(frozen=True)
class MuscleState:
    """State of a musculotendon.

    Attributes:
        activation: Active state a, in [0, 1].
        cc_length: Contractile component length, m.
    """

    activation: float
    cc_length: float


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """What the muscle went through, one row per sample. All arrays have shape (n,).

    Attributes:
        time: s.
        stimulation: Stimulation u as given (before the delay).
        activation: Active state a.
        force: Musculotendon force F (the same through CC, SECf and tendon), N.
        cc_length: CC length, m.
        cc_velocity: CC lengthening velocity (shortening negative), m/s.
        secf_stretch: SECf stretch x_f, m.
        tendon_length: Tendon length, m (below slack when the tendon is slack).
        mtu_length: Musculotendon length, m.
        iterations: Newton/bisection iterations of each step.
        params: The muscle's parameters.
    """

    time: np.ndarray
    stimulation: np.ndarray
    activation: np.ndarray
    force: np.ndarray
    cc_length: np.ndarray
    cc_velocity: np.ndarray
    secf_stretch: np.ndarray
    tendon_length: np.ndarray
    mtu_length: np.ndarray
    iterations: np.ndarray
    params: MuscleParameters = dataclasses.field(repr=False)

    @property
    def fiber_length(self) -> np.ndarray:
        """CC + SECf length, m."""
        return self.cc_length + self.secf_stretch

    @property
    def tendon_strain(self) -> np.ndarray:
        """(L_t - L_slack) / L_slack; negative while the tendon is slack."""
        return self.tendon_length / self.params.tendon_slack_length - 1.0

    @property
    def tendon_stress(self) -> np.ndarray:
        """F / tendon CSA, Pa."""
        return self.force / self.params.tendon_csa

    def columns(self) -> dict[str, np.ndarray]:
        """Every series with its SI unit in the name (for CSV output)."""
        return {
            "time_s": self.time,
            "stimulation": self.stimulation,
            "activation": self.activation,
            "force_N": self.force,
            "cc_length_m": self.cc_length,
            "cc_velocity_m_per_s": self.cc_velocity,
            "secf_stretch_m": self.secf_stretch,
            "fiber_length_m": self.fiber_length,
            "tendon_length_m": self.tendon_length,
            "tendon_strain": self.tendon_strain,
            "tendon_stress_Pa": self.tendon_stress,
            "mtu_length_m": self.mtu_length,
        }


def _state_error(status, *, where, a, l_cc, u, l_mtu, dt):
    text = _STATUS_TEXT.get(int(status), f"status {status}")
    return MuscleStateError(
        f"muscle step failed ({text}) at {where}: activation={float(a)!r}, "
        f"cc_length={float(l_cc)!r} m, stimulation={float(u)!r}, mtu_length={float(l_mtu)!r} m, "
        f"dt={float(dt)!r} s"
    )


TANGENT_STRAIN_STEP = 1e-12
"""Strain above the loaded one at which :meth:`Musculotendon.series_stiffness` reads the
tendon's tangent (its right-hand slope: 0 N would otherwise read the slack side's 0)."""


class SeriesStiffness(typing.NamedTuple):
    """Stiffness of the series elastic component, N/m."""

    series: float
    """SECf and tendon in series."""
    tendon: float
    fibre: float
    """The SECf (cross-bridge) stiffness at the activation."""


class Musculotendon:
    """A Hill musculotendon: parameters, activation dynamics and the implicit step.

    Args:
        params: Muscle parameters (e.g. :func:`forearm_sim.muscle.parameters.fpl`).
        activation: Activation dynamics or a preset name; default ``"methods"``.

    Attributes:
        delay_line: The electromechanical delay every simulation of this muscle applies
            (:class:`forearm_sim.muscle.activation.DelayLine` of ``activation.delay``).

    Example:
        >>> from forearm_sim.muscle.parameters import fpl
        >>> m = Musculotendon(fpl())
        >>> L = m.reference_mtu_length()  # FPL at 0.52 rad of IP flexion
        >>> round(m.steady_force(L, activation=1.0), 1)  # FL(1.01) Po
        161.1
        >>> round(0.25 / 8.6e-3 / m.steady_force(L, 1.0), 3)  # activation of a 0.25 N m hold
        0.18
    """

    def __init__(
        self, params: MuscleParameters, activation: ActivationParameters | str = "methods"
    ):
        if isinstance(activation, str):
            activation = activation_preset(activation)
        self.params = params
        self.activation = activation
        self.delay_line = DelayLine.of(activation)
        self.packed = pack(params, activation)
        self._out = np.zeros(N_OUT)

    def reference_mtu_length(self) -> float:
        """Musculotendon length of the reference posture, m (:func:`reference_mtu_length`)."""
        return float(self.packed[L_MTU_REF])

    def force_length_factor(self, cc_length: float, mtu_length: float) -> float:
        """FL on the muscle's F-L axis (kinematic: from ``mtu_length``; cc: ``cc_length``)."""
        return float(force_length_factor(float(cc_length), float(mtu_length), self.packed))

    def force_length_position(self, cc_length, mtu_length) -> np.ndarray:
        """L/Lo where F-L is read (kinematic or CC length), at each sample; shape (n,)."""
        cc, mtu = np.broadcast_arrays(np.asarray(cc_length, float), np.asarray(mtu_length, float))
        out = np.empty(cc.size)
        _fl_positions(cc.ravel(), mtu.ravel(), self.packed, out)
        return out

    def steady_force(self, mtu_length: float, activation: float) -> float:
        """Isometric steady-state force at a musculotendon length and activation, N."""
        return self.force(self.equilibrium(mtu_length, activation), mtu_length)

    def equilibrium(self, mtu_length: float, activation: float) -> MuscleState:
        """Static (isometric) equilibrium at a musculotendon length and activation.

        Raises:
            ValueError: If an argument is out of range or no equilibrium exists.
        """
        _check_mtu_length(mtu_length)
        if not (math.isfinite(activation) and 0.0 <= activation <= 1.0):
            raise ValueError(f"activation must be within [0, 1], got {activation!r}")
        length, status = equilibrium_kernel(self.packed, float(mtu_length), float(activation))
        if status != STATUS_OK:
            raise ValueError(
                f"no equilibrium at mtu_length={mtu_length!r} m, activation={activation!r}: "
                f"{_STATUS_TEXT[int(status)]} (tendon slack length "
                f"{self.params.tendon_slack_length!r} m)"
            )
        return MuscleState(float(activation), float(length))

    def force(self, state: MuscleState, mtu_length: float) -> float:
        """Series force at a state and musculotendon length, N."""
        return float(
            force_kernel(self.packed, state.activation, state.cc_length, float(mtu_length))
        )

    def series_stiffness(self, force: float, activation: float) -> SeriesStiffness:
        """Small-signal stiffness of the series elastic component at a force (N) and
        activation: SECf and tendon in series, N/m.

        The tendon's tangent is taken just above the strain that carries ``force``
        (:data:`TANGENT_STRAIN_STEP` higher), so that a slack or unloaded tendon reports
        the stiffness it stretches with, not the zero slope of its slack side.
        """
        p = self.params
        kf = curves.secf_stiffness(
            activation, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
        )
        model = int(p.tendon_model)
        strain = curves.tendon_strain(force / p.tendon_csa, model, p.tendon_line_modulus)
        _, modulus = curves.tendon_stress(
            strain + TANGENT_STRAIN_STEP, model, p.tendon_line_modulus
        )
        kt = modulus * p.tendon_csa / p.tendon_slack_length
        return SeriesStiffness(series=1.0 / (1.0 / kf + 1.0 / kt), tendon=kt, fibre=kf)

    def step(self, state: MuscleState, stimulation: float, mtu_length: float, dt: float):
        """One implicit step. ``stimulation`` is the (already delayed) u over the step.

        Returns:
            (new state, :class:`StepOutput`). The compiled :func:`step_kernel` behind it
            writes the same numbers into a vector (``OUT_*`` indices) for loops that
            must not allocate.

        Raises:
            ValueError: stimulation outside [0, 1], state activation outside [0, 1], CC
                length, ``mtu_length`` or ``dt`` not finite and > 0 (named).
            MuscleStateError: the step cannot be taken (the message holds the state).
        """
        return self._step(state, stimulation, None, mtu_length, dt)

    def extrapolated_step(
        self, state: MuscleState, stimulation: float, start_length: float, end_length: float, dt
    ):
        """One second-order step (:func:`extrapolated_step_kernel`, the MuJoCo coupling's):
        the musculotendon goes from ``start_length`` to ``end_length`` (m) over the step;
        ``stimulation`` is u at the step's middle. Returns and raises as :meth:`step`."""
        _check_mtu_length(start_length, "start_length")
        return self._step(state, stimulation, start_length, end_length, dt)

    def _step(self, state, stimulation, start_length, mtu_length, dt):
        check_stimulation(stimulation)
        _check_state(state)
        _check_mtu_length(mtu_length)
        _check_finite_positive("dt", dt)
        out = np.zeros(N_OUT)
        if start_length is None:
            step_kernel(
                self.packed,
                state.activation,
                state.cc_length,
                float(stimulation),
                float(mtu_length),
                float(dt),
                out,
            )
        else:
            extrapolated_step_kernel(
                self.packed,
                state.activation,
                state.cc_length,
                float(stimulation),
                float(start_length),
                float(mtu_length),
                float(dt),
                out,
            )
        if out[OUT_STATUS] != STATUS_OK:
            raise _state_error(
                out[OUT_STATUS],
                where="step",
                a=state.activation,
                l_cc=state.cc_length,
                u=stimulation,
                l_mtu=mtu_length,
                dt=dt,
            )
        return MuscleState(out[OUT_ACT], out[OUT_LCC]), StepOutput.of(out)

    def simulate(
        self,
        time,
        stimulation,
        mtu_length,
        *,
        initial_state: MuscleState | None = None,
        relaxed_start: bool = False,
    ) -> Trajectory:
        """Integrates the muscle over sampled inputs.

        Args:
            time: Sample times, s, shape (n,), strictly increasing.
            stimulation: u(t) at the samples, shape (n,), in [0, 1]; the
                electromechanical delay is applied here (first sample held before t0).
            mtu_length: Musculotendon length at the samples, m, shape (n,) or a scalar.
            initial_state: State at time[0]; default: the steady state of the first
                delayed stimulation sample u0 at mtu_length[0] (activation u0 — the
                fixed point of the activation dynamics — and the CC in isometric
                equilibrium), so a run has no start-up transient.
            relaxed_start: Start from activation 0 instead (ignored with
                ``initial_state``).

        Returns:
            The trajectory.

        Raises:
            ValueError: Inputs of the wrong shape, non-finite or out of range.
            MuscleStateError: A step failed.
        """
        time = np.ascontiguousarray(time, dtype=float)
        if time.ndim != 1 or time.size < 2:
            raise ValueError(f"time must be 1-D with at least 2 samples, got shape {time.shape}")
        if not np.all(np.isfinite(time)):
            raise ValueError("time must be finite")
        steps = np.diff(time)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise ValueError(f"time must be strictly increasing; time[{i}]={float(time[i])!r} s")
        u = check_stimulation(stimulation)
        if u.shape != time.shape:
            raise ValueError(f"stimulation must have shape {time.shape}, got {u.shape}")
        lmtu = np.broadcast_to(np.asarray(mtu_length, dtype=float), time.shape).copy()
        bad = ~((lmtu > 0) & (lmtu <= MAX_MTU_LENGTH_M))
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"mtu_length must be finite, > 0 and <= {MAX_MTU_LENGTH_M:g} m; "
                f"got {float(lmtu[i])!r} at index {i}"
            )
        u_del = self.delay_line.delayed(time, u)
        if initial_state is None:
            initial_state = self.equilibrium(lmtu[0], 0.0 if relaxed_start else float(u_del[0]))
        _check_state(initial_state, "initial_state")
        budget.check(time.size, N_OUT + 3, what="a muscle simulation")
        out = np.zeros((time.size, N_OUT))
        done = simulate_kernel(
            self.packed, time, u_del, lmtu, initial_state.activation, initial_state.cc_length, out
        )
        if done != time.size:
            i = done
            raise _state_error(
                out[i, OUT_STATUS],
                where=f"t={float(time[i])!r} s (sample {i})",
                a=out[i - 1, OUT_ACT],
                l_cc=out[i - 1, OUT_LCC],
                u=u_del[i],
                l_mtu=lmtu[i],
                dt=time[i] - time[i - 1],
            )
        return Trajectory(
            time=time,
            stimulation=u,
            activation=out[:, OUT_ACT],
            force=out[:, OUT_FORCE],
            cc_length=out[:, OUT_LCC],
            cc_velocity=out[:, OUT_VCC],
            secf_stretch=out[:, OUT_XF],
            tendon_length=out[:, OUT_LT],
            mtu_length=lmtu,
            iterations=out[:, OUT_ITER].astype(int),
            params=self.params,
        )


# Human musculotendons are well under 1 m; beyond this a length is a unit error, and near
# 1e308 the kernel's arithmetic overflows to an infinite CC length with status OK.
MAX_MTU_LENGTH_M = 10.0


def _check_mtu_length(value, name="mtu_length") -> None:
    _check_finite_positive(name, value)
    if value > MAX_MTU_LENGTH_M:
        raise ValueError(f"{name} must be at most {MAX_MTU_LENGTH_M:g} m, got {value!r}")


def _check_state(state: MuscleState, name: str = "state") -> None:
    """Activation in [0, 1] and a finite CC length > 0, named in the message: the kernels
    would otherwise return a force above Po or a length of inf with status OK."""
    a, l_cc = state.activation, state.cc_length
    if not (isinstance(a, (int, float, np.floating)) and 0.0 <= a <= 1.0):
        raise ValueError(f"{name}.activation must be within [0, 1], got {a!r}")
    _check_finite_positive(f"{name}.cc_length", l_cc)


def _check_finite_positive(name, value):
    if not (isinstance(value, (int, float, np.floating)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
