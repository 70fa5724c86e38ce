"""The Hill muscle inside MuJoCo: an actuator plugin whose native callbacks read the muscle
from the model.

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
import dataclasses
import math
import re
import weakref
import zlib
from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np
from llvmlite import binding as llvm
from llvmlite import ir
from numba import carray, cfunc, njit, types
from numba.core import cgutils
from numba.core.extending import intrinsic

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)
from forearm_sim.coupling import native
from forearm_sim.errors import MuscleStateError
from forearm_sim.muscle.musculotendon import (
    EL_FORCE,
    EL_SECF_STRETCH,
    EL_TENDON_LENGTH,
    EL_TENDON_STRAIN,
    N_ELEMENTS,
    N_OUT,
    N_PARAMS,
    OUT_ACT,
    OUT_LCC,
    OUT_STATUS,
    OUT_STIFFNESS,
    STATUS_OK,
    MuscleState,
    Musculotendon,
    elements_kernel,
    equilibrium_kernel,
    extrapolated_step_kernel,
    force_kernel,
)

STIMULATION_MESSAGE = "stimulation of {name} must be finite and within [0, 1], got {value!r}"
RK4_MESSAGE = (
    "the Hill muscle cannot be integrated with RK4 (it would combine four secant slopes of "
    "its implicit step); use implicitfast (the models' default), implicit or Euler"
)
NUMERIC_PREFIX = "forearm_sim:"

# Marks in dynprm[0]/biasprm[0] of the actuators the callbacks serve, and their roles.
MARK = 19960314.0
ROLE_FORCE, ROLE_ACTIVATION, ROLE_CC, ROLE_DELAY = 1.0, 2.0, 3.0, 4.0
# dynprm of the activation actuator: mark, role, then the ids of the muscle's parts.
P_MARK, P_ROLE, P_NUMERIC, P_FORCE, P_STIM, P_CC, P_TAG = range(7)
# Layout of the custom numeric: N_PARAMS, tag, then the packed parameters and the length
# offset (m), each float64 as four 16-bit integers (low first). MuJoCo's XML writers
# (mj_saveLastXML, MjSpec.to_xml) keep 6 significant digits and zero tiny values but
# write integers exactly, so these survive any save and reload bit for bit.
H_NPARAMS, H_TAG, H_PARAMS = 0, 1, 2
CHUNKS = 4
NUMERIC_SIZE = H_PARAMS + CHUNKS * (N_PARAMS + 1)
NDYN = 10  # mjNDYN
NBIAS = 10  # mjNBIAS

# Status codes left in the ctrl of the activation actuator.
ACT_OK, ACT_BAD_STIMULATION, ACT_BAD_STATE, ACT_STEP_FAILED = 0, 1, 2, 3
ACT_RESET_FAILED, ACT_BAD_LAYOUT, ACT_RK4, ACT_NO_PARAMETERS = 4, 5, 6, 7
ACT_BAD_TIMESTEP = 8
_CODE_TEXT = {
    ACT_BAD_STATE: "has an impossible state",
    ACT_STEP_FAILED: "step failed",
    ACT_RESET_FAILED: "was zeroed by a reset and has no equilibrium at this posture",
    ACT_BAD_LAYOUT: (
        "does not match its model (ids, tag or parameter layout differ; the parameter "
        f"vector has {N_PARAMS} entries in this forearm-sim): call coupling.attach or "
        "regenerate the model"
    ),
    ACT_NO_PARAMETERS: "has no parameters yet: call coupling.attach",
}
_RK4 = int(mujoco.mjtIntegrator.mjINT_RK4)
# Share of the step's stiffness K made implicit. For a mass m on a spring k, MuJoCo's
# semi-implicit step with a velocity gain c on the spring force is stable whenever
# h^2 (k - 4 c / h) < 4 m: c = K h / 2 is stable at any step with a margin of 2 and adds
# half the artificial inertia (K h^2 / 2) of a fully implicit coupling (measured: half
# the 1 ms force error on the unloaded phalanx of c = K h).
_IMPLICIT_SHARE = 0.5
_BADCTRL = int(mujoco.mjtWarning.mjWARN_BADCTRL)


def tag(name: str) -> float:
    """The number that ties a muscle's numeric to its actuators (31 bits of the name's
    CRC-32: an integer, so XML keeps it exactly)."""
    return float(zlib.crc32(name.encode()) & 0x7FFFFFFF)


def encode(values) -> np.ndarray:
    """float64 values as 16-bit integer chunks, low first, shape (4 n,)."""
    bits = np.ascontiguousarray(values, dtype=np.float64).view(np.uint64)
    return (
        np.stack([(bits >> np.uint64(16 * c)) & np.uint64(0xFFFF) for c in range(CHUNKS)], axis=-1)
        .ravel()
        .astype(np.float64)
    )


def decode(chunks) -> np.ndarray:
    """Inverse of :func:`encode`."""
    c = np.asarray(chunks, dtype=np.float64).reshape(-1, CHUNKS).astype(np.uint64)
    bits = sum(c[:, k] << np.uint64(16 * k) for k in range(CHUNKS))
    return np.ascontiguousarray(bits, dtype=np.uint64).view(np.float64)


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


@intrinsic
def _address(typingctx, ptr):
    def codegen(context, builder, signature, args):
        return builder.ptrtoint(args[0], ir.IntType(64))

    return types.int64(types.voidptr), codegen


def _pointer_intrinsic(dtype):
    @intrinsic
    def cast(typingctx, address):
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(sig.return_type))

        return sig, codegen

    return cast


_f64p = _pointer_intrinsic(types.float64)
_i64p = _pointer_intrinsic(types.int64)
_i32p = _pointer_intrinsic(types.int32)


@njit(inline="always")
def _f64(base, offset, n):
    return carray(_f64p(_i64p(base + offset)[0]), (n,))


@njit(inline="always")
def _i32(base, offset, n):
    return carray(_i32p(_i64p(base + offset)[0]), (n,))


def _mujoco_library() -> Path:
    """The MuJoCo library the bindings load (the same loaded copy: dlopen shares it)."""
    folder = Path(mujoco.__file__).parent
    for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll"):
        found = sorted(folder.glob(pattern))
        if found:
            return found[0]
    raise ImportError(f"forearm-sim: no MuJoCo library in {folder} to read the callback slots")


_LIBRARY_PATH = _mujoco_library()
_LIBRARY = ctypes.CDLL(str(_LIBRARY_PATH))
# The callbacks call mju_warning by name; the JIT links the name against this library
# when it compiles or loads them from the cache (no process's address is baked in).
llvm.load_library_permanently(str(_LIBRARY_PATH))


@intrinsic(prefer_literal=True)
def _mju_warning(typingctx, text, actuator):
    """Calls MuJoCo's ``mju_warning(text, actuator)``: ``text`` a string literal with one
    ``%d``. It reaches ``mju_user_warning`` if one is set (e.g.
    ``mujoco.set_mju_user_warning(logging.getLogger("mujoco").warning)``), else MuJoCo
    prints it to stderr and appends it to ``MUJOCO_LOG.TXT``, as for its own warnings."""
    if not isinstance(text, types.StringLiteral):
        return None
    message = text.literal_value

    def codegen(context, builder, signature, args):
        char_p = ir.IntType(8).as_pointer()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [char_p], var_arg=True), "mju_warning"
        )
        builder.call(fn, [context.insert_const_string(builder.module, message), args[1]])
        return context.get_dummy_value()

    return types.void(text, types.int32), codegen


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


def _plugin_members() -> list[str]:
    """The members of ``mjpPlugin`` in the order MuJoCo's shipped ``mjplugin.h``
    declares them (``mujoco.introspect`` describes no plugin struct)."""
    header = Path(mujoco.__file__).parent / "include" / "mujoco" / "mjplugin.h"
    try:
        text = header.read_text()
    except OSError as exc:
        raise ImportError(f"forearm-sim: cannot read MuJoCo's {header}: {exc}") from None
    body = re.search(r"struct mjpPlugin_ \{(.*?)\n\}", text, re.S)
    if body is None:
        raise ImportError(f"forearm-sim: no struct mjpPlugin_ in {header}")
    code = re.sub(r"//[^\n]*", "", body.group(1))
    return [f or v for f, v in re.findall(r"\(\s*\*\s*(\w+)\s*\)\s*\(|(\w+)\s*(?:\[\w*\])?;", code)]


_CALL = ctypes.c_void_p  # a function pointer
_PLUGIN_LAYOUT = [
    ("name", ctypes.c_char_p),
    ("nattribute", ctypes.c_int),
    ("attributes", ctypes.c_void_p),
    ("capabilityflags", ctypes.c_int),
    ("needstage", ctypes.c_int),
    *(
        (name, _CALL)
        for name in (
            "nstate nsensordata init destroy copy reset compute advance visualize "
            "actuator_act_dot sdf_distance sdf_gradient sdf_staticdistance sdf_attribute sdf_aabb"
        ).split()
    ),
]
if _plugin_members() != [name for name, _ in _PLUGIN_LAYOUT]:
    raise ImportError(
        f"forearm-sim: MuJoCo {mujoco.__version__}'s mjpPlugin has the members "
        f"{_plugin_members()}, forearm-sim registers {[n for n, _ in _PLUGIN_LAYOUT]}"
    )


class _MjpPlugin(ctypes.Structure):
    _fields_ = _PLUGIN_LAYOUT


PLUGIN_NAME = "forearm_sim.hill"
"""The actuator plugin every Hill muscle's activation actuator is an instance of."""
_OURS = {
    "nstate": _nstate,
    "init": _init,
    "reset": _reset,
    "compute": _compute,
    "actuator_act_dot": _act_dot,
}
_LIBRARY.mjp_getPlugin.restype = ctypes.POINTER(_MjpPlugin)
_LIBRARY.mjp_getPlugin.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int)]
_LIBRARY.mjp_getPluginAtSlot.restype = ctypes.POINTER(_MjpPlugin)
_LIBRARY.mjp_getPluginAtSlot.argtypes = [ctypes.c_int]
_LIBRARY.mjp_registerPlugin.restype = ctypes.c_int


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
    found = _LIBRARY.mjp_getPlugin(PLUGIN_NAME.encode(), ctypes.byref(slot))
    if found:
        if not _is_ours(found):
            raise ImportError(
                f"forearm-sim: another library registered a MuJoCo plugin named {PLUGIN_NAME!r}"
            )
        return slot.value
    plugin = _MjpPlugin()
    _LIBRARY.mjp_defaultPlugin(ctypes.byref(plugin))
    plugin.name = PLUGIN_NAME.encode()  # MuJoCo copies the name and the struct
    plugin.capabilityflags = int(mujoco.mjtPluginCapabilityBit.mjPLUGIN_ACTUATOR)
    for name, f in _OURS.items():
        setattr(plugin, name, f.address)
    return _LIBRARY.mjp_registerPlugin(ctypes.byref(plugin))


