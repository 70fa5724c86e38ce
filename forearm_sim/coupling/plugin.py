"""The Hill muscle inside MuJoCo: the actuator plugin ``forearm_sim.hill``, its native
entry points and their kernels, and its registration with MuJoCo.

A model carries its muscles (see ``models/README.md``). Per muscle ``<name>`` it has a
tendon ``<name>``, a custom numeric ``forearm_sim:<name>`` holding the packed parameters
(:func:`forearm_sim.muscle.musculotendon.pack`) and the length offset, and four actuators on the
tendon:

* ``<name>`` — the force: ``gaintype="affine"`` with ``gainprm="0 0 1"`` (a gain on the
  tendon velocity times its ``act``, ``dyntype="user"``). Each forward sets its ``act``
  to ``-K dt / 2`` (K = dF/dL of the implicit muscle step: the SEC in series with the
  CC's force-velocity response, N/m; half of it is stable at any step, see
  ``_IMPLICIT_SHARE``) and the plugin writes its force, -F, in place of the gain term:
  MuJoCo differentiates the gain, so ``implicitfast``/``implicit`` integrate the force
  as ``-F - K dt (v' - v) / 2`` at the step's new velocity v' — the muscle's stiffness
  is treated implicitly, which keeps 2 ms steps stable on the 7.5e-7 kg m^2 phalanx;
* ``<name>_stimulation`` — no force; its ``ctrl`` is the neural stimulation u in [0, 1]
  (already past the electromechanical delay);
* ``<name>_activation`` — an instance of the actuator plugin :data:`PLUGIN_NAME`
  (``<plugin plugin="forearm_sim.hill" .../>``, declared in the model's
  ``<extension>``); its ``act`` is the activation;
* ``<name>_cc_length`` — ``dyntype="user"``, no force; its ``act`` is the CC length, m.

The ids that tie these together are written into the activation actuator's ``dynprm``
(:func:`attach` fixes them from the names), with a tag of the muscle's name that the
numeric repeats, so a copy of a model is its own description: ``copy.copy``, pickling,
dm_control's ``Physics.copy`` with or without ``share_model``, ``mj_saveLastXML`` and a
reload, and :class:`mujoco.MjSpec` (from such XML, or written by :func:`attach_spec`)
all carry their muscles and their state, and step exactly as the original.

Importing this module registers the plugin with MuJoCo (``mjp_registerPlugin``; its
callbacks are numba ``@cfunc``\\ s: they run natively, without the GIL, and read
everything from the raw ``mjModel``/``mjData``). A model file names the plugin, so
where it is not registered the file does not load ("plugin forearm_sim.hill not
found") instead of stepping an inert muscle, and MuJoCo's global ``mjcb_act_dyn`` and
``mjcb_act_bias``, which another library may hold, play no part. Inside
``mj_fwdActuation`` (so in ``mj_step2``, after any new stimulation) MuJoCo calls, per
muscle, the plugin's ``actuator_act_dot`` (after the built-in rates) and its
``compute`` (after the built-in forces). The first (:func:`hill_rate`), one compiled
kernel per step,

1. re-initialises a state that a reset zeroed (activation 0, CC length at passive
   equilibrium at the current posture),
2. computes the force -F at the current state and tendon length, for ``compute``
   (left in the force actuator's ``ctrl``, which MuJoCo does not use),
3. takes the second-order muscle step over ``opt.timestep``
   (:func:`~forearm_sim.muscle.musculotendon.extrapolated_step_kernel`: backward Euler
   extrapolated from steps of dt and dt/2, L-stable) along the tendon length from L to
   the length predicted at the step's end (L + dt dL/dt), and writes its increments
   divided by dt as the rates, so MuJoCo's Euler update of ``act`` lands exactly on it,
4. sets the force's velocity gain from that step's stiffness dF/dL at its end (exact, by
   the implicit function theorem at the three solves' roots).

The second (:func:`hill_force`) writes the force. Actuators marked with role
``ROLE_DELAY`` (the tasks' delay lines) are plugin instances too, so MuJoCo leaves their
rates zero: their ``act`` holds stimulations in flight, written by the task between
steps.

A native callback cannot raise. A stimulation outside [0, 1] is clamped, as MuJoCo clamps
any limited control (``ctrlrange`` 0 1); the run loops and tasks refuse one first. A
failing muscle (NaN stimulation, impossible state, step that did not converge, a model
whose ids or parameter layout do not match, RK4, a timestep <= 0) exerts no force for
that step, its code is left in the ``ctrl`` of its activation actuator and MuJoCo's
``mjWARN_BADCTRL`` counter is raised (``lastinfo`` = that actuator, ``mju_warning`` on
the first count); :func:`check` turns it into an exception that names the muscle, time
and cause (the tasks call it after every step; the run loop reads the codes and warning
counters after every step with :func:`exchange` and calls it when one is set).
RK4 is refused: it would combine four secant slopes of the implicit step.

The muscle sees its musculotendon length as the model's reference length plus the change
of the MuJoCo tendon length from the reference posture (the centroid path includes the
belly's aponeurosis, which the lumped model has not); the numeric stores that offset.
"""

