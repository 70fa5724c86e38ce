"""Backhand replay (chapter 4): wrist kinematics + EMG -> ECRB force and element lengths.

The wrist model's joints are driven kinematically (``qpos`` set, ``mj_kinematics`` and
``mj_tendon``; no forward dynamics) to get ECRB's musculotendon length, its rate and both
moment arms; the muscle is then integrated by its implicit step with the EMG as
stimulation (after the electromechanical delay).

Inputs are resampled to the simulation step: angles by shape-preserving cubic (PCHIP)
interpolation, so the length rate is continuous and nothing overshoots between samples;
EMG linearly. Kinematics and EMG may have different rates and start times: the replay
covers the interval where both are defined.

Rest: the musculotendon length at the neutral wrist (0 deg, 0 deg) — a geometric length,
the same whatever the muscle's state (0.296 m for ECRB); "length change from rest" is the
musculotendon length minus it.

Variants: ``dynamic`` (both joints move), ``isometric`` (musculotendon length held at its
initial value: both joints held at their initial angles), ``flexion-extension`` (deviation
held at its initial value), ``deviation`` (flexion held at its initial value).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import mujoco
import numpy as np
from scipy import interpolate

from forearm_sim.coupling.simulation import WRIST_REFERENCE
from forearm_sim.models import load_wrist, tendon_jacobian
from forearm_sim.muscle import reconstruction as rc
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.scaling import ecrb

DEFAULT_DT = 5e-4


class Variant(str, enum.Enum):
    DYNAMIC = "dynamic"
    ISOMETRIC = "isometric"
    FLEXION_EXTENSION = "flexion-extension"
    DEVIATION = "deviation"


@dataclasses.dataclass(frozen=True)
class Stroke:
    """A recorded stroke, SI units.

    Attributes:
        kin_time: Kinematics sample times, s, shape (n,).
        flexion: Wrist flexion (+) / extension (-), rad, shape (n,).
        deviation: Ulnar (+) / radial (-) deviation, rad, shape (n,).
        emg_time: EMG sample times, s, shape (m,).
        emg: Processed EMG (stimulation) in [0, 1], shape (m,).
        impact: Ball impact time, s, or None.
        source: Where the data came from.
    """

    kin_time: np.ndarray
    flexion: np.ndarray
    deviation: np.ndarray
    emg_time: np.ndarray
    emg: np.ndarray
    impact: float | None = None
    source: str = ""

    def scaled(self, amplitude: float) -> Stroke:
        return dataclasses.replace(self, emg=self.emg * amplitude)


@dataclasses.dataclass(frozen=True)
class Replay:
    """One variant's replay. Arrays have shape (n,) on the simulation time grid."""

    variant: Variant
    time: np.ndarray
    stimulation: np.ndarray
    flexion: np.ndarray
    deviation: np.ndarray
    force: np.ndarray
    activation: np.ndarray
    mtu_length: np.ndarray
    tendon_length: np.ndarray
    fiber_length: np.ndarray
    cc_length: np.ndarray
    secf_stretch: np.ndarray
    extension_arm: np.ndarray
    deviation_arm: np.ndarray
    rest_length: float
    mtu_velocity: np.ndarray
    fl_position: np.ndarray  # L/Lo where F-L is read (the kinematic muscle length)
    excursion_check_m: float
    tendon_csa: float
    impact: float | None

    @property
    def length_change_from_rest(self) -> np.ndarray:
        return self.mtu_length - self.rest_length

    def summary(self) -> dict:
        i = int(np.argmax(self.force))
        out = {
            "peak_force_N": float(self.force[i]),
            "peak_force_time_s": float(self.time[i]),
            "max_tendon_stress_MPa": float(self.force.max() / self.tendon_csa / 1e6),
            "min_length_change_from_rest_mm": float(self.length_change_from_rest.min() * 1e3),
            "max_length_change_from_rest_mm": float(self.length_change_from_rest.max() * 1e3),
            "max_excursion_difference_vs_r_theta_mm": float(self.excursion_check_m * 1e3),
        }
        out["fl_position_at_peak_force"] = float(self.fl_position[i])
        if self.impact is not None:
            out["peak_force_time_rel_impact_s"] = float(self.time[i] - self.impact)
            out["mtu_length_change_at_impact_mm"] = float(
                np.interp(self.impact, self.time, self.length_change_from_rest) * 1e3
            )
            out["fl_position_at_impact"] = float(
                np.interp(self.impact, self.time, self.fl_position)
            )
        return out

    def columns(self, prefix: str) -> dict[str, np.ndarray]:
        return {
            f"{prefix}_force_N": self.force,
            f"{prefix}_activation": self.activation,
            f"{prefix}_tendon_stress_Pa": self.force / self.tendon_csa,
            f"{prefix}_extension_torque_Nm": self.force * self.extension_arm,
            f"{prefix}_deviation_torque_Nm": self.force * self.deviation_arm,
            f"{prefix}_mtu_length_m": self.mtu_length,
            f"{prefix}_mtu_velocity_m_per_s": self.mtu_velocity,
            f"{prefix}_length_change_from_rest_m": self.length_change_from_rest,
            f"{prefix}_tendon_length_m": self.tendon_length,
            f"{prefix}_fiber_length_m": self.fiber_length,
            f"{prefix}_cc_length_m": self.cc_length,
            f"{prefix}_secf_stretch_m": self.secf_stretch,
            f"{prefix}_fl_position_L_per_Lo": self.fl_position,
            f"{prefix}_flexion_rad": self.flexion,
            f"{prefix}_deviation_rad": self.deviation,
        }