PLUGIN_SLOT = _register()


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


# --- run loops: reading and writing mjData by address -----------------------------------

TIME_OFFSET = _OFF["d.time"]  # bytes from an mjData's address to its time
WARNING_OFFSET = _D_WARNING  # ... to its warnings: mjNWARNING {int lastinfo, int number}


@njit(cache=True)
def exchange(k, sources, rows, targets, values, codes, warnings, nwarning):
    """What a run loop does between two steps, in one compiled call.

    Copies the float64 at each address of ``sources`` (n,) into ``rows[k]``, then writes
    ``values[k]`` to the addresses ``targets`` (the next step's inputs; nothing when k is
    past the last row of ``values``).

    Returns:
        -1 if a float64 at an address of ``codes`` (the muscles' ACT_* codes) is not
        ACT_OK, else the sum of the ``nwarning`` warning counters at ``warnings`` (a
        run compares it with the sum before the run).
    """
    row = rows[k]
    for j in range(sources.shape[0]):
        row[j] = _f64p(sources[j])[0]
    if k < values.shape[0]:
        for j in range(targets.shape[0]):
            _f64p(targets[j])[0] = values[k, j]
    for j in range(codes.shape[0]):
        if _f64p(codes[j])[0] != ACT_OK:
            return -1
    w = _i32p(warnings)
    total = 0
    for j in range(nwarning):
        total += w[2 * j + 1]
    return total