from __future__ import annotations

import ctypes
import math

import mujoco
import numpy as np
from numba import cfunc, njit, types

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)
from forearm_sim.coupling import native
from forearm_sim.coupling.layout import (
    _BADCTRL,
    _IMPLICIT_SHARE,
    _RK4,
    ACT_BAD_LAYOUT,
    ACT_BAD_STATE,
    ACT_BAD_STIMULATION,
    ACT_BAD_TIMESTEP,
    ACT_NO_PARAMETERS,
    ACT_OK,
    ACT_RESET_FAILED,
    ACT_RK4,
    ACT_STEP_FAILED,
    CHUNKS,
    H_NPARAMS,
    H_PARAMS,
    H_TAG,
    MARK,
    NBIAS,
    NDYN,
    NUMERIC_SIZE,
    P_CC,
    P_FORCE,
    P_MARK,
    P_NUMERIC,
    P_ROLE,
    P_STIM,
    P_TAG,
    ROLE_ACTIVATION,
    ROLE_CC,
    ROLE_FORCE,
)
from forearm_sim.coupling.native import _address, _f64, _f64p, _i32, _i32p, _i64p, _mju_warning
from forearm_sim.muscle.musculotendon import (
    N_OUT,
    N_PARAMS,
    OUT_ACT,
    OUT_LCC,
    OUT_STATUS,
    OUT_STIFFNESS,
    STATUS_OK,
    equilibrium_kernel,
    extrapolated_step_kernel,
    force_kernel,
)


@njit(cache=True)
def _decode(ndata, adr):
    """The packed parameters and length offset at numeric address ``adr``, (N_PARAMS + 1,)."""
    out = np.empty(N_PARAMS + 1)
    bits = out.view(np.int64)
    for j in range(N_PARAMS + 1):
        b = 0
        for c in range(CHUNKS):
            b |= np.int64(ndata[adr + H_PARAMS + CHUNKS * j + c]) << np.int64(16 * c)
        bits[j] = b
    return out


@njit(cache=True)
def _fail(i, code, ids, ctrl):
    for j in ids:
        if 0 <= j < ctrl.shape[0]:
            ctrl[j] = 0.0
    ctrl[i] = code
    return code


