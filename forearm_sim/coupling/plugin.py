"""The Hill muscle inside MuJoCo: the actuator plugin ``forearm_sim.hill``, its native
entry points, and its registration with MuJoCo.

A muscle ``<m>`` of a model is the plugin instance ``<m>_activation`` (its ``act`` the
activation), the force actuator ``<m>`` (``gaintype="affine" gainprm="0 0 1"
dyntype="user" actearly="true"``), ``<m>_stimulation`` (its ``ctrl`` the neural
stimulation u in [0, 1], past the electromechanical delay), ``<m>_cc_length`` (its ``act``
the CC length, m) and the custom numeric ``forearm_sim:<m>`` (packed parameters and the
length offset: the muscle's length is the offset plus the MuJoCo tendon length); see
``docs/mujoco.md``. Instances named ``<m>_delay`` are the tasks' delay lines: their rates
stay zero, the task writes their ``act`` between steps.

As for MuJoCo's ``plugin/actuator/pid.cc``, everything per instance is found and checked
in ``init`` (when an mjData is made), kept in the instance's own memory
(:mod:`~forearm_sim.coupling.instance`) and freed in ``destroy``. Inside
``mj_fwdActuation`` MuJoCo calls ``actuator_act_dot`` (after the built-in rates:
:func:`~forearm_sim.coupling.instance.hill_rate`, the second-order muscle step over
``opt.timestep`` along the tendon length predicted for the step's end, its increments
divided by dt as the rates, so that MuJoCo's Euler update of ``act`` lands on it) and
``compute`` (after the built-in forces: the force -F at the step's start in place of the
gain term). The gain term's derivative is what ``implicitfast``/``implicit`` keep:
``mjd_actuator_vel`` reads the force actuator's *next* act (``actearly``), its act (held
at 0 by ``advance``, called after MuJoCo integrated act) plus dt times the rate -K/2 the
step set, so the step feels ``-F - K dt (v' - v) / 2`` at its new velocity v' (K = dF/dL
of the muscle step, SEC in series with the CC's force-velocity response; half of it is
stable at any step, see ``_IMPLICIT_SHARE``), which keeps 2 ms steps stable on the
7.5e-7 kg m^2 phalanx. Nothing else is written: ``ctrl`` stays the user's and
``mj_forward`` changes no state.

The callbacks are numba ``@cfunc``\\ s registered with ``mjp_registerPlugin`` when this
module is imported: they run natively, without the GIL, and read everything from the raw
``mjModel``/``mjData``. A model file names the plugin, so where it is not registered the
file does not load ("plugin forearm_sim.hill not found") instead of stepping an inert
muscle (:func:`explain_missing_plugin` says what to import). A native callback cannot
raise: a failing muscle (NaN stimulation, impossible state, a step that did not converge,
no parameters yet, RK4, a timestep outside (0, 16 ms]) exerts no force for that step, its
code is left in its block and MuJoCo's ``mjWARN_BADCTRL`` counter is raised (``lastinfo``
= its activation actuator, a ``mju_warning`` naming the muscle on the first count);
:func:`forearm_sim.coupling.checks.check` turns it into an exception naming muscle, time
and cause. RK4 is refused: it would combine four secant slopes of the implicit step.
"""

from __future__ import annotations

import ctypes
import secrets

import mujoco
import numpy as np
from llvmlite import binding as llvm
from numba import carray, cfunc, njit, types

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)
from forearm_sim.coupling import native
from forearm_sim.coupling.instance import (
    B_ACT_GAIN,
    B_ACTIVATION,
    B_FORCE,
    B_FORCE_VALUE,
    B_INSTANCE,
    B_KIND,
    B_OUT_FORCE,
    B_STATUS,
    BLOCK_SIZE,
    INIT_MEMORY,
    INIT_OK,
    KIND_MUSCLE,
    hill_rate,
    resolve,
)
from forearm_sim.coupling.layout import (
    _BADCTRL,
    ACT_OK,
)
from forearm_sim.coupling.messages import refuse, warn
from forearm_sim.coupling.native import (
    _address,
    _cas,
    _f64,
    _f64p,
    _i32,
    _i32p,
    _i64,
    _i64p,
    _mju_free,
    _mju_malloc,
    _u8,
)

# --- native callbacks -------------------------------------------------------------------

