"""The chapter 2-3 experiments in MuJoCo, one function each.

Each returns a :class:`Result` (summary, time series with SI units in the column names)
and, given ``rrd``, writes a rerun recording of the run. The CLI, the dm-control tasks
and ``reproduce`` all call these.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy import optimize

from forearm_sim import models as mjcf
from forearm_sim import registry, thesis
from forearm_sim.coupling.simulation import Rig, run, stimulation_schedule
from forearm_sim.errors import ParameterError
from forearm_sim.experiments.muscle import contraction_summary
from forearm_sim.experiments.options import (
    AMPLITUDE_RANGE_DEG,
    DURATION_RANGE_MS,
    LOAD_NAMES,
    Direction,
    InertialLoad,
)
from forearm_sim.io.recording import RunRecorder
from forearm_sim.muscle import curves, signals
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import ForceLengthAxis


@dataclasses.dataclass(frozen=True)
class Result:
    """One experiment's outcome.

    Attributes:
        name: Experiment name (file stem of its outputs).
        summary: Scalars (and short lists) with SI units in the keys, JSON-ready.
        columns: Time series, each shape (n,), SI units in the names.
    """

    name: str
    summary: Mapping[str, object]
    columns: Mapping[str, np.ndarray]

    def to_json(self) -> dict:
        """The summary as a JSON-ready dict."""
        return dict(self.summary)


def _signed_moment_arm(rig: Rig, entry: registry.MuscleEntry, joint: str) -> float:
    """dL/dθ of the muscle about ``joint`` at the rig's state, m: the path's capstan
    radius with the sign of the model's tendon Jacobian (+: the joint's positive turn
    lengthens the muscle)."""
    dl = mjcf.moment_arms(rig.model, rig.data, entry.name)[joint]
    return math.copysign(entry.moment_arm(joint), dl)


def _lock_all(rig: Rig, entry: registry.MuscleEntry, *, except_joint: str | None = None):
    """Locks the model's joints (but ``except_joint``) at the muscle's reference posture."""
    for joint in entry.model.joints:
        if joint != except_joint:
            rig.lock(f"{joint}_lock", angle=entry.reference_angle(joint))


def _recorder(rrd, rig):
    return RunRecorder(rrd, rig.model) if rrd is not None else None


def _finish(recorder):
    if recorder is not None:
        recorder.close()


def _motor_run(rig: Rig, muscle: str, activation: float, duration: float, control, rrd):
    """A torque-motor protocol: ``control(rig, t)`` drives the motor from t = 0 while the
    muscle's stimulation holds ``activation``; recorded to ``rrd`` if given."""
    control(rig, 0.0)
    rec = _recorder(rrd, rig)
    cols = run(
        rig, duration, stimulation={muscle: lambda t: activation}, control=control, recorder=rec
    )
    _finish(rec)
    return cols


# --- Isometric --------------------------------------------------------------------------


def isometric(
    time,
    stimulation,
    *,
    muscle: str = "fpl",
    name: str = "isometric",
    rrd: Path | None = None,
    timestep: float = 5e-4,
    relaxed_start: bool = False,
    changes: Mapping[str, float] | None = None,
    muscle_file: str | Path | None = None,
) -> Result:
    """Isometric contraction: a registered muscle with its model's joints locked at the
    muscle's reference posture (FPL: IP at 0.52 rad, the optimal angle; ECRB: the neutral
    wrist). ``peak_torque_Nm`` is the largest lock torque about the muscle's joint.

    ``changes`` (here and in the other experiments): muscle parameter name -> value, SI
    (:func:`forearm_sim.muscle.variation.with_changes`); ``muscle_file``: a muscle file
    whose muscle replaces the registered one of its name, geometry kept
    (:meth:`forearm_sim.coupling.simulation.Rig.of`).

    Args:
        time, stimulation: The stimulation trace (processed, in [0, 1]); the
            electromechanical delay is applied.
        relaxed_start: Start at activation 0; by default the run starts in the steady
            state of its first (delayed) stimulation sample.
    """
    entry = registry.muscle(muscle)
    joint, arm, angle = entry.joint, entry.moment_arm(), entry.reference_angle()
    rig = Rig.of(muscle, timestep=timestep, changes=changes, muscle_file=muscle_file)
    try:
        h = rig.muscles[muscle]
        u = stimulation_schedule(time, stimulation, h.muscle.activation.delay)
        rig.reset(
            dict(entry.reference_posture),
            activation={muscle: 0.0 if relaxed_start else u(0.0)},
        )
        _lock_all(rig, entry)
        rec = _recorder(rrd, rig)
        cols = run(rig, float(time[-1]), stimulation={muscle: u}, recorder=rec)  # from t = 0
        _finish(rec)
    finally:
        rig.close()
    force = cols[f"{muscle}_force_N"]
    torque = np.abs(cols[f"{joint}_constraint_torque_Nm"])
    po = h.muscle.params.max_isometric_force
    summary = {
        **contraction_summary(name, muscle, cols["time_s"], force, po),
        "peak_torque_Nm": float(torque.max()),
        "moment_arm_m": arm,
        "joint_angle_rad": angle,
        "dt_s": timestep,
    }
    return Result(name, summary, cols)


