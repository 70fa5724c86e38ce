"""Muscle-only experiments: element curves, MVC torque-angle, isometric contractions.

The thumb is represented here by its constant-moment-arm excursion E = r θ (Landsmeer
model I, ch.2 §3.2): the FPL musculotendon shortens by r per radian of IP flexion from
its reference length at 0.52 rad (where the CC is at Lo carrying Po, and the kinematic
muscle length F-L sees is 1.01 Lo).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from forearm_sim import budget, thesis
from forearm_sim.muscle import curves, reconstruction, signals
from forearm_sim.muscle.activation import check_stimulation
from forearm_sim.muscle.musculotendon import N_OUT, Musculotendon, Trajectory
from forearm_sim.muscle.parameters import MuscleParameters, fpl


def fpl_mtu_length(muscle: Musculotendon, ip_angle):
    """FPL musculotendon length at IP flexion angle(s), m (E = r θ about 0.52 rad)."""
    return muscle.reference_mtu_length() - thesis.FPL_IP_MOMENT_ARM * (
        np.asarray(ip_angle) - thesis.FPL_OPTIMAL_ANGLE
    )


def rise_times(time, force) -> dict[str, float]:
    """Rise metrics of a contraction, from its start to its peak.

    ``time_to_peak_s`` is the time of the largest sample, which on a plateau is wherever
    the last rounding lifted it; ``time_to_99pct_peak_s`` (first reaching 99 % of the
    rise) and ``rise_time_10_90_s`` (from first reaching 10 % to first reaching 90 % of
    the rise) say when the force got there. Levels are fractions of the rise from the
    first sample's force to the peak (runs start in a steady state that need not be
    zero); crossings are interpolated linearly between samples.
    """
    time, force = np.asarray(time, dtype=float), np.asarray(force, dtype=float)
    i = int(np.argmax(force))
    f0, peak = float(force[0]), float(force[i])

    def first(level):
        target = f0 + level * (peak - f0)
        k = int(np.argmax(force[: i + 1] >= target))
        if k == 0:
            return float(time[0])
        f_a, f_b = force[k - 1], force[k]
        return float(time[k - 1] + (time[k] - time[k - 1]) * (target - f_a) / (f_b - f_a))

    return {
        "time_to_peak_s": float(time[i]),
        "time_to_99pct_peak_s": first(0.99),
        "rise_time_10_90_s": first(0.9) - first(0.1),
    }


def contraction_summary(
    name: str, muscle: str, time, force, max_isometric_force: float
) -> dict[str, object]:
    """The summary every isometric experiment opens with (muscle alone or in MuJoCo):
    name, muscle, peak force (N and / Po) and :func:`rise_times`."""
    force = np.asarray(force, dtype=float)
    i = int(np.argmax(force))
    return {
        "experiment": name,
        "muscle": muscle,
        "peak_force_N": float(force[i]),
        "peak_force_rel": float(force[i] / max_isometric_force),
        **rise_times(time, force),
    }


@dataclasses.dataclass(frozen=True)
class TorqueAngle:
    """Static MVC (activation 1) torque-angle curve of the thumb.

    Attributes:
        angle: IP flexion, rad, shape (n,).
        force: Muscle force, N.
        torque: force x 8.6 mm, N m.
        cc_length: CC length, m.
    """

    angle: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    cc_length: np.ndarray

    def at(self, angle: float) -> float:
        """Torque at an angle, relative to the curve's peak (linear interpolation)."""
        return float(np.interp(angle, self.angle, self.torque) / self.torque.max())


def mvc_torque_angle(muscle: Musculotendon | None = None, angles=None) -> TorqueAngle:
    """The model's MVC torque-angle curve from isometric equilibria at activation 1."""
    muscle = muscle or Musculotendon(fpl())
    angles = np.radians(np.arange(0.0, 90.05, 0.1)) if angles is None else np.asarray(angles)
    lengths = fpl_mtu_length(muscle, angles)
    states = [muscle.equilibrium(float(L), 1.0) for L in lengths]
    force = np.array([muscle.force(s, float(L)) for s, L in zip(states, lengths)])
    return TorqueAngle(
        angles, force, force * thesis.FPL_IP_MOMENT_ARM, np.array([s.cc_length for s in states])
    )


@dataclasses.dataclass(frozen=True)
class IsometricResult:
    """An isometric contraction at the optimal joint angle (0.52 rad IP flexion)."""

    name: str
    trajectory: Trajectory
    moment_arm: float
    muscle: Musculotendon

    def summary(self) -> dict:
        tr = self.trajectory
        i = int(np.argmax(tr.force))
        p = tr.params
        return {
            **contraction_summary(self.name, p.name, tr.time, tr.force, p.max_isometric_force),
            "peak_torque_Nm": float(tr.force[i] * self.moment_arm),
            "peak_stimulation": float(tr.stimulation.max()),
            "peak_activation": float(tr.activation.max()),
            "final_force_N": float(tr.force[-1]),
            "cc_length_at_peak_m": float(tr.cc_length[i]),
            "isometric_capacity_at_peak_N": float(
                tr.activation[i]
                * tr.params.max_isometric_force
                * self.muscle.force_length_factor(tr.cc_length[i], tr.mtu_length[i])
            ),
            "mtu_length_m": float(tr.mtu_length[0]),
            "dt_s": float(tr.time[1] - tr.time[0]),
        }

    def columns(self) -> dict:
        cols = self.trajectory.columns()
        cols["torque_Nm"] = self.trajectory.force * self.moment_arm
        return cols


