"""The virtual subject: the chapter-2 protocols run on a (changed) FPL in the MuJoCo thumb
and written as a session folder (:mod:`forearm_sim.io.session`), as a lab would record it.

Protocols (ch.2 §2.2-2.4):

* **MVC** at 11 IP angles from 0 to 60 deg: the stimulation rises to 1 over 0.2 s and
  holds for 0.5 s, the joint locked; the transducer reads the lock's torque.
* **Quick release** (:func:`forearm_sim.experiments.mujoco_runs.quick_release`): three
  efforts, those that hold 0.25 / 0.75 / 1.25 N m at 0.52 rad (activation 0.18 / 0.54 /
  0.90 for the thesis's FPL), each held at 10, 30 and 40 deg (the thesis's positions;
  1.25 N m itself exceeds the model's MVC torque at 10 deg, so the effort is kept, as the
  subject "maintained the same level of effort", and the torque it holds there is
  recorded); five concentric steps to 30-90 % of the hold and three eccentric steps to
  105-115 % (the thesis's minimum: 5 and 3 per level).
* **Quick stretch** (:func:`forearm_sim.experiments.mujoco_runs.stretch`): 3 / 5 / 10 deg
  in 9 / 15 / 30 ms, stretch and release, from the three holds at 0.52 rad, 5 repeats
  each, and the same rotations relaxed (stimulation 0).

Measurement (what makes the files a lab's): samples at 2 kHz (the thesis's rate), the
torque with Gaussian noise (``noise_torque_nm``, default 2 mN m, 0.15 % of the MVC
torque), the angle quantised to :data:`ANGLE_RESOLUTION_DEG` (a 14-bit encoder), the
angular velocity (a tachometer) with Gaussian noise of :data:`NOISE_VELOCITY_DEG_S`. The model
is deterministic, so a condition is simulated once and its repeats differ by their noise
only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from forearm_sim import registry
from forearm_sim.coupling.simulation import Rig, run
from forearm_sim.errors import ParameterError
from forearm_sim.experiments import mujoco_runs, stiffness
from forearm_sim.io.output import write_csv, write_json
from forearm_sim.io.session import COLUMNS, INDEX

SAMPLE_RATE = 2000.0  # Hz, ch.3 §2.5.1
ANGLE_RESOLUTION_DEG = 360.0 / 2**14
NOISE_TORQUE_NM = 0.002
NOISE_VELOCITY_DEG_S = 2.0  # the tachometer's noise, deg/s (0.1 % of 2000 deg/s)
MVC_ANGLES_DEG = tuple(float(a) for a in np.linspace(0.0, 60.0, 11))
QR_HOLDS_NM = (0.25, 0.75, 1.25)
QR_ANGLES_DEG = (10.0, 30.0, 40.0)
QR_CONCENTRIC = (0.3, 0.45, 0.6, 0.75, 0.9)  # step torque / hold torque
QR_ECCENTRIC = (1.05, 1.1, 1.15)
STRETCH_REPEATS = 5
RELAXED_ACTIVATION = 1e-9  # a stretch needs an activation > 0; this is 0 to the force
MVC_RISE_S, MVC_HOLD_S = 0.2, 0.5


@dataclasses.dataclass(frozen=True)
class _Recorded:
    """One simulated trial before measurement: time (s), angle (rad), torque (N m)."""

    time: np.ndarray
    angle: np.ndarray
    torque: np.ndarray
    velocity: np.ndarray


def _resampled(time, angle, torque, velocity) -> _Recorded:
    t = np.arange(0.0, time[-1] + 1e-12, 1.0 / SAMPLE_RATE)
    return _Recorded(
        t, np.interp(t, time, angle), np.interp(t, time, torque), np.interp(t, time, velocity)
    )


def mvc_trial(angle_deg: float, *, changes=None) -> _Recorded:
    """A maximal isometric contraction at an IP angle (joint locked)."""
    entry = registry.muscle("fpl")
    rig = Rig.of("fpl", changes=changes)
    try:
        theta = math.radians(angle_deg)
        rig.reset({entry.joint: theta})
        rig.lock(f"{entry.joint}_lock", angle=theta)

        def u(t):
            s = min(max(t / MVC_RISE_S, 0.0), 1.0)
            return 0.5 - 0.5 * math.cos(math.pi * s)

        cols = run(rig, MVC_RISE_S + MVC_HOLD_S, stimulation={"fpl": u})
    finally:
        rig.close()
    j = entry.joint
    return _resampled(
        cols["time_s"],
        cols[f"{j}_angle_rad"],
        -cols[f"{j}_constraint_torque_Nm"],
        cols[f"{j}_velocity_rad_s"],
    )


def stretch_trial(amplitude_deg, duration_ms, torque_nm, direction, *, changes=None):
    """A torque-motor rotation (``torque_nm`` None: relaxed). Returns the recording and
    the ramp's onset, s."""
    kwargs = (
        {"torque_nm": torque_nm} if torque_nm is not None else {"activation": RELAXED_ACTIVATION}
    )
    r = mujoco_runs.stretch(
        amplitude_deg=amplitude_deg,
        duration_ms=duration_ms,
        direction=direction,
        changes=changes,
        **kwargs,
    )
    c = r.columns
    # The transducer between motor and phalanx reads minus the motor's torque.
    rec = _resampled(
        c["time_s"], c["ip_angle_rad"], -c["ip_motor_torque_Nm"], c["ip_velocity_rad_s"]
    )
    return rec, mujoco_runs.SETTLE