# --- Inertial loads ----------------------------------------------------------------------

# The maximal flexion contraction (synthetic, the thesis's averaged EMG is unpublished):
# stimulation rises from 0 to 1 over 50 ms from t = 20 ms and stays on.
MAXIMAL = dict(onset=0.02, rise=0.05, hold=10.0, fall=0.1, peak=1.0)
INERTIA_START_ANGLE = 0.0  # rad: full extension (see :func:`inertia`)
INERTIA_STOP_ANGLE = math.radians(90.0)


def maximal_stimulation(duration: float, fs: float = 2000.0):
    t = np.arange(0.0, duration + 0.5 / fs, 1.0 / fs)
    return t, signals.raised_cosine_pulse(t, **MAXIMAL)


def inertia(
    load: InertialLoad,
    *,
    duration: float = 0.35,
    rrd: Path | None = None,
    timestep: float = 5e-4,
    time=None,
    stimulation=None,
    relaxed_start: bool = False,
    changes: Mapping[str, float] | None = None,
    muscle_file: str | Path | None = None,
) -> Result:
    """Maximal FPL flexion from full extension against the load bar (Ismall/Imed/Ilarge).

    Starting posture: the IP joint at full extension (0 rad), at rest. The thesis gives
    the posture of the apparatus (ch.2 §2.1, the MRI posture: thumb fully extended) and
    describes the trials as maximal flexion contractions whose angle is measured from
    full extension (figs. 3.12-3.14 start at 0 rad); the built-in stimulation is 0 at
    t = 0, so the muscle starts relaxed (its steady state). A user stimulation that starts
    above 0 starts in its steady state at that posture unless ``relaxed_start``.

    The run lasts ``duration`` s; the joint's range limit (100 deg, a hard stop) ends the
    flexion, so the peak velocity is reached before the limit.

    Side by side, the thesis's impulse-momentum joint integration (ω += F r dt / I,
    θ += ω dt, the same muscle model fed the same stimulation) is run on the same time
    grid; the largest angle difference is reported until either reaches 90 deg.
    """
    if load not in LOAD_NAMES:
        raise ValueError(f"unknown load {load!r}; choose one of {', '.join(LOAD_NAMES)}")
    if time is None:
        time, stimulation = maximal_stimulation(duration)
    rig = Rig.thumb(
        load=load,
        activation="methods",
        timestep=timestep,
        changes=changes,
        muscle_file=muscle_file,
    )
    try:
        (h,) = rig.muscles.values()  # the thumb's one muscle, FPL
        entry = registry.muscle(h.name)
        joint = entry.joint
        u = stimulation_schedule(time, stimulation, h.muscle.activation.delay)
        a0 = 0.0 if relaxed_start else u(0.0)
        rig.reset({joint: INERTIA_START_ANGLE}, activation=a0)
        inertia_kgm2 = float(mjcf.mass_matrix(rig.model, rig.data)[0, 0])
        arm = _signed_moment_arm(rig, entry, joint)
        rec = _recorder(rrd, rig)
        cols = run(rig, duration, stimulation={h.name: u}, recorder=rec)
        _finish(rec)
    finally:
        rig.close()
    im_angle = impulse_momentum(
        h.muscle,
        cols["time_s"],
        u,
        inertia_kgm2,
        activation=a0,
        moment_arm=arm,
        reference_angle=entry.reference_angle(),
    )
    t = cols["time_s"]
    angle, vel, acc = (
        cols[f"{joint}_angle_rad"],
        cols[f"{joint}_velocity_rad_s"],
        cols[f"{joint}_acceleration_rad_s2"],
    )
    both = np.cumprod((angle < INERTIA_STOP_ANGLE) & (im_angle < INERTIA_STOP_ANGLE)) > 0
    cols["impulse_momentum_angle_rad"] = im_angle
    i = int(np.argmax(vel))
    summary = {
        "experiment": f"inertia_{load}",
        "load": load,
        "load_mass_kg": mjcf.LOADS[load],
        "inertia_kgm2": inertia_kgm2,
        "peak_velocity_rad_s": float(vel[i]),
        "time_of_peak_velocity_s": float(t[i]),
        "peak_acceleration_rad_s2": float(acc.max()),
        "start_angle_rad": INERTIA_START_ANGLE,
        "max_angle_rad": float(angle.max()),
        "range_limit_rad": float(rig.model.jnt_range[rig.model.joint(joint).id][1]),
        "final_angle_rad": float(angle[-1]),
        "final_time_s": float(t[-1]),
        "impulse_momentum_compared_until_s": float(t[both][-1]),
        "impulse_momentum_max_angle_diff_rad": float(np.max(np.abs(angle - im_angle)[both])),
        "dt_s": timestep,
    }
    return Result(f"inertia_{load}", summary, cols)


