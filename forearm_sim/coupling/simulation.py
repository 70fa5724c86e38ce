"""A MuJoCo model with Hill muscles attached, and the run loop every experiment shares."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from pathlib import Path

import mujoco
import numpy as np

from forearm_sim import budget, registry
from forearm_sim import models as mjcf
from forearm_sim.coupling import callbacks
from forearm_sim.errors import MujocoWarningError, ParameterError
from forearm_sim.io import tables
from forearm_sim.io.muscle_file import read_muscle_file
from forearm_sim.muscle.activation import DelayLine, Schedule, check_stimulation
from forearm_sim.muscle.musculotendon import Musculotendon

# The largest MuJoCo step measured to keep the muscles tracking the joints (docs/mujoco.md, step
# limits: 0.18-0.34 rad angle error at 16 ms; at 32 ms runs end far past the range limits
# without a MuJoCo warning, so a larger step would be a silent wrong answer).
MAX_TIMESTEP = callbacks.MAX_TIMESTEP


@dataclasses.dataclass
class Rig:
    """A compiled model, its data and the attached muscles.

    Use :meth:`of` (a muscle's model), :meth:`thumb` or :meth:`wrist`: every muscle the
    registry lists for the model is attached. Any ``mj_step`` steps the muscles (see
    :mod:`forearm_sim.coupling.callbacks`); :func:`run` also checks muscles and MuJoCo warnings.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    muscles: dict[str, callbacks.HillActuator]

    @classmethod
    def of(
        cls,
        muscle: str,
        *,
        load: mjcf.Load = "none",
        activation: str = "isometric",
        timestep: float | None = None,
        changes: Mapping[str, float] | None = None,
        muscle_file: str | Path | None = None,
    ) -> Rig:
        """The model of a registered ``muscle`` with all its muscles; ``muscle_file`` (a
        muscle file, :mod:`forearm_sim.io.muscle_file`) replaces the model's muscle it
        names, in that muscle's body (geometry kept: see
        :meth:`forearm_sim.registry.MuscleEntry.musculotendon`); ``changes`` (parameter
        name -> value, SI, see :func:`forearm_sim.muscle.variation.with_changes`) apply to
        ``muscle`` only, on top; ``load`` to the thumb only; ``timestep`` (s, default the
        model's 0.5 ms) at most :data:`MAX_TIMESTEP`.

        Raises:
            ParameterError: ``timestep`` not finite, not > 0 or above MAX_TIMESTEP; the
                ``muscle_file``'s muscle is not one of the model's.
            InputFileError: ``muscle_file`` cannot be read or is malformed.
        """
        if timestep is not None and (problem := callbacks.timestep_problem(timestep)):
            raise ParameterError(problem, "timestep")
        entry = registry.muscle(muscle)
        if entry.model is registry.Model.THUMB:
            model = mjcf.load_thumb(load=load)
        else:
            model = mjcf.compiled(entry.model.file)
        if timestep is not None:
            model.opt.timestep = timestep
        muscles = model_muscles(
            entry.model,
            activation=activation,
            changes=changes,
            changed=entry.name,
            muscle_file=muscle_file,
        )
        hs = attach_muscles(model, muscles)
        return cls(model, mujoco.MjData(model), {h.name: h for h in hs})

    @classmethod
    def thumb(cls, *, load: mjcf.Load = "none", **kwargs) -> Rig:
        """The thumb (FPL); keyword arguments as for :meth:`of`."""
        return cls.of(registry.names(registry.Model.THUMB)[0], load=load, **kwargs)

    @classmethod
    def wrist(cls, **kwargs) -> Rig:
        """The wrist (ECRB and any other registered wrist muscle); ``changes`` apply to
        the first wrist muscle (ECRB); keyword arguments as for :meth:`of`."""
        return cls.of(registry.names(registry.Model.WRIST)[0], **kwargs)

    def close(self) -> None:
        callbacks.detach(self.model)

    def reset(
        self,
        qpos: dict[str, float] | None = None,
        *,
        activation: float | Mapping[str, float] = 0.0,
    ) -> None:
        """Resets data, sets joint angles (rad) and puts the muscles at equilibrium, each
        at its ``activation`` (one value for all, or muscle name -> value, others at 0),
        with that stimulation in ``ctrl``."""
        mujoco.mj_resetData(self.model, self.data)
        for joint, value in (qpos or {}).items():
            self.data.qpos[self.model.joint(joint).qposadr[0]] = value
        callbacks.initialize(self.model, self.data, activation=activation)
        by_muscle = callbacks.activations(self.model, activation)
        for name, h in self.muscles.items():
            self.data.ctrl[h.stimulation_id] = by_muscle[name]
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
        """The standard series at the current state, SI units in the names (the data as
        the last forward left them; :func:`run` records the same series every step)."""
        return _Series(self).sample()


def model_muscles(
    model: registry.Model | registry.ModelName,
    *,
    activation: str | None = None,
    changes: Mapping[str, float] | Mapping[str, Mapping[str, float]] | None = None,
    changed: str | None = None,
    muscle_file: str | Path | None = None,
) -> dict[str, Musculotendon]:
    """Every registered muscle of ``model`` (registry order), as the rigs and the tasks
    attach them.

    Args:
        activation: Activation preset of all of them (default each entry's own).
        changes: Parameter name -> value, SI
            (:func:`forearm_sim.muscle.variation.with_changes`), for muscle ``changed``;
            or muscle name -> such a mapping, for each muscle named (e.g. every wrist
            muscle's tendon stiffer: ``{m: {"tendon_line_modulus": ...} for m in ...}``).
        changed: The muscle a flat ``changes`` applies to (default the model's first).
        muscle_file: A muscle file (:mod:`forearm_sim.io.muscle_file`) whose muscle
            replaces the model's muscle of that name, geometry kept
            (:meth:`forearm_sim.registry.MuscleEntry.musculotendon`); ``changes`` apply
            on top.

    Raises:
        ParameterError: the ``muscle_file``'s muscle, or a muscle named in ``changes``,
            is not one of the model's; ``changes`` mixes both forms.
        TypeError: ``changes``, or a muscle's changes in it, is no mapping.
        InputFileError: ``muscle_file`` cannot be read or is malformed.
    """
    model = registry.Model(model)
    names = registry.names(model)
    by_muscle = _changes_by_muscle(model, names, changes, changed or names[0])
    own = {}
    if muscle_file is not None:
        params = read_muscle_file(muscle_file)
        if params.name not in names:
            raise ParameterError(
                f"muscle_file {str(muscle_file)!r} holds {params.name}, which is not in the "
                f"{model.value} model (its muscles: {', '.join(names)})",
                "muscle_file",
            )
        own[params.name] = params
    return {
        e.name: e.musculotendon(activation, changes=by_muscle.get(e.name), params=own.get(e.name))
        for e in registry.of_model(model)
    }


def _changes_by_muscle(model, names, changes, changed) -> dict[str, Mapping[str, float]]:
    """``changes`` of either form of :func:`model_muscles` as muscle name -> changes."""
    if changes is None:
        return {}
    if not isinstance(changes, Mapping):  # e.g. "delay=0" (an empty one was no change)
        raise TypeError(
            "changes: expected a mapping, parameter name -> value (e.g. {'delay': 0.0}) for "
            f"{changed}, or muscle name -> such a mapping (e.g. {{{names[0]!r}: "
            f"{{'delay': 0.0}}}}), got {type(changes).__name__} {changes!r}"
        )
    nested = [isinstance(v, Mapping) for v in changes.values()]
    if not any(nested):
        # A muscle's changes that are no mapping would be refused as an unknown parameter.
        for m in (m for m in changes if m in names):
            raise TypeError(
                f"changes[{m!r}]: expected a mapping parameter name -> value (e.g. "
                f"{{'delay': 0.0}}), got {type(changes[m]).__name__} {changes[m]!r}"
            )
        return {changed: changes} if changes else {}
    if not all(nested):
        raise ParameterError(
            "changes: either parameter name -> value (for one muscle) or muscle name -> "
            f"{{parameter: value}}, not both; got {dict(changes)!r}",
            "changes",
        )
    unknown = [m for m in changes if m not in names]
    if unknown:
        raise ParameterError(
            f"changes: {', '.join(map(repr, unknown))} is not a muscle of the {model.value} "
            f"model (its muscles: {', '.join(names)})",
            "changes",
        )
    return dict(changes)


def attach_muscles(
    model: mujoco.MjModel, muscles: Mapping[str, Musculotendon]
) -> list[callbacks.HillActuator]:
    """Attaches registered muscles to their tendons (:func:`callbacks.attach`), each
    anchored at its registry reference posture."""
    postures = {name: registry.muscle(name).reference_posture for name in muscles}
    return callbacks.attach(model, dict(muscles), postures=postures)


def stimulation_schedule(time, stimulation, delay: float) -> Schedule:
    """u(t - delay) from samples, for :func:`run` (validated, held at ends; the
    delay is the muscle's, ``muscle.activation.delay``: see
    :class:`forearm_sim.muscle.activation.DelayLine`).

    ``time`` is simulation time, so it must start at 0 (see ``tables.time_problem``): a trace
    from 10 to 11 s would otherwise be read as all-zero stimulation.
    """
    time = np.asarray(time, dtype=float)
    problem = tables.time_problem(time, from_zero=True, max_duration=math.inf)
    if problem:
        raise ValueError(f"stimulation time[{problem[0]}]: {problem[1]}")
    return DelayLine(delay).schedule(time, check_stimulation(stimulation))


class _Series:
    """The standard series of a rig, read between steps straight from the data's memory.

    A sample is the state at t with the inputs applied over [t, t + dt], so forces,
    torques and accelerations in a row belong together. After a step from t the data
    hold both halves of that sample: time, qpos, qvel and act are already at t + dt,
    while the step's forward at t left the accelerations, constraint and actuator forces,
    tendon lengths and the inputs it used. So a run reads ``sources`` (the addresses of
    those float64s: :attr:`n_state` state values, then the step's) into one row before
    the first step and after each step, and row k of a series takes its state part from
    read k and its step part from read k + 1; the muscle readings are computed from
    them afterwards, for all rows at once.
    """

    def __init__(self, rig: Rig):
        m, d = rig.model, rig.data
        state, step = {}, {}  # key -> address of a float64 in d (valid while d lives)

        def at(array, i):
            return array.ctypes.data + array.itemsize * int(i)

        state["time"] = d._address + callbacks.TIME_OFFSET
        self.joints = [m.joint(j).name for j in range(m.njnt)]
        for j, name in enumerate(self.joints):
            q, v = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
            state[f"{name}_angle_rad"] = at(d.qpos, q)
            state[f"{name}_velocity_rad_s"] = at(d.qvel, v)
            step[f"{name}_acceleration_rad_s2"] = at(d.qacc, v)
            step[f"{name}_constraint_torque_Nm"] = at(d.qfrc_constraint, v)
        self.muscles = list(rig.muscles.values())
        for h in self.muscles:
            state[f"{h.name}_activation"] = at(d.act, h.act_adr[0])
            state[f"{h.name}_cc_length_m"] = at(d.act, h.act_adr[1])
            step[f"{h.name}_stimulation"] = at(d.ctrl, h.stimulation_id)
            step[f"{h.name}_ten_length"] = at(d.ten_length, h.tendon_id)
        self.motors = [m.actuator(i).name for i in range(m.nu)]
        self.motors = [name for name in self.motors if name.endswith("_motor")]
        for name in self.motors:
            step[f"{name}_torque_Nm"] = at(d.actuator_force, m.actuator(name).id)
        self.n_state = len(state)
        self.index = {key: i for i, key in enumerate([*state, *step])}
        self.sources = np.array([*state.values(), *step.values()], dtype=np.int64)
        self.width = self.sources.size
        self.codes = np.array([at(d.ctrl, h.rate_ids[0]) for h in self.muscles], dtype=np.int64)
        self.warnings = d._address + callbacks.WARNING_OFFSET
        self.nwarning = len(d.warning)

    def read(self, rows, k=0, targets=None, values=None) -> int:
        """Reads the sources into ``rows[k]`` and writes ``values[k]`` to ``targets``
        (see :func:`callbacks.exchange`, whose status it returns)."""
        if targets is None:
            targets, values = np.zeros(0, dtype=np.int64), np.zeros((0, 0))
        return callbacks.exchange(
            k, self.sources, rows, targets, values, self.codes, self.warnings, self.nwarning
        )

    def sample(self) -> dict[str, float]:
        """The series at the data as they are (state and step part from one read)."""
        row = np.empty((1, self.width))
        self.read(row)
        return {key: float(value[0]) for key, value in self.columns(row, row).items()}

    def columns(self, state_rows, step_rows) -> dict[str, np.ndarray]:
        """The named series from reads: state part from ``state_rows``, step part from
        ``step_rows`` (shape (n, width) each)."""

        def col(key):
            i = self.index[key]
            return (state_rows if i < self.n_state else step_rows)[:, i].copy()

        out = {"time_s": col("time")}
        for name in self.joints:
            for series in ("angle_rad", "velocity_rad_s", "acceleration_rad_s2"):
                out[f"{name}_{series}"] = col(f"{name}_{series}")
            out[f"{name}_constraint_torque_Nm"] = col(f"{name}_constraint_torque_Nm")
        for h in self.muscles:
            r = callbacks.read_series(
                h,
                col(f"{h.name}_activation"),
                col(f"{h.name}_cc_length_m"),
                col(f"{h.name}_ten_length"),
            )
            out[f"{h.name}_stimulation"] = col(f"{h.name}_stimulation")
            out[f"{h.name}_activation"] = r.activation
            out[f"{h.name}_force_N"] = r.force
            out[f"{h.name}_cc_length_m"] = r.cc_length
            out[f"{h.name}_secf_stretch_m"] = r.secf_stretch
            out[f"{h.name}_fiber_length_m"] = r.fiber_length
            out[f"{h.name}_tendon_length_m"] = r.tendon_length
            out[f"{h.name}_tendon_strain"] = r.tendon_strain
            out[f"{h.name}_tendon_stress_Pa"] = r.force / h.muscle.params.tendon_csa
            out[f"{h.name}_mtu_length_m"] = r.mtu_length
        for name in self.motors:
            out[f"{name}_torque_Nm"] = col(f"{name}_torque_Nm")
        return out


def _step_ends(time: float, dt: float, n: int) -> np.ndarray:
    """End times of the next ``n`` steps from ``time``, summed as MuJoCo advances time
    (``time += timestep``), so they equal the data's time after each step bit for bit."""
    out = np.empty(n)
    for k in range(n):
        time += dt
        out[k] = time
    return out


def _inputs(u: Callable, times: np.ndarray) -> np.ndarray:
    if isinstance(u, Schedule):
        return u(times)
    return np.array([u(float(t)) for t in times], dtype=float)


def run(
    rig: Rig,
    duration: float,
    *,
    stimulation: Mapping[str, Callable[[float], float]],
    control: Callable[[Rig, float], None] | None = None,
    recorder=None,
) -> dict[str, np.ndarray]:
    """Steps the rig for ``duration`` s, recording :meth:`Rig.sample` after every step.

    The loop is a bare ``mj_step`` loop plus one compiled call between steps that reads
    the samples into preallocated rows, writes the next stimulation and checks the
    muscles' codes and MuJoCo's warning counters; it raises at the step where a muscle
    fails or MuJoCo warns (instability, NaN/Inf, bad control), and if the native
    callbacks were not installed.

    Args:
        stimulation: Muscle name -> u(t) (delay included): a
            :class:`forearm_sim.muscle.activation.Schedule` (evaluated for all steps at
            once) or a function of time only (called once per step, before the run).
            Each step holds u at the step's middle, t + dt/2: the muscle step is second
            order (:func:`forearm_sim.muscle.musculotendon.extrapolated_step_kernel`), and
            u at either end would lead or lag by dt/2, a first-order error (it was 5 %
            of peak force at 1 ms on the loaded thumb).
        control: Called before each step with (rig, t_end) to drive motors or loads,
            evaluated at the step's end time.
        recorder: Optional :class:`forearm_sim.io.recording.RunRecorder`: it needs the
            whole data at t, so each step is preceded by a forward (same results).

    Returns:
        Each series as an array of shape (n + 1,), the first row the initial state.

    Raises:
        MujocoWarningError, MuscleStateError, ValueError, RuntimeError: see
        :func:`step_checked`.
    """
    m, d = rig.model, rig.data
    dt = m.opt.timestep
    if problem := callbacks.timestep_problem(dt):  # set on the model after the rig was made
        raise ValueError(f"model.opt.{problem}")
    n = int(round(duration / dt))
    series = _Series(rig)
    budget.check(
        n + 2, series.width + len(stimulation) + 1, what=f"a {duration:g} s run at dt = {dt:g} s"
    )
    t_end = _step_ends(float(d.time), dt, n + 1)
    names = list(stimulation)
    targets = np.array(
        [d.ctrl.ctypes.data + 8 * rig.muscles[name].stimulation_id for name in names],
        dtype=np.int64,
    )
    values = np.empty((n + 1, len(names)))
    for j, name in enumerate(names):
        values[:, j] = _inputs(stimulation[name], t_end - 0.5 * dt)  # midpoints
        bad = np.flatnonzero(~((values[:, j] >= 0.0) & (values[:, j] <= 1.0)))
        if bad.size:  # refused before the run (the native step would clamp it, as MuJoCo)
            k = int(bad[0])
            raise ValueError(
                callbacks.STIMULATION_MESSAGE.format(name=name, value=float(values[k, j]))
                + f" at t = {t_end[k] - 0.5 * dt:.6g} s"
            )
    rows = np.empty((n + 2, series.width))
    callbacks.check_plugin(m)
    before = warning_counts(d)
    expected = int(before.sum())
    series.read(rows, 0, targets, values)  # the initial state; the first step's inputs
    # Bound once: the loop is a bare mj_step loop plus one compiled call per step.
    step, exchange = mujoco.mj_step, callbacks.exchange
    fixed = (series.sources, rows, targets, values, series.codes, series.warnings)
    nwarning = series.nwarning
    for k in range(n + 1):
        if control is not None:
            control(rig, float(t_end[k]))
        if recorder is not None or k == n:
            mujoco.mj_forward(m, d)
            if recorder is not None:
                _record(recorder, rig, series.sample())
            if k == n:
                break
        step(m, d)
        if exchange(k + 1, *fixed, nwarning) != expected:
            _raise_step_failure(m, d, before, time=float(rows[k, series.index["time"]]))
    if series.read(rows, n + 1) != expected:
        _raise_step_failure(m, d, before, time=float(rows[n, series.index["time"]]))
    callbacks.check(m, d)
    return series.columns(rows[: n + 1], rows[1 : n + 2])


def _raise_step_failure(model, data, before, *, time):
    raise_new_warnings(model, data, before, time=time)
    callbacks.check(model, data)
    raise RuntimeError(f"the step from t={time!r} s failed without a code or warning")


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