class WristKinematics:
    """ECRB length changes and moment arms from the wrist model, by kinematics only.

    The geometry does not depend on the muscle's parameters: a muscle sees its reference
    musculotendon length plus the path's change from the neutral wrist (see
    :func:`replay_prepared`).
    """

    def __init__(self, muscle: Musculotendon | None = None):
        self.model = load_wrist()
        self.data = mujoco.MjData(self.model)
        self.q_fe = self.model.joint("flexion").qposadr[0]
        self.q_dev = self.model.joint("deviation").qposadr[0]
        self.v_fe = self.model.joint("flexion").dofadr[0]
        self.v_dev = self.model.joint("deviation").dofadr[0]
        self.tendon = self.model.tendon("ecrb").id
        self.neutral_length = self.tendon_length(
            WRIST_REFERENCE["flexion"], WRIST_REFERENCE["deviation"]
        )
        self.range = {
            "flexion": tuple(self.model.jnt_range[self.model.joint("flexion").id]),
            "deviation": tuple(self.model.jnt_range[self.model.joint("deviation").id]),
        }

    def pose(self, flexion: float, deviation: float) -> None:
        self.data.qpos[self.q_fe] = flexion
        self.data.qpos[self.q_dev] = deviation
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # cdof: the tendon Jacobian needs it
        mujoco.mj_tendon(self.model, self.data)

    def tendon_length(self, flexion: float, deviation: float) -> float:
        self.pose(flexion, deviation)
        return float(self.data.ten_length[self.tendon])

    def sweep(self, flexion, deviation):
        """(path length change from neutral m, dL/dθ_FE m, dL/dθ_RUD m) at each pose,
        each shape (n,)."""
        n = len(flexion)
        length, arm_fe, arm_dev = np.empty(n), np.empty(n), np.empty(n)
        for k in range(n):
            self.pose(flexion[k], deviation[k])
            length[k] = self.data.ten_length[self.tendon] - self.neutral_length
            row = tendon_jacobian(self.model, self.data)[self.tendon]
            arm_fe[k], arm_dev[k] = row[self.v_fe], row[self.v_dev]
        return length, arm_fe, arm_dev


def _held(variant: Variant, flexion, deviation):
    if variant is Variant.ISOMETRIC:
        return np.full_like(flexion, flexion[0]), np.full_like(deviation, deviation[0])
    if variant is Variant.FLEXION_EXTENSION:
        return flexion, np.full_like(deviation, deviation[0])
    if variant is Variant.DEVIATION:
        return np.full_like(flexion, flexion[0]), deviation
    return flexion, deviation


def resample(stroke: Stroke, dt: float):
    """Simulation grid, angles (PCHIP) and EMG (linear) on it."""
    start = max(stroke.kin_time[0], stroke.emg_time[0])
    stop = min(stroke.kin_time[-1], stroke.emg_time[-1])
    if not stop - start > 2 * dt:
        raise ValueError(
            f"kinematics ({stroke.kin_time[0]:g}..{stroke.kin_time[-1]:g} s) and EMG "
            f"({stroke.emg_time[0]:g}..{stroke.emg_time[-1]:g} s) do not overlap"
        )
    t = np.arange(start, stop + 0.5 * dt, dt)
    t = t[t <= stop + 1e-12]
    fe_i = interpolate.PchipInterpolator(stroke.kin_time, stroke.flexion)
    dev_i = interpolate.PchipInterpolator(stroke.kin_time, stroke.deviation)
    u = np.clip(np.interp(t, stroke.emg_time, stroke.emg), 0.0, 1.0)
    return t, fe_i(t), dev_i(t), u, fe_i.derivative()(t), dev_i.derivative()(t)