def release_trial(activation, angle_deg, ratio, *, changes=None):
    """A quick release at an effort (activation) to ``ratio`` times the hold torque."""
    entry = registry.muscle("fpl")
    muscle = entry.musculotendon(changes=changes)
    r_ip = entry.moment_arm()
    l_mtu = muscle.reference_mtu_length() - r_ip * (
        math.radians(angle_deg) - entry.reference_angle()
    )
    hold = muscle.steady_force(l_mtu, activation) * r_ip  # the capstan's constant moment arm
    r = mujoco_runs.quick_release(
        activation=activation,
        start_angle_deg=angle_deg,
        step_torque_nm=ratio * hold,
        changes=changes,
    )
    c = r.columns
    rec = _resampled(
        c["time_s"], c["ip_angle_rad"], c["transducer_torque_Nm"], c["ip_velocity_rad_s"]
    )
    return rec, r.summary


def _measured(rec: _Recorded, rng, noise_torque_nm) -> dict[str, np.ndarray]:
    q = ANGLE_RESOLUTION_DEG
    return {
        "time_s": rec.time,
        "angle_deg": np.round(np.degrees(rec.angle) / q) * q,
        "torque_Nm": rec.torque + rng.normal(0.0, noise_torque_nm, rec.torque.size),
        "velocity_deg_s": np.degrees(rec.velocity)
        + rng.normal(0.0, NOISE_VELOCITY_DEG_S, rec.velocity.size),
    }


