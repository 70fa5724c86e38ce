"""A wrist strength map: maximal isometric torque of each prime mover and muscle group.

At each posture (flexion, deviation) every muscle is fully active and isometric, so its
force is the steady MVC force at its musculotendon length there
(:meth:`Musculotendon.steady_force`, activation 1); its torque about each wrist axis is
the generalized force of a tension F on a path of length L(q), tau_q = -F dL/dq. The
paths are capstans (constant dL/dq, the thesis's choice for ECRB), so
L(q) = L_ref + dL/dflexion q_flexion + dL/ddeviation q_deviation from the neutral wrist.

Groups are formed by the sign of each muscle's torque at neutral: flexors and extensors
about flexion, radial and ulnar deviators about deviation; a group's torque is the sum
of its members' torques about that axis, all maximally active (no co-contraction of the
antagonists, as in a maximal voluntary effort in one direction).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from forearm_sim.errors import ParameterError
from forearm_sim.muscle.musculotendon import Musculotendon

FLEXION_RANGE = (math.radians(-70.0), math.radians(70.0))
"""rad: the source model's flexion range, ±70° (wrist.osim allows ±70°)."""
DEVIATION_RANGE = (math.radians(-25.0), math.radians(35.0))
"""rad: radial 25° to ulnar 35° (wrist.osim's deviation range)."""

GROUPS = {
    "flexors": (0, +1),
    "extensors": (0, -1),
    "ulnar_deviators": (1, +1),
    "radial_deviators": (1, -1),
}
"""Group -> (axis index: 0 flexion, 1 deviation; sign of the members' torque at neutral)."""


@dataclasses.dataclass(frozen=True)
class StrengthMuscle:
    """A muscle of the map: its model and constant path, SI."""

    name: str
    muscle: Musculotendon
    dl_dq: tuple[float, float]  # m/rad: dL/dflexion, dL/ddeviation

    def mtu_length(self, flexion, deviation):
        """Musculotendon length at a posture, m (reference length at the neutral wrist)."""
        return (
            self.muscle.reference_mtu_length()
            + self.dl_dq[0] * np.asarray(flexion)
            + self.dl_dq[1] * np.asarray(deviation)
        )


@dataclasses.dataclass(frozen=True)
class StrengthMap:
    """Maximal isometric torques over a posture grid (axis 0 flexion, axis 1 deviation).

    ``force[m]`` N and ``torque[m]`` N m (shape (2, nf, nd): about flexion, about
    deviation) per muscle; ``group_torque[g]`` N m about the group's axis, signed (an
    extensor group's torque is negative about flexion).
    """

    flexion: np.ndarray  # rad, (nf,)
    deviation: np.ndarray  # rad, (nd,)
    force: dict[str, np.ndarray]
    torque: dict[str, np.ndarray]
    members: dict[str, tuple[str, ...]]
    group_torque: dict[str, np.ndarray]

    @property
    def columns(self) -> dict[str, np.ndarray]:
        """Long-format table: one row per posture, SI units in the names."""
        f, d = np.meshgrid(self.flexion, self.deviation, indexing="ij")
        out = {"flexion_rad": f.ravel(), "deviation_rad": d.ravel()}
        for m in self.force:
            out[f"{m}_force_N"] = self.force[m].ravel()
            out[f"{m}_torque_flexion_Nm"] = self.torque[m][0].ravel()
            out[f"{m}_torque_deviation_Nm"] = self.torque[m][1].ravel()
        for g, t in self.group_torque.items():
            out[f"{g}_torque_Nm"] = t.ravel()
        return out

    def peak(self, group: str) -> tuple[float, float, float]:
        """The group's largest torque magnitude, N m, and the (flexion, deviation) posture
        where it occurs, rad."""
        t = np.abs(self.group_torque[group])
        i, j = np.unravel_index(int(np.argmax(t)), t.shape)
        return float(t[i, j]), float(self.flexion[i]), float(self.deviation[j])

    def to_json(self) -> dict:
        """Summary: members and peak torque (N m) with its posture (deg) per group, and each
        muscle's MVC torques at the neutral wrist."""
        i0 = int(np.argmin(np.abs(self.flexion)))
        j0 = int(np.argmin(np.abs(self.deviation)))
        groups = {}
        for g in self.group_torque:
            peak, f, d = self.peak(g)
            groups[g] = {
                "members": list(self.members[g]),
                "peak_torque_Nm": peak,
                "peak_flexion_deg": math.degrees(f),
                "peak_deviation_deg": math.degrees(d),
                "neutral_torque_Nm": float(abs(self.group_torque[g][i0, j0])),
            }
        muscles = {
            m: {
                "neutral_force_N": float(self.force[m][i0, j0]),
                "neutral_torque_flexion_Nm": float(self.torque[m][0, i0, j0]),
                "neutral_torque_deviation_Nm": float(self.torque[m][1, i0, j0]),
            }
            for m in self.force
        }
        return {"groups": groups, "muscles": muscles}