def impulse_momentum(
    muscle: Musculotendon,
    time,
    u,
    inertia_kgm2: float,
    *,
    activation: float = 0.0,
    moment_arm: float = -thesis.FPL_IP_MOMENT_ARM,
    reference_angle: float = thesis.FPL_OPTIMAL_ANGLE,
) -> np.ndarray:
    """The thesis's joint integration: angular impulse = change of angular momentum.

    ω_{n+1} = ω_n - F_n r Δt / I, θ_{n+1} = θ_n + ω_{n+1} Δt, with the musculotendon
    length L = L_ref + r (θ - θ_ref) and the muscle advanced along L(θ_n) -> L(θ_{n+1}) by
    the coupling's second-order step (:meth:`Musculotendon.extrapolated_step`, u at the
    step's middle, as :func:`forearm_sim.coupling.simulation.run` holds it). The joint
    is integrated independently of MuJoCo (no constraint solver, the length along the
    actual path rather than predicted), so this checks MuJoCo's joint dynamics and the
    coupling's bookkeeping; its own error must stay below what it checks (with the
    first-order muscle step and u at the step's end it agreed with the first-order
    coupling to 0.9 mrad while both were about 16 mrad off the converged angle at 0.5 ms).

    Args:
        moment_arm: r = dL/dθ, m (default FPL's about the IP joint: -8.6 mm, flexion
            shortens it).
        reference_angle: θ_ref, rad, where L = L_ref (default FPL's 0.52 rad).

    Returns:
        Joint angle, rad, at ``time``.
    """
    r = moment_arm
    l_ref = muscle.reference_mtu_length()

    def length(theta):
        return l_ref + r * (theta - reference_angle)

    theta, omega = INERTIA_START_ANGLE, 0.0
    state = muscle.equilibrium(length(theta), activation)
    force = muscle.force(state, length(theta))
    out = np.empty(len(time))
    out[0] = theta
    for k in range(1, len(time)):
        dt = time[k] - time[k - 1]
        omega += -force * r * dt / inertia_kgm2
        start = length(theta)
        theta += omega * dt
        u_mid = u(time[k] - 0.5 * dt)
        state, step = muscle.extrapolated_step(state, u_mid, start, length(theta), dt)
        force = step.force
        out[k] = theta
    return out


# --- Torque-motor stretches ------------------------------------------------------------


# Per model (the joint's inertia sets them): the phalanx or the hand on its servo.
STRETCH_TIMESTEP = {registry.Model.THUMB: 5e-5, registry.Model.WRIST: 2.5e-4}
SERVO_KP = {registry.Model.THUMB: 100.0, registry.Model.WRIST: 2000.0}  # N m/rad: >> muscle
SETTLE = 0.05  # s before the ramp
AFTER = 0.10  # s after the ramp
# Static stiffness is read in a window after the ramp's end: after the motor's transient,
# before the CC has yielded much (the model has no reflexes; the thesis read "after
# transients, before reflexes"). The model's own transients set the start: the FPL
# phalanx (7.5e-7 kg m^2) on its 100 N m/rad servo settles within 0.5 ms of the ramp's
# end, the hand (3.0e-3 kg m^2) on its 2000 N m/rad servo within about 10 ms. Reading
# FPL 10-20 ms after the ramp (session 1) let the CC take 40-76 % of the stretch there
# and halved the recovered fibre stiffness. LATE_WINDOW is reported beside it.
STATIC_WINDOW = {  # s after the ramp's end
    registry.Model.THUMB: (0.001, 0.003),
    registry.Model.WRIST: (0.010, 0.020),
}