# --- the Python view of a model's muscles -----------------------------------------------


@dataclasses.dataclass
class HillActuator:
    """One Hill muscle of a compiled model.

    Attributes:
        name: Muscle name (the tendon's name).
        muscle: The musculotendon, if it was attached in this process (else None: the
            model came from elsewhere; its packed parameters are in ``packed``).
        tendon_id: Id of the tendon.
        force_id, stimulation_id: Ids of the force actuator and of the stimulation actuator
            (whose ctrl is the neural stimulation u; the state lives in the rate actuators).
        rate_ids: Ids of the activation and CC-length actuators.
        act_adr: Addresses of activation and CC length in ``act``.
        length_offset: Muscle length minus MuJoCo tendon length, m.
        packed: Packed parameters, shape (N_PARAMS,).
    """

    name: str
    muscle: Musculotendon | None
    tendon_id: int
    force_id: int
    stimulation_id: int
    rate_ids: tuple[int, int]
    act_adr: tuple[int, int]
    length_offset: float
    packed: np.ndarray = dataclasses.field(repr=False)

    def mtu_length(self, data: mujoco.MjData) -> float:
        """The muscle's musculotendon length at the data's posture, m."""
        return self.length_offset + float(data.ten_length[self.tendon_id])

    def state(self, data: mujoco.MjData) -> MuscleState:
        return MuscleState(float(data.act[self.act_adr[0]]), float(data.act[self.act_adr[1]]))

    def force(self, data: mujoco.MjData) -> float:
        """Series force at the data's state, N (0 for a zeroed state not yet stepped)."""
        s = self.state(data)
        if s.activation == 0.0 and s.cc_length == 0.0:
            return 0.0
        return force_kernel(self.packed, s.activation, s.cc_length, self.mtu_length(data))


_KNOWN_MUSCLES: dict[bytes, Musculotendon] = {}  # packed bytes -> the attached muscle