@dataclasses.dataclass(frozen=True)
class Motion:
    """One variant's kinematics on the simulation grid; independent of the muscle.

    Arrays have shape (n,): time s, stimulation (processed EMG), flexion and deviation
    rad, ``excursion`` (musculotendon length change from the neutral wrist, m), both
    moment arms dL/dθ (m), the musculotendon rate (m/s).
    """

    variant: Variant
    time: np.ndarray
    stimulation: np.ndarray
    flexion: np.ndarray
    deviation: np.ndarray
    excursion: np.ndarray
    extension_arm: np.ndarray
    deviation_arm: np.ndarray
    mtu_velocity: np.ndarray
    excursion_check_m: float
    impact: float | None


def prepare(
    stroke: Stroke,
    variants=tuple(Variant),
    *,
    dt: float = DEFAULT_DT,
    kinematics: WristKinematics | None = None,
) -> dict[Variant, Motion]:
    """Resamples a stroke and computes each variant's path kinematics (no muscle)."""
    kin = kinematics or WristKinematics()
    t, fe, dev, u, fe_rate, dev_rate = resample(stroke, dt)
    for name, angles in (("flexion", fe), ("deviation", dev)):
        lo, hi = kin.range[name]
        if angles.min() < lo or angles.max() > hi:
            raise ValueError(
                f"{name} leaves the model's range {math.degrees(lo):.0f}..{math.degrees(hi):.0f}"
                f" deg ({math.degrees(angles.min()):.1f}..{math.degrees(angles.max()):.1f} deg)"
            )
    out = {}
    for variant in variants:
        variant = Variant(variant)
        f, d = _held(variant, fe, dev)
        f_rate = fe_rate if f is fe else np.zeros_like(fe_rate)
        d_rate = dev_rate if d is dev else np.zeros_like(dev_rate)
        excursion, arm_fe, arm_dev = kin.sweep(f, d)
        r_theta = (
            excursion[0]
            + rc.ECRB_EXTENSION_MOMENT_ARM * (f - f[0])
            + rc.ECRB_RADIAL_MOMENT_ARM * (d - d[0])
        )
        out[variant] = Motion(
            variant=variant,
            time=t,
            stimulation=u,
            flexion=f,
            deviation=d,
            excursion=excursion,
            extension_arm=arm_fe,
            deviation_arm=arm_dev,
            mtu_velocity=arm_fe * f_rate + arm_dev * d_rate,
            excursion_check_m=float(np.max(np.abs(excursion - r_theta))),
            impact=stroke.impact,
        )
    return out


def replay_prepared(
    motions: dict[Variant, Motion], muscle: Musculotendon, *, relaxed_start: bool = False
) -> dict[Variant, Replay]:
    """Integrates the muscle along prepared kinematics.

    The musculotendon length is the muscle's reference length (that of the neutral wrist,
    its reference posture) plus the path's change from neutral, so a muscle with other
    parameters is anchored the same way.
    """
    rest = muscle.reference_mtu_length()
    out = {}
    for variant, mo in motions.items():
        length = rest + mo.excursion
        tr = muscle.simulate(mo.time, mo.stimulation, length, relaxed_start=relaxed_start)
        out[variant] = Replay(
            variant=variant,
            time=mo.time,
            stimulation=mo.stimulation,
            flexion=mo.flexion,
            deviation=mo.deviation,
            force=tr.force,
            activation=tr.activation,
            mtu_length=length,
            tendon_length=tr.tendon_length,
            fiber_length=tr.fiber_length,
            cc_length=tr.cc_length,
            secf_stretch=tr.secf_stretch,
            extension_arm=mo.extension_arm,
            deviation_arm=mo.deviation_arm,
            rest_length=rest,
            mtu_velocity=mo.mtu_velocity,
            fl_position=muscle.force_length_position(tr.cc_length, length),
            excursion_check_m=mo.excursion_check_m,
            tendon_csa=muscle.params.tendon_csa,
            impact=mo.impact,
        )
    return out


def replay(
    stroke: Stroke,
    variants=tuple(Variant),
    *,
    dt: float = DEFAULT_DT,
    muscle: Musculotendon | None = None,
    kinematics: WristKinematics | None = None,
    relaxed_start: bool = False,
) -> dict[Variant, Replay]:
    """Replays a stroke for each variant (see the module docstring).

    Each replay starts in the steady state of the first (delayed) EMG sample at the
    initial posture (no start-up transient), or at activation 0 with ``relaxed_start``.
    """
    muscle = muscle or Musculotendon(ecrb(), "methods")
    motions = prepare(stroke, variants, dt=dt, kinematics=kinematics)
    return replay_prepared(motions, muscle, relaxed_start=relaxed_start)