LATE_WINDOW = (0.010, 0.020)  # s after the ramp's end


def activation_for_torque(
    muscle: Musculotendon, l_mtu: float, torque_nm: float, arm: float
) -> float:
    """Steady activation at which the muscle holds ``torque_nm`` (N m) isometrically at
    ``l_mtu`` (m) with moment arm ``arm`` (m).

    Raises:
        ValueError: ``torque_nm`` is not > 0, or outside what the muscle holds there.
    """
    target = torque_nm / arm

    def excess(a):
        return muscle.force(muscle.equilibrium(l_mtu, a), l_mtu) - target

    if not (torque_nm > 0 and math.isfinite(torque_nm)):
        raise ParameterError(
            f"torque_nm must be a finite number > 0, got {torque_nm!r}", "torque_nm"
        )
    if excess(1e-9) > 0:
        raise ParameterError(
            f"torque_nm {torque_nm!r} is below the smallest hold torque here "
            f"({(excess(1e-9) + target) * arm:.3g} N m, the relaxed muscle's)",
            "torque_nm",
        )
    if excess(1.0) < 0:
        raise ParameterError(
            f"torque_nm {torque_nm!r} N m exceeds what the muscle holds at full "
            f"activation here ({(excess(1.0) + target) * arm:.3f} N m)",
            "torque_nm",
        )
    return float(optimize.brentq(excess, 1e-9, 1.0, xtol=1e-12))


def _fl_slope(muscle: Musculotendon, activation: float, l_mtu: float) -> float:
    """How fast the isometric force capacity act FL Po changes with the musculotendon
    length on the kinematic F-L axis, N/m (0 on the cc axis: there F-L follows the CC)."""
    p = muscle.params
    if p.force_length_axis is not ForceLengthAxis.KINEMATIC:
        return 0.0
    x = float(muscle.force_length_position(0.0, l_mtu)[0])
    dfl = curves.force_length(x, p.fl_width_short, p.fl_width_long)[1]
    return activation * p.max_isometric_force * dfl / p.optimal_fiber_length