def _actuator(model, name, *, dyntype=None, biastype=None):
    try:
        i = model.actuator(name).id
    except KeyError:
        raise ValueError(f"model has no actuator {name!r}") from None
    if dyntype is not None and model.actuator_dyntype[i] != dyntype:
        raise ValueError(f"actuator {name!r} must have dyntype {dyntype.name}")
    if biastype is not None and model.actuator_biastype[i] != biastype:
        raise ValueError(f"actuator {name!r} must have biastype {biastype.name}")
    return i


def _numeric(model, name):
    key = NUMERIC_PREFIX + name
    try:
        nid = model.numeric(key).id
    except KeyError:
        raise ValueError(
            f"model has no custom numeric {key!r}: build it with coupling.add_muscle or "
            "regenerate it (scripts/generate_models.py)"
        ) from None
    size = int(model.numeric_size[nid])
    if size != NUMERIC_SIZE:
        raise ValueError(
            f"custom numeric {key!r} has size {size}, expected {NUMERIC_SIZE} "
            f"({N_PARAMS} parameters in this forearm-sim, header and length offset): "
            "regenerate the model"
        )
    return nid, int(model.numeric_adr[nid])


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Ids of one muscle's parts, found by name."""

    name: str
    numeric_id: int
    numeric_adr: int
    tendon_id: int
    force_id: int
    stimulation_id: int
    activation_id: int
    cc_id: int

    @classmethod
    def of(cls, model, name):
        nid, adr = _numeric(model, name)
        try:
            tid = model.tendon(name).id
        except KeyError:
            raise ValueError(f"model has no tendon {name!r}") from None
        user_dyn, none = mujoco.mjtDyn.mjDYN_USER, mujoco.mjtBias.mjBIAS_NONE
        layout = cls(
            name=name,
            numeric_id=nid,
            numeric_adr=adr,
            tendon_id=tid,
            force_id=_actuator(model, name, dyntype=user_dyn, biastype=none),
            stimulation_id=_actuator(model, f"{name}_stimulation"),
            activation_id=_actuator(model, f"{name}_activation"),
            cc_id=_actuator(model, f"{name}_cc_length", dyntype=user_dyn),
        )
        if model.actuator_delay[layout.stimulation_id] != 0.0:
            raise ValueError(
                f"actuator {name}_stimulation: delay must be 0 (the muscle reads its ctrl; "
                "its electromechanical delay is the muscle's own, ActivationParameters.delay)"
            )
        if model.actuator_plugin[layout.activation_id] < 0:
            raise ValueError(
                f"actuator {name}_activation must be an instance of the plugin {PLUGIN_NAME!r} "
                "(a model of an older forearm-sim: regenerate it)"
            )
        if not model.nu == model.nout == model.nactuator:
            raise ValueError(
                f"model has {model.nu} controls and {model.nout} force outputs for "
                f"{model.nactuator} actuators; the Hill muscles need one of each per actuator"
            )
        if not layout.activation_id < layout.cc_id:
            raise ValueError(f"actuator {name}_activation must come before {name}_cc_length")
        if model.actuator_gaintype[layout.force_id] != mujoco.mjtGain.mjGAIN_AFFINE:
            raise ValueError(f"actuator {name!r} must have gaintype affine (gainprm 0 0 1)")
        for i in (layout.force_id, layout.activation_id, layout.cc_id):
            if model.actuator_trnid[i, 0] != tid:
                raise ValueError(f"actuator {model.actuator(i).name!r} must act on tendon {name!r}")
        return layout

    def dynprm(self):
        row = np.zeros(NDYN)
        row[[P_MARK, P_ROLE, P_NUMERIC, P_FORCE, P_STIM, P_CC, P_TAG]] = [
            MARK,
            ROLE_ACTIVATION,
            self.numeric_id,
            self.force_id,
            self.stimulation_id,
            self.cc_id,
            tag(self.name),
        ]
        return row

    def write_ids(self, model):
        """Writes the marks and ids the native callback reads into the model."""
        model.actuator_dynprm[self.activation_id] = self.dynprm()
        model.actuator_dynprm[self.cc_id, :2] = [MARK, ROLE_CC]
        model.actuator_biasprm[self.force_id, :3] = [MARK, ROLE_FORCE, self.activation_id]
        model.actuator_dynprm[self.force_id, :3] = [MARK, ROLE_FORCE, self.activation_id]

    def ids_match(self, model) -> bool:
        return bool(
            np.array_equal(model.actuator_dynprm[self.activation_id], self.dynprm())
            and np.array_equal(model.actuator_dynprm[self.cc_id, :2], [MARK, ROLE_CC])
            and np.array_equal(
                model.actuator_biasprm[self.force_id, :3],
                [MARK, ROLE_FORCE, self.activation_id],
            )
            and np.array_equal(
                model.actuator_dynprm[self.force_id, :3],
                [MARK, ROLE_FORCE, self.activation_id],
            )
        )

    def actuator(self, model) -> HillActuator:
        data = model.numeric_data[self.numeric_adr : self.numeric_adr + NUMERIC_SIZE]
        values = decode(data[H_PARAMS:])
        packed = values[:N_PARAMS].copy()
        return HillActuator(
            name=self.name,
            muscle=_KNOWN_MUSCLES.get(packed.tobytes()),
            tendon_id=self.tendon_id,
            force_id=self.force_id,
            stimulation_id=self.stimulation_id,
            rate_ids=(self.activation_id, self.cc_id),
            act_adr=(
                int(model.actuator_actadr[self.activation_id]),
                int(model.actuator_actadr[self.cc_id]),
            ),
            length_offset=float(values[N_PARAMS]),
            packed=packed,
        )