@njit(cache=True)
def _muscle(i, dynprm, biasprm, nadr, nsize, ndata, trnid, actadr, act):
    """Checks the parts of the muscle whose activation actuator is ``i``.

    Returns:
        (code, force id, stimulation id, CC id, numeric address, tendon id, act addresses
        of activation, CC length and velocity gain); code is an ACT_* status.
    """
    base = i * NDYN
    nu = dynprm.shape[0] // NDYN
    fid = int(dynprm[base + P_FORCE])
    sid = int(dynprm[base + P_STIM])
    cid = int(dynprm[base + P_CC])
    nid = int(dynprm[base + P_NUMERIC])
    bad = (ACT_BAD_LAYOUT, fid, sid, cid, 0, 0, 0, 0, 0)
    if not (
        dynprm[base + P_MARK] == MARK
        and dynprm[base + P_ROLE] == ROLE_ACTIVATION
        and 0 <= fid < nu
        and 0 <= sid < nu
        and 0 <= cid < nu
        and 0 <= nid < nadr.shape[0]
        and dynprm[cid * NDYN + P_MARK] == MARK
        and dynprm[cid * NDYN + P_ROLE] == ROLE_CC
        and biasprm[fid * NBIAS] == MARK
        and biasprm[fid * NBIAS + 1] == ROLE_FORCE
        and biasprm[fid * NBIAS + 2] == i
        and dynprm[fid * NDYN + P_MARK] == MARK
        and dynprm[fid * NDYN + P_ROLE] == ROLE_FORCE
        and dynprm[fid * NDYN + 2] == i
    ):
        return bad
    adr = nadr[nid]
    if nsize[nid] != NUMERIC_SIZE or not (0 <= adr and adr + NUMERIC_SIZE <= ndata.shape[0]):
        return bad
    if ndata[adr + H_NPARAMS] == 0.0:
        return (ACT_NO_PARAMETERS, fid, sid, cid, 0, 0, 0, 0, 0)
    if ndata[adr + H_NPARAMS] != N_PARAMS or ndata[adr + H_TAG] != dynprm[base + P_TAG]:
        return bad
    t = trnid[2 * i]
    ia, ic, iv = actadr[i], actadr[cid], actadr[fid]
    if not (
        0 <= t
        and trnid[2 * fid] == t
        and 0 <= ia < act.shape[0]
        and 0 <= ic < act.shape[0]
        and 0 <= iv < act.shape[0]
    ):
        return bad
    return (ACT_OK, fid, sid, cid, adr, t, ia, ic, iv)


@njit(cache=True)
def hill_rate(
    i,
    dynprm,
    biasprm,
    nadr,
    nsize,
    ndata,
    trnid,
    actadr,
    act,
    act_dot,
    ctrl,
    ten_length,
    ten_velocity,
    dt,
    integrator,
):
    """The plugin's ``actuator_act_dot`` for the muscle whose activation actuator is ``i``.

    Steps the muscle (see the module docstring): writes the rates of its activation and
    CC length into ``act_dot`` (0 for the force's act, its velocity gain, set here),
    the force -F into the force actuator's ``ctrl`` for :func:`hill_force` and the
    status into its own ``ctrl``.

    Returns:
        An ACT_* code.
    """
    code, fid, sid, cid, adr, t, ia, ic, iv = _muscle(
        i, dynprm, biasprm, nadr, nsize, ndata, trnid, actadr, act
    )
    ids = (fid, cid)
    if code != ACT_OK or t >= ten_length.shape[0]:
        return _fail(i, code if code != ACT_OK else ACT_BAD_LAYOUT, ids, ctrl)
    act_dot[ia] = act_dot[ic] = act_dot[iv] = 0.0  # MuJoCo's Euler update keeps act[iv]
    act[iv] = 0.0  # no implicit stiffness unless this step succeeds
    if integrator == _RK4:
        return _fail(i, ACT_RK4, ids, ctrl)
    if not (0.0 < dt < math.inf):
        return _fail(i, ACT_BAD_TIMESTEP, ids, ctrl)
    values = _decode(ndata, adr)
    p = values[:N_PARAMS]
    l_mtu = values[N_PARAMS] + ten_length[t]
    a, l_cc = act[ia], act[ic]
    if a == 0.0 and l_cc == 0.0:
        # Zeroed by mj_resetData or MuJoCo's auto-reset: start from rest at this posture.
        l0, status = equilibrium_kernel(p, l_mtu, 0.0)
        if status != STATUS_OK:
            return _fail(i, ACT_RESET_FAILED, ids, ctrl)
        act[ic] = l0
        l_cc = l0
    if not (l_cc > 0.0 and 0.0 <= a <= 1.0):
        return _fail(i, ACT_BAD_STATE, ids, ctrl)
    u = ctrl[sid]
    if u != u:  # NaN: MuJoCo warns (mjWARN_BADCTRL) and zeroes ctrl; we refuse the step
        return _fail(i, ACT_BAD_STIMULATION, ids, ctrl)
    # A limited control, as MuJoCo treats one: clamped to ctrlrange [0, 1] where it is used
    # (a plain mj_step loop); forearm-sim's runs and tasks refuse it before stepping.
    u = min(max(u, 0.0), 1.0)
    out = np.empty(N_OUT)
    l_end = l_mtu + dt * ten_velocity[t]
    extrapolated_step_kernel(p, a, l_cc, u, l_mtu, l_end, dt, out)
    if out[OUT_STATUS] != STATUS_OK:
        return _fail(i, ACT_STEP_FAILED, ids, ctrl)
    # The step's stiffness K = dF/dL at its end (SEC in series with the CC's F-V
    # response): the force actuator's velocity gain is -K dt / 2.
    act[iv] = -_IMPLICIT_SHARE * max(out[OUT_STIFFNESS], 0.0) * dt
    ctrl[fid] = -force_kernel(p, a, l_cc, l_mtu)  # the force, for hill_force
    act_dot[ia] = (out[OUT_ACT] - a) / dt
    act_dot[ic] = (out[OUT_LCC] - l_cc) / dt
    ctrl[i] = ACT_OK
    return ACT_OK