def stretch(
    *,
    muscle: str = "fpl",
    amplitude_deg: float,
    duration_ms: float,
    torque_nm: float | None = None,
    activation: float | None = None,
    direction: Direction | str = Direction.STRETCH,
    rrd: Path | None = None,
    changes: Mapping[str, float] | None = None,
    muscle_file: str | Path | None = None,
) -> Result:
    """An isovelocity rotation by the torque motor from an isometric hold.

    The hold is at the muscle's reference posture (FPL: 0.52 rad; ECRB: neutral), at the
    steady stimulation that holds ``torque_nm`` (found here) or at ``activation``, the
    model's other joints locked. ``stretch`` lengthens the muscle, ``release`` shortens
    it; which way the joint turns for that is the tendon Jacobian's sign (FPL: IP
    extension; ECRB: wrist flexion). Static stiffness is Δtorque/Δangle between the hold
    and a window after the ramp (after the motor's transient: :data:`STATIC_WINDOW`,
    thumb 1-3 ms, wrist 10-20 ms); the muscle's part, in N/mm, is its force change over
    its length change, also at the ramp's end and in :data:`LATE_WINDOW`. Where the joint
    has passive stiffness (the wrist) the motor's torque includes it and the hand's
    inertia, as in the thesis's measured total torque.

    Args:
        amplitude_deg: Rotation, deg, in [0.001, 30] (:data:`AMPLITUDE_RANGE_DEG`).
        duration_ms: Ramp duration, ms, in (0, 1000].
        torque_nm: Hold torque, N m (or give ``activation``).
        activation: Hold activation in (0, 1] (or give ``torque_nm``).
        direction: :class:`Direction`.

    Raises:
        ValueError: an argument out of range (the message names it).
    """
    entry = registry.muscle(muscle)
    try:
        direction = Direction(direction)
    except ValueError:
        raise ParameterError(
            f"direction must be stretch or release, got {direction!r}", "direction"
        ) from None
    lo, hi = AMPLITUDE_RANGE_DEG
    if not (lo <= amplitude_deg <= hi and math.isfinite(amplitude_deg)):
        raise ParameterError(
            f"amplitude_deg must be in [{lo:g}, {hi:g}], got {amplitude_deg!r}", "amplitude_deg"
        )
    lo, hi = DURATION_RANGE_MS
    if not (lo < duration_ms <= hi and math.isfinite(duration_ms)):
        raise ParameterError(
            f"duration_ms must be in ({lo:g}, {hi:g}], got {duration_ms!r}", "duration_ms"
        )
    if (torque_nm is None) == (activation is None):
        raise ParameterError(
            "give exactly one of torque_nm or activation", "torque_nm", "activation"
        )
    dt = STRETCH_TIMESTEP[entry.model]
    joint, arm, theta0 = entry.joint, entry.moment_arm(), entry.reference_angle()
    rig = Rig.of(muscle, timestep=dt, changes=changes, muscle_file=muscle_file)
    try:
        h = rig.muscles[muscle]
        rig.reset(dict(entry.reference_posture))
        l0 = h.mtu_length(rig.data)
        if torque_nm is not None:
            activation = activation_for_torque(h.muscle, l0, torque_nm, arm)
        elif not (0 < activation <= 1):
            raise ParameterError(f"activation must be in (0, 1], got {activation!r}", "activation")
        rig.reset(dict(entry.reference_posture), activation={muscle: activation})
        f0 = h.force(rig.data)
        # +1 where the joint's positive turn lengthens the muscle (dL/dθ > 0).
        lengthens = math.copysign(1.0, _signed_moment_arm(rig, entry, joint))
        sign = lengthens if direction is Direction.STRETCH else -lengthens
        amp = math.radians(amplitude_deg)
        ramp = duration_ms * 1e-3
        motor = rig.model.actuator(f"{joint}_motor").id
        inertia_joint = float(
            mjcf.mass_matrix(rig.model, rig.data)[rig.joint(joint)[1], rig.joint(joint)[1]]
        )
        kp = SERVO_KP[entry.model]
        mjcf.set_servo(rig.model, f"{joint}_motor", kp=kp, inertia=inertia_joint)
        mjcf.enable_motor(rig.model)
        _lock_all(rig, entry, except_joint=joint)
        # The muscle's joint torque at the hold is -F dL/dθ; the servo's target is offset
        # so that its torque cancels it at theta0.
        muscle_torque = -f0 * arm * lengthens
        offset = -muscle_torque / kp

        def control(r, t):
            s = min(max((t - SETTLE) / ramp, 0.0), 1.0)
            r.data.ctrl[motor] = theta0 + offset + sign * amp * s

        cols = _motor_run(rig, muscle, activation, SETTLE + ramp + AFTER, control, rrd)
    finally:
        rig.close()
    t = cols["time_s"]
    before = (t >= SETTLE - 0.02) & (t <= SETTLE)
    at_end = np.zeros_like(before)
    at_end[int(np.argmin(np.abs(t - (SETTLE + ramp))))] = True

    def change(series, window):
        """Mean of a series over a window after the ramp's end minus its mean at the hold."""
        if window is None:
            sel = at_end
        else:
            sel = (t >= SETTLE + ramp + window[0]) & (t <= SETTLE + ramp + window[1])
        return float(cols[series][sel].mean() - cols[series][before].mean())

    def muscle_stiffness(window):
        """Muscle force change over musculotendon length change, N/m."""
        return abs(change(f"{muscle}_force_N", window) / change(f"{muscle}_mtu_length_m", window))

    def cc_share(window):
        """Fraction of the musculotendon length change taken up by the CC."""
        return change(f"{muscle}_cc_length_m", window) / change(f"{muscle}_mtu_length_m", window)

    window = STATIC_WINDOW[entry.model]
    # The motor's settling: from the ramp's end until the joint's speed stays below 2 %
    # of the ramp's (the static window must start after it).
    speed = np.abs(cols[f"{joint}_velocity_rad_s"])
    moving = np.flatnonzero((t >= SETTLE + ramp) & (speed > 0.02 * amp / ramp))
    settle = float(t[moving[-1]] - (SETTLE + ramp)) if moving.size else 0.0
    d_theta = change(f"{joint}_angle_rad", window)
    d_total = change(f"{joint}_motor_torque_Nm", window)
    force = cols[f"{muscle}_force_N"]
    k = h.muscle.series_stiffness(f0, activation)
    cols["muscle_torque_Nm"] = force * arm
    summary = {
        "experiment": f"stretch_{muscle}",
        "muscle": muscle,
        "direction": direction.value,
        "amplitude_deg": amplitude_deg,
        "duration_ms": duration_ms,
        "torque_Nm": torque_nm if torque_nm is not None else float(f0 * arm),
        "activation": float(activation),
        "initial_force_N": float(f0),
        "angle_change_rad": float(d_theta),
        "static_window_ms": [window[0] * 1e3, window[1] * 1e3],
        "motor_settle_ms": settle * 1e3,
        "static_stiffness_Nm_per_rad": float(abs(d_total / d_theta)),
        "static_stiffness_N_per_mm": muscle_stiffness(window) / 1e3,
        "ramp_end_stiffness_N_per_mm": muscle_stiffness(None) / 1e3,
        "late_window_ms": [LATE_WINDOW[0] * 1e3, LATE_WINDOW[1] * 1e3],
        "late_stiffness_N_per_mm": muscle_stiffness(LATE_WINDOW) / 1e3,
        "cc_share_of_stretch_ramp_end": cc_share(None),
        "cc_share_of_stretch_static": cc_share(window),
        "cc_share_of_stretch_late": cc_share(LATE_WINDOW),
        "model_series_stiffness_N_per_mm": float(k.series / 1e3),
        "model_series_stiffness_Nm_per_rad": float(k.series * arm**2),
        "tendon_stiffness_N_per_mm": float(k.tendon / 1e3),
        "secf_stiffness_N_per_mm": float(k.fibre / 1e3),
        "fl_slope_N_per_mm": _fl_slope(h.muscle, activation, l0) / 1e3,
        "dt_s": dt,
    }
    passive = float(rig.model.jnt_stiffness[rig.model.joint(joint).id])
    if passive > 0:
        summary["passive_stiffness_Nm_per_rad"] = passive
        summary["hand_inertia_kgm2"] = inertia_joint
    return Result(f"stretch_{muscle}", summary, cols)