def strength_map(
    muscles: list[StrengthMuscle], flexion: np.ndarray, deviation: np.ndarray
) -> StrengthMap:
    """Each muscle's MVC force and torques over the grid, and the group torques."""
    flexion = np.asarray(flexion, dtype=float)
    deviation = np.asarray(deviation, dtype=float)
    f, d = np.meshgrid(flexion, deviation, indexing="ij")
    force, torque = {}, {}
    for m in muscles:
        lengths = m.mtu_length(f, d)
        fm = np.array([m.muscle.steady_force(float(x), 1.0) for x in lengths.ravel()])
        fm = fm.reshape(f.shape)
        force[m.name] = fm
        torque[m.name] = np.stack([-fm * m.dl_dq[0], -fm * m.dl_dq[1]])
    members, group_torque = {}, {}
    for g, (axis, sign) in GROUPS.items():
        names = tuple(m.name for m in muscles if sign * (-m.dl_dq[axis]) > 0)
        members[g] = names
        group_torque[g] = sum((torque[n][axis] for n in names), np.zeros(f.shape))
    return StrengthMap(flexion, deviation, force, torque, members, group_torque)


@dataclasses.dataclass(frozen=True)
class MeasuredTorque:
    """A published maximal isometric wrist torque, N m (mean and SD over subjects)."""

    mean: float
    sd: float
    where: str


DELP_1996 = {
    "flexors": MeasuredTorque(12.2, 3.7, "peak of the mean at 40° flexion"),
    "extensors": MeasuredTorque(7.1, 2.1, "mean nearly constant from 30° flexion to 70° extension"),
    "radial_deviators": MeasuredTorque(11.0, 2.0, "peak"),
    "ulnar_deviators": MeasuredTorque(9.5, 2.2, "peak"),
}
"""Delp, Grierson & Buchanan (1996, J Biomech 29:1371-1375): maximal isometric wrist
moments of 10 healthy adult males (shoulder abducted 90°, elbow flexed 90°), peak over the
range. They are the moments of *all* muscles crossing the wrist — the finger flexors and
extensors and the thumb muscles too — where the map has the five prime movers only."""


def wrist_muscles() -> list[StrengthMuscle]:
    """Every registered wrist muscle with its signed moment arms read from the generated
    model's tendon Jacobian at the neutral wrist (capstans: the same at every posture)."""
    import mujoco

    from forearm_sim import models, registry

    model = models.load_wrist()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = []
    for entry in registry.of_model(registry.Model.WRIST):
        arms = models.moment_arms(model, data, entry.name)
        out.append(
            StrengthMuscle(entry.name, entry.musculotendon(), (arms["flexion"], arms["deviation"]))
        )
    return out


def wrist_strength_map(
    step_deg: float = 5.0, muscles: list[StrengthMuscle] | None = None
) -> StrengthMap:
    """The map of every wrist muscle (or of ``muscles``, default :func:`wrist_muscles`)
    over the source's range (flexion ±70°, deviation -25° radial to 35° ulnar) every
    ``step_deg`` degrees (0 included)."""
    if not (math.isfinite(step_deg) and 0.5 <= step_deg <= 35.0):
        raise ParameterError(f"step_deg must be in [0.5, 35] deg, got {step_deg!r}", "step_deg")

    def grid(lo, hi):
        lo_deg, hi_deg = math.degrees(lo), math.degrees(hi)
        k = np.arange(math.ceil(lo_deg / step_deg - 1e-9), math.floor(hi_deg / step_deg + 1e-9) + 1)
        return np.radians(k * step_deg)

    muscles = wrist_muscles() if muscles is None else muscles
    return strength_map(muscles, grid(*FLEXION_RANGE), grid(*DEVIATION_RANGE))


def moment_arm_sources() -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """The source's dL/dq of each prime mover over flexion and over deviation (shipped
    data), axis -> (angle rad, muscle -> dL/dq m/rad)."""
    from importlib import resources

    from forearm_sim.io import tables
    from forearm_sim.muscle import prime_movers

    names = ("ecrb", *prime_movers.NAMES)
    out = {}
    for axis in ("flexion", "deviation"):
        path = resources.files("forearm_sim.data") / f"wrist_moment_arms_{axis}.csv"
        t = tables.read_table(path, required=(f"{axis}_rad", *(f"{m}_m" for m in names)))
        out[axis] = (t.columns[f"{axis}_rad"], {m: t.columns[f"{m}_m"] for m in names})
    return out