def muscle_names(model: mujoco.MjModel) -> list[str]:
    """Names of the muscles a model carries (its ``forearm_sim:<name>`` numerics)."""
    names = (model.numeric(i).name for i in range(model.nnumeric))
    return [n[len(NUMERIC_PREFIX) :] for n in names if n.startswith(NUMERIC_PREFIX)]


@dataclasses.dataclass
class _Entry:
    ref: weakref.ref
    muscles: list[HillActuator]
    tables: dict = dataclasses.field(default_factory=dict)  # names -> readings' arrays


class _Registry:
    """Python views of models' muscles, keyed by address; models held by weak reference.

    A lookup checks that the address still belongs to the same live model (a model's
    sizes never change; :func:`attach` forgets the entry it changes); a collected model
    is forgotten. Stepping never needs this registry.
    """

    def __init__(self):
        self._entries: dict[int, _Entry] = {}

    def __len__(self):
        return len(self._entries)

    def lookup(self, model) -> list[HillActuator]:
        addr = model._address
        e = self._entries.get(addr)
        if e is not None and e.ref() is model:
            return e.muscles
        muscles = []
        for name in muscle_names(model):
            layout = _Layout.of(model, name)
            if not layout.ids_match(model):
                raise MuscleStateError(
                    f"muscle {name} {_CODE_TEXT[ACT_BAD_LAYOUT]} (model {model_name(model)!r})"
                )
            muscles.append(layout.actuator(model))

        def forget(ref, addr=addr):
            current = self._entries.get(addr)
            if current is not None and current.ref is ref:
                del self._entries[addr]

        self._entries[addr] = _Entry(weakref.ref(model, forget), muscles)
        return muscles

    def instances(self, model) -> tuple[np.ndarray, np.ndarray]:
        """(ids, plugin instances) of the model's actuators that are instances of
        forearm-sim's plugin (muscles and delay lines), cached with the model's entry."""
        tables = self.tables(model)
        if "instances" not in tables:
            instance = model.actuator_plugin
            ours = np.flatnonzero((instance >= 0) & (model.actuator_dynprm[:, P_MARK] == MARK))
            tables["instances"] = (ours, instance[ours].copy())
        return tables["instances"]

    def tables(self, model) -> dict:
        """The cache of :func:`readings`' arrays for a model (after :meth:`lookup`)."""
        self.lookup(model)
        return self._entries[model._address].tables

    def forget(self, model) -> None:
        e = self._entries.get(model._address)
        if e is not None and e.ref() is model:
            del self._entries[model._address]


_REGISTRY = _Registry()


def model_name(model: mujoco.MjModel) -> str:
    return model.names[: model.names.index(b"\0")].decode() if model.names else ""


def muscle_numeric(
    model: mujoco.MjModel, name: str, muscle: Musculotendon, *, reference_qpos: dict[str, float]
) -> np.ndarray:
    """The numeric a model stores for a muscle, shape (NUMERIC_SIZE,).

    Args:
        reference_qpos: Joint name -> angle (rad) of the reference posture, where the
            muscle's length is its ``reference_mtu_length()``; other joints at 0.
    """
    offset = length_offset(model, name, muscle, reference_qpos=reference_qpos)
    return np.concatenate([[N_PARAMS, tag(name)], encode(np.append(muscle.packed, offset))])


def reference_path_length(
    model: mujoco.MjModel, tendon: str, *, reference_qpos: Mapping[str, float]
) -> float:
    """Length of a tendon's MuJoCo path at the reference posture, m (joint name -> angle,
    rad; other joints at 0). The one place the anchoring posture is posed: the coupling's
    length offset and the backhand replay's excursions both start from it."""
    scratch = mujoco.MjData(model)
    for joint, value in reference_qpos.items():
        scratch.qpos[model.joint(joint).qposadr[0]] = value
    mujoco.mj_kinematics(model, scratch)
    mujoco.mj_tendon(model, scratch)
    return float(scratch.ten_length[model.tendon(tendon).id])


def length_offset(
    model: mujoco.MjModel, name: str, muscle: Musculotendon, *, reference_qpos: Mapping[str, float]
) -> float:
    """Musculotendon length minus MuJoCo tendon length, m: the muscle has its
    ``reference_mtu_length()`` where its path has :func:`reference_path_length`."""
    path = reference_path_length(model, name, reference_qpos=reference_qpos)
    return muscle.reference_mtu_length() - path