_OFF = native.find_offsets()
_M_NU, _M_NA, _M_NTENDON = _OFF["m.nu"], _OFF["m.na"], _OFF["m.ntendon"]
_M_NACTUATOR, _M_NOUT, _M_NPLUGIN = _OFF["m.nactuator"], _OFF["m.nout"], _OFF["m.nplugin"]
_M_NNUMERIC, _M_NNUMERICDATA = _OFF["m.nnumeric"], _OFF["m.nnumericdata"]
_M_NADR, _M_NSIZE, _M_NDATA = _OFF["m.numeric_adr"], _OFF["m.numeric_size"], _OFF["m.numeric_data"]
_M_NAMES, _M_NNAMES = _OFF["m.names"], _OFF["m.nnames"]
_M_NAME_ACTUATOR, _M_NAME_NUMERIC = _OFF["m.name_actuatoradr"], _OFF["m.name_numericadr"]
_M_TRNTYPE, _M_TRNID = _OFF["m.actuator_trntype"], _OFF["m.actuator_trnid"]
_M_DYNTYPE, _M_GAINTYPE = _OFF["m.actuator_dyntype"], _OFF["m.actuator_gaintype"]
_M_BIASTYPE, _M_ACTEARLY = _OFF["m.actuator_biastype"], _OFF["m.actuator_actearly"]
_M_GEAR, _M_ACTADR = _OFF["m.actuator_gear"], _OFF["m.actuator_actadr"]
_M_ACTNUM = _OFF["m.actuator_actnum"]
_M_CTRLADR, _M_OUTADR = _OFF["m.actuator_ctrladr"], _OFF["m.actuator_outadr"]
_M_ACTUATOR_PLUGIN, _M_GROUP = _OFF["m.actuator_plugin"], _OFF["m.actuator_group"]
_M_TIMESTEP, _M_INTEGRATOR = _OFF["m.opt.timestep"], _OFF["m.opt.integrator"]
_M_DISABLEACTUATOR = _OFF["m.opt.disableactuator"]
_D_ACT, _D_CTRL = _OFF["d.act"], _OFF["d.ctrl"]
_D_TEN_LENGTH, _D_TEN_VELOCITY = _OFF["d.ten_length"], _OFF["d.ten_velocity"]
_D_ACT_DOT, _D_ACTUATOR_FORCE = _OFF["d.act_dot"], _OFF["d.actuator_force"]
_D_PLUGIN_DATA, _D_NPLUGIN = _OFF["d.plugin_data"], _OFF["d.nplugin"]
_D_WARNING = _OFF["d.warning"]


@njit(inline="always")
def _n(mb, offset):
    return _i64p(mb + offset)[0]


# The pool of the blocks of this process: entry k (1 <= k < POOL_SIZE) is the address
# of the mjData that owns it and of its block (0, 0: free); entry 0 holds the process's
# tag. plugin_data[instance] = tag << 32 | k. A value of another process (an mjData
# unpickled there) has another tag, one of this process another owner: neither is
# followed; the entry this data's init made is found by a scan of the pool.
POOL_SIZE = 1 << 16
"""How many Hill-muscle instances (muscles times data) a process holds at once."""
_POOL = np.zeros(2 * POOL_SIZE, dtype=np.int64)
_POOL[0] = secrets.randbits(31) | 1
llvm.add_symbol("forearm_sim_hill_pool", _POOL.ctypes.data)
_pool_address = native._global_address("forearm_sim_hill_pool")


@njit(inline="always")
def _pool():
    return carray(_i64p(_pool_address()), (2 * POOL_SIZE,))


@njit(cache=True)
def _entry(db, nplugin, instance):
    """The pool entry of this data's block for ``instance``, 0 if it has none."""
    pool = _pool()
    data = _i64(_i64p(db + _D_PLUGIN_DATA)[0], nplugin)
    value = data[instance]
    if value == 0:
        return 0
    k = value & 0xFFFFFFFF
    if (value >> 32) == pool[0] and 1 <= k < POOL_SIZE and pool[2 * k] == db:
        return k
    # Another data's values (an unpickled data): find the block this data's init made.
    for j in range(1, POOL_SIZE):
        if pool[2 * j] == db and pool[2 * j + 1] != 0:
            if _f64p(pool[2 * j + 1] + 8 * B_INSTANCE)[0] == instance:
                data[instance] = (pool[0] << 32) | j
                return j
    data[instance] = 0
    return 0


@njit(inline="always")
def _block(db, nplugin, instance):
    """The instance's block (see :mod:`~forearm_sim.coupling.instance`), or an empty
    array if it has none (an instance no actuator uses, or init failed)."""
    k = _entry(db, nplugin, instance)
    address = _pool()[2 * k + 1] if k != 0 else 0
    return carray(_f64p(address), (BLOCK_SIZE if address != 0 else 0,))


@njit(inline="always")
def _disabled(mb, nactuator, i):
    """MuJoCo's mj_actuatorDisabled: actuator i's group is in opt.disableactuator."""
    group = _i32(mb, _M_GROUP, nactuator)[i]
    return 0 <= group <= 30 and (_i32p(mb + _M_DISABLEACTUATOR)[0] >> group) & 1 == 1


