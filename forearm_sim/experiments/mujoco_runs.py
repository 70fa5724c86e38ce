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
from forearm_sim import thesis
from forearm_sim.coupling.simulation import Rig, run, stimulation_schedule
from forearm_sim.experiments.muscle import rise_times
from forearm_sim.io.recording import RunRecorder
from forearm_sim.muscle import curves, signals
from forearm_sim.muscle import reconstruction as rc
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import ForceLengthAxis

MUSCLES = ("fpl", "ecrb")
LOAD_NAMES = ("small", "medium", "large")


@dataclasses.dataclass(frozen=True)
class Result:
    """One experiment's outcome."""

    name: str
    summary: dict
    columns: dict


def _check_muscle(muscle):
    if muscle not in MUSCLES:
        raise ValueError(f"unknown muscle {muscle!r}; choose one of {', '.join(MUSCLES)}")


def _rig(muscle, **kwargs) -> tuple[Rig, str, float]:
    """The rig, its main joint and the muscle's moment arm about it."""
    if muscle == "fpl":
        return Rig.thumb(**kwargs), "ip", thesis.FPL_IP_MOMENT_ARM
    kwargs.pop("load", None)
    return Rig.wrist(**kwargs), "flexion", rc.ECRB_EXTENSION_MOMENT_ARM


def _recorder(rrd, rig):
    return RunRecorder(rrd, rig.model) if rrd is not None else None


