"""Estimation: a subject's FPL from the chapter-2 experiments (thesis ch.2 §2.2-2.4, §3.2-3.5).

From a session (:mod:`forearm_sim.io.session`) of MVCs, quick releases and quick stretches
on the thumb IP joint, with the moment arm r (constant, MRI), this estimates:

* **Force-length and Po** (MVC at several IP angles, fig. 2.1): the plateau torque of each
  MVC over r is the force at that angle; the muscle length is read on the kinematic axis,
  L/Lo = fl_reference_length - r (theta - theta_ref) / Lo (excursion E = r theta, the
  thesis's resting length at theta_ref = 0.52 rad). Fitted by least squares:
  F = Po FL(L/Lo) with the project's asymmetric Gaussian FL, which gives Po, both limbs'
  widths and the peak angle (the peak is where L = Lo, so the peak angle sets
  ``fl_reference_length``). The thesis's 4th-order polynomial is fitted for its figure.
* **SECf law** (quick stretches, figs. 2.6, 2.9): static stiffness kT = dtorque / dangle
  / r^2 between the hold and a window 1-3 ms after the ramp (after the phalanx's
  transient, before reflexes); the tendon removed as springs in series,
  kf = kt kT / (kt - kT), with the tendon's stiffness at the hold force from its stated
  law (the thesis took it from Rack & Ross; it is not identified here). The hold's
  activation is its force over Po FL at its angle (the thesis's "0.25 N m = 0.18
  activation"). k_f(act) = kp + kg act^e is fitted to each hold's mean kf.
  *Bias and its correction*: under the stretch the CC yields (the eccentric F-V branch),
  so kT is below the springs' stiffness; the raw figure is 61-79 % of the law in the
  round trips (docs/estimation.md). The correction is by simulation: the protocol is
  simulated on the estimated muscle (F-V from the quick releases; muscle alone, the length
  imposed as r times the ideal ramp, read in the same window), the ratio recovered/law of
  each condition divides the measured hold means, the law is refitted, and this repeats
  until it changes by less than 0.1 %. Both the raw and the corrected figures are reported.
* **Passive SECf stiffness kp** (relaxed stretches): identified only if the relaxed
  stretches measure a stiffness above their noise and :data:`PASSIVE_DETECTION`;
  otherwise kept from the base muscle and said so (the model has no parallel elastic
  element, so a virtual subject's relaxed muscle measures none).
* **Hill's a and b, and Ps** (quick releases, fig. 2.3): the force at the CC's peak
  velocity. The CC is fastest at the force's trough after a release (its crest after an
  eccentric step), where dF/dt = 0: there the SEC's velocity (1/kt + 1/kf) dF/dt, which
  the thesis "estimated from the stiffness and displacement-time profile ... and
  subtracted", vanishes, and the joint's shortening velocity r omega is the CC's. The
  trough is the vertex of a parabola through 20 ms of force (:func:`release_points`),
  read while the muscle is loaded and the thumb within the MVCs' angles or
  :data:`FL_EXTRAPOLATION_DEG` beyond. With the hold's activation and FL at the trough's
  angle, Po_eff = act FL Po; one a, one b (and Ps / Po from the eccentric steps) for all
  activations are fitted by least squares on force, through the model's own F-V law
  (:func:`forearm_sim.muscle.curves.force_velocity`). Measured bias: a and b 2.8-2.9 %
  low on a noise-free session (reported, not corrected).

Uncertainty: 95 % intervals by bootstrap over the trials of each protocol (the other
protocols' estimates held; the stiffness bias ratios held at the point estimate's).
What the protocols cannot identify (activation time constants, delay, Lo, the tendon) is
kept from the base muscle with its own provenance; an estimate the data cannot support
(too few trials or angles, one activation level for a and b) raises
:class:`EstimationError` naming the protocol and what is missing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
from scipy import optimize, signal

from forearm_sim import registry, thesis
from forearm_sim.errors import ParameterError
from forearm_sim.experiments.stiffness import recovered_fibre_stiffness
from forearm_sim.io.session import Protocol, Session, Trial, implausible_allowed
from forearm_sim.muscle import curves, plausibility
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import MuscleParameters, Note, Provenance


class EstimationError(ValueError):
    """The session cannot identify an estimate, or a fit did not converge."""


# The thesis's minima (ch.2 §2.2-2.4) and what a fit needs.
MIN_MVC_ANGLES = 5  # 4 parameters (Po, two widths, peak angle); the thesis used 11
MIN_MVC_SPAN_DEG = 20.0  # both limbs of F-L need angles well apart; the thesis spanned 60
MIN_CONCENTRIC_PER_LEVEL = 5  # "at least 5 torque steps ... at each initial level"
MIN_ECCENTRIC = 3  # "and 3 for eccentric contractions"
MIN_LEVELS_FOR_HILL = 2  # one activation level cannot separate a from b
MIN_HOLDS_FOR_EXPONENT = 3
MVC_WINDOW_S = 0.2  # the MVC plateau: the 0.2 s of highest mean torque
STATIC_WINDOW_S = (0.001, 0.003)  # after the ramp's end (experiments.mujoco_runs)
BEFORE_S = 0.02  # the hold: the 20 ms before the ramp or the step
RELEASE_SETTLE_S = 0.005  # the F-V window starts this long after the torque step
VERTEX_HALF_WINDOW_S = 0.01  # s: the parabola through the force's trough spans 20 ms
# s: the Savitzky-Golay window (21 samples at 2 kHz, cubic) that smooths force and velocity
SAVGOL_WINDOW_S = 0.0105
# A relaxed stretch's stiffness below this is not told from the apparatus: the virtual
# subject's relaxed muscle carries no force, yet its stretches read about 0.13 N/mm (the
# servo's and phalanx's transient in the static window). 0.5 N/mm is 18 % of the thesis's
# passive 2.79 N/mm.
PASSIVE_DETECTION = 0.5e3  # N/m
# F-V points are read up to this far beyond the MVCs' angles, on the fitted F-L curve
# extrapolated: a quick release's SEC recoil alone turns the phalanx 20-45 deg (the force
# drop over the series stiffness, over r), so releases from the thesis's 30 and 40 deg
# reach their force trough past the 60 deg the thesis's MVCs covered.
FL_EXTRAPOLATION_DEG = 20.0
MIN_LOAD_FRACTION = 0.1  # of the hold force: below it the tendon may be slack (see release_points)
MAX_HOLD_ACTIVATION = 1.05  # a hold above the fitted MVC torque by more is refused
# The maximal force (MVC torque / r) plausible for a human FPL: its PCSA is 2-4 cm^2
# (the thesis's MRI: 3.14) at a specific tension of 15-60 N/cm^2 (the thesis's: 51.4), so
# 30-240 N; 600 N leaves room for a strong hand. The thesis's subject: 161.3 N. A moment
# arm 10 times off (0.86 or 86 mm for 8.6) lands outside (1612 or 16 N).
PLAUSIBLE_PO_N = (30.0, 600.0)
REASONS_SHOWN = 5  # a refusal names this many trials' reasons, then counts the rest
BOOTSTRAP = 200
CORRECTION_ITERATIONS = 20  # the round trips converge in 5-7
CORRECTION_TOLERANCE = 1e-3


@dataclasses.dataclass(frozen=True)
class Entry:
    """One estimated quantity (``estimate.json``'s rows)."""

    name: str
    value: float | None
    unit: str
    ci_low: float | None
    ci_high: float | None
    method: str
    n_trials: int
    raw: float | None = None
    thesis: float | None = None

    def to_json(self) -> dict:
        return {
            k: v
            for k, v in dataclasses.asdict(self).items()
            if k not in ("raw", "thesis") or v is not None
        }


@dataclasses.dataclass(frozen=True)
class Result:
    """What :func:`estimate` finds.

    Attributes:
        params: The subject's muscle: estimated fields with provenance ``estimated``, the
            rest from the base muscle.
        entries: One :class:`Entry` per estimate.
        points: The data behind each fit, for the figures: ``mvc``, ``stiffness``,
            ``secf``, ``release`` (dicts of arrays).
        notes: What could not be identified and why.
        diagnostics: One :class:`Diagnosis` per trial of the session, in its order.
    """

    params: MuscleParameters
    entries: tuple[Entry, ...]
    points: dict
    notes: tuple[str, ...]
    diagnostics: tuple[Diagnosis, ...] = ()


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    """What one trial gave the estimate (``diagnostics.csv``'s rows).

    Attributes:
        trial: Its name.
        protocol: Its protocol.
        used: Whether it gave a data point.
        reason: The point it gave, or why it gave none.
    """

    trial: str
    protocol: Protocol
    used: bool
    reason: str


# --- The pieces of the model the fits use (one law each, from curves) -------------------


def _fl(x, ws, wl) -> np.ndarray:
    return np.array([curves.force_length(float(v), ws, wl)[0] for v in np.atleast_1d(x)])


def kinematic_length(theta, *, r, lo, theta_ref, fl_ref):
    """L/Lo on the kinematic axis at IP flexion ``theta``, rad (flexion shortens FPL by
    r per radian: the excursion E = r theta; L/Lo = ``fl_ref`` at ``theta_ref``)."""
    return fl_ref - r * (np.asarray(theta) - theta_ref) / lo


def fl_reference_from_peak(peak, *, r, lo, theta_ref):
    """``fl_reference_length`` whose force-length peak (L = Lo) is at IP angle ``peak``."""
    return 1.0 + r * (peak - theta_ref) / lo


def activation_levels(act, *, tolerance: float = 0.1) -> np.ndarray:
    """Each point's effort level: activations within ``tolerance`` (relative) of a level's
    lowest are one level (a subject's effort varies a little between trials and angles).
    Returns each point's level, the mean activation of its cluster, shape (n,)."""
    act = np.asarray(act, dtype=float)
    order = np.argsort(act)
    labels = np.empty(act.size, dtype=int)
    level, start = -1, -math.inf
    for i in order:
        if act[i] > start * (1.0 + tolerance) + 0.01:
            level, start = level + 1, act[i]
        labels[i] = level
    means = np.array([act[labels == k].mean() for k in range(level + 1)])
    return means[labels]


def _windowed_mean(t, y, start, end):
    sel = (t >= start) & (t <= end)
    if not sel.any():
        return math.nan
    return float(np.mean(y[sel]))


def _check_bounds(fit, names, protocol: str) -> None:
    """A least-squares fit that ends on a bound has not found the data's value there."""
    on = np.flatnonzero(fit.active_mask != 0)
    if on.size:
        which = ", ".join(f"{names[i]} = {fit.x[i]:.4g}" for i in on)
        raise EstimationError(
            f"protocol {protocol}: the fit ends on its bound ({which}): the data do not "
            "determine it"
        )


# --- MVC: force-length and Po --------------------------------------------------------------


def mvc_points(trials: Sequence[Trial], r: float) -> dict:
    """Each MVC's plateau: the highest 0.2 s mean torque, its angle and force (= torque / r)."""
    angle, torque = [], []
    for tr in trials:
        dt = float(np.median(np.diff(tr.time)))
        n = max(1, int(round(MVC_WINDOW_S / dt)))
        if tr.time.size < n:
            raise EstimationError(
                f"mvc trial {tr.name!r} ({tr.path.name}): shorter than the "
                f"{MVC_WINDOW_S:g} s plateau window"
            )
        means = np.convolve(tr.torque, np.ones(n) / n, mode="valid")
        k = int(np.argmax(means))
        torque.append(float(means[k]))
        angle.append(float(np.median(tr.angle[k : k + n])))
    angle, torque = np.array(angle), np.array(torque)
    return {"angle_rad": angle, "torque_Nm": torque, "force_N": torque / r}


def fit_force_length(points: dict, base: MuscleParameters, *, r: float, theta_ref: float):
    """Po, peak angle and both widths from MVC points. Returns (po, theta_peak, ws, wl)."""
    angle, force = points["angle_rad"], points["force_N"]
    distinct = np.unique(np.round(np.degrees(angle), 1))
    if distinct.size < MIN_MVC_ANGLES:
        raise EstimationError(
            f"protocol mvc: {distinct.size} distinct IP angles; the force-length fit needs at "
            f"least {MIN_MVC_ANGLES} (the thesis used 11, 0-60 deg)"
        )
    span = math.degrees(float(np.ptp(angle)))
    if span < MIN_MVC_SPAN_DEG:
        raise EstimationError(
            f"protocol mvc: the MVCs span {span:.3g} deg of IP angle; force-length needs at "
            f"least {MIN_MVC_SPAN_DEG:g} deg (the thesis: 0-60 deg; are the angles in radians?)"
        )
    k = int(np.argmax(force))
    if angle[k] in (angle.min(), angle.max()):
        raise EstimationError(
            "protocol mvc: the largest torque is at the first or last angle tested "
            f"({math.degrees(angle[k]):.1f} deg): the peak of force-length is not bracketed; "
            "add MVCs on its other side"
        )
    lo = base.optimal_fiber_length

    def model(p, theta):
        po, peak, ws, wl = p
        fl_ref = fl_reference_from_peak(peak, r=r, lo=lo, theta_ref=theta_ref)
        return po * _fl(
            kinematic_length(theta, r=r, lo=lo, theta_ref=theta_ref, fl_ref=fl_ref), ws, wl
        )

    p0 = (float(force.max()), float(angle[k]), base.fl_width_short, base.fl_width_long)
    fit = optimize.least_squares(
        lambda p: (model(p, angle) - force) / p0[0],
        p0,
        bounds=([1e-6, angle.min() - 0.5, 0.02, 0.02], [np.inf, angle.max() + 0.5, 5.0, 5.0]),
        x_scale=[p0[0], 0.1, 0.1, 0.1],
    )
    if not fit.success:
        raise EstimationError(
            f"protocol mvc: the force-length fit did not converge ({fit.message})"
        )
    _check_bounds(fit, ("Po", "peak angle", "fl_width_short", "fl_width_long"), "mvc")
    return tuple(float(v) for v in fit.x)


# --- Quick stretches: series stiffness and the SECf law ------------------------------------


def stretch_points(trials: Sequence[Trial], r: float, tendon: Callable[[float], float]) -> dict:
    """Static stiffness of each stretch (hold -> 1-3 ms after the ramp) and the fibre's
    stiffness with the tendon removed. ``tendon(F)`` is the tendon's stiffness, N/m."""
    rows = {k: [] for k in ("hold", "force", "amp", "kT", "kf", "relaxed", "direction", "angle")}
    for tr in trials:
        t = tr.time
        start = tr.onset
        end = tr.onset + tr.duration
        tau0 = _windowed_mean(t, tr.torque, start - BEFORE_S, start)
        th0 = _windowed_mean(t, tr.angle, start - BEFORE_S, start)
        tau1 = _windowed_mean(t, tr.torque, end + STATIC_WINDOW_S[0], end + STATIC_WINDOW_S[1])
        th1 = _windowed_mean(t, tr.angle, end + STATIC_WINDOW_S[0], end + STATIC_WINDOW_S[1])
        if not all(math.isfinite(v) for v in (tau0, th0, tau1, th1)):
            raise EstimationError(
                f"quick-stretch trial {tr.name!r} ({tr.path.name}): the file does not cover the "
                f"hold ({BEFORE_S * 1e3:g} ms before onset_s) and the static window "
                f"({STATIC_WINDOW_S[0] * 1e3:g}-{STATIC_WINDOW_S[1] * 1e3:g} ms after the ramp)"
            )
        if th1 == th0:  # movement_onset agrees with onset_s, so this is a ramp of no size
            raise EstimationError(
                f"quick-stretch trial {tr.name!r} ({tr.path.name}): the angle is the same in "
                "the hold and the static window: the ramp did not move the joint"
            )
        k_total = abs((tau1 - tau0) / (th1 - th0)) / r**2  # N/m
        force = max(tau0 / r, 0.0)
        kt = tendon(force)
        kf = recovered_fibre_stiffness(k_total, kt) if k_total < kt else math.inf
        rows["hold"].append(math.nan if tr.relaxed else tr.hold_torque)
        rows["force"].append(force)
        rows["amp"].append(round(math.degrees(tr.amplitude), 6))
        rows["kT"].append(k_total)
        rows["kf"].append(kf)
        rows["relaxed"].append(tr.relaxed)
        rows["direction"].append(tr.direction)
        rows["angle"].append(th0)
    return {k: np.array(v) for k, v in rows.items()}


def fit_secf(act, kf, *, kp: float, exponent: float | None = None):
    """kg and e of k_f = kp + kg act^e (e fixed if given). Returns (kg, e)."""
    act, kf = np.asarray(act), np.asarray(kf)

    def residual(p):
        kg, e = p[0], (exponent if exponent is not None else p[1])
        return (kp + kg * act**e - kf) / kf

    p0 = (
        [max(float(np.max(kf)) - kp, 1.0), 0.4]
        if exponent is None
        else [max(float(np.max(kf)) - kp, 1.0)]
    )
    bounds = ([1e-9, 0.01], [np.inf, 5.0]) if exponent is None else ([1e-9], [np.inf])
    fit = optimize.least_squares(residual, p0, bounds=bounds)
    if not fit.success:
        raise EstimationError(
            f"protocol quick-stretch: the SECf law fit did not converge ({fit.message})"
        )
    _check_bounds(fit, ("secf_stiffness_gain", "secf_activation_exponent"), "quick-stretch")
    return float(fit.x[0]), float(fit.x[1]) if exponent is None else exponent


def simulated_recovery(muscle: Musculotendon, conditions, *, r: float, theta_ref: float, dt=5e-5):
    """The stiffness protocol on a muscle alone: for each (activation, start angle,
    amplitude rad, duration s, sign) the recovered fibre stiffness, N/m, read as the
    measurement is (hold -> :data:`STATIC_WINDOW_S` after the ramp, tendon removed)."""
    out = []
    l_ref = muscle.reference_mtu_length()
    for act, theta0, amp, ramp, sign in conditions:
        t = np.arange(0.0, BEFORE_S + ramp + STATIC_WINDOW_S[1] + 1e-3, dt)
        s = np.clip((t - BEFORE_S) / ramp, 0.0, 1.0)
        theta = theta0 + sign * amp * s
        l_mtu = l_ref - r * (theta - theta_ref)
        tr = muscle.simulate(t, np.full(t.size, act), l_mtu)
        f0 = float(tr.force[0])
        end = BEFORE_S + ramp
        sel = (t >= end + STATIC_WINDOW_S[0]) & (t <= end + STATIC_WINDOW_S[1])
        k_total = abs((tr.force[sel].mean() - f0) / (l_mtu[sel].mean() - l_mtu[0]))
        kt = muscle.series_stiffness(f0, act).tendon
        out.append(recovered_fibre_stiffness(k_total, kt))
    return np.array(out)


# --- Quick releases: force-velocity -------------------------------------------------------


def release_points(
    trials: Sequence[Trial],
    *,
    r: float,
    angle_range: tuple[float, float],
    activation: Callable[[float, float], float],
    fl_at: Callable[[float], float],
) -> dict:
    """One F-V point per quick release: the force at the CC's peak velocity.

    The CC is fastest where the force is lowest after a release (highest after an
    eccentric step): there dF/dt = 0, so the SEC's velocity, (1/kt + 1/kf) dF/dt, vanishes
    and the joint's shortening velocity r omega is the CC's without an SEC stiffness to
    subtract it with. (The SEC still shapes the trial: a softer one rings slower and
    further, so fewer troughs fall inside the F-L range; the SECf x 0.6 round trip's a and
    b are 6-7 % low against 1-2 % for the others.)
    The trough is the vertex of a parabola fitted to the force over
    :data:`VERTEX_HALF_WINDOW_S` either side of the smoothed force's extremum, which
    averages the torque noise instead of picking its extreme.

    Args:
        angle_range: IP angles (rad) where F-L is known.
        activation: act(hold torque N m, angle rad) of the hold.
        fl_at: FL at an IP angle.
    """
    rows = {
        k: []
        for k in (
            "force",
            "velocity",
            "activation",
            "fl",
            "angle",
            "direction",
            "hold",
            "trial",
            "time",
        )
    }
    skipped = []
    for tr in trials:
        t = tr.time
        dt = float(np.median(np.diff(t)))
        n = max(5, int(round(SAVGOL_WINDOW_S / dt)) | 1)
        force = tr.torque / r
        smooth_force = signal.savgol_filter(force, n, 3)
        omega = (
            signal.savgol_filter(tr.velocity, n, 3)
            if tr.velocity is not None
            else signal.savgol_filter(tr.angle, n, 3, deriv=1, delta=dt)
        )
        hold = _windowed_mean(t, tr.torque, tr.release_time - BEFORE_S, tr.release_time)
        theta0 = _windowed_mean(t, tr.angle, tr.release_time - BEFORE_S, tr.release_time)
        # After the step, inside the F-L range and loaded (where the recoil slackens the
        # tendon the force says nothing of the SEC's length): the first such stretch.
        ok = (
            (t >= tr.release_time + RELEASE_SETTLE_S)
            & (tr.angle >= angle_range[0])
            & (tr.angle <= angle_range[1])
            & (smooth_force > MIN_LOAD_FRACTION * hold / r)
        )
        start = int(np.argmax(t >= tr.release_time + RELEASE_SETTLE_S))
        stop = start
        while stop < t.size and ok[stop]:
            stop += 1
        window = np.arange(start, stop)
        concentric = tr.direction == "concentric"
        half = int(round(VERTEX_HALF_WINDOW_S / dt))
        point = None
        trough = "trough" if concentric else "crest"
        # What ended the window the trough is sought in (messages without parentheses:
        # a refusal puts each one in parentheses after its trial).
        when = f" {(t[stop - 1] - tr.release_time) * 1e3:.0f} ms after the step"
        if stop == t.size:
            ended = "the file ends" + when
        elif not angle_range[0] <= tr.angle[stop] <= angle_range[1]:
            ended = (
                f"the thumb leaves {math.degrees(angle_range[0]):.0f} to "
                f"{math.degrees(angle_range[1]):.0f} deg{when}, where F-L is known"
            )
        else:
            ended = (
                f"the force falls below {MIN_LOAD_FRACTION:.0%} of the hold{when}, where the "
                "tendon may be slack"
            )
        if window.size <= 2 * half:
            why = f"{ended}, before {2 * VERTEX_HALF_WINDOW_S * 1e3:g} ms of force to read"
        else:
            j = int(np.argmin(smooth_force[window] if concentric else -smooth_force[window]))
            why = f"the force is still {'falling' if concentric else 'rising'} where {ended}"
            if half <= j < window.size - half:  # else the force was still changing at the edge
                k = window[j - half : j + half + 1]
                c2, c1, c0 = np.polyfit(t[k] - t[window[j]], force[k], 2)
                vertex = -c1 / (2 * c2)
                why = f"the force's {trough} is no parabola's vertex within its 20 ms: noise?"
                if (c2 > 0) == concentric and abs(vertex) < VERTEX_HALF_WINDOW_S:
                    point = (t[window[j]] + vertex, c0 - c1**2 / (4 * c2))
        if point is None:
            skipped.append((tr.name, f"no {trough} after the step: {why}"))
            continue
        t_star, f_star = point
        angle = float(np.interp(t_star, t, tr.angle))
        rows["force"].append(float(f_star))
        rows["velocity"].append(float(r * np.interp(t_star, t, omega)))
        rows["activation"].append(activation(hold, theta0))
        rows["fl"].append(fl_at(angle))
        rows["angle"].append(angle)
        rows["direction"].append(tr.direction)
        rows["hold"].append(hold)
        rows["trial"].append(tr.name)
        rows["time"].append(float(t_star))
    out = {k: np.array(v) for k, v in rows.items()}
    out["skipped"] = skipped  # (trial, why it gave no point)
    return out


def fit_hill(points: dict, po: float, base: MuscleParameters, *, fit_saturation: bool):
    """One a, one b (and Ps/Po) for all activations, by least squares on force.
    Returns (a, b, saturation)."""
    f, v = points["force"], points["velocity"]
    po_eff = points["activation"] * points["fl"] * po

    def residual(p):
        a, b = p[0], p[1]
        s = p[2] if fit_saturation else base.eccentric_saturation
        model = np.array([curves.force_velocity(-vi, pe, a, b, s)[0] for vi, pe in zip(v, po_eff)])
        return (model - f) / po

    p0 = [base.hill_a, base.hill_b] + ([base.eccentric_saturation] if fit_saturation else [])
    lo = [1e-3 * po, 1e-4] + ([1.0 + 1e-6] if fit_saturation else [])
    hi = [100.0 * po, 100.0] + ([10.0] if fit_saturation else [])
    # The base muscle's a may lie outside the bounds of this Po (a session read with
    # --allow-implausible): start inside them (scipy refuses otherwise, in its words).
    p0 = [min(max(x, 1.000001 * low), 0.999999 * high) for x, low, high in zip(p0, lo, hi)]
    fit = optimize.least_squares(
        residual, p0, bounds=(lo, hi), x_scale=[po, 0.1] + ([0.1] if fit_saturation else [])
    )
    if not fit.success:
        raise EstimationError(
            f"protocol quick-release: the Hill fit did not converge ({fit.message})"
        )
    _check_bounds(fit, ("hill_a", "hill_b", "eccentric_saturation"), "quick-release")
    a, b = float(fit.x[0]), float(fit.x[1])
    return a, b, float(fit.x[2]) if fit_saturation else base.eccentric_saturation


# --- The whole estimation ----------------------------------------------------------------


MIN_RESAMPLES = 10  # an interval from fewer bootstrap resamples is not given


def _ci(samples) -> tuple[float | None, float | None]:
    """The 95 % percentile interval, or (None, None) from fewer than MIN_RESAMPLES."""
    s = np.asarray([x for x in samples if np.isfinite(x)])
    if s.size < MIN_RESAMPLES:
        return None, None
    return float(np.percentile(s, 2.5)), float(np.percentile(s, 97.5))


def _ci_col(boot: np.ndarray, i: int) -> tuple[float, float]:
    """The 95 % interval of column ``i`` of bootstrap results (NaN without them)."""
    if boot.ndim < 2 or boot.shape[0] == 0:
        return None, None
    return _ci(boot[:, i])


def _bootstrap(rng, n_items: int, fn, n=BOOTSTRAP, *, protocol: str, notes: list[str]):
    """fn(indices) -> tuple of values, over resamples of ``n_items`` items; a resample
    whose refit is impossible (a lost level or hold, a fit on a bound) is left out and
    counted in ``notes``."""
    out = []
    for _ in range(n):
        idx = rng.integers(0, n_items, n_items)
        try:
            out.append(fn(idx))
        except (EstimationError, ValueError, FloatingPointError):
            continue
    if len(out) < n:
        notes.append(
            f"protocol {protocol}: {n - len(out)} of {n} bootstrap resamples could not be "
            f"refitted; the intervals are from the other {len(out)}"
            + (
                f" (none is given from fewer than {MIN_RESAMPLES})"
                if len(out) < MIN_RESAMPLES
                else ""
            )
        )
    return np.array(out, dtype=float) if out else np.empty((0, 0))


def estimate(
    session: Session,
    *,
    moment_arm: float = thesis.FPL_IP_MOMENT_ARM,
    muscle: str = "fpl",
    bootstrap: int = BOOTSTRAP,
    seed: int = 0,
    muscle_file=None,
    allow_implausible: bool | None = None,
) -> Result:
    """The subject's muscle from a session (see the module docstring).

    Args:
        moment_arm: r, m (constant; the thesis's MRI value 8.6 mm by default).
        muscle: The base muscle (its geometry, Lo, tendon and activation dynamics are kept).
        muscle_file: A muscle file (:mod:`forearm_sim.io.muscle_file`) of that muscle to
            start from instead of the registered one (geometry kept).
        bootstrap: Resamples for the confidence intervals (0: none).
        seed: The bootstrap's seed.
        allow_implausible: Estimate from MVCs whose largest force lies outside
            :data:`PLAUSIBLE_PO_N` (noted in the result; else refused), and read
            ``muscle_file`` as it is; None: as the command's ``--allow-implausible``
            (:func:`forearm_sim.io.session.implausible_allowed`).

    Raises:
        EstimationError: what cannot be identified, naming the session's index and the
            protocol; a fit that did not converge.
    """
    try:
        return _estimate(
            session, moment_arm, muscle, bootstrap, seed, muscle_file, allow_implausible
        )
    except EstimationError as exc:
        if str(session.index) in str(exc):
            raise
        raise EstimationError(f"{session.index}: {exc}") from None


def _estimate(
    session, moment_arm, muscle, bootstrap, seed, muscle_file, allow_implausible
) -> Result:
    if not (math.isfinite(moment_arm) and 1e-4 <= moment_arm <= 0.1):
        raise ParameterError(
            f"moment_arm must be in [0.1, 100] mm, got {moment_arm * 1e3!r} mm", "moment_arm"
        )
    if not (isinstance(bootstrap, int) and 0 <= bootstrap <= 10_000):
        raise ParameterError(
            f"bootstrap must be a whole number 0-10000, got {bootstrap!r}", "bootstrap"
        )
    if not (isinstance(seed, int) and seed >= 0):
        raise ParameterError(f"seed must be a whole number >= 0, got {seed!r}", "seed")
    entry = registry.muscle(muscle)
    if entry.model is not registry.Model.THUMB:
        raise ParameterError(
            f"the chapter-2 protocols are the thumb's; got muscle {muscle!r}", "muscle"
        )
    if muscle_file is not None:
        from forearm_sim.io.muscle_file import read_muscle_file

        own = read_muscle_file(muscle_file, allow_implausible=allow_implausible)
        if own.name != entry.name:
            raise ParameterError(
                f"muscle_file {str(muscle_file)!r} holds {own.name}, not {entry.name}",
                "muscle_file",
            )
        base_mt = entry.musculotendon(params=own)
    else:
        base_mt = entry.musculotendon()
    base = base_mt.params
    r = moment_arm
    theta_ref = entry.reference_angle()
    lo = base.optimal_fiber_length
    rng = np.random.default_rng(seed)
    notes: list[str] = []
    if bootstrap == 0:
        notes.append("bootstrap 0: no confidence intervals were computed")
    entries: list[Entry] = []
    where = f"{session.index}"

    # 1. MVC --------------------------------------------------------------------------
    mvc = session.of(Protocol.MVC)
    if not mvc:
        raise EstimationError(
            f"{where}: protocol mvc: no trials; Po and force-length need MVCs at several IP angles"
        )
    mp = mvc_points(mvc, r)
    largest = float(mp["force_N"].max())
    if not PLAUSIBLE_PO_N[0] <= largest <= PLAUSIBLE_PO_N[1]:  # before a fit fails on it
        implausible = (
            f"the MVCs' largest torque, {largest * r:.3g} N m, over the moment arm "
            f"{r * 1e3:g} mm implies a maximal force of {largest:.4g} N, outside the range "
            f"plausible for a human FPL ({PLAUSIBLE_PO_N[0]:g}-{PLAUSIBLE_PO_N[1]:g} N; the "
            f"thesis's subject: {thesis.FPL_MAX_ISOMETRIC_FORCE:g} N, 1.39 N m over "
            f"{thesis.FPL_IP_MOMENT_ARM * 1e3:g} mm)"
        )
        if not implausible_allowed(allow_implausible):
            raise EstimationError(
                f"{where}: protocol mvc: {implausible}: is the moment arm right "
                "(--moment-arm-mm, in mm)? --allow-implausible reads the session as it is"
            )
        notes.append(f"protocol mvc: {implausible}; read as it is (--allow-implausible)")
    po, peak, ws, wl = fit_force_length(mp, base, r=r, theta_ref=theta_ref)
    fl_ref = fl_reference_from_peak(peak, r=r, lo=lo, theta_ref=theta_ref)

    def fl_at(theta, po_peak_ws_wl=(po, peak, ws, wl)):
        _, pk, a_, b_ = po_peak_ws_wl
        ref = fl_reference_from_peak(pk, r=r, lo=lo, theta_ref=theta_ref)
        return float(
            _fl(kinematic_length(theta, r=r, lo=lo, theta_ref=theta_ref, fl_ref=ref), a_, b_)[0]
        )

    end_angles = (thesis.FL_LONGEST_ANGLE, thesis.FL_SHORTEST_ANGLE)

    def mvc_quantities(p):
        return (p[0], p[1], p[2], p[3], fl_at(end_angles[0], p), fl_at(end_angles[1], p))

    boot = _bootstrap(
        rng,
        len(mvc),
        lambda idx: mvc_quantities(
            fit_force_length({k: v[idx] for k, v in mp.items()}, base, r=r, theta_ref=theta_ref)
        ),
        bootstrap,
        protocol="mvc",
        notes=notes,
    )
    est = mvc_quantities((po, peak, ws, wl))
    names = ("max_isometric_force", "mvc_peak_angle_rad", "fl_width_short", "fl_width_long")
    units = ("N", "rad", "1", "1")
    thesis_values = (  # the widths are the project's reconstruction
        thesis.FPL_MAX_ISOMETRIC_FORCE,
        thesis.FPL_OPTIMAL_ANGLE,  # stated; the kinematic reading's FPL peaks at 0.551 rad
        base.fl_width_short,
        base.fl_width_long,
    )
    method = "MVC plateau torque / r, least squares F = Po FL(L/Lo) on the kinematic axis"
    for i, (name, unit) in enumerate(zip(names, units)):
        entries.append(
            Entry(name, est[i], unit, *_ci_col(boot, i), method, len(mvc), thesis=thesis_values[i])
        )
    boot_ref = (
        fl_reference_from_peak(boot[:, 1], r=r, lo=lo, theta_ref=theta_ref)
        if boot.shape[0]
        else np.array([])
    )
    entries.append(
        Entry(
            "fl_reference_length",
            fl_ref,
            "1",
            *_ci(boot_ref),
            "1 + r (peak angle - 0.52 rad) / Lo: L = Lo where the MVC torque peaks",
            len(mvc),
            thesis=thesis.FPL_RESTING_LENGTH_RATIO,
        )
    )
    for j, (name, angle, stated) in enumerate(
        (
            ("fl_at_0deg", end_angles[0], thesis.FL_FORCE_AT_LONGEST),
            ("fl_at_60deg", end_angles[1], thesis.FL_FORCE_AT_SHORTEST),
        )
    ):
        ci = _ci_col(boot, 4 + j)
        entries.append(
            Entry(
                name,
                est[4 + j],
                "1",
                *ci,
                f"fitted FL at {math.degrees(angle):g} deg",
                len(mvc),
                thesis=stated,
            )
        )
    mp["fl_reference_length"] = fl_ref
    mp["moment_arm_m"] = r

    def act_for(hold_torque, theta):
        """The hold's activation: its force over Po FL at its angle (the thesis's "0.25 N m
        corresponded to 0.18 activation")."""
        act = hold_torque / (r * po * fl_at(theta))
        if act > MAX_HOLD_ACTIVATION:
            raise EstimationError(
                f"a hold of {hold_torque:.3g} N m at {math.degrees(theta):.1f} deg is "
                f"{act:.2f} of the MVC torque there ({r * po * fl_at(theta):.3g} N m): a hold "
                "cannot exceed the maximal contraction (is the moment arm right?)"
            )
        return min(act, 1.0)

    # 2-3. Quick releases, then quick stretches ------------------------------------------
    # The F-V points need no SEC stiffness (they are read where the SEC's velocity
    # vanishes); the stiffness's bias correction needs F-V (the CC's yield under the stretch).
    def tendon_k(force):
        return base_mt.series_stiffness(force, 1.0).tendon

    def muscle_with(**fields):
        return Musculotendon(
            base.replace(
                max_isometric_force=po,
                fl_width_short=ws,
                fl_width_long=wl,
                fl_reference_length=fl_ref,
                mtu_reference_length=base_mt.reference_mtu_length(),
                **fields,
            ),
            base_mt.activation,
        )

    stretches = session.of(Protocol.QUICK_STRETCH)
    releases = session.of(Protocol.QUICK_RELEASE)
    if not stretches:
        notes.append("protocol quick-stretch: no trials; the SECf law is kept from the base muscle")
    if not releases:
        notes.append(
            "protocol quick-release: no trials; Hill's a and b are kept from the base muscle"
        )
    hill = (base.hill_a, base.hill_b, base.eccentric_saturation)
    fv = secf = None
    if releases:
        fv = _force_velocity(releases, mp, base, po, act_for, fl_at, where=where)
        hill = (fv["a"], fv["b"], fv["sat"])
    sp = stretch_points(stretches, r, tendon_k) if stretches else None
    kp, kp_entry = _passive(sp, tendon_k, base, rng, bootstrap, notes)
    law = (kp, base.secf_stiffness_gain, base.secf_activation_exponent)
    if sp is not None and (~sp["relaxed"]).any():
        secf = _secf_law(
            sp, stretches, kp, base, act_for, muscle_with, hill, r=r, theta_ref=theta_ref, po=po
        )
        law = (kp, secf["kg"], secf["expo"]) if secf["fitted"] else law
    kp, kg, expo = law
    a, b, sat = hill
    if kp_entry is not None:
        entries.append(kp_entry)
    if secf is not None:
        notes.extend(secf["notes"])
        entries.extend(
            _secf_entries(secf, sp, kp, entry.musculotendon(), rng, bootstrap, notes, r=r)
        )
    if fv is not None:
        notes.extend(fv["notes"])
        entries.extend(_hill_entries(fv, po, base, rng, bootstrap, notes))
    rp = fv["points"] if fv is not None else None

    # The subject's muscle ------------------------------------------------------------------
    changed = {
        "max_isometric_force": po,
        "fl_width_short": ws,
        "fl_width_long": wl,
        "fl_reference_length": fl_ref,
    }
    if any(e.name == "secf_stiffness_passive" for e in entries):
        changed["secf_stiffness_passive"] = kp
    if any(e.name == "secf_stiffness_gain" for e in entries):
        changed["secf_stiffness_gain"] = kg
    if any(e.name == "secf_activation_exponent" for e in entries):
        changed["secf_activation_exponent"] = expo
    if any(e.name == "hill_a" for e in entries):
        changed["hill_a"], changed["hill_b"] = a, b
    if any(e.name == "eccentric_saturation" for e in entries):
        changed["eccentric_saturation"] = sat
    notes_out = dict(base.notes)
    for name in changed:
        e = next(x for x in entries if x.name == name)
        notes_out[name] = Note(
            base.notes[name].unit, Provenance.ESTIMATED, f"{session.index}: {e.method}"
        )
    notes_out["mtu_reference_length"] = Note(
        "m",
        Provenance.DERIVED,
        f"geometry kept: the base {muscle.upper()}'s length at its reference posture",
    )
    # PCSA is morphometry (MRI); the specific tension follows the estimated Po.
    changed["specific_tension"] = po / base.pcsa
    notes_out["specific_tension"] = Note("Pa", Provenance.DERIVED, "estimated Po / PCSA")
    params = base.replace(
        **changed, mtu_reference_length=base_mt.reference_mtu_length(), notes=notes_out
    )
    # The muscle file written is read by every command, which refuses what is
    # implausible for a human forearm muscle: say so here, where the values were made.
    for problem in plausibility.problems(params):
        notes.append(
            f"the estimated muscle is implausible for a human forearm muscle ({problem}): "
            "check the session's units and protocols; commands read its muscle file only "
            "with --allow-implausible"
        )
    points = {
        "mvc": mp,
        "stiffness": sp,
        "secf": secf,
        "release": rp,
        "moment_arm_m": r,
        "theta_ref_rad": theta_ref,
    }
    return Result(params, tuple(entries), points, tuple(notes), _diagnoses(session, mp, rp, sp, r))


def _diagnoses(session: Session, mp, rp, sp, r: float) -> tuple[Diagnosis, ...]:
    """Each trial's use, in the session's order (see :class:`Diagnosis`)."""
    said = {}
    for k, tr in enumerate(session.of(Protocol.MVC)):
        said[tr.name] = (
            True,
            f"MVC plateau {mp['torque_Nm'][k]:.4g} N m at {math.degrees(mp['angle_rad'][k]):.1f} "
            f"deg (the {MVC_WINDOW_S:g} s of highest mean torque)",
        )
    if rp is not None:
        for k, name in enumerate(rp["trial"]):
            said[name] = (
                True,
                f"F-V point {rp['force'][k]:.4g} N at {rp['velocity'][k]:.4g} m/s, "
                f"{math.degrees(rp['angle'][k]):.1f} deg, activation {rp['activation'][k]:.3f}",
            )
        for name, why in rp["skipped"]:
            said[name] = (False, why)
    for k, tr in enumerate(session.of(Protocol.QUICK_STRETCH)):
        kind = "relaxed (the passive test)" if tr.relaxed else f"hold {tr.hold_torque:g} N m"
        said[tr.name] = (
            True,
            f"static stiffness {sp['kT'][k] * r**2:.4g} N m/rad, {sp['kT'][k] / 1e3:.4g} N/mm at "
            f"the muscle; {kind}",
        )
    return tuple(Diagnosis(tr.name, tr.protocol, *said[tr.name]) for tr in session.trials)


def _passive(sp, tendon_k, base, rng, bootstrap, notes):
    """kp from the relaxed stretches where they measure one; else the base's, said so.
    Returns (kp, entry or None)."""
    if sp is None or not sp["relaxed"].any():
        if sp is not None:
            notes.append(
                "protocol quick-stretch: no relaxed stretches: the passive SECf stiffness "
                "is kept from the base muscle"
            )
        return base.secf_stiffness_passive, None
    k0 = sp["kT"][sp["relaxed"]]
    se = float(np.std(k0, ddof=1) / math.sqrt(k0.size)) if k0.size > 1 else math.inf
    mean = float(np.mean(k0))
    if not (k0.size >= 2 and mean > 3 * se and mean > PASSIVE_DETECTION):
        notes.append(
            f"protocol quick-stretch: the {k0.size} relaxed stretches measured "
            f"{mean / 1e3:.3g} +- {se / 1e3:.2g} N/mm, below the {PASSIVE_DETECTION / 1e3:g} N/mm "
            "the apparatus's own transient can account for: the passive SECf stiffness is not "
            "identified and is kept from the base muscle "
            f"({base.secf_stiffness_passive / 1e3:.3g} N/mm, "
            f"{base.notes['secf_stiffness_passive'].provenance.value})"
        )
        return base.secf_stiffness_passive, None
    kt0 = tendon_k(0.0)

    def fibre(k):
        return recovered_fibre_stiffness(k, kt0)

    boot = _bootstrap(
        rng,
        k0.size,
        lambda idx: (fibre(np.mean(k0[idx])),),
        bootstrap,
        protocol="quick-stretch (relaxed)",
        notes=notes,
    )
    entry = Entry(
        "secf_stiffness_passive",
        fibre(mean),
        "N/m",
        *_ci_col(boot, 0),
        "relaxed stretches: static stiffness, tendon removed",
        int(k0.size),
        thesis=thesis.PASSIVE_SERIES_STIFFNESS,
    )
    return fibre(mean), entry


def _secf_law(sp, stretches, kp, base, act_for, muscle_with, hill, *, r, theta_ref, po) -> dict:
    """Each hold's mean fibre stiffness, raw and corrected by simulation with the F-V
    constants ``hill`` = (a, b, Ps/Po), and the law kp + kg act^e fitted to them."""
    notes = []
    active = ~sp["relaxed"]
    if not np.all(np.isfinite(sp["kf"][active])):
        bad = int(np.flatnonzero(active & ~np.isfinite(sp["kf"]))[0])
        raise EstimationError(
            f"protocol quick-stretch: trial {stretches[bad].name!r} measured a total stiffness "
            "above the tendon's: the fibre's cannot be recovered (kt - kT <= 0; kT scales "
            f"with 1 / r^2: is the moment arm right? r = {r * 1e3:g} mm, with which the MVCs "
            f"imply Po = {po:.4g} N)"
        )
    # Grouped by the stated hold; each group's activation from its measured hold torque.
    hold_of = np.round(sp["hold"][active], 6)
    holds = np.unique(hold_of)
    hold_index = np.searchsorted(holds, hold_of)
    angles = sp["angle"][active]
    measured = sp["force"][active] * r  # N m
    hold_act = np.array(
        [
            act_for(
                float(np.mean(measured[hold_index == j])), float(np.mean(angles[hold_index == j]))
            )
            for j in range(holds.size)
        ]
    )
    raw = np.array([float(np.mean(sp["kf"][active][hold_index == j])) for j in range(holds.size)])
    n_hold = np.bincount(hold_index, minlength=holds.size)
    fit_exponent = holds.size >= MIN_HOLDS_FOR_EXPONENT
    expo0 = base.secf_activation_exponent
    out = {
        "holds_Nm": holds,
        "activation": hold_act,
        "raw_N_per_m": raw,
        "corrected_N_per_m": raw.copy(),
        "recovery_ratio": np.ones(holds.size),
        "n": n_hold,
        "hold_index": hold_index,
        "fit_exponent": fit_exponent,
        "fitted": holds.size >= 2,
        "notes": notes,
        "kg": base.secf_stiffness_gain,
        "expo": expo0,
        "kg_raw": None,
        "expo_raw": None,
    }
    if holds.size < 2:
        notes.append(
            f"protocol quick-stretch: one hold ({holds[0]:g} N m): the stiffness there is "
            "measured, but the SECf law's activation dependence needs at least 2 holds; "
            "kept from the base muscle"
        )
        return out
    if not fit_exponent:
        notes.append(
            f"protocol quick-stretch: {holds.size} holds: kg fitted with the exponent kept "
            f"from the base muscle ({expo0:g}); the exponent needs {MIN_HOLDS_FOR_EXPONENT} holds"
        )
    # One simulated condition per (hold, rotation, duration, direction).
    conds, cond_of, keys = [], [], {}
    for k, i in enumerate(np.flatnonzero(active)):
        tr = stretches[i]
        j = int(hold_index[k])
        key = (j, round(tr.amplitude, 9), round(tr.duration, 9), tr.direction)
        if key not in keys:
            keys[key] = len(conds)
            sign = -1.0 if tr.direction == "stretch" else 1.0  # stretching FPL extends the IP
            theta = float(np.mean(angles[hold_index == j]))
            conds.append((hold_act[j], theta, tr.amplitude, tr.duration, sign))
        cond_of.append(keys[key])
    cond_of = np.array(cond_of)
    exponent = None if fit_exponent else expo0
    kg, expo = fit_secf(hold_act, raw, kp=kp, exponent=exponent)
    out["kg_raw"], out["expo_raw"] = kg, expo
    a, b, sat = hill
    for _ in range(CORRECTION_ITERATIONS):
        mt = muscle_with(
            secf_stiffness_passive=kp,
            secf_stiffness_gain=kg,
            secf_activation_exponent=expo,
            hill_a=a,
            hill_b=b,
            eccentric_saturation=sat,
        )
        recovered = simulated_recovery(mt, conds, r=r, theta_ref=theta_ref)
        law = np.array([curves.secf_stiffness(c[0], kp, kg, expo) for c in conds])
        cond_ratio = recovered / law
        ratio = np.array([np.mean(cond_ratio[cond_of[hold_index == j]]) for j in range(holds.size)])
        kg_new, expo_new = fit_secf(hold_act, raw / ratio, kp=kp, exponent=exponent)
        done = (
            abs(kg_new / kg - 1) < CORRECTION_TOLERANCE
            and abs(expo_new / expo - 1) < CORRECTION_TOLERANCE
        )
        kg, expo = kg_new, expo_new
        if done:
            break
    else:
        raise EstimationError(
            "protocol quick-stretch: the bias correction did not converge in "
            f"{CORRECTION_ITERATIONS} iterations"
        )
    out.update(kg=kg, expo=expo, recovery_ratio=ratio, corrected_N_per_m=raw / ratio)
    return out


def _secf_entries(secf, sp, kp, thesis_mt, rng, bootstrap, notes, *, r) -> list[Entry]:
    """The SECf estimates; the thesis column is the thesis's law at the activation each
    hold has on the thesis's FPL (``thesis_mt``, the registered muscle) at its reference
    posture."""
    from forearm_sim.experiments.mujoco_runs import activation_for_torque

    if not secf["fitted"]:
        return []
    active = ~sp["relaxed"]
    kf_active = sp["kf"][active]
    hold_index, holds, ratio = secf["hold_index"], secf["holds_Nm"], secf["recovery_ratio"]
    exponent = None if secf["fit_exponent"] else secf["expo"]

    def one(idx):
        h_b = hold_index[idx]
        if np.unique(h_b).size < holds.size:
            raise EstimationError("a resample lost a hold")
        means = np.array([np.mean(kf_active[idx][h_b == j]) for j in range(holds.size)])
        g, e = fit_secf(secf["activation"], means / ratio, kp=kp, exponent=exponent)
        return (g, e, *(means / ratio))

    boot = _bootstrap(rng, int(active.sum()), one, bootstrap, protocol="quick-stretch", notes=notes)
    n = int(active.sum())
    method = (
        "quick stretches: static stiffness 1-3 ms after the ramp, tendon removed, hold means "
        "corrected by simulation of the protocol, k_f = kp + kg act^e"
    )
    po_thesis = thesis.FPL_MAX_ISOMETRIC_FORCE
    out = [
        Entry(
            "secf_stiffness_gain",
            secf["kg"],
            "N/m",
            *_ci_col(boot, 0),
            method,
            n,
            raw=secf["kg_raw"],
            thesis=thesis.SECF_GAIN_PER_PO * po_thesis,
        )
    ]
    if secf["fit_exponent"]:
        out.append(
            Entry(
                "secf_activation_exponent",
                secf["expo"],
                "1",
                *_ci_col(boot, 1),
                method,
                n,
                raw=secf["expo_raw"],
                thesis=thesis.SECF_ACTIVATION_EXPONENT,
            )
        )
    for j, h in enumerate(holds):
        lo_ci, hi_ci = _ci_col(boot, 2 + j)
        stated = curves.secf_stiffness(
            activation_for_torque(thesis_mt, thesis_mt.reference_mtu_length(), h, r),
            thesis.SECF_PASSIVE_PER_PO * po_thesis,
            thesis.SECF_GAIN_PER_PO * po_thesis,
            thesis.SECF_ACTIVATION_EXPONENT,
        )
        out.append(
            Entry(
                f"secf_stiffness_at_hold_N_per_mm[{h:g} Nm]",
                secf["corrected_N_per_m"][j] / 1e3,
                "N/mm",
                None if lo_ci is None else lo_ci / 1e3,
                None if hi_ci is None else hi_ci / 1e3,
                f"hold {h:g} N m (activation {secf['activation'][j]:.3f}): mean of {secf['n'][j]} "
                f"stretches, raw {secf['raw_N_per_m'][j] / 1e3:.3f} N/mm over the simulated "
                "recovery "
                f"{ratio[j]:.3f}",
                int(secf["n"][j]),
                raw=secf["raw_N_per_m"][j] / 1e3,
                thesis=stated / 1e3,
            )
        )
    return out


def _force_velocity(releases, mp, base, po, act_for, fl_at, *, where) -> dict:
    """F-V points of the quick releases and Hill's a, b (and Ps/Po) fitted to them."""
    notes = []
    r = mp["moment_arm_m"]
    margin = math.radians(FL_EXTRAPOLATION_DEG)
    angle_range = (float(mp["angle_rad"].min()) - margin, float(mp["angle_rad"].max()) + margin)
    rp = release_points(releases, r=r, angle_range=angle_range, activation=act_for, fl_at=fl_at)
    conc = rp["direction"] == "concentric"
    level_of = activation_levels(rp["activation"])[conc]
    levels = np.unique(level_of)
    per_level = {round(float(lv), 3): int((level_of == lv).sum()) for lv in levels}
    good = [lv for lv, n in per_level.items() if n >= MIN_CONCENTRIC_PER_LEVEL]
    if len(good) < MIN_LEVELS_FOR_HILL:
        raise EstimationError(
            f"{where}: protocol quick-release: Hill's a and b need concentric steps at "
            f"{MIN_LEVELS_FOR_HILL} activation levels or more with {MIN_CONCENTRIC_PER_LEVEL} "
            f"usable steps each; the session has {len(good)} such level(s) (usable concentric "
            f"steps by activation: {per_level}; {_no_points(rp['skipped'], len(releases))})"
        )
    n_ecc = int((~conc).sum())
    fit_sat = n_ecc >= MIN_ECCENTRIC
    if not fit_sat:
        notes.append(
            f"protocol quick-release: {n_ecc} usable eccentric steps (at least {MIN_ECCENTRIC} "
            "needed): Ps/Po kept from the base muscle"
        )
    a, b, sat = fit_hill(rp, po, base, fit_saturation=fit_sat)
    lo, hi = float(mp["angle_rad"].min()), float(mp["angle_rad"].max())
    beyond = int(((rp["angle"] < lo) | (rp["angle"] > hi)).sum())
    if beyond:
        notes.append(
            f"protocol quick-release: {beyond} of {rp['force'].size} F-V points lie beyond the "
            f"MVCs' angles ({math.degrees(lo):.0f}-{math.degrees(hi):.0f} deg), on the fitted "
            "force-length curve extrapolated"
        )
    if rp["skipped"]:
        notes.append(
            f"protocol quick-release: {len(rp['skipped'])} of {len(releases)} trials gave no "
            "F-V point: the force had no trough (crest) after the step, with the muscle "
            f"loaded, within {math.degrees(angle_range[0]):.0f}-"
            f"{math.degrees(angle_range[1]):.0f} deg (the MVCs' angles and "
            f"{FL_EXTRAPOLATION_DEG:g} deg beyond, where force-length is known); "
            "each trial's reason: diagnostics.csv"
        )
    return {
        "a": a,
        "b": b,
        "sat": sat,
        "fit_sat": fit_sat,
        "points": rp,
        "n_ecc": n_ecc,
        "notes": notes,
    }


def _no_points(skipped, n_trials: int) -> str:
    """'k of n trials gave no point: 'name' (why); ...' for a refusal's message."""
    shown = "; ".join(f"{name!r} ({why})" for name, why in skipped[:REASONS_SHOWN])
    more = len(skipped) - REASONS_SHOWN
    return (
        f"{len(skipped)} of {n_trials} trials gave no point"
        + (f": {shown}" if skipped else "")
        + (f"; and {more} more" if more > 0 else "")
    )


def _hill_entries(fv, po, base, rng, bootstrap, notes) -> list[Entry]:
    rp = fv["points"]

    def one(idx):
        sub = {k: v[idx] for k, v in rp.items() if k != "skipped"}
        conc = sub["direction"] == "concentric"
        if np.unique(activation_levels(sub["activation"][conc])).size < MIN_LEVELS_FOR_HILL:
            raise EstimationError("a resample has one activation level")
        if fv["fit_sat"] and (~conc).sum() < MIN_ECCENTRIC:
            raise EstimationError("a resample has too few eccentric steps for Ps/Po")
        return fit_hill(sub, po, base, fit_saturation=fv["fit_sat"])

    boot = _bootstrap(rng, rp["force"].size, one, bootstrap, protocol="quick-release", notes=notes)
    method = (
        "quick releases: force at the CC's peak velocity (the force's trough, where the SEC's "
        "velocity vanishes), one Hill a and b for all activations, least squares on force"
    )
    n = int(rp["force"].size)
    out = [
        Entry("hill_a", fv["a"], "N", *_ci_col(boot, 0), method, n, thesis=thesis.FPL_HILL_A),
        Entry("hill_b", fv["b"], "m/s", *_ci_col(boot, 1), method, n, thesis=thesis.FPL_HILL_B),
    ]
    if fv["fit_sat"]:
        out.append(
            Entry(
                "eccentric_saturation",
                fv["sat"],
                "1",
                *_ci_col(boot, 2),
                method + "; Ps/Po from the eccentric steps",
                fv["n_ecc"],
                thesis=thesis.ECCENTRIC_SATURATION,
            )
        )
    return out


def true_values(muscle: Musculotendon, holds_nm, *, r: float = thesis.FPL_IP_MOMENT_ARM) -> dict:
    """The quantities :func:`estimate` reports, computed from a known muscle (a virtual
    subject's): what a round trip compares the estimate with.

    Args:
        holds_nm: The stretch holds, N m (at the muscle's reference posture).
    """
    from forearm_sim.experiments.mujoco_runs import activation_for_torque

    p = muscle.params
    entry = registry.muscle(p.name)
    theta_ref = entry.reference_angle()
    lo = p.optimal_fiber_length

    def fl(theta):
        x = kinematic_length(theta, r=r, lo=lo, theta_ref=theta_ref, fl_ref=p.fl_reference_length)
        return float(_fl(x, p.fl_width_short, p.fl_width_long)[0])

    out = {
        "max_isometric_force": p.max_isometric_force,
        "mvc_peak_angle_rad": theta_ref + (p.fl_reference_length - 1.0) * lo / r,
        "fl_at_0deg": fl(thesis.FL_LONGEST_ANGLE),
        "fl_at_60deg": fl(thesis.FL_SHORTEST_ANGLE),
        "hill_a": p.hill_a,
        "hill_b": p.hill_b,
        "eccentric_saturation": p.eccentric_saturation,
        "secf_stiffness_gain": p.secf_stiffness_gain,
        "secf_activation_exponent": p.secf_activation_exponent,
    }
    l_ref = muscle.reference_mtu_length()
    for h in holds_nm:
        act = activation_for_torque(muscle, l_ref, h, r)
        k = curves.secf_stiffness(
            act, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
        )
        out[f"secf_stiffness_at_hold_N_per_mm[{h:g} Nm]"] = k / 1e3
    return out


def thesis_secf_fit() -> dict:
    """The SECf law fitted, as :func:`estimate` fits it, to the thesis's own fig. 2.6
    lines (its recovered fibre stiffness against force, tendon already removed) read at
    the three holds' forces (0.25 / 0.75 / 1.25 N m over 8.6 mm) and stated activations
    (0.18 / 0.54 / 0.90), with the stated passive 2.79 N/mm at activation 0.

    Returns:
        ``{"all": (kg, e), "3.0": ..., "5.0": ..., "10.0": ...}`` in Po/m (kg) for the
        three lines together and each alone, and the points, N/mm.
    """
    acts = np.array([0.18, 0.54, 0.90])  # ch.2 §2.3, stated
    forces = np.array([0.25, 0.75, 1.25]) / thesis.FPL_IP_MOMENT_ARM
    po = thesis.FPL_MAX_ISOMETRIC_FORCE
    kp = thesis.PASSIVE_SERIES_STIFFNESS
    out = {"points_N_per_mm": {}, "fits_per_Po": {}}
    all_act, all_k = [], []
    for amp, (slope, intercept) in thesis.FIG2_6_SECF_LINES.items():
        k = (slope * forces + intercept) * 1e3  # N/m
        out["points_N_per_mm"][f"{amp:g} deg"] = (k / 1e3).tolist()
        kg, e = fit_secf(acts, k, kp=kp)
        out["fits_per_Po"][f"{amp:g} deg"] = (kg / po, e)
        all_act += list(acts)
        all_k += list(k)
    kg, e = fit_secf(np.array(all_act), np.array(all_k), kp=kp)
    out["fits_per_Po"]["all"] = (kg / po, e)
    out["thesis_per_Po"] = (thesis.SECF_GAIN_PER_PO, thesis.SECF_ACTIVATION_EXPONENT)
    return out
