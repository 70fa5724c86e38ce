"""A MuJoCo model with Hill muscles attached, and the run loop every experiment shares."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping

import mujoco
import numpy as np

from forearm_sim import models as mjcf
from forearm_sim import thesis
from forearm_sim.coupling import callbacks
from forearm_sim.errors import MujocoWarningError
from forearm_sim.io import tables
from forearm_sim.muscle.activation import check_stimulation, delayed
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import fpl
from forearm_sim.muscle.scaling import ecrb

THUMB_REFERENCE = {"ip": thesis.FPL_OPTIMAL_ANGLE}
WRIST_REFERENCE = {"flexion": 0.0, "deviation": 0.0}


@dataclasses.dataclass
class Rig:
    """A compiled model, its data and the attached muscles.

    Use :meth:`thumb` or :meth:`wrist`. Any ``mj_step`` steps the muscles (see
    :mod:`forearm_sim.coupling.callbacks`); :func:`run` also checks muscles and MuJoCo warnings.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    muscles: dict[str, callbacks.HillActuator]

    @classmethod
    def thumb(
        cls,
        *,
        load: str = "none",
        activation: str = "isometric",
        timestep: float | None = None,
        changes: Mapping[str, float] | None = None,
    ) -> Rig:
        """The thumb with FPL; ``changes``: parameter name -> value (SI, see
        :func:`forearm_sim.muscle.variation.with_changes`)."""
        model = mjcf.load_thumb(load=load)
        if timestep:
            model.opt.timestep = timestep
        muscle = _changed(Musculotendon(fpl(), activation), changes)
        hs = callbacks.attach(model, {"fpl": muscle}, reference_qpos=THUMB_REFERENCE)
        return cls(model, mujoco.MjData(model), {h.name: h for h in hs})

    @classmethod
    def wrist(
        cls,
        *,
        activation: str = "isometric",
        timestep: float | None = None,
        changes: Mapping[str, float] | None = None,
    ) -> Rig:
        """The wrist with ECRB; ``changes`` as for :meth:`thumb`."""
        model = mjcf.load_wrist()
        if timestep:
            model.opt.timestep = timestep
        muscle = _changed(Musculotendon(ecrb(), activation), changes)
        hs = callbacks.attach(model, {"ecrb": muscle}, reference_qpos=WRIST_REFERENCE)
        return cls(model, mujoco.MjData(model), {h.name: h for h in hs})

    def close(self) -> None:
        callbacks.detach(self.model)

    def reset(self, qpos: dict[str, float] | None = None, *, activation: float = 0.0) -> None:
        """Resets data, sets joint angles (rad) and puts the muscles at equilibrium."""
        mujoco.mj_resetData(self.model, self.data)
        for joint, value in (qpos or {}).items():
            self.data.qpos[self.model.joint(joint).qposadr[0]] = value
        callbacks.initialize(self.model, self.data, activation=activation)
        for h in self.muscles.values():
            self.data.ctrl[h.state_id] = activation
        mujoco.mj_forward(self.model, self.data)

    def joint(self, name: str) -> tuple[int, int]:
        j = self.model.joint(name)
        return int(j.qposadr[0]), int(j.dofadr[0])

    def lock(self, name: str, *, angle: float) -> None:
        mjcf.set_lock(self.model, self.data, name, active=True, angle=angle)

    def lock_torque(self, joint: str) -> float:
        """Torque the constraints exert on a joint, N m (the lock's reading)."""
        return float(self.data.qfrc_constraint[self.joint(joint)[1]])

    def sample(self) -> dict[str, float]:
        """The standard series at the current state, SI units in the names."""
        m, d = self.model, self.data
        out = {"time_s": float(d.time)}
        for j in range(m.njnt):
            name = m.joint(j).name
            out[f"{name}_angle_rad"] = float(d.qpos[m.jnt_qposadr[j]])
            out[f"{name}_velocity_rad_s"] = float(d.qvel[m.jnt_dofadr[j]])
            out[f"{name}_acceleration_rad_s2"] = float(d.qacc[m.jnt_dofadr[j]])
            out[f"{name}_constraint_torque_Nm"] = float(d.qfrc_constraint[m.jnt_dofadr[j]])
        for name, h in self.muscles.items():
            r = callbacks.read(h, d)
            out[f"{name}_stimulation"] = float(d.ctrl[h.state_id])
            out[f"{name}_activation"] = r.activation
            out[f"{name}_force_N"] = r.force
            out[f"{name}_cc_length_m"] = r.cc_length
            out[f"{name}_secf_stretch_m"] = r.secf_stretch
            out[f"{name}_fiber_length_m"] = r.fiber_length
            out[f"{name}_tendon_length_m"] = r.tendon_length
            out[f"{name}_tendon_strain"] = r.tendon_strain
            out[f"{name}_tendon_stress_Pa"] = r.force / h.muscle.params.tendon_csa
            out[f"{name}_mtu_length_m"] = r.mtu_length
        for i in range(m.nu):
            if m.actuator(i).name.endswith("_motor"):
                out[f"{m.actuator(i).name}_torque_Nm"] = float(d.actuator_force[i])
        return out


def _changed(muscle: Musculotendon, changes: Mapping[str, float] | None) -> Musculotendon:
    if not changes:
        return muscle
    from forearm_sim.muscle.variation import with_changes

    return with_changes(muscle, changes)