def _finish(recorder):
    if recorder is not None:
        recorder.close()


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
) -> Result:
    """Isometric contraction: FPL with the IP joint locked at 0.52 rad (the optimal
    angle), or ECRB with the wrist locked at neutral.

    ``changes`` (here and in the other experiments): muscle parameter name -> value, SI
    (:func:`forearm_sim.muscle.variation.with_changes`).

    Args:
        time, stimulation: The stimulation trace (processed, in [0, 1]); the
            electromechanical delay is applied.
        relaxed_start: Start at activation 0; by default the run starts in the steady
            state of its first (delayed) stimulation sample.
    """
    _check_muscle(muscle)
    rig, joint, arm = _rig(muscle, timestep=timestep, changes=changes)
    try:
        angle = thesis.FPL_OPTIMAL_ANGLE if muscle == "fpl" else 0.0
        h = rig.muscles[muscle]
        u = stimulation_schedule(time, stimulation, h.muscle.activation.delay)
        rig.reset({joint: angle}, activation=0.0 if relaxed_start else u(0.0))
        for lock in ("ip_lock",) if muscle == "fpl" else ("flexion_lock", "deviation_lock"):
            rig.lock(lock, angle=angle if lock != "deviation_lock" else 0.0)
        rec = _recorder(rrd, rig)
        cols = run(rig, float(time[-1]), stimulation={muscle: u}, recorder=rec)  # from t = 0
        _finish(rec)
    finally:
        rig.close()
    force = cols[f"{muscle}_force_N"]
    torque = np.abs(cols[f"{joint}_constraint_torque_Nm"])
    i = int(np.argmax(force))
    po = h.muscle.params.max_isometric_force
    summary = {
        "experiment": name,
        "muscle": muscle,
        "peak_force_N": float(force[i]),
        "peak_force_rel": float(force[i] / po),
        **rise_times(cols["time_s"], force),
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
    load: str,
    *,
    duration: float = 0.35,
    rrd: Path | None = None,
    timestep: float = 5e-4,
    time=None,
    stimulation=None,
    relaxed_start: bool = False,
    changes: Mapping[str, float] | None = None,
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
    rig = Rig.thumb(load=load, activation="methods", timestep=timestep, changes=changes)
    try:
        h = rig.muscles["fpl"]
        u = stimulation_schedule(time, stimulation, h.muscle.activation.delay)
        a0 = 0.0 if relaxed_start else u(0.0)
        rig.reset({"ip": INERTIA_START_ANGLE}, activation=a0)
        inertia_kgm2 = float(mjcf.mass_matrix(rig.model, rig.data)[0, 0])
        rec = _recorder(rrd, rig)
        cols = run(rig, duration, stimulation={"fpl": u}, recorder=rec)
        _finish(rec)
    finally:
        rig.close()
    im_angle = impulse_momentum(h.muscle, cols["time_s"], u, inertia_kgm2, activation=a0)
    t = cols["time_s"]
    angle, vel, acc = (
        cols["ip_angle_rad"],
        cols["ip_velocity_rad_s"],
        cols["ip_acceleration_rad_s2"],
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
        "range_limit_rad": float(rig.model.jnt_range[rig.model.joint("ip").id][1]),
        "final_angle_rad": float(angle[-1]),
        "final_time_s": float(t[-1]),
        "impulse_momentum_compared_until_s": float(t[both][-1]),
        "impulse_momentum_max_angle_diff_rad": float(np.max(np.abs(angle - im_angle)[both])),
        "dt_s": timestep,
    }
    return Result(f"inertia_{load}", summary, cols)


def impulse_momentum(
    muscle: Musculotendon, time, u, inertia_kgm2: float, *, activation: float = 0.0
) -> np.ndarray:
    """The thesis's joint integration: angular impulse = change of angular momentum.

    ω_{n+1} = ω_n + F_n r Δt / I, θ_{n+1} = θ_n + ω_{n+1} Δt, with the FPL length
    L = L_ref - r (θ - 0.52) and the muscle advanced by its implicit step.

    Returns:
        IP angle, rad, at ``time``.
    """
    r = thesis.FPL_IP_MOMENT_ARM
    l_ref = muscle.reference_mtu_length()

    def length(theta):
        return l_ref - r * (theta - thesis.FPL_OPTIMAL_ANGLE)

    theta, omega = INERTIA_START_ANGLE, 0.0
    state = muscle.equilibrium(length(theta), activation)
    force = muscle.force(state, length(theta))
    out = np.empty(len(time))
    out[0] = theta
    for k in range(1, len(time)):
        dt = time[k] - time[k - 1]
        omega += force * r * dt / inertia_kgm2
        theta += omega * dt
        state, step = muscle.step(state, u(time[k]), length(theta), dt)
        force = step[3]
        out[k] = theta
    return out


# --- Torque-motor stretches ------------------------------------------------------------


STRETCH_TIMESTEP = {"fpl": 5e-5, "ecrb": 2.5e-4}
SERVO_KP = {"fpl": 100.0, "ecrb": 2000.0}  # N m/rad: far stiffer than the muscle
HOLD_ANGLE = {"fpl": thesis.FPL_OPTIMAL_ANGLE, "ecrb": 0.0}
SETTLE = 0.05  # s before the ramp
AFTER = 0.10  # s after the ramp
# Static stiffness is read in a window after the ramp's end: after the motor's transient,
# before the CC has yielded much (the model has no reflexes; the thesis read "after
# transients, before reflexes"). The model's own transients set the start: the FPL
# phalanx (7.5e-7 kg m^2) on its 100 N m/rad servo settles within 0.5 ms of the ramp's
# end, the hand (3.0e-3 kg m^2) on its 2000 N m/rad servo within about 10 ms. Reading
# FPL 10-20 ms after the ramp (session 1) let the CC take 40-76 % of the stretch there
# and halved the recovered fibre stiffness. LATE_WINDOW is reported beside it.
STATIC_WINDOW = {"fpl": (0.001, 0.003), "ecrb": (0.010, 0.020)}  # s after the ramp's end
LATE_WINDOW = (0.010, 0.020)  # s after the ramp's end


def activation_for_torque(muscle: Musculotendon, l_mtu: float, torque: float, arm: float) -> float:
    """Steady activation at which the muscle holds ``torque`` isometrically at ``l_mtu``."""
    target = torque / arm

    def excess(a):
        return muscle.force(muscle.equilibrium(l_mtu, a), l_mtu) - target

    if not (torque > 0 and math.isfinite(torque)):
        raise ValueError(f"--torque-Nm must be a finite number > 0, got {torque!r}")
    if excess(1e-9) > 0:
        raise ValueError(
            f"--torque-Nm {torque!r} is below the smallest hold torque here "
            f"({(excess(1e-9) + target) * arm:.3g} N m, the relaxed muscle's)"
        )
    if excess(1.0) < 0:
        raise ValueError(
            f"torque {torque!r} N m exceeds what the muscle holds at full "
            f"activation here ({(excess(1.0) + target) * arm:.3f} N m)"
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


def series_stiffness(muscle: Musculotendon, force: float, activation: float):
    """(k_series, k_tendon, k_fibre) of the model at a force and activation, N/m."""
    p = muscle.params
    kf = curves.secf_stiffness(
        activation, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
    )
    strain = curves.tendon_strain(force / p.tendon_csa, int(p.tendon_model), p.tendon_line_modulus)
    _, modulus = curves.tendon_stress(strain + 1e-12, int(p.tendon_model), p.tendon_line_modulus)
    kt = modulus * p.tendon_csa / p.tendon_slack_length
    return 1.0 / (1.0 / kf + 1.0 / kt), kt, kf


def stretch(
    *,
    muscle: str = "fpl",
    amplitude_deg: float,
    duration_ms: float,
    torque_nm: float | None = None,
    activation: float | None = None,
    direction: str = "stretch",
    rrd: Path | None = None,
    changes: Mapping[str, float] | None = None,
) -> Result:
    """An isovelocity rotation by the torque motor from an isometric hold.

    The hold is at 0.52 rad (FPL) or neutral (ECRB), at the steady stimulation that holds
    ``torque_nm`` (found here) or at ``activation``. ``stretch`` lengthens the muscle
    (IP extension, wrist flexion), ``release`` shortens it. Static stiffness is
    Δtorque/Δangle between the hold and a window after the ramp (after the motor's
    transient: :data:`STATIC_WINDOW`, FPL 1-3 ms, ECRB 10-20 ms); the muscle's part, in
    N/mm, is its force change over its length change, also at the ramp's end and in
    :data:`LATE_WINDOW`.
    For ECRB the motor's torque includes the hand's inertia and the passive wrist
    stiffness, as in the thesis's measured total torque.
    """
    _check_muscle(muscle)
    if direction not in ("stretch", "release"):
        raise ValueError(f"--direction must be stretch or release, got {direction!r}")
    if not (0 < amplitude_deg <= 30 and math.isfinite(amplitude_deg)):
        raise ValueError(f"--amplitude-deg must be in (0, 30], got {amplitude_deg!r}")
    if not (0 < duration_ms <= 1000 and math.isfinite(duration_ms)):
        raise ValueError(f"--duration-ms must be in (0, 1000], got {duration_ms!r}")
    if (torque_nm is None) == (activation is None):
        raise ValueError("give exactly one of --torque-Nm or --activation")
    dt = STRETCH_TIMESTEP[muscle]
    rig, joint, arm = _rig(muscle, timestep=dt, changes=changes)
    try:
        h = rig.muscles[muscle]
        theta0 = HOLD_ANGLE[muscle]
        rig.reset({joint: theta0})
        l0 = h.mtu_length(rig.data)
        if torque_nm is not None:
            activation = activation_for_torque(h.muscle, l0, torque_nm, arm)
        elif not (0 < activation <= 1):
            raise ValueError(f"--activation must be in (0, 1], got {activation!r}")
        rig.reset({joint: theta0}, activation=activation)
        f0 = h.force(rig.data)
        # Lengthening is extension for FPL (dL/dθ < 0) and flexion for ECRB (dL/dθ > 0).
        lengthens = -1.0 if muscle == "fpl" else 1.0
        sign = lengthens if direction == "stretch" else -lengthens
        amp = math.radians(amplitude_deg)
        ramp = duration_ms * 1e-3
        motor = rig.model.actuator(f"{joint}_motor").id
        inertia_joint = float(
            mjcf.mass_matrix(rig.model, rig.data)[rig.joint(joint)[1], rig.joint(joint)[1]]
        )
        kp = SERVO_KP[muscle]
        mjcf.set_servo(rig.model, f"{joint}_motor", kp=kp, inertia=inertia_joint)
        mjcf.enable_motor(rig.model)
        if muscle == "ecrb":
            rig.lock("deviation_lock", angle=0.0)
        # The muscle's joint torque at the hold is -F dL/dθ = F r (FPL) or -F r (ECRB); the
        # servo's target is offset so that its torque cancels it at theta0.
        muscle_torque = -f0 * arm * (-1.0 if muscle == "fpl" else 1.0)
        offset = -muscle_torque / kp

        def control(r, t):
            s = min(max((t - SETTLE) / ramp, 0.0), 1.0)
            r.data.ctrl[motor] = theta0 + offset + sign * amp * s

        control(rig, 0.0)
        rec = _recorder(rrd, rig)
        cols = run(
            rig,
            SETTLE + ramp + AFTER,
            stimulation={muscle: lambda t: activation},
            control=control,
            recorder=rec,
        )
        _finish(rec)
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

    window = STATIC_WINDOW[muscle]
    # The motor's settling: from the ramp's end until the joint's speed stays below 2 %
    # of the ramp's (the static window must start after it).
    speed = np.abs(cols[f"{joint}_velocity_rad_s"])
    moving = np.flatnonzero((t >= SETTLE + ramp) & (speed > 0.02 * amp / ramp))
    settle = float(t[moving[-1]] - (SETTLE + ramp)) if moving.size else 0.0
    d_theta = change(f"{joint}_angle_rad", window)
    d_total = change(f"{joint}_motor_torque_Nm", window)
    force = cols[f"{muscle}_force_N"]
    k_series, k_t, k_f = series_stiffness(h.muscle, f0, activation)
    cols["muscle_torque_Nm"] = force * arm
    summary = {
        "experiment": f"stretch_{muscle}",
        "muscle": muscle,
        "direction": direction,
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
        "model_series_stiffness_N_per_mm": float(k_series / 1e3),
        "model_series_stiffness_Nm_per_rad": float(k_series * arm**2),
        "tendon_stiffness_N_per_mm": float(k_t / 1e3),
        "secf_stiffness_N_per_mm": float(k_f / 1e3),
        "fl_slope_N_per_mm": _fl_slope(h.muscle, activation, l0) / 1e3,
        "dt_s": dt,
    }
    if muscle == "ecrb":
        summary["passive_stiffness_Nm_per_rad"] = rc.WRIST_PASSIVE_STIFFNESS
        summary["hand_inertia_kgm2"] = inertia_joint
    return Result(f"stretch_{muscle}", summary, cols)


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
    rrd: Path | None = None,
    timestep: float = 5e-4,
    relaxed_start: bool = False,
    changes: Mapping[str, float] | None = None,
) -> Result:
    """ECRB driven by its processed stimulation train, wrist locked at neutral.

    The train is processed like EMG (rectified, 3 Hz dual-pass Butterworth, normalised to
    its peak: the amplitude is unknown, so only time courses compare). Extension and
    radial-deviation torques are the locks' torques; the transducer forces are those
    torques over the transducers' distances (5.5 cm dorsum, 6.7 cm radial side).
    """
    t_raw, raw = pulse_train()
    u = signals.stimulation_from_emg(raw, fs=TRAIN["fs"])
    t = t_raw[::20]
    u = u[::20]
    result = isometric(
        t,
        u,
        muscle="ecrb",
        name="stimulate_ecrb",
        rrd=rrd,
        timestep=timestep,
        relaxed_start=relaxed_start,
        changes=changes,
    )
    cols = result.columns
    ext = cols["flexion_constraint_torque_Nm"]
    dev = cols["deviation_constraint_torque_Nm"]
    i = int(np.argmax(ext))
    end = int(np.argmin(np.abs(cols["time_s"] - (TRAIN["start"] + TRAIN["duration"]))))
    cols["extension_transducer_force_N"] = ext / 0.055
    cols["deviation_transducer_force_N"] = dev / 0.067
    summary = {
        "experiment": "stimulate_ecrb",
        "muscle": "ecrb",
        "peak_extension_torque_Nm": float(ext[i]),
        "peak_deviation_torque_Nm": float(dev.max()),
        "torque_ratio": float(ext[i] / dev[i]),
        "torque_ratio_end_of_train": float(ext[end] / dev[end]),
        "moment_arm_ratio": rc.ECRB_EXTENSION_MOMENT_ARM / rc.ECRB_RADIAL_MOMENT_ARM,
        "thesis_measured_torque_ratio_peak": 1.6,
        "thesis_measured_torque_ratio_end": 1.46,
        "peak_extension_transducer_force_N": float(ext[i] / 0.055),
        "peak_deviation_transducer_force_N": float(dev.max() / 0.067),
        "peak_force_N": result.summary["peak_force_N"],
        "time_to_peak_s": result.summary["time_to_peak_s"],
    }
    return Result("stimulate_ecrb", summary, cols)