def attach(
    model: mujoco.MjModel,
    muscles: dict[str, Musculotendon],
    *,
    reference_qpos: Mapping[str, float] | None = None,
    postures: Mapping[str, Mapping[str, float]] | None = None,
) -> list[HillActuator]:
    """Writes Hill muscles into a compiled model (to the tendons of the same names).

    The parameters, length offset and ids go into the model itself, so copies of it
    carry them. Models from ``models/`` already carry their default muscles; attach
    replaces them (e.g. with another activation preset).

    Args:
        model: A model with, per muscle ``name``, the numeric and actuators listed in the
            module docstring (``models/thumb_ip.xml``, or :func:`add_muscle`).
        muscles: Tendon name -> musculotendon.
        reference_qpos: Joint name -> angle (rad) of the reference posture.
        postures: Muscle name -> its own reference posture (instead of
            ``reference_qpos``).

    Returns:
        The attached actuators.

    Raises:
        ValueError: a part is missing or of the wrong type, the force actuator's gear is
            not 1, or the integrator is RK4.
    """
    if model.opt.integrator == _RK4:
        raise ValueError(RK4_MESSAGE)
    try:
        for name, muscle in muscles.items():
            layout = _Layout.of(model, name)
            gear = model.actuator_gear[layout.force_id]
            if gear[0] != 1.0 or np.any(gear[1:] != 0.0):
                raise ValueError(
                    f"actuator {name!r}: gear must be 1 (the force is the muscle's, in N, "
                    f"along its tendon), got {gear[0]:g}; a gear would scale the joint "
                    "torque unchecked"
                )
            posture = (postures or {}).get(name, reference_qpos or {})
            adr = layout.numeric_adr
            model.numeric_data[adr : adr + NUMERIC_SIZE] = muscle_numeric(
                model, name, muscle, reference_qpos=posture
            )
            layout.write_ids(model)
            _KNOWN_MUSCLES[muscle.packed.tobytes()] = muscle
    finally:  # the muscles written before a failure are new too
        _REGISTRY.forget(model)
    return [h for h in muscles_of(model) if h.name in muscles]


def attach_spec(
    spec: mujoco.MjSpec,
    muscles: dict[str, Musculotendon],
    *,
    reference_qpos: Mapping[str, float] | None = None,
    postures: Mapping[str, Mapping[str, float]] | None = None,
) -> None:
    """Writes Hill muscles into a spec (as :func:`attach` into a model), so that every
    model compiled from it, ``spec.recompile``, ``spec.to_xml()`` and ``spec.copy()``
    carry them with their parameters. (A muscle attached to a compiled model lives in
    that model only: its spec still holds the file's muscle.)

    Raises:
        ValueError: as :func:`attach`.
    """
    model = spec.copy().compile()  # the muscles' numerics and ids, as attach writes them
    attach(model, muscles, reference_qpos=reference_qpos, postures=postures)
    for name in muscles:
        layout = _Layout.of(model, name)
        spec.numeric(NUMERIC_PREFIX + name).data = model.numeric_data[
            layout.numeric_adr : layout.numeric_adr + NUMERIC_SIZE
        ]
        for i in (layout.force_id, layout.activation_id, layout.cc_id):
            actuator = spec.actuator(model.actuator(i).name)
            actuator.dynprm = model.actuator_dynprm[i]
            actuator.biasprm = model.actuator_biasprm[i]
    _REGISTRY.forget(model)


def add_muscle(spec: mujoco.MjSpec, name: str, *, tendon: str | None = None) -> None:
    """Adds a Hill muscle's numeric and actuators to a spec, on tendon ``tendon``
    (default ``name``); after compiling, :func:`attach` gives it parameters."""
    numeric = spec.add_numeric()
    numeric.name = NUMERIC_PREFIX + name
    numeric.data = np.zeros(NUMERIC_SIZE)
    trn = mujoco.mjtTrn.mjTRN_TENDON
    user_dyn = mujoco.mjtDyn.mjDYN_USER
    for suffix, kw in (
        (
            "",
            dict(
                gaintype=mujoco.mjtGain.mjGAIN_AFFINE,
                gainprm=[0, 0, 1] + [0] * 7,
                dyntype=user_dyn,
                dynprm=[MARK, ROLE_FORCE] + [0] * 8,
                biasprm=[MARK, ROLE_FORCE] + [0] * 8,
            ),
        ),
        ("_stimulation", dict(ctrlrange=[0, 1], ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE)),
        ("_activation", dict(actdim=1, dynprm=[MARK, ROLE_ACTIVATION] + [0] * 8)),
        ("_cc_length", dict(dyntype=user_dyn, dynprm=[MARK, ROLE_CC] + [0] * 8)),
    ):
        a = spec.add_actuator()
        a.name = name + suffix
        a.target = tendon or name
        a.trntype = trn
        a.gainprm = kw.pop("gainprm", [0] * 10)
        for key, value in kw.items():
            setattr(a, key, value)
        if suffix == "_activation":
            make_plugin_instance(spec, a)