def write_session(
    out: Path,
    *,
    changes: Mapping[str, float] | None = None,
    noise_torque_nm: float = NOISE_TORQUE_NM,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Runs every protocol on FPL changed by ``changes`` (relative: 0.2 = +20 %, as
    ``with_changes(..., relative=True)``) and writes the session into ``out`` (an
    existing folder, normally a run's scratch).

    Returns:
        The subject's description (also written as ``subject.json``): the changes, the
        noise, the seed and the true parameters, so a round trip can be judged.
    """
    if not (isinstance(seed, int) and seed >= 0):
        raise ParameterError(f"seed must be a whole number >= 0, got {seed!r}", "seed")
    if not (math.isfinite(noise_torque_nm) and noise_torque_nm >= 0):
        raise ParameterError(
            f"noise_torque_nm must be a finite number >= 0, got {noise_torque_nm!r}",
            "noise_torque_nm",
        )
    entry = registry.muscle("fpl")
    base = entry.musculotendon()
    muscle = entry.musculotendon(changes=_absolute(base, changes)) if changes else base
    absolute = _absolute(base, changes) if changes else None
    rng = np.random.default_rng(seed)
    rows = []
    plan = (
        [("mvc", a) for a in MVC_ANGLES_DEG]
        + [
            ("qr", h, a, s)
            for h in QR_HOLDS_NM
            for a in QR_ANGLES_DEG
            for s in QR_CONCENTRIC + QR_ECCENTRIC
        ]
        + [
            ("st", r, h, d)
            for h in (*stiffness.TORQUES, None)
            for r in stiffness.ROTATIONS
            for d in stiffness.DIRECTIONS
        ]
    )
    efforts = {h: _effort(muscle, h) for h in QR_HOLDS_NM}
    for k, item in enumerate(plan):
        if item[0] == "mvc":
            angle = item[1]
            rec = mvc_trial(angle, changes=absolute)
            name = f"mvc_{angle:02.0f}deg"
            write_csv(out / f"{name}.csv", _measured(rec, rng, noise_torque_nm))
            rows.append(
                {"trial": name, "file": f"{name}.csv", "protocol": "mvc", "start_angle_deg": angle}
            )
        elif item[0] == "qr":
            _, level, angle, ratio = item
            rec, s = release_trial(efforts[level], angle, ratio, changes=absolute)
            hold = s["hold_torque_Nm"]
            direction = "concentric" if ratio < 1 else "eccentric"
            name = f"qr_{level:.2f}Nm_{angle:02.0f}deg_{ratio:.2f}"
            write_csv(out / f"{name}.csv", _measured(rec, rng, noise_torque_nm))
            rows.append(
                {
                    "trial": name,
                    "file": f"{name}.csv",
                    "protocol": "quick-release",
                    "start_angle_deg": angle,
                    "hold_torque_Nm": round(hold, 6),
                    "step_torque_Nm": round(s["step_torque_Nm"], 6),
                    "release_s": s["release_s"],
                    "direction": direction,
                }
            )
        else:
            _, (amp, ms), hold, direction = item
            rec, onset = stretch_trial(amp, ms, hold, direction, changes=absolute)
            for repeat in range(1, STRETCH_REPEATS + 1):
                held = "relaxed" if hold is None else f"{hold:.2f}Nm"
                name = f"st_{held}_{amp:02.0f}deg_{direction}_{repeat}"
                write_csv(out / f"{name}.csv", _measured(rec, rng, noise_torque_nm))
                rows.append(
                    {
                        "trial": name,
                        "file": f"{name}.csv",
                        "protocol": "quick-stretch",
                        "start_angle_deg": round(math.degrees(entry.reference_angle()), 6),
                        "hold_torque_Nm": "" if hold is None else hold,
                        "amplitude_deg": amp,
                        "duration_ms": ms,
                        "onset_s": onset,
                        "direction": direction,
                        "relaxed": "yes" if hold is None else "no",
                    }
                )
        if progress is not None:
            progress(k + 1, len(plan))
    with open(out / INDEX, "w", encoding="utf-8") as f:
        f.write(
            "# forearm-sim virtual subject (forearm-sim subject); the format: docs/estimation.md\n"
        )
        f.write(",".join(COLUMNS) + "\n")
        for row in rows:
            f.write(",".join(_cell(row.get(c, "")) for c in COLUMNS) + "\n")
    subject = {
        "muscle": "fpl",
        "changes_relative": dict(changes or {}),
        "noise_torque_Nm": noise_torque_nm,
        "noise_velocity_deg_s": NOISE_VELOCITY_DEG_S,
        "angle_resolution_deg": ANGLE_RESOLUTION_DEG,
        "sample_rate_Hz": SAMPLE_RATE,
        "seed": seed,
        "trials": len(rows),
        "true_parameters": {k: v["value"] for k, v in muscle.params.info().items()},
    }
    write_json(out / "subject.json", subject)
    return subject


def _effort(muscle, torque_nm: float) -> float:
    """The activation that holds ``torque_nm`` at the muscle's reference posture."""
    entry = registry.muscle("fpl")
    return mujoco_runs.activation_for_torque(
        muscle, muscle.reference_mtu_length(), torque_nm, entry.moment_arm()
    )


def _absolute(base, changes):
    """Relative changes -> absolute values (SI), as ``with_changes(relative=True)``."""
    from forearm_sim.muscle.variation import base_value

    return {name: base_value(base, name) * (1.0 + value) for name, value in (changes or {}).items()}


def _cell(value) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)