# --- Quick release (ch.2 §2.3, fig. 2.2) -------------------------------------------------

# The subject holds an isometric contraction against the torque motor (0.25 / 0.75 /
# 1.25 N m at 10, 30 or 40 deg of IP flexion); the motor's torque is then stepped down
# (concentric) or up (eccentric) while the effort, the stimulation here, stays constant.
# Torque, angle and angular velocity are recorded; the force at peak velocity is one point
# of the force-velocity relation (forearm_sim.experiments.estimation reads it).
#
# The apparatus: the motor drives the phalanx through a shaft whose inertia the thesis does
# not print; here it is the thesis's Ismall load bar (50 g at 7 cm, 2.45e-4 kg m^2), on the
# motor's side of the torque transducer. The transducer reads the torque between the
# phalanx and the shaft, tau = F r - I_phalanx * acceleration: at peak velocity exactly
# the muscle's torque. The torque step is a 2 ms ramp (a motor's torque cannot jump).

APPARATUS_LOAD = "small"  # the shaft's inertia: Ismall (see above)
RELEASE_TIMESTEP = 1e-4  # s: the shaft-loaded phalanx on its SEC rings at about 12 Hz
RELEASE_HOLD_S = 0.05  # s of isometric hold before the step
RELEASE_RAMP_S = 0.002  # s: the torque step's ramp
RELEASE_AFTER_S = 0.15  # s recorded after the step