@njit(cache=True)
def hill_force(i, dynprm, biasprm, ctrl, force):
    """The plugin's ``compute`` for the muscle whose activation actuator is ``i``: the
    force actuator's force is -F, left in its ``ctrl`` by :func:`hill_rate` in this
    forward (0 if the muscle failed in it), in place of MuJoCo's gain term (its act
    times its velocity), whose derivative -K dt / 2 implicitfast/implicit keep: the step
    feels -F - K dt (v' - v) / 2 at its new velocity v'. The plugin's own actuator
    exerts none.
    """
    force[i] = 0.0
    nu = ctrl.shape[0]
    fid = int(dynprm[i * NDYN + P_FORCE])
    if not (
        dynprm[i * NDYN + P_MARK] == MARK
        and dynprm[i * NDYN + P_ROLE] == ROLE_ACTIVATION
        and 0 <= fid < nu
        and biasprm[fid * NBIAS] == MARK
        and biasprm[fid * NBIAS + 1] == ROLE_FORCE
        and biasprm[fid * NBIAS + 2] == i
    ):
        return
    force[fid] = ctrl[fid] if ctrl[i] == ACT_OK else 0.0


# --- native callbacks -------------------------------------------------------------------

_OFF = native.find_offsets()
_M_NU, _M_NA, _M_NTENDON = _OFF["m.nu"], _OFF["m.na"], _OFF["m.ntendon"]
_M_NNUMERIC, _M_NNUMERICDATA = _OFF["m.nnumeric"], _OFF["m.nnumericdata"]
_M_NADR, _M_NSIZE, _M_NDATA = _OFF["m.numeric_adr"], _OFF["m.numeric_size"], _OFF["m.numeric_data"]
_M_TRNID, _M_ACTADR = _OFF["m.actuator_trnid"], _OFF["m.actuator_actadr"]
_M_DYNPRM, _M_BIASPRM = _OFF["m.actuator_dynprm"], _OFF["m.actuator_biasprm"]
_M_TIMESTEP, _M_INTEGRATOR = _OFF["m.opt.timestep"], _OFF["m.opt.integrator"]
_D_ACT, _D_CTRL = _OFF["d.act"], _OFF["d.ctrl"]
_D_TEN_LENGTH, _D_TEN_VELOCITY = _OFF["d.ten_length"], _OFF["d.ten_velocity"]
_D_ACT_DOT, _D_ACTUATOR_FORCE = _OFF["d.act_dot"], _OFF["d.actuator_force"]
_M_ACTUATOR_PLUGIN, _M_NOUT = _OFF["m.actuator_plugin"], _OFF["m.nout"]
_M_ACTNUM, _M_GROUP = _OFF["m.actuator_actnum"], _OFF["m.actuator_group"]
_M_DISABLEACTUATOR = _OFF["m.opt.disableactuator"]