def make_plugin_instance(spec: mujoco.MjSpec, actuator) -> None:
    """Makes a spec's actuator an instance of forearm-sim's plugin, named after it
    (``MjSpec.copy()`` loses the link to an unnamed instance made through the API)."""
    spec.activate_plugin(PLUGIN_NAME)  # idempotent
    instance = spec.add_plugin()
    instance.name = actuator.name
    instance.plugin_name = PLUGIN_NAME
    instance.active = True
    actuator.plugin = instance


def remove_muscle(spec: mujoco.MjSpec, name: str) -> None:
    """Removes a Hill muscle from a spec: its four actuators, its numeric and, where the
    generator added it, its ``<name>_force`` sensor (the tendon stays: a path without a
    muscle). The inverse of :func:`add_muscle`. The muscles after it in the spec move to
    other actuator ids: after compiling they refuse to step until :func:`attach` gives
    them their parameters again (the last muscle, or all but the first, needs no attach).

    Raises:
        ValueError: the spec has no muscle ``name``.
    """
    if spec.numeric(NUMERIC_PREFIX + name) is None:
        raise ValueError(f"the spec has no muscle {name!r} (no numeric {NUMERIC_PREFIX}{name})")
    for suffix in ("", "_stimulation", "_activation", "_cc_length"):
        spec.delete(spec.actuator(name + suffix))
    sensor = spec.sensor(name + "_force")
    if sensor is not None:
        spec.delete(sensor)
    spec.delete(spec.numeric(NUMERIC_PREFIX + name))


def detach(model: mujoco.MjModel) -> None:
    """Forgets the Python view of a model's muscles (the model keeps its muscles)."""
    _REGISTRY.forget(model)


def muscles_of(model: mujoco.MjModel) -> list[HillActuator]:
    """The muscles a model carries (empty if none).

    Raises:
        MuscleStateError: the model's muscle ids do not match their names.
    """
    return _REGISTRY.lookup(model)


def muscle(model: mujoco.MjModel, name: str) -> HillActuator:
    """One muscle of a model by name.

    Raises:
        KeyError: the model has no such muscle (the message lists those it has).
    """
    for h in muscles_of(model):
        if h.name == name:
            return h
    have = ", ".join(h.name for h in muscles_of(model)) or "none"
    raise KeyError(f"model {model_name(model)!r} has no Hill muscle {name!r} (it has: {have})")


MAX_TIMESTEP = 0.016
"""The longest timestep the coupled muscle follows the joint at, s (docs/mujoco.md)."""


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
        self._codes = at(data.ctrl, [h.rate_ids[0] for h in muscles_of(model)]).astype(np.int64)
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
        code = int(data.ctrl[h.rate_ids[0]])
        if code != ACT_OK:
            raise _error(code, h, model, data)


def _error(code, h, model, data):
    u = float(data.ctrl[h.stimulation_id])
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


def initialize(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    activation: float | Mapping[str, float] = 0.0,
) -> None:
    """Sets every muscle to static equilibrium at the data's posture.

    ``activation``: one value for every muscle, or muscle name -> activation with the
    muscles not named at 0 (a model with several muscles where one is held active).
    Call after ``mj_resetData`` or after setting ``qpos``; then ``mj_forward``. (A state
    left zero by a reset is re-initialised at activation 0 by the step itself.)
    """
    by_muscle = activations(model, activation)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_tendon(model, data)
    for h in muscles_of(model):
        a = by_muscle[h.name]
        l_cc, status = equilibrium_kernel(h.packed, h.mtu_length(data), float(a))
        if status != STATUS_OK:
            raise ValueError(
                f"no equilibrium for muscle {h.name} at mtu_length={h.mtu_length(data)!r} m, "
                f"activation={a!r}"
            )
        data.act[h.act_adr[0]] = a
        data.act[h.act_adr[1]] = l_cc


def activations(model: mujoco.MjModel, activation) -> dict[str, float]:
    """Muscle name -> activation from one value for all muscles or a mapping (the muscles
    not named at 0).

    Raises:
        ValueError: a name that is not one of the model's muscles, or a value that is not
            a finite number in [0, 1] (both named).
    """
    names = [h.name for h in muscles_of(model)]
    if isinstance(activation, Mapping):
        unknown = sorted(set(activation) - set(names))
        if unknown:
            raise ValueError(
                f"activation names {', '.join(unknown)}, not a muscle of this model "
                f"(muscles: {', '.join(names)})"
            )
        out = {n: activation.get(n, 0.0) for n in names}
    else:
        out = dict.fromkeys(names, activation)
    for n, a in out.items():
        if not (isinstance(a, (int, float)) and math.isfinite(a) and 0.0 <= a <= 1.0):
            raise ValueError(f"activation of {n} must be a finite number in [0, 1], got {a!r}")
    return {n: float(a) for n, a in out.items()}


