"""Checks and their messages: whether a model's muscles run forearm-sim's plugin, whether
its timestep is one they follow, and the codes a step left, turned into exceptions that
name muscle, time and cause (:func:`check`), also by address for a task's step
(:class:`StepGuard`)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from forearm_sim.coupling.instance import MAX_TIMESTEP
from forearm_sim.coupling.layout import (
    _CODE_TEXT,
    ACT_BAD_STIMULATION,
    ACT_BAD_TIMESTEP,
    ACT_OK,
    ACT_RK4,
    RK4_MESSAGE,
    STIMULATION_MESSAGE,
)
from forearm_sim.coupling.muscles import _REGISTRY, model_name, muscles_of
from forearm_sim.coupling.native import _f64p, _i32p
from forearm_sim.coupling.plugin import _M_TIMESTEP, PLUGIN_NAME, PLUGIN_SLOT
from forearm_sim.coupling.readings import TIME_OFFSET, WARNING_OFFSET
from forearm_sim.errors import MuscleStateError


def plugin_problem(model: mujoco.MjModel) -> str | None:
    """Why a model's Hill muscles would not run forearm-sim's plugin, or None.

    A model stores the plugin's slot in MuJoCo's table of registered plugins, a number
    of this process: a model pickled (MJB) in a process that registered other plugins
    first would point at another plugin."""
    ours, instances = _REGISTRY.instances(model)
    slots = model.plugin[instances]
    if (slots == PLUGIN_SLOT).all():
        return None
    bad = int(np.flatnonzero(slots != PLUGIN_SLOT)[0])
    i, slot = int(ours[bad]), int(slots[bad])
    return (
        f"actuator {model.actuator(i).name!r} is an instance of the plugin at slot "
        f"{slot} of MuJoCo's plugin table, forearm-sim's {PLUGIN_NAME!r} is at slot "
        f"{PLUGIN_SLOT} in this process (a model pickled or saved as MJB in a process "
        "that registered other plugins first): load it from XML instead"
    )


def check_plugin(model: mujoco.MjModel) -> None:
    """Raises :class:`RuntimeError` with :func:`plugin_problem`'s reason, if any."""
    if problem := plugin_problem(model):
        raise RuntimeError(f"model {model_name(model)!r}: {problem}")


def timestep_problem(dt: float) -> str | None:
    """Why ``dt`` cannot step the muscles, or None."""
    if math.isfinite(dt) and 0.0 < dt <= MAX_TIMESTEP:
        return None
    return (
        f"timestep must be > 0 and at most {MAX_TIMESTEP:g} s, got {dt!r}: above 16 ms the "
        "coupled muscle does not track the joint (at 32 ms the thumb passed its 100 deg stop "
        "by 36-39 deg without a MuJoCo warning; see docs/mujoco.md, step limits)"
    )


STEP_OK, STEP_CODE, STEP_TIMESTEP, STEP_PLUGIN, STEP_WARNING, STEP_RESET = 0, -1, -2, -3, -4, -5


@njit(cache=True)
def step_status(slots, slot, timestep, codes, warnings, counts, time, kept, nstep):
    """:func:`check`'s questions by address, in one compiled call (a task asks them
    before and after each of its steps; see :class:`StepGuard`).

    Before a step (``nstep`` 0): the warning counters at ``warnings`` are written to
    ``counts`` (mjNWARNING,), the float64 at ``time`` and the timestep to ``kept`` (2,).
    After ``nstep`` >= 1 steps: they are compared with those.

    Returns:
        STEP_PLUGIN if an int32 at an address of ``slots`` (the model's plugin instances
        of forearm-sim's actuators) is not ``slot``; STEP_TIMESTEP if the float64 at
        ``timestep`` is not in (0, MAX_TIMESTEP]; STEP_CODE if a float64 at an address of
        ``codes`` (the muscles' ACT_* codes) is not ACT_OK; after a step, STEP_WARNING if
        a warning counter changed (up, or down: MuJoCo reset the data) and STEP_RESET if
        the time is not ``nstep`` steps of the kept timestep on (a reset may leave the
        counters as they were); else STEP_OK.
    """
    for j in range(slots.shape[0]):
        if _i32p(slots[j])[0] != slot:
            return STEP_PLUGIN
    dt = _f64p(timestep)[0]
    if not (dt > 0.0 and dt <= MAX_TIMESTEP):  # NaN fails too
        return STEP_TIMESTEP
    for j in range(codes.shape[0]):
        if _f64p(codes[j])[0] != ACT_OK:
            return STEP_CODE
    w = _i32p(warnings)
    t = _f64p(time)[0]
    if nstep == 0:
        for j in range(counts.shape[0]):
            counts[j] = w[2 * j + 1]
        kept[0], kept[1] = t, dt
        return STEP_OK
    for j in range(counts.shape[0]):
        if w[2 * j + 1] != counts[j]:
            return STEP_WARNING
    if not abs(t - kept[0] - nstep * kept[1]) <= 0.5 * kept[1]:
        return STEP_RESET
    return STEP_OK