_D_WARNING = _OFF["d.warning"]


@njit(inline="always")
def _warn(code, i):
    """What MuJoCo's mj_warning prints on a warning's first count, for a muscle's code."""
    if code == ACT_RK4:
        _mju_warning(
            "forearm-sim: the Hill muscle of actuator %d cannot be integrated with RK4 and "
            "exerts no force; use implicitfast, implicit or Euler",
            i,
        )
    elif code == ACT_BAD_TIMESTEP:
        _mju_warning(
            "forearm-sim: the Hill muscle of actuator %d needs a timestep > 0 and exerts no force",
            i,
        )
    elif code == ACT_BAD_STIMULATION:
        _mju_warning(
            "forearm-sim: NaN stimulation of the Hill muscle of actuator %d: no force this step",
            i,
        )
    else:
        _mju_warning(
            "forearm-sim: the Hill muscle of actuator %d failed and exerts no force this "
            "step (its code is in that actuator's ctrl; forearm_sim.coupling.check names "
            "the cause)",
            i,
        )


@njit(inline="always")
def _actuator_of(mb, nu, instance):
    """The actuator that is plugin instance ``instance`` (MuJoCo calls a plugin once per
    instance; each Hill muscle's activation actuator is one), -1 if none."""
    plugin = _i32(mb, _M_ACTUATOR_PLUGIN, nu)
    for i in range(nu):
        if plugin[i] == instance:
            return i
    return -1


@njit(inline="always")
def _disabled(mb, nu, i):
    """MuJoCo's mj_actuatorDisabled: actuator i's group is in opt.disableactuator."""
    group = _i32(mb, _M_GROUP, nu)[i]
    return 0 <= group <= 30 and (_i32p(mb + _M_DISABLEACTUATOR)[0] >> group) & 1 == 1


@cfunc(types.void(types.voidptr, types.voidptr, types.int32), nopython=True, cache=True)
def _act_dot(m, d, instance):
    mb, db = _address(m), _address(d)
    nu = _i64p(mb + _M_NU)[0]
    na = _i64p(mb + _M_NA)[0]
    i = _actuator_of(mb, nu, instance)
    if i < 0:
        return
    # MuJoCo calls a global mjcb_act_dyn, if another library set one, for a plugin
    # actuator too (dyntype none): its rates are ours, whatever that wrote.
    act_dot = _f64(db, _D_ACT_DOT, na)
    adr, num = _i32(mb, _M_ACTADR, nu)[i], _i32(mb, _M_ACTNUM, nu)[i]
    for k in range(max(adr, 0), min(adr + num, na)):
        act_dot[k] = 0.0
    dynprm = _f64(mb, _M_DYNPRM, nu * NDYN)
    if dynprm[i * NDYN + P_MARK] != MARK or dynprm[i * NDYN + P_ROLE] != ROLE_ACTIVATION:
        return  # a delay line (ROLE_DELAY): rates zero; the task writes its act
    ntendon = _i64p(mb + _M_NTENDON)[0]
    nnum = _i64p(mb + _M_NNUMERIC)[0]
    status = hill_rate(
        i,
        dynprm,
        _f64(mb, _M_BIASPRM, nu * NBIAS),
        _i32(mb, _M_NADR, nnum),
        _i32(mb, _M_NSIZE, nnum),
        _f64(mb, _M_NDATA, _i64p(mb + _M_NNUMERICDATA)[0]),
        _i32(mb, _M_TRNID, 2 * nu),
        _i32(mb, _M_ACTADR, nu),
        _f64(db, _D_ACT, na),
        act_dot,
        _f64(db, _D_CTRL, nu),
        _f64(db, _D_TEN_LENGTH, ntendon),
        _f64(db, _D_TEN_VELOCITY, ntendon),
        _f64p(mb + _M_TIMESTEP)[0],
        _i32p(mb + _M_INTEGRATOR)[0],
    )
    if status != ACT_OK and status != ACT_NO_PARAMETERS:
        # As mj_warning(d, mjWARN_BADCTRL, i), with our message on the first count
        # (mjWarningStat is {int lastinfo, int number}).
        w = _i32p(db + _D_WARNING + 8 * _BADCTRL)
        if w[1] == 0:
            _warn(status, i)
        w[0] = i
        w[1] += 1


