"""Backhand replay (chapter 4): wrist kinematics + EMG -> each wrist muscle's force and
element lengths.

The wrist model's joints are driven kinematically (``qpos`` set, ``mj_kinematics`` and
``mj_tendon``; no forward dynamics) to get every wrist muscle's musculotendon length, its
rate and both moment arms; a muscle with EMG is then integrated by its implicit step with
its EMG as stimulation (after the electromechanical delay). A muscle without EMG is
**not driven**: its replay has the kinematics (length change, moment arms) and no force
(``None``, never zeros).

EMG per muscle: :attr:`Stroke.emg` maps muscle names to processed traces; a single
trace (the thesis's strokes, and the one EMG column :func:`load_stroke` reads) is the EMG
of the wrist's first muscle, ECRB, the one the thesis recorded.

Inputs are resampled to the simulation step: angles by shape-preserving cubic (PCHIP)
interpolation, so the length rate is continuous and nothing overshoots between samples;
EMG linearly. Kinematics and EMG may have different rates and start times: the replay
covers the interval where both are defined.

Rest: the musculotendon length at the muscle's reference posture (the neutral wrist,
0 deg, 0 deg) — a geometric length, the same whatever the muscle's state (0.296 m for
ECRB); "length change from rest" is the musculotendon length minus it.

Variants (:class:`~forearm_sim.experiments.options.Variant`): ``dynamic`` (both joints
move), ``isometric`` (musculotendon length held at its initial value: both joints held at
their initial angles), ``flexion-extension`` (deviation held at its initial value),
``deviation`` (flexion held at its initial value).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import mujoco
import numpy as np
from scipy import interpolate

from forearm_sim import budget, registry
from forearm_sim.coupling.callbacks import reference_path_length
from forearm_sim.experiments.options import Variant
from forearm_sim.models import load_wrist, tendon_jacobian
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import ActivationPreset

DEFAULT_DT = 5e-4
ACTIVATION = ActivationPreset.METHODS
"""Activation preset of the replay (ch.3 §2.2 methods: the thesis's backhand runs)."""


def recorded_muscle() -> str:
    """The muscle a single, unnamed EMG trace belongs to: the wrist's first (ECRB)."""
    return registry.names(registry.Model.WRIST)[0]


@dataclasses.dataclass(frozen=True)
class Stroke:
    """A recorded stroke, SI units.

    Attributes:
        kin_time: Kinematics sample times, s, shape (n,).
        flexion: Wrist flexion (+) / extension (-), rad, shape (n,).
        deviation: Ulnar (+) / radial (-) deviation, rad, shape (n,).
        emg_time: EMG sample times, s, shape (m,).
        emg: Muscle name -> processed EMG (stimulation) in [0, 1], shape (m,); a bare
            array is :func:`recorded_muscle`'s.
        impact: Ball impact time, s, or None.
        source: Where the data came from.
    """

    kin_time: np.ndarray
    flexion: np.ndarray
    deviation: np.ndarray
    emg_time: np.ndarray
    emg: Mapping[str, np.ndarray]
    impact: float | None = None
    source: str = ""

    def __post_init__(self):
        if not isinstance(self.emg, Mapping):
            object.__setattr__(self, "emg", {recorded_muscle(): np.asarray(self.emg)})
        for name in self.emg:
            entry = registry.muscle(name)
            if entry.model is not registry.Model.WRIST:
                raise ValueError(f"EMG of {name!r}: that muscle does not cross the wrist")

    def scaled(self, amplitude: float) -> Stroke:
        """The stroke with every EMG trace multiplied by ``amplitude``."""
        return dataclasses.replace(self, emg={k: v * amplitude for k, v in self.emg.items()})


@dataclasses.dataclass(frozen=True)
class Replay:
    """One muscle's replay in one variant. Arrays have shape (n,) on the simulation grid.

    The muscle-state arrays (``force`` ... ``fl_position``, ``stimulation``) are None for
    a muscle that is not driven (no EMG): see :attr:`driven`.
    """

    muscle: str
    variant: Variant
    time: np.ndarray
    flexion: np.ndarray
    deviation: np.ndarray
    mtu_length: np.ndarray
    extension_arm: np.ndarray
    deviation_arm: np.ndarray
    rest_length: float
    mtu_velocity: np.ndarray
    excursion_check_m: float
    tendon_csa: float
    impact: float | None
    stimulation: np.ndarray | None = None
    force: np.ndarray | None = None
    activation: np.ndarray | None = None
    tendon_length: np.ndarray | None = None
    fiber_length: np.ndarray | None = None
    cc_length: np.ndarray | None = None
    secf_stretch: np.ndarray | None = None
    fl_position: np.ndarray | None = None  # L/Lo where F-L is read (the kinematic length)

    @property
    def driven(self) -> bool:
        """Whether the muscle had EMG (and so a force)."""
        return self.force is not None

    @property
    def length_change_from_rest(self) -> np.ndarray:
        return self.mtu_length - self.rest_length

    def summary(self) -> dict:
        change = self.length_change_from_rest
        if not self.driven:
            out = {
                "driven": False,
                "min_length_change_from_rest_mm": float(change.min() * 1e3),
                "max_length_change_from_rest_mm": float(change.max() * 1e3),
                "max_excursion_difference_vs_r_theta_mm": float(self.excursion_check_m * 1e3),
            }
            if self.impact is not None:
                out["mtu_length_change_at_impact_mm"] = float(
                    np.interp(self.impact, self.time, change) * 1e3
                )
            return out
        i = int(np.argmax(self.force))
        out = {
            "peak_force_N": float(self.force[i]),
            "peak_force_time_s": float(self.time[i]),
            "max_tendon_stress_MPa": float(self.force.max() / self.tendon_csa / 1e6),
            "min_length_change_from_rest_mm": float(change.min() * 1e3),
            "max_length_change_from_rest_mm": float(change.max() * 1e3),
            "max_excursion_difference_vs_r_theta_mm": float(self.excursion_check_m * 1e3),
        }
        out["fl_position_at_peak_force"] = float(self.fl_position[i])
        if self.impact is not None:
            out["peak_force_time_rel_impact_s"] = float(self.time[i] - self.impact)
            out["mtu_length_change_at_impact_mm"] = float(
                np.interp(self.impact, self.time, change) * 1e3
            )
            out["fl_position_at_impact"] = float(
                np.interp(self.impact, self.time, self.fl_position)
            )
        return out

    def to_json(self) -> dict:
        """:meth:`summary`, JSON-ready."""
        return self.summary()

    def columns(self, prefix: str) -> dict[str, np.ndarray]:
        """The series, each name ``<prefix>_<quantity>_<unit>`` (a not-driven muscle has
        the kinematic ones only)."""
        kinematic = {
            f"{prefix}_mtu_length_m": self.mtu_length,
            f"{prefix}_mtu_velocity_m_per_s": self.mtu_velocity,
            f"{prefix}_length_change_from_rest_m": self.length_change_from_rest,
            f"{prefix}_extension_moment_arm_m": self.extension_arm,
            f"{prefix}_deviation_moment_arm_m": self.deviation_arm,
        }
        if not self.driven:
            return {**kinematic, f"{prefix}_flexion_rad": self.flexion,
                    f"{prefix}_deviation_rad": self.deviation}  # fmt: skip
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
    """Every wrist muscle's path length change and moment arms, by kinematics only.

    The geometry does not depend on the muscles' parameters: a muscle sees its reference
    musculotendon length plus its path's change from its reference posture (see
    :func:`replay_prepared`).
    """

    def __init__(self):
        self.model = load_wrist()
        self.data = mujoco.MjData(self.model)
        self.q_fe = self.model.joint("flexion").qposadr[0]
        self.q_dev = self.model.joint("deviation").qposadr[0]
        self.v_fe = self.model.joint("flexion").dofadr[0]
        self.v_dev = self.model.joint("deviation").dofadr[0]
        self.muscles = registry.names(registry.Model.WRIST)
        self.tendons = {n: self.model.tendon(n).id for n in self.muscles}
        self.reference_length = {
            n: reference_path_length(
                self.model, n, reference_qpos=registry.muscle(n).reference_posture
            )
            for n in self.muscles
        }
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

    def tendon_length(self, muscle: str, flexion: float, deviation: float) -> float:
        """A muscle's path length at a posture, m."""
        self.pose(flexion, deviation)
        return float(self.data.ten_length[self.tendons[muscle]])

    def sweep(self, flexion, deviation) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Muscle name -> (path length change from its reference posture m, dL/dθ_FE m,
        dL/dθ_RUD m) at each pose, each shape (n,)."""
        n = len(flexion)
        out = {m: (np.empty(n), np.empty(n), np.empty(n)) for m in self.muscles}
        for k in range(n):
            self.pose(flexion[k], deviation[k])
            jac = tendon_jacobian(self.model, self.data)
            for m, (length, arm_fe, arm_dev) in out.items():
                t = self.tendons[m]
                length[k] = self.data.ten_length[t] - self.reference_length[m]
                arm_fe[k], arm_dev[k] = jac[t, self.v_fe], jac[t, self.v_dev]
        return out


def _held(variant: Variant, flexion, deviation):
    if variant is Variant.ISOMETRIC:
        return np.full_like(flexion, flexion[0]), np.full_like(deviation, deviation[0])
    if variant is Variant.FLEXION_EXTENSION:
        return flexion, np.full_like(deviation, deviation[0])
    if variant is Variant.DEVIATION:
        return np.full_like(flexion, flexion[0]), deviation
    return flexion, deviation


def resample(stroke: Stroke, dt: float):
    """Simulation grid, angles (PCHIP) and each muscle's EMG (linear) on it: (t, flexion,
    deviation, {muscle: u}, flexion rate, deviation rate)."""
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
    u = {m: np.clip(np.interp(t, stroke.emg_time, e), 0.0, 1.0) for m, e in stroke.emg.items()}
    return t, fe_i(t), dev_i(t), u, fe_i.derivative()(t), dev_i.derivative()(t)


@dataclasses.dataclass(frozen=True)
class PathMotion:
    """One muscle's path in one variant, arrays of shape (n,): ``excursion`` (path length
    change from the reference posture, m), both moment arms dL/dθ (m), the musculotendon
    rate (m/s), and the largest difference of the excursion from the constant-moment-arm
    r θ (m)."""

    excursion: np.ndarray
    extension_arm: np.ndarray
    deviation_arm: np.ndarray
    mtu_velocity: np.ndarray
    excursion_check_m: float


@dataclasses.dataclass(frozen=True)
class Motion:
    """One variant's kinematics on the simulation grid; independent of the muscles'
    parameters. Arrays have shape (n,): time s, flexion and deviation rad; ``stimulation``
    maps each muscle with EMG to its processed EMG; ``paths`` each wrist muscle to its
    :class:`PathMotion`."""

    variant: Variant
    time: np.ndarray
    stimulation: Mapping[str, np.ndarray]
    flexion: np.ndarray
    deviation: np.ndarray
    paths: Mapping[str, PathMotion]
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
    span = min(stroke.kin_time[-1], stroke.emg_time[-1])
    span -= max(stroke.kin_time[0], stroke.emg_time[0])
    budget.check(  # the grid, angles, rates and EMG; per variant its angles and each path
        int(span / dt) + 2,
        5 + len(stroke.emg) + len(variants) * (3 + 4 * len(kin.muscles)),
        what=f"a {span:g} s replay",
    )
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
        paths = {}
        for muscle, (excursion, arm_fe, arm_dev) in kin.sweep(f, d).items():
            entry = registry.muscle(muscle)
            # The constant-moment-arm excursion: the path's radii, signed as the Jacobian.
            r_fe = math.copysign(entry.moment_arm("flexion"), arm_fe[0])
            r_dev = math.copysign(entry.moment_arm("deviation"), arm_dev[0])
            r_theta = excursion[0] + r_fe * (f - f[0]) + r_dev * (d - d[0])
            paths[muscle] = PathMotion(
                excursion=excursion,
                extension_arm=arm_fe,
                deviation_arm=arm_dev,
                mtu_velocity=arm_fe * f_rate + arm_dev * d_rate,
                excursion_check_m=float(np.max(np.abs(excursion - r_theta))),
            )
        out[variant] = Motion(
            variant=variant,
            time=t,
            stimulation=u,
            flexion=f,
            deviation=d,
            paths=paths,
            impact=stroke.impact,
        )
    return out


def replay_prepared(
    motions: dict[Variant, Motion],
    muscle: Musculotendon,
    *,
    name: str | None = None,
    relaxed_start: bool = False,
) -> dict[Variant, Replay]:
    """Integrates one muscle along prepared kinematics (if it has EMG; else its replay
    is the kinematics alone, not driven).

    The musculotendon length is the muscle's reference length (that of its reference
    posture, the neutral wrist) plus the path's change from there, so a muscle with other
    parameters is anchored the same way.

    Args:
        muscle: The musculotendon (e.g. with changed parameters).
        name: The registered muscle whose path and EMG it follows; default
            ``muscle.params.name``.
    """
    name = name or muscle.params.name
    rest = muscle.reference_mtu_length()
    out = {}
    for variant, mo in motions.items():
        path = mo.paths[name]
        length = rest + path.excursion
        common = dict(
            muscle=name,
            variant=variant,
            time=mo.time,
            flexion=mo.flexion,
            deviation=mo.deviation,
            mtu_length=length,
            extension_arm=path.extension_arm,
            deviation_arm=path.deviation_arm,
            rest_length=rest,
            mtu_velocity=path.mtu_velocity,
            excursion_check_m=path.excursion_check_m,
            tendon_csa=muscle.params.tendon_csa,
            impact=mo.impact,
        )
        u = mo.stimulation.get(name)
        if u is None:
            out[variant] = Replay(**common)
            continue
        tr = muscle.simulate(mo.time, u, length, relaxed_start=relaxed_start)
        out[variant] = Replay(
            **common,
            stimulation=u,
            force=tr.force,
            activation=tr.activation,
            tendon_length=tr.tendon_length,
            fiber_length=tr.fiber_length,
            cc_length=tr.cc_length,
            secf_stretch=tr.secf_stretch,
            fl_position=muscle.force_length_position(tr.cc_length, length),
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
    """Replays a stroke for each variant for one muscle (see the module docstring):
    ``muscle`` (its ``params.name`` a wrist muscle), by default the first wrist muscle the
    stroke has EMG for, with the :data:`ACTIVATION` preset.

    Each replay starts in the steady state of the first (delayed) EMG sample at the
    initial posture (no start-up transient), or at activation 0 with ``relaxed_start``.
    """
    if muscle is None:
        driven = [n for n in registry.names(registry.Model.WRIST) if n in stroke.emg]
        muscle = registry.muscle(driven[0]).musculotendon(ACTIVATION)
    motions = prepare(stroke, variants, dt=dt, kinematics=kinematics)
    return replay_prepared(motions, muscle, relaxed_start=relaxed_start)


def replay_all(
    stroke: Stroke,
    variants=tuple(Variant),
    *,
    dt: float = DEFAULT_DT,
    kinematics: WristKinematics | None = None,
    relaxed_start: bool = False,
) -> dict[str, dict[Variant, Replay]]:
    """Every wrist muscle's replay (muscle name -> variant -> replay), each with its
    registry parameters and the :data:`ACTIVATION` preset; those without EMG not driven."""
    motions = prepare(stroke, variants, dt=dt, kinematics=kinematics)
    return {
        e.name: replay_prepared(motions, e.musculotendon(ACTIVATION), relaxed_start=relaxed_start)
        for e in registry.of_model(registry.Model.WRIST)
    }


def columns(replays: Mapping[str, Mapping[Variant, Replay]]) -> dict[str, np.ndarray]:
    """One table: time, joint angles, each driven muscle's stimulation
    (``<muscle>_stimulation``) and every muscle's series in every variant, prefixed
    ``<variant>_<muscle>`` (``dynamic_ecrb_force_N``)."""
    first = next(iter(next(iter(replays.values())).values()))
    cols = {"time_s": first.time}
    for muscle, by_variant in replays.items():
        r = next(iter(by_variant.values()))
        if r.driven:
            cols[f"{muscle}_stimulation"] = r.stimulation
    dyn = next(iter(replays.values()))
    dyn = dyn.get(Variant.DYNAMIC, first)
    cols["flexion_rad"], cols["deviation_rad"] = dyn.flexion, dyn.deviation
    for muscle, by_variant in replays.items():
        for v, r in by_variant.items():
            cols.update(r.columns(f"{v.value.replace('-', '_')}_{muscle}"))
    return cols


def summary(replays: Mapping[str, Mapping[Variant, Replay]], stroke: Stroke) -> dict:
    """The stroke and, per muscle, its rest length, whether it was driven, and each
    variant's :meth:`Replay.summary`."""
    return {
        "experiment": "backhand",
        "source": stroke.source,
        "impact_s": stroke.impact,
        "muscles": {
            muscle: {
                "driven": next(iter(by_variant.values())).driven,
                "rest_mtu_length_m": next(iter(by_variant.values())).rest_length,
                **{v.value: r.summary() for v, r in by_variant.items()},
            }
            for muscle, by_variant in replays.items()
        },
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
    ``emg_column``). A CSV's unnamed EMG (``emg``/``emg_raw_V``) is ECRB's; columns
    ``emg_<muscle>`` (processed, 0-1) drive the other wrist muscles. See
    :func:`forearm_sim.io.tables.read_stroke` for the formats and limits
    (``max_duration``, s; default ``tables.MAX_DURATION_S``)."""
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
        muscles=registry.names(registry.Model.WRIST),
    )
    emg_by_muscle = kin.pop("muscle_emg")
    unnamed = kin.pop("emg")
    if unnamed is not None:
        if recorded_muscle() in emg_by_muscle:
            raise InputFileError(
                path,
                f"both an unnamed EMG column and 'emg_{recorded_muscle()}': they are the "
                f"same muscle's ({recorded_muscle()}); keep one",
            )
        emg_by_muscle = {recorded_muscle(): unnamed, **emg_by_muscle}
    kin["emg"] = emg_by_muscle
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


def record(replays: Mapping[str, Mapping[Variant, Replay]], path, *, every: int = 4) -> None:
    """A rerun recording of the replay: the moving hand and the muscle paths (dynamic
    variant, driven ones coloured by force) and every muscle's series in every variant
    under ``muscles/<muscle>/<variant>/``."""
    from forearm_sim.io.recording import RunRecorder

    kin = WristKinematics()
    rec = RunRecorder(path, kin.model)
    dyn = {
        m: by_variant.get(Variant.DYNAMIC, next(iter(by_variant.values())))
        for m, by_variant in replays.items()
    }
    po = {m: registry.parameters(m).max_isometric_force for m in replays}
    any_replay = next(iter(dyn.values()))
    fields = ("force_N", "mtu_length_m", "tendon_length_m", "fiber_length_m", "cc_length_m",
              "secf_stretch_m")  # fmt: skip
    for k in range(0, len(any_replay.time), every):
        kin.pose(any_replay.flexion[k], any_replay.deviation[k])
        kin.data.time = any_replay.time[k]
        scalars = {
            "joints/flexion/angle_rad": any_replay.flexion[k],
            "joints/deviation/angle_rad": any_replay.deviation[k],
        }
        for m, r in dyn.items():
            if r.driven:
                scalars[f"muscles/{m}/stimulation"] = r.stimulation[k]
        for m, by_variant in replays.items():
            for v, r in by_variant.items():
                base = f"muscles/{m}/{v.value}"
                series = {
                    "force_N": r.force,
                    "mtu_length_m": r.mtu_length,
                    "tendon_length_m": r.tendon_length,
                    "fiber_length_m": r.fiber_length,
                    "cc_length_m": r.cc_length,
                    "secf_stretch_m": r.secf_stretch,
                }
                for f in fields:
                    if series[f] is not None:
                        scalars[f"{base}/{f}"] = series[f][k]
        forces = {m: (r.force[k], po[m]) for m, r in dyn.items() if r.driven}
        rec.add(kin.data, scalars, forces)
    rec.close()