def quick_release(
    *,
    start_angle_deg: float,
    step_torque_nm: float,
    hold_torque_nm: float | None = None,
    activation: float | None = None,
    muscle: str = "fpl",
    after_s: float = RELEASE_AFTER_S,
    rrd: Path | None = None,
    changes: Mapping[str, float] | None = None,
    muscle_file: str | Path | None = None,
) -> Result:
    """A torque step from an isometric hold, stimulation constant (thesis fig. 2.2).

    Args:
        hold_torque_nm: Isometric hold torque, N m, > 0; the steady stimulation that holds
            it at the start angle is found here (as the subject's effort). Or give
        activation: The hold's activation (the effort), in (0, 1].
        start_angle_deg: IP flexion of the hold, deg.
        step_torque_nm: Motor torque after the step, N m, >= 0: below the hold a
            concentric release, above it an eccentric step.
        after_s: Time recorded after the step, s.
        changes, muscle_file: The muscle (see :func:`forearm_sim.coupling.simulation.Rig.of`).

    Returns:
        Columns ``time_s``, ``ip_angle_rad``, ``ip_velocity_rad_s``,
        ``transducer_torque_Nm`` (flexion positive) and the rig's standard series; the
        summary has the hold, the step and the peak velocity's sample.
    """
    entry = registry.muscle(muscle)
    if entry.model is not registry.Model.THUMB:
        raise ParameterError(
            f"quick release is a thumb experiment, got muscle {muscle!r}", "muscle"
        )
    if (hold_torque_nm is None) == (activation is None):
        raise ParameterError(
            "give exactly one of hold_torque_nm or activation", "hold_torque_nm", "activation"
        )
    if activation is not None and not 0 < activation <= 1:
        raise ParameterError(f"activation must be in (0, 1], got {activation!r}", "activation")
    if not (math.isfinite(step_torque_nm) and step_torque_nm >= 0):
        raise ParameterError(
            f"step_torque_nm must be a finite number >= 0, got {step_torque_nm!r}", "step_torque_nm"
        )
    if not (math.isfinite(start_angle_deg) and -10.0 < start_angle_deg < 100.0):
        raise ParameterError(
            f"start_angle_deg must be within the joint's range (-10, 100), got {start_angle_deg!r}",
            "start_angle_deg",
        )
    rig = Rig.of(
        muscle,
        load=APPARATUS_LOAD,
        timestep=RELEASE_TIMESTEP,
        changes=changes,
        muscle_file=muscle_file,
    )
    try:
        h = rig.muscles[muscle]
        theta0 = math.radians(start_angle_deg)
        rig.reset({entry.joint: theta0})
        arm = -_signed_moment_arm(rig, entry, entry.joint)  # > 0: the muscle flexes
        if activation is None:
            activation = activation_for_torque(
                h.muscle, h.mtu_length(rig.data), hold_torque_nm, arm
            )
        rig.reset({entry.joint: theta0}, activation={muscle: activation})
        hold = h.force(rig.data) * arm
        motor = f"{entry.joint}_motor"
        mjcf.set_torque_motor(rig.model, motor)
        mjcf.enable_motor(rig.model)
        i_motor = rig.model.actuator(motor).id
        dof = rig.joint(entry.joint)[1]
        inertia = float(mjcf.mass_matrix(rig.model, rig.data)[dof, dof])
        i_phalanx = inertia - mjcf.LOADS[APPARATUS_LOAD] * thesis.LOAD_BAR_RADIUS**2

        def control(r, t):
            s = min(max((t - RELEASE_HOLD_S) / RELEASE_RAMP_S, 0.0), 1.0)
            r.data.ctrl[i_motor] = -(hold + (step_torque_nm - hold) * s)

        cols = _motor_run(
            rig, muscle, activation, RELEASE_HOLD_S + RELEASE_RAMP_S + after_s, control, rrd
        )
    finally:
        rig.close()
    joint = entry.joint
    force = cols[f"{muscle}_force_N"]
    acc = cols[f"{joint}_acceleration_rad_s2"]
    cols["transducer_torque_Nm"] = force * arm - i_phalanx * acc
    velocity = cols[f"{joint}_velocity_rad_s"]
    after = cols["time_s"] > RELEASE_HOLD_S
    concentric = step_torque_nm < hold
    k = np.flatnonzero(after)[np.argmax((velocity if concentric else -velocity)[after])]
    summary = {
        "experiment": "quick_release",
        "muscle": muscle,
        "direction": "concentric" if concentric else "eccentric",
        "start_angle_deg": start_angle_deg,
        "hold_torque_Nm": float(hold),
        "step_torque_Nm": step_torque_nm,
        "activation": float(activation),
        "moment_arm_m": arm,
        "release_s": RELEASE_HOLD_S,
        "ramp_s": RELEASE_RAMP_S,
        "apparatus_inertia_kgm2": inertia - i_phalanx,
        "phalanx_inertia_kgm2": i_phalanx,
        "peak_velocity_rad_s": float(velocity[k]),
        "time_of_peak_velocity_s": float(cols["time_s"][k]),
        "angle_at_peak_velocity_rad": float(cols[f"{joint}_angle_rad"][k]),
        "force_at_peak_velocity_N": float(force[k]),
        "max_angle_rad": float(cols[f"{joint}_angle_rad"].max()),
        "min_angle_rad": float(cols[f"{joint}_angle_rad"].min()),
        "dt_s": RELEASE_TIMESTEP,
    }
    return Result("quick_release", summary, cols)


# --- ECRB electrical stimulation ---------------------------------------------------------

TRAIN = dict(start=0.2, duration=0.8, rate=60.0, width=0.2e-3, fs=20000.0, total=1.6)