@njit(inline="always")
def _name_address(mb, nactuator, i):
    return _i64p(mb + _M_NAMES)[0] + _i32(mb, _M_NAME_ACTUATOR, nactuator)[i]


@njit(cache=True)
def _make(mb, db, instance):
    """What init does: the instance's block for this data, its parts found by name."""
    nactuator, nplugin = _n(mb, _M_NACTUATOR), _n(mb, _M_NPLUGIN)
    data = _i64(_i64p(db + _D_PLUGIN_DATA)[0], nplugin)
    data[instance] = 0
    address = _mju_malloc(8 * BLOCK_SIZE)
    if address == 0:
        return -1
    block = carray(_f64p(address), (BLOCK_SIZE,))
    nnumeric = _n(mb, _M_NNUMERIC)
    code, i = resolve(
        block,
        instance,
        _u8(mb, _M_NAMES, _n(mb, _M_NNAMES)),
        _i32(mb, _M_NAME_ACTUATOR, nactuator),
        _i32(mb, _M_NAME_NUMERIC, nnumeric),
        _i32(mb, _M_ACTUATOR_PLUGIN, nactuator),
        _i32(mb, _M_TRNTYPE, nactuator),
        _i32(mb, _M_TRNID, 2 * nactuator),
        _i32(mb, _M_DYNTYPE, nactuator),
        _i32(mb, _M_GAINTYPE, nactuator),
        _i32(mb, _M_BIASTYPE, nactuator),
        _u8(mb, _M_ACTEARLY, nactuator),
        _f64(mb, _M_GEAR, 6 * nactuator),
        _i32(mb, _M_ACTADR, nactuator),
        _i32(mb, _M_ACTNUM, nactuator),
        _i32(mb, _M_CTRLADR, nactuator),
        _i32(mb, _M_OUTADR, nactuator),
        _i32(mb, _M_NADR, nnumeric),
        _i32(mb, _M_NSIZE, nnumeric),
        _f64(mb, _M_NDATA, _n(mb, _M_NNUMERICDATA)),
    )
    if code != INIT_OK:
        refuse(code, _name_address(mb, nactuator, i))
        _mju_free(address)
        return -1
    pool = _pool()
    for k in range(1, POOL_SIZE):
        if pool[2 * k] == 0 and _cas(_pool_address() + 16 * k, 0, db):
            pool[2 * k + 1] = address
            data[instance] = (pool[0] << 32) | k
            return 0
    refuse(INIT_MEMORY, _name_address(mb, nactuator, i))
    _mju_free(address)
    return -1


@cfunc(types.int32(types.voidptr, types.voidptr, types.int32), nopython=True, cache=True)
def _init(m, d, instance):
    return _make(_address(m), _address(d), instance)


@cfunc(types.void(types.voidptr, types.int32), nopython=True, cache=True)
def _destroy(d, instance):
    db = _address(d)
    nplugin = _i32p(db + _D_NPLUGIN)[0]
    k = _entry(db, nplugin, instance)
    if k != 0:
        pool = _pool()
        _mju_free(pool[2 * k + 1])
        pool[2 * k + 1] = 0
        pool[2 * k] = 0
    _i64(_i64p(db + _D_PLUGIN_DATA)[0], nplugin)[instance] = 0


@cfunc(
    types.void(types.voidptr, types.voidptr, types.voidptr, types.int32),
    nopython=True,
    cache=True,
)
def _copy(dest, m, src, instance):
    # mj_copyData keeps dest's own blocks (made by its init); copy what the last forward
    # left: the status and the force.
    mb = _address(m)
    nplugin = _n(mb, _M_NPLUGIN)
    to, source = _block(_address(dest), nplugin, instance), _block(_address(src), nplugin, instance)
    if to.shape[0] and source.shape[0]:
        to[B_STATUS], to[B_FORCE_VALUE] = source[B_STATUS], source[B_FORCE_VALUE]