@cfunc(
    types.void(types.voidptr, types.voidptr, types.int32, types.int32), nopython=True, cache=True
)
def _compute(m, d, instance, capability):
    mb, db = _address(m), _address(d)
    nu = _i64p(mb + _M_NU)[0]
    i = _actuator_of(mb, nu, instance)
    if i < 0 or _i64p(mb + _M_NOUT)[0] != nu:  # attach refuses multi-output actuators
        return
    fid = int(_f64(mb, _M_DYNPRM, nu * NDYN)[i * NDYN + P_FORCE])
    if 0 <= fid < nu and _disabled(mb, nu, fid):
        return  # MuJoCo zeroed a disabled actuator's force (actuatorgroupdisable)
    hill_force(
        i,
        _f64(mb, _M_DYNPRM, nu * NDYN),
        _f64(mb, _M_BIASPRM, nu * NBIAS),
        _f64(db, _D_CTRL, nu),
        _f64(db, _D_ACTUATOR_FORCE, nu),
    )


@cfunc(types.int32(types.voidptr, types.int32), nopython=True, cache=True)
def _nstate(m, instance):
    return 0  # the muscle's state is its actuators' act


@cfunc(types.int32(types.voidptr, types.voidptr, types.int32), nopython=True, cache=True)
def _init(m, d, instance):
    return 0


@cfunc(
    types.void(types.voidptr, types.voidptr, types.voidptr, types.int32),
    nopython=True,
    cache=True,
)
def _reset(m, plugin_state, plugin_data, instance):
    return  # a zeroed act is re-initialised at rest by the next step (hill_rate)


PLUGIN_NAME = "forearm_sim.hill"
"""The actuator plugin every Hill muscle's activation actuator is an instance of."""
_OURS = {
    "nstate": _nstate,
    "init": _init,
    "reset": _reset,
    "compute": _compute,
    "actuator_act_dot": _act_dot,
}
native._LIBRARY.mjp_getPlugin.restype = ctypes.POINTER(native._MjpPlugin)
native._LIBRARY.mjp_getPlugin.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
native._LIBRARY.mjp_getPluginAtSlot.restype = ctypes.POINTER(native._MjpPlugin)
native._LIBRARY.mjp_getPluginAtSlot.argtypes = [ctypes.c_int]
native._LIBRARY.mjp_registerPlugin.restype = ctypes.c_int


def _is_ours(plugin) -> bool:
    return bool(plugin) and all(
        getattr(plugin.contents, name) == f.address for name, f in _OURS.items()
    )


def _register() -> int:
    """Registers the plugin with MuJoCo (once per process), returns its slot.

    Raises:
        ImportError: another plugin holds the name (MuJoCo would abort on registering it).
    """
    slot = ctypes.c_int(-1)
    found = native._LIBRARY.mjp_getPlugin(PLUGIN_NAME.encode(), ctypes.byref(slot))
    if found:
        if not _is_ours(found):
            raise ImportError(
                f"forearm-sim: another library registered a MuJoCo plugin named {PLUGIN_NAME!r}"
            )
        return slot.value
    plugin = native._MjpPlugin()
    native._LIBRARY.mjp_defaultPlugin(ctypes.byref(plugin))
    plugin.name = PLUGIN_NAME.encode()  # MuJoCo copies the name and the struct
    plugin.capabilityflags = int(mujoco.mjtPluginCapabilityBit.mjPLUGIN_ACTUATOR)
    for name, f in _OURS.items():
        setattr(plugin, name, f.address)
    return native._LIBRARY.mjp_registerPlugin(ctypes.byref(plugin))


PLUGIN_SLOT = _register()