def columns(replays: dict[Variant, Replay]) -> dict[str, np.ndarray]:
    """One table: time, inputs, and every variant's series (prefixed by its name)."""
    first = next(iter(replays.values()))
    cols = {"time_s": first.time, "stimulation": first.stimulation}
    dyn = replays.get(Variant.DYNAMIC, first)
    cols["flexion_rad"], cols["deviation_rad"] = dyn.flexion, dyn.deviation
    for v, r in replays.items():
        cols.update(r.columns(v.value.replace("-", "_")))
    return cols


def summary(replays: dict[Variant, Replay], stroke: Stroke) -> dict:
    return {
        "experiment": "backhand",
        "source": stroke.source,
        "impact_s": stroke.impact,
        "rest_mtu_length_m": next(iter(replays.values())).rest_length,
        **{v.value: r.summary() for v, r in replays.items()},
    }


GROUPS = ("novice", "advanced")


def model_angle_ranges() -> dict[str, tuple[float, float]]:
    """The wrist model's joint ranges in degrees, keyed by the stroke CSV column names."""
    m = load_wrist()
    return {
        f"{j}_deg": tuple(math.degrees(v) for v in m.jnt_range[m.joint(j).id])
        for j in ("flexion", "deviation")
    }


def builtin_stroke(group: str) -> Stroke:
    """A shipped reconstructed group-average stroke (``novice`` or ``advanced``)."""
    from importlib import resources

    if group not in GROUPS:
        raise ValueError(f"unknown group {group!r}; choose one of {', '.join(GROUPS)}")
    path = resources.files("forearm_sim.data") / f"backhand_{group}.csv"
    return load_stroke(path)


def load_stroke(
    path,
    *,
    emg=None,
    emg_column=None,
    flexion_column="flexion",
    deviation_column="deviation",
    emg_max=None,
    max_duration=None,
) -> Stroke:
    """A stroke from a CSV (angles and EMG in one file, or the EMG in ``emg``) or an
    OpenSim .mot/.sto (the EMG in ``emg``, a CSV or .sto/.mot, or in its own column
    ``emg_column``). See :func:`forearm_sim.io.tables.read_stroke` for the formats and
    limits (``max_duration``, s; default ``tables.MAX_DURATION_S``)."""
    from pathlib import Path

    from forearm_sim.errors import InputFileError
    from forearm_sim.io import tables

    path = Path(str(path))
    kin = tables.read_stroke(
        path,
        emg=emg,
        emg_column=emg_column,
        flexion_column=flexion_column,
        deviation_column=deviation_column,
        emg_max=emg_max,
        angle_range=model_angle_ranges(),
        max_duration=tables.MAX_DURATION_S if max_duration is None else max_duration,
    )
    shared = min(kin["kin_time"][-1], kin["emg_time"][-1]) - max(
        kin["kin_time"][0], kin["emg_time"][0]
    )
    if not shared > 2 * DEFAULT_DT:  # what resample() needs for a replay
        raise InputFileError(
            emg or path,
            f"kinematics and EMG share {max(shared, 0.0):g} s; a replay needs more than "
            f"two {DEFAULT_DT:g} s steps",
        )
    return Stroke(source=path.name, **kin)


def record(replays: dict[Variant, Replay], path, *, every: int = 4) -> None:
    """A rerun recording of the replay: the moving hand and ECRB path (dynamic variant,
    coloured by force) and every variant's series under ``muscles/ecrb/<variant>/``."""
    from forearm_sim.io.recording import RunRecorder

    dyn = replays.get(Variant.DYNAMIC, next(iter(replays.values())))
    kin = WristKinematics()
    rec = RunRecorder(path, kin.model)
    po = ecrb().max_isometric_force
    for k in range(0, len(dyn.time), every):
        kin.pose(dyn.flexion[k], dyn.deviation[k])
        kin.data.time = dyn.time[k]
        scalars = {
            "joints/flexion/angle_rad": dyn.flexion[k],
            "joints/deviation/angle_rad": dyn.deviation[k],
            "muscles/ecrb/stimulation": dyn.stimulation[k],
        }
        for v, r in replays.items():
            base = f"muscles/ecrb/{v.value}"
            scalars[f"{base}/force_N"] = r.force[k]
            scalars[f"{base}/mtu_length_m"] = r.mtu_length[k]
            scalars[f"{base}/tendon_length_m"] = r.tendon_length[k]
            scalars[f"{base}/fiber_length_m"] = r.fiber_length[k]
            scalars[f"{base}/cc_length_m"] = r.cc_length[k]
            scalars[f"{base}/secf_stretch_m"] = r.secf_stretch[k]
        rec.add(kin.data, scalars, {"ecrb": (dyn.force[k], po)})
    rec.close()