class StepGuard:
    """The checks around a step of one model and data, by address (a task's physics
    steps through one): before the step the plugin slots and the timestep, the warning
    counters and the time then kept in :attr:`counts` and :attr:`time`
    (:meth:`before`); after it also the muscles' codes, and the counters and time
    against those kept (:meth:`after`). Each returns a STEP_* status.

    Holds addresses into ``model`` and ``data``: made again for another model or data,
    or after an :func:`attach` (the owner keys it on :func:`muscles_of`).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        def at(array, i):
            return array.ctypes.data + array.itemsize * np.asarray(i, dtype=np.int64)

        _, instances = _REGISTRY.instances(model)
        self.key = (muscles_of(model), data)
        self._slots = at(model.plugin, instances).astype(np.int64)
        self._timestep = model._address + _M_TIMESTEP
        self._codes = np.array([h.code_address(data, model) for h in muscles_of(model)], np.int64)
        self._none = np.zeros(0, np.int64)
        self._warnings = data._address + WARNING_OFFSET
        self._time = data._address + TIME_OFFSET
        self.counts = np.zeros(len(data.warning.number), np.int64)
        self._kept = np.zeros(2)  # time and timestep before the step

    @property
    def time(self) -> float:
        """The time before the step, s."""
        return float(self._kept[0])

    def before(self) -> int:
        return step_status(self._slots, PLUGIN_SLOT, self._timestep, self._none,
                           self._warnings, self.counts, self._time, self._kept, 0)  # fmt: skip

    def after(self, nstep: int) -> int:
        """The checks after ``nstep`` >= 1 steps (0 would be :meth:`before`)."""
        return step_status(self._slots, PLUGIN_SLOT, self._timestep, self._codes,
                           self._warnings, self.counts, self._time, self._kept, nstep)  # fmt: skip


def check(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raises if a muscle failed in the last step (the native callback left a code), or
    if the model's timestep is one the muscles cannot follow.

    Raises:
        ValueError: a NaN stimulation (one outside [0, 1] is clamped, as MuJoCo clamps a
            limited control), RK4 selected, or a timestep out of (0, :data:`MAX_TIMESTEP`].
        MuscleStateError: any other failure; the message names muscle, time and cause.
        RuntimeError: the model's muscles point at another plugin than forearm-sim's
            (:func:`plugin_problem`).
    """
    check_plugin(model)
    check_codes(model, data)
    if problem := timestep_problem(float(model.opt.timestep)):
        raise ValueError(f"model {model_name(model)!r}: opt.{problem}")


def check_codes(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """The part of :func:`check` that reads the muscles' codes of the last step (a task
    checks the plugin and the timestep before it steps)."""
    for h in muscles_of(model):
        code = h.code(data, model)
        if code != ACT_OK:
            raise _error(code, h, model, data)


def _error(code, h, model, data):
    u = float(data.ctrl[h.stimulation_ctrl])
    if code == ACT_BAD_STIMULATION:
        return ValueError(STIMULATION_MESSAGE.format(name=h.name, value=u))
    if code == ACT_RK4:
        return ValueError(RK4_MESSAGE)
    if code == ACT_BAD_TIMESTEP:
        problem = timestep_problem(float(model.opt.timestep))
        return ValueError(f"model {model_name(model)!r}: opt.{problem}")
    s = h.state(data)
    what = _CODE_TEXT.get(code, f"failed with code {code}")
    return MuscleStateError(
        f"muscle {h.name} {what} in the step ending at t={data.time!r} s: "
        f"activation={s.activation!r}, cc_length={s.cc_length!r} m, stimulation={u!r}, "
        f"mtu_length={h.mtu_length(data)!r} m, dt={model.opt.timestep!r} s"
    )