def stimulation_schedule(time, stimulation, delay: float) -> Callable[[float], float]:
    """u(t - delay) from samples, for the step ending at t (validated, held at ends).

    ``time`` is simulation time, so it must start at 0 (see ``tables.time_problem``): a trace
    from 10 to 11 s would otherwise be read as all-zero stimulation.
    """
    time = np.asarray(time, dtype=float)
    problem = tables.time_problem(time, from_zero=True, max_duration=math.inf)
    if problem:
        raise ValueError(f"stimulation time[{problem[0]}]: {problem[1]}")
    u = delayed(time, check_stimulation(stimulation), delay)
    return lambda t: float(np.interp(t, time, u))


def run(
    rig: Rig,
    duration: float,
    *,
    stimulation: dict[str, Callable[[float], float]],
    control: Callable[[Rig, float], None] | None = None,
    recorder=None,
    stop: Callable[[dict], bool] | None = None,
) -> dict[str, np.ndarray]:
    """Steps the rig for ``duration`` s, recording :meth:`Rig.sample` after every step.

    Args:
        stimulation: Muscle name -> u(t) for the step ending at t (delay included).
        control: Called before each step with (rig, t_end) to drive motors or loads;
            stimulation and control are evaluated at the step's end time.
        recorder: Optional :class:`forearm_sim.io.recording.RunRecorder`.
        stop: Optional predicate on the latest sample that ends the run early.

    Returns:
        Each series as an array of shape (n + 1,), the first row the initial state.
    """
    m, d = rig.model, rig.data
    dt = m.opt.timestep
    n = int(round(duration / dt))
    rows = []

    def apply_inputs():
        t_end = d.time + dt
        for name, u in stimulation.items():
            d.ctrl[rig.muscles[name].state_id] = u(t_end)
        if control is not None:
            control(rig, t_end)

    callbacks.install_callbacks()
    for k in range(n + 1):
        # Each sample is the state at t with the inputs applied over [t, t + dt], so
        # forces, torques and accelerations in a row belong together.
        apply_inputs()
        mujoco.mj_forward(m, d)
        row = rig.sample()
        rows.append(row)
        _record(recorder, rig, row)
        if k == n or (stop is not None and stop(row)):
            break
        step_checked(m, d)
    return {k: np.array([r[k] for r in rows]) for k in rows[0]}


WARNING_MESSAGE = (
    "MuJoCo warning {warning} in model {model!r} in the step from t={time!r} s "
    "(dt={dt!r} s): {text}{reset}"
)


def warning_counts(data: mujoco.MjData) -> np.ndarray:
    """How often each MuJoCo warning has been raised, shape (mjNWARNING,)."""
    # The list's vectorised field: iterating the list builds a wrapper per warning, which
    # cost 0.2 ms per call (10x a whole muscle step) in the run loop.
    return data.warning.number.copy()


def raise_new_warnings(model, data, before: np.ndarray, *, time: float) -> None:
    """Raises :class:`MujocoWarningError` for a warning raised since ``before``.

    A muscle's own failure (left as mjWARN_BADCTRL by the native callback) is raised first
    as the muscle's error (see :func:`callbacks.check`).
    """
    new = np.flatnonzero(warning_counts(data) > before)
    if new.size == 0:
        return
    callbacks.check(model, data)
    w = int(new[0])
    reset = " (MuJoCo reset the data)" if data.time < time else ""
    raise MujocoWarningError(
        WARNING_MESSAGE.format(
            warning=mujoco.mjtWarning(w).name,
            model=callbacks.model_name(model),
            time=time,
            dt=model.opt.timestep,
            text=mujoco.mju_warningText(w, data.warning[w].lastinfo),
            reset=reset,
        )
    )


def step_checked(model: mujoco.MjModel, data: mujoco.MjData, nstep: int = 1) -> None:
    """``mj_step`` that raises on a muscle failure or a MuJoCo warning (never continues).

    Raises:
        MujocoWarningError: MuJoCo raised a warning (instability, bad qacc ...).
        MuscleStateError, ValueError: see :func:`callbacks.check`.
    """
    for _ in range(nstep):
        before = warning_counts(data)
        t0 = data.time
        mujoco.mj_step(model, data)
        raise_new_warnings(model, data, before, time=t0)
        callbacks.check(model, data)


def _record(recorder, rig, row):
    if recorder is None:
        return
    scalars = {}
    for key, value in row.items():
        if key == "time_s":
            continue
        joint = next(
            (
                j
                for j in (rig.model.joint(i).name for i in range(rig.model.njnt))
                if key.startswith(j + "_")
            ),
            None,
        )
        if joint is not None:
            scalars[f"joints/{joint}/{key[len(joint) + 1 :]}"] = value
            continue
        muscle = next((mu for mu in rig.muscles if key.startswith(mu + "_")), None)
        if muscle is not None:
            scalars[f"muscles/{muscle}/{key[len(muscle) + 1 :]}"] = value
        else:
            scalars[f"series/{key}"] = value
    forces = {
        name: (row[f"{name}_force_N"], h.muscle.params.max_isometric_force)
        for name, h in rig.muscles.items()
    }
    recorder.add(rig.data, scalars, forces)