@cfunc(types.void(types.voidptr, types.voidptr, types.int32), nopython=True, cache=True)
def _act_dot(m, d, instance):
    mb, db = _address(m), _address(d)
    block = _block(db, _n(mb, _M_NPLUGIN), instance)
    if block.shape[0] == 0 or block[B_KIND] == 0.0:
        return
    nactuator, na = _n(mb, _M_NACTUATOR), _n(mb, _M_NA)
    # MuJoCo calls a global mjcb_act_dyn, if another library set one, for a plugin
    # actuator too (dyntype none): its rates are ours, whatever that wrote.
    act_dot = _f64(db, _D_ACT_DOT, na)
    i = int(block[B_ACTIVATION])
    adr, num = _i32(mb, _M_ACTADR, nactuator)[i], _i32(mb, _M_ACTNUM, nactuator)[i]
    for k in range(max(adr, 0), min(adr + num, na)):
        act_dot[k] = 0.0
    if block[B_KIND] != KIND_MUSCLE:
        return  # a delay line: rates zero; the task writes its act
    ntendon = _n(mb, _M_NTENDON)
    status = hill_rate(
        block,
        _f64(mb, _M_NDATA, _n(mb, _M_NNUMERICDATA)),
        _f64(db, _D_ACT, na),
        act_dot,
        _f64(db, _D_CTRL, _n(mb, _M_NU)),
        _f64(db, _D_TEN_LENGTH, ntendon),
        _f64(db, _D_TEN_VELOCITY, ntendon),
        _f64p(mb + _M_TIMESTEP)[0],
        _i32p(mb + _M_INTEGRATOR)[0],
    )
    if status != ACT_OK:
        # As mj_warning(d, mjWARN_BADCTRL, i), with our message on the first count
        # (mjWarningStat is {int lastinfo, int number}).
        w = _i32p(db + _D_WARNING + 8 * _BADCTRL)
        if w[1] == 0:
            warn(status, _name_address(mb, nactuator, int(block[B_FORCE])))
        w[0] = i
        w[1] += 1


@cfunc(
    types.void(types.voidptr, types.voidptr, types.int32, types.int32), nopython=True, cache=True
)
def _compute(m, d, instance, capability):
    mb, db = _address(m), _address(d)
    block = _block(db, _n(mb, _M_NPLUGIN), instance)
    if block.shape[0] == 0 or block[B_KIND] != KIND_MUSCLE:
        return
    fid = int(block[B_FORCE])
    if _disabled(mb, _n(mb, _M_NACTUATOR), fid):
        return  # MuJoCo zeroed a disabled actuator's force (actuatorgroupdisable)
    force = _f64(db, _D_ACTUATOR_FORCE, _n(mb, _M_NOUT))
    # The force -F in place of MuJoCo's gain term, whose derivative -K dt / 2
    # implicitfast/implicit keep: the step feels -F - K dt (v' - v) / 2 at its new v'.
    force[int(block[B_OUT_FORCE])] = block[B_FORCE_VALUE] if block[B_STATUS] == ACT_OK else 0.0


@cfunc(types.void(types.voidptr, types.voidptr, types.int32), nopython=True, cache=True)
def _advance(m, d, instance):
    # After MuJoCo integrated act: the force actuator's act, whose next value carried
    # the velocity gain through the step, is held at 0 (it is no state of the muscle).
    mb, db = _address(m), _address(d)
    block = _block(db, _n(mb, _M_NPLUGIN), instance)
    if block.shape[0] == 0 or block[B_KIND] != KIND_MUSCLE:
        return
    _f64(db, _D_ACT, _n(mb, _M_NA))[int(block[B_ACT_GAIN])] = 0.0


@cfunc(types.int32(types.voidptr, types.int32), nopython=True, cache=True)
def _nstate(m, instance):
    return 0  # the muscle's state is its actuators' act


@cfunc(
    types.void(types.voidptr, types.voidptr, types.voidptr, types.int32),
    nopython=True,
    cache=True,
)
def _reset(m, plugin_state, plugin_data, instance):
    return  # a zeroed act starts from rest at the next step (instance.hill_rate)


PLUGIN_NAME = "forearm_sim.hill"
"""The actuator plugin every Hill muscle's activation actuator is an instance of."""
_OURS = {
    "nstate": _nstate,
    "init": _init,
    "destroy": _destroy,
    "copy": _copy,
    "reset": _reset,
    "compute": _compute,
    "advance": _advance,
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


def register() -> int:
    """Registers the plugin with MuJoCo, once per process (importing this module does);
    returns its slot. After it, plain ``mujoco.MjModel.from_xml_path`` loads a model file
    with Hill muscles."""
    return PLUGIN_SLOT


MISSING_PLUGIN_HINT = (
    f"forearm-sim: the model uses the MuJoCo plugin {PLUGIN_NAME!r}, which forearm-sim "
    "registers when imported: 'import forearm_sim.models' (or call "
    "forearm_sim.register_plugin()) before loading it with mujoco"
)


def explain_missing_plugin(error: Exception) -> Exception:
    """``error`` (MuJoCo's "plugin forearm_sim.hill not found") with
    :data:`MISSING_PLUGIN_HINT` added; any other error as it is."""
    if f"plugin {PLUGIN_NAME} not found" in str(error):
        return type(error)(f"{error}\n{MISSING_PLUGIN_HINT}")
    return error