@dataclasses.dataclass(frozen=True)
class MuscleReading:
    """What one muscle is doing at a data's state (SI units); from :func:`read_series`
    each field is an array of shape (n,)."""

    force: float
    activation: float
    cc_length: float
    secf_stretch: float
    tendon_length: float
    tendon_strain: float
    mtu_length: float

    @property
    def fiber_length(self) -> float:
        return self.cc_length + self.secf_stretch


def read(h: HillActuator, data: mujoco.MjData) -> MuscleReading:
    """Force, activation and element lengths of a muscle at the current state."""
    s = h.state(data)
    r = read_series(
        h, np.array([s.activation]), np.array([s.cc_length]), data.ten_length[[h.tendon_id]]
    )
    return MuscleReading(*(float(getattr(r, f.name)[0]) for f in dataclasses.fields(r)))


@njit(cache=True)
def _read_all(packed, offset, tendon, adr, act, ten_length, out):
    """Rows of ``out`` (n, 7): each muscle's force, activation, CC length, SECf stretch,
    tendon length, tendon strain and musculotendon length at the data's state."""
    el = np.empty((1, N_ELEMENTS))
    a, l_cc, l_mtu = np.empty(1), np.empty(1), np.empty(1)
    for i in range(packed.shape[0]):
        a[0], l_cc[0] = act[adr[i, 0]], act[adr[i, 1]]
        l_mtu[0] = offset[i] + ten_length[tendon[i]]
        elements_kernel(packed[i], a, l_cc, l_mtu, el)
        out[i, 0], out[i, 1], out[i, 2] = el[0, EL_FORCE], a[0], l_cc[0]
        out[i, 3], out[i, 4] = el[0, EL_SECF_STRETCH], el[0, EL_TENDON_LENGTH]
        out[i, 5], out[i, 6] = el[0, EL_TENDON_STRAIN], l_mtu[0]


def readings(model: mujoco.MjModel, data: mujoco.MjData, names: tuple[str, ...]) -> MuscleReading:
    """:func:`read` of several muscles at once (one compiled call); each field is an
    array of shape (len(names),) in the order of ``names``.

    Raises:
        KeyError: a name that is not a muscle of the model (as :func:`muscle`).
    """
    tables = _REGISTRY.tables(model)
    reader = tables.get(names)
    if reader is None:
        reader = tables[names] = Reader([muscle(model, n) for n in names])
    return reader(data)


class Reader:
    """:func:`readings` of the muscles ``hs`` of one model, found once (what a task
    observes every step: it keeps one for each attached set of muscles)."""

    def __init__(self, hs: list[HillActuator]):
        self._table = (
            np.stack([h.packed for h in hs]),
            np.array([h.length_offset for h in hs]),
            np.array([h.tendon_id for h in hs], dtype=np.int64),
            np.array([h.act_adr for h in hs], dtype=np.int64).reshape(len(hs), 2),
        )

    def __call__(self, data: mujoco.MjData) -> MuscleReading:
        out = np.empty((self._table[1].size, 7))
        _read_all(*self._table, data.act, data.ten_length, out)
        return MuscleReading(*out.T)


def read_series(h: HillActuator, activation, cc_length, ten_length) -> MuscleReading:
    """:func:`read` over samples of a run: the muscle's state (activation, CC length m)
    and its MuJoCo tendon length (m), arrays of shape (n,); the reading's fields are
    arrays of shape (n,)."""
    a = np.ascontiguousarray(activation, dtype=np.float64)
    l_cc = np.ascontiguousarray(cc_length, dtype=np.float64)
    l_mtu = h.length_offset + np.ascontiguousarray(ten_length, dtype=np.float64)
    out = np.empty((a.shape[0], N_ELEMENTS))
    elements_kernel(h.packed, a, l_cc, l_mtu, out)
    return MuscleReading(
        force=out[:, EL_FORCE],
        activation=a,
        cc_length=l_cc,
        secf_stretch=out[:, EL_SECF_STRETCH],
        tendon_length=out[:, EL_TENDON_LENGTH],
        tendon_strain=out[:, EL_TENDON_STRAIN],
        mtu_length=l_mtu,
    )


def joint_torques(model: mujoco.MjModel, data: mujoco.MjData, h: HillActuator) -> np.ndarray:
    """Joint torques of one muscle's force, -F x dL/dq (N m), shape (nv,)."""
    from forearm_sim.models import tendon_jacobian

    return -h.force(data) * tendon_jacobian(model, data)[h.tendon_id]