def isometric_contraction(
    time,
    stimulation,
    *,
    muscle: Musculotendon | None = None,
    dt: float = 5e-4,
    name: str = "isometric",
    relaxed_start: bool = False,
) -> IsometricResult:
    """FPL held at the optimal joint angle, driven by a stimulation trace.

    Args:
        time: Stimulation sample times, s, shape (n,).
        stimulation: u at those times, shape (n,).
        muscle: Default FPL with the ``isometric`` activation preset (ch.3 §3.3).
        dt: Integration step, s; the stimulation is linearly resampled to it.
        name: Experiment name recorded in the summary.
        relaxed_start: Start at activation 0 instead of the steady state of the first
            (delayed) stimulation sample.
    """
    muscle = muscle or Musculotendon(fpl(), activation="isometric")
    time = np.asarray(time, dtype=float)
    budget.check(  # the grid and the muscle's series, before either is allocated
        int((time[-1] - time[0]) / dt) + 2, N_OUT + 3, what=f"a {time[-1] - time[0]:g} s run"
    )
    t = np.arange(time[0], time[-1] + 0.5 * dt, dt)
    u = np.interp(t, time, check_stimulation(stimulation))
    length = float(fpl_mtu_length(muscle, thesis.FPL_OPTIMAL_ANGLE))
    tr = muscle.simulate(t, u, length, relaxed_start=relaxed_start)
    return IsometricResult(name, tr, thesis.FPL_IP_MOMENT_ARM, muscle)


def preset_isometric(shape: str, **kwargs) -> IsometricResult:
    """Isometric contraction driven by the built-in SLOW or FAST shape."""
    t, u = signals.isometric_stimulation(shape)
    return isometric_contraction(t, u, name=f"isometric_{shape}", **kwargs)


@dataclasses.dataclass(frozen=True)
class ElementCurves:
    """The characteristic curves of FPL and ECRB for figs. 2.1, 2.3, 2.5, 2.9 and 3.5."""

    fl_x: np.ndarray
    fl: np.ndarray
    fl_points: tuple
    fl_axis: str  # "kinematic" or "cc": the length F-L is read at
    fl_rest: float  # L/Lo at the reference posture (kinematic axis)
    fv_force: dict  # activation -> (velocity m/s (shortening +), force N)
    tendon_strain_percent: np.ndarray  # thesis axis
    tendon_stress_mpa: np.ndarray
    tendon_line: tuple  # (strain %, stress MPa)
    secf_activation: np.ndarray
    secf_stiffness: np.ndarray  # N/m (FPL)
    fv_ecrb: tuple  # (velocity, force) at activation 1
    fv_fpl: tuple


def element_curves(fpl_params: MuscleParameters, ecrb_params: MuscleParameters) -> ElementCurves:
    p = fpl_params
    x = np.linspace(0.5, 1.6, 441)
    fl = np.array([curves.force_length(v, p.fl_width_short, p.fl_width_long)[0] for v in x])

    def fv(params, act):
        """(shortening velocity m/s, force N) from half the unloaded speed lengthening
        (eccentric, negative) to the unloaded speed b Po_eff / a (force 0)."""
        po = act * params.max_isometric_force
        v_max = params.hill_b * po / params.hill_a
        vel = np.linspace(-0.5 * v_max, v_max, 400)
        force = np.array(
            [
                curves.force_velocity(
                    -v, po, params.hill_a, params.hill_b, params.eccentric_saturation
                )[0]
                for v in vel
            ]
        )
        return vel, np.maximum(force, 0.0)

    fv_force = {a: fv(p, a) for a in (0.18, 0.54, 0.90)}
    fine = np.linspace(1.0, p.max_isometric_force, 200)
    stress = fine / p.tendon_csa
    strain = reconstruction.thesis_strain(stress) * 100.0
    fit = reconstruction.tendon_line_fit()
    line_strain = np.linspace(fit.zero_strain * 100, strain.max(), 50)
    acts = np.linspace(0.0, 1.0, 101)
    k = np.array(
        [
            curves.secf_stiffness(
                a, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
            )
            for a in acts
        ]
    )
    return ElementCurves(
        fl_x=x,
        fl=fl,
        fl_points=reconstruction.force_length_points(p.force_length_axis.name.lower()),
        fl_axis=p.force_length_axis.name.lower(),
        fl_rest=p.fl_reference_length,
        fv_force=fv_force,
        tendon_strain_percent=strain,
        tendon_stress_mpa=stress / 1e6,
        tendon_line=(line_strain, fit.slope_mpa_per_percent * line_strain + fit.intercept_mpa),
        secf_activation=acts,
        secf_stiffness=k,
        fv_ecrb=fv(ecrb_params, 1.0),
        fv_fpl=fv(p, 1.0),
    )