def pulse_train(
    *,
    start=TRAIN["start"],
    duration=TRAIN["duration"],
    rate=TRAIN["rate"],
    width=TRAIN["width"],
    fs=TRAIN["fs"],
    total=TRAIN["total"],
):
    """Surface-recorded stimulation train: 0.2 ms pulses at 60 pps for 800 ms (synthetic,
    sampled at 20 kHz). Returns (time s, signal V).

    Each pulse is recorded biphasic (+1 V then -1 V, 0.1 ms each), as a surface electrode
    sees a stimulus: the signal has zero mean, so the EMG pipeline's mean removal leaves
    the silent stretches at 0. (A unipolar 0/1 V train has a mean of 0.01 V that
    rectification turned into a baseline of a third of the peak before and after the train.)
    """
    t = np.arange(0.0, total, 1.0 / fs)
    phase = np.mod(t - start, 1.0 / rate)
    on = (t >= start) & (t < start + duration)
    return t, np.where(on & (phase < width / 2), 1.0, 0.0) - np.where(
        on & (phase >= width / 2) & (phase < width), 1.0, 0.0
    )


def stimulate(
    *,
    muscle: str = "ecrb",
    rrd: Path | None = None,
    timestep: float = 5e-4,
    relaxed_start: bool = False,
    changes: Mapping[str, float] | None = None,
    muscle_file: str | Path | None = None,
) -> Result:
    """A wrist muscle (default ECRB) driven by its processed stimulation train, the wrist
    locked at neutral.

    The train is processed like EMG (rectified, 3 Hz dual-pass Butterworth, normalised to
    its peak: the amplitude is unknown, so only time courses compare). The extension and
    radial-deviation torques are the locks' torques about flexion and deviation (positive:
    extension, radial), so a flexor's or an ulnar muscle's are negative; their peaks are
    the samples of largest magnitude. The transducer forces are those torques over the
    transducers' distances (5.5 cm dorsum, 6.7 cm radial side). The moment-arm ratio is
    the path's, signed by the tendon Jacobian at neutral.
    """
    entry = registry.muscle(muscle)
    if entry.model is not registry.Model.WRIST:
        wrist = ", ".join(registry.names(registry.Model.WRIST))
        raise ValueError(f"muscle {muscle!r} does not cross the wrist; choose one of {wrist}")
    t_raw, raw = pulse_train()
    u = signals.stimulation_from_emg(raw, fs=TRAIN["fs"])
    t = t_raw[::20]
    u = u[::20]
    name = f"stimulate_{muscle}"
    result = isometric(
        t,
        u,
        muscle=muscle,
        name=name,
        rrd=rrd,
        timestep=timestep,
        relaxed_start=relaxed_start,
        changes=changes,
        muscle_file=muscle_file,
    )
    cols = dict(result.columns)
    ext = cols["flexion_constraint_torque_Nm"]
    dev = cols["deviation_constraint_torque_Nm"]
    i = int(np.argmax(np.abs(ext)))
    j = int(np.argmax(np.abs(dev)))
    end = int(np.argmin(np.abs(cols["time_s"] - (TRAIN["start"] + TRAIN["duration"]))))
    ext_lever = thesis.EXTENSION_TRANSDUCER_DISTANCE
    dev_lever = thesis.DEVIATION_TRANSDUCER_DISTANCE
    cols["extension_transducer_force_N"] = ext / ext_lever
    cols["deviation_transducer_force_N"] = dev / dev_lever
    arm_fe, arm_dev = _neutral_moment_arms(entry)
    summary = {
        "experiment": name,
        "muscle": muscle,
        "peak_extension_torque_Nm": float(ext[i]),
        "peak_deviation_torque_Nm": float(dev[j]),
        "torque_ratio": float(ext[i] / dev[i]),
        "torque_ratio_end_of_train": float(ext[end] / dev[end]),
        "moment_arm_ratio": arm_fe / arm_dev,
        **entry.stimulation_reference,
        "peak_extension_transducer_force_N": float(ext[i] / ext_lever),
        "peak_deviation_transducer_force_N": float(dev[j] / dev_lever),
        "peak_force_N": result.summary["peak_force_N"],
        "time_to_peak_s": result.summary["time_to_peak_s"],
    }
    return Result(name, summary, cols)


def _neutral_moment_arms(entry: registry.MuscleEntry) -> tuple[float, float]:
    """The muscle's signed moment arms dL/dθ about flexion and deviation at its reference
    posture, m (radius from the path, sign from the tendon Jacobian)."""
    rig = Rig.of(entry.name)
    try:
        rig.reset(dict(entry.reference_posture))
        return tuple(_signed_moment_arm(rig, entry, j) for j in ("flexion", "deviation"))
    finally:
        rig.close()
