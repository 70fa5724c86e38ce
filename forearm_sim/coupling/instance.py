"""One instance of the plugin in one mjData: its memory, its parts found by name, and the
kernels its entry points call.

As MuJoCo's ``pid`` plugin keeps its per-instance object behind ``mjData.plugin_data``
(``plugin/actuator/pid.cc``: ``init`` reads and checks the instance's configuration and
stores the object there), each instance of ``forearm_sim.hill`` owns a block of float64
(:data:`BLOCK_SIZE`, allocated with ``mju_malloc`` by ``init``, freed by ``destroy``):

* the ids of its muscle's parts, **found by name when the data is made** (the
  activation actuator ``<m>_activation`` is the instance; ``<m>``, ``<m>_stimulation``,
  ``<m>_cc_length`` and the custom numeric ``[prefix]forearm_sim:<name>`` are its
  force, stimulation, CC length and parameters, so a prefix from ``MjSpec.attach``
  applies to all of them alike), their ``ctrl``/``actuator_force``/``act`` addresses
  from ``actuator_ctrladr``/``actuator_outadr``/``actuator_actadr``;
* its instance. ``plugin_data[instance]`` holds no address but a process tag and an index
  into the plugin's pool (:mod:`~forearm_sim.coupling.plugin`), each entry the owning
  mjData's address and the block's: MuJoCo's Python bindings unpickle an mjData by making
  one (``init`` runs) and then reading every array of the pickled one over it,
  ``plugin_data`` included, so an unpickled data holds the pickled data's values, from
  this process or another; they are never followed, the pool finds the data's own block;
* the parameters decoded once (and again only if the numeric changes: an
  :func:`~forearm_sim.coupling.editing.attach` after the data was made), the step's
  scratch, and what a forward leaves for ``compute`` and for the checks: its status
  code and the force.

``init`` refuses a muscle whose parts are missing or of the wrong kind (a warning naming
it, then -1: MuJoCo's ``mj_makeData`` fails). Nothing is written outside the block, the
instance's own ``act_dot`` and its force: ``ctrl`` stays the user's and ``mj_forward``
leaves the state alone.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)
from forearm_sim.coupling.layout import (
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
    NUMERIC_PREFIX,
    NUMERIC_SIZE,
)
from forearm_sim.muscle.musculotendon import (
    N_OUT,
    N_PARAMS,
    OUT_ACT,
    OUT_LCC,
    OUT_STATUS,
    OUT_STIFFNESS,
    STATUS_OK,
    equilibrium_kernel,
    extrapolated_step_into,
    force_kernel,
)

MAX_TIMESTEP = 0.016
"""The longest timestep the coupled muscle follows the joint at, s (docs/mujoco.md)."""

KIND_MUSCLE, KIND_DELAY = 1.0, 2.0
# The block: float64 slots.
(
    B_KIND,
    B_ACTIVATION,
    B_FORCE,
    B_STIMULATION,
    B_CC,
    B_TENDON,
    B_ACT_A,
    B_ACT_CC,
    B_ACT_GAIN,
    B_CTRL,
    B_OUT_FORCE,
    B_NUMERIC,
    B_TAG,
    B_STATUS,
    B_FORCE_VALUE,
    B_OFFSET,
    B_INSTANCE,
) = range(17)
B_PARAMS = 17
B_RAW = B_PARAMS + N_PARAMS  # the numeric as last decoded (NaN: not yet)
B_OUT = B_RAW + NUMERIC_SIZE  # three step outputs of N_OUT: the step's, its halves'
BLOCK_SIZE = B_OUT + 3 * N_OUT

# Why init refused an instance (the messages are in forearm_sim.coupling.plugin).
(
    INIT_OK,
    INIT_NAME,
    INIT_NO_FORCE,
    INIT_NO_STIMULATION,
    INIT_NO_CC,
    INIT_NO_NUMERIC,
    INIT_FORCE_KIND,
    INIT_CC_KIND,
    INIT_ACTIVATION_KIND,
    INIT_NUMERIC_SIZE,
    INIT_NUMERIC_MUSCLE,
    INIT_GEAR,
    INIT_MEMORY,
) = range(13)

_SUFFIX_ACTIVATION = np.frombuffer(b"_activation", dtype=np.uint8).copy()
_SUFFIX_DELAY = np.frombuffer(b"_delay", dtype=np.uint8).copy()
_SUFFIX_STIMULATION = np.frombuffer(b"_stimulation", dtype=np.uint8).copy()
_SUFFIX_CC = np.frombuffer(b"_cc_length", dtype=np.uint8).copy()
_NUMERIC_PREFIX = np.frombuffer(NUMERIC_PREFIX.encode(), dtype=np.uint8).copy()
_NONE = np.zeros(0, dtype=np.uint8)

_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
_DYN_USER = int(mujoco.mjtDyn.mjDYN_USER)
_GAIN_AFFINE = int(mujoco.mjtGain.mjGAIN_AFFINE)
_BIAS_NONE = int(mujoco.mjtBias.mjBIAS_NONE)


@njit(cache=True)
def name_length(names, start):
    """Length of the NUL-terminated name at ``start`` of ``names`` (uint8)."""
    n = 0
    while start + n < names.shape[0] and names[start + n] != 0:
        n += 1
    return n


@njit(cache=True)
def _ends_with(names, start, n, suffix):
    if n < suffix.shape[0]:
        return False
    for k in range(suffix.shape[0]):
        if names[start + n - suffix.shape[0] + k] != suffix[k]:
            return False
    return True


@njit(cache=True)
def find_named(names, nameadr, base, nbase, suffix):
    """The index of the element whose name is ``names[base:base+nbase]`` + ``suffix``, -1
    if none (``nameadr`` the elements' name addresses)."""
    for j in range(nameadr.shape[0]):
        s = nameadr[j]
        n = name_length(names, s)
        if n != nbase + suffix.shape[0]:
            continue
        same = True
        for k in range(nbase):
            if names[s + k] != names[base + k]:
                same = False
                break
        if same and _ends_with(names, s, n, suffix):
            return j
    return -1


@njit(cache=True)
def find_numeric(names, nameadr, base, nbase):
    """(index, prefix length) of the numeric named P + ``forearm_sim:`` + R where the
    muscle's name is P + R (P a prefix an attach gave all the muscle's elements), else
    (-1, 0)."""
    np_ = _NUMERIC_PREFIX.shape[0]
    for j in range(nameadr.shape[0]):
        s = nameadr[j]
        n = name_length(names, s)
        if n != nbase + np_:
            continue
        for k in range(nbase + 1):  # P = the first k characters
            same = True
            for c in range(np_):
                if names[s + k + c] != _NUMERIC_PREFIX[c]:
                    same = False
                    break
            if not same:
                continue
            for c in range(nbase):
                if names[s + (c if c < k else c + np_)] != names[base + c]:
                    same = False
                    break
            if same:
                return j, k
    return -1, 0


@njit(cache=True)
def crc_tag(names, start, n):
    """:func:`forearm_sim.coupling.layout.tag` of ``names[start:start+n]`` (31 bits of its
    CRC-32, as zlib computes it)."""
    crc = np.int64(0xFFFFFFFF)
    for k in range(n):
        crc ^= np.int64(names[start + k])
        for _ in range(8):
            if crc & 1:
                crc = (crc >> 1) ^ np.int64(0xEDB88320)
            else:
                crc = crc >> 1
    return float((crc ^ np.int64(0xFFFFFFFF)) & np.int64(0x7FFFFFFF))


@njit(cache=True)
def resolve(
    block,
    instance,
    names,
    name_actuator,
    name_numeric,
    plugin,
    trntype,
    trnid,
    dyntype,
    gaintype,
    biastype,
    actearly,
    gear,
    actadr,
    actnum,
    ctrladr,
    outadr,
    nadr,
    nsize,
    ndata,
):
    """Fills ``block`` for plugin instance ``instance``: its parts found by name, checked.

    Returns:
        (INIT_* code, the actuator id of the instance, -1 if no actuator is).
    """
    for k in range(block.shape[0]):
        block[k] = 0.0
    for k in range(NUMERIC_SIZE):
        block[B_RAW + k] = math.nan
    block[B_INSTANCE] = instance
    i = -1
    for j in range(plugin.shape[0]):
        if plugin[j] == instance:
            i = j
            break
    if i < 0:
        return INIT_OK, i  # an instance no actuator uses: nothing to step
    s = name_actuator[i]
    n = name_length(names, s)
    if _ends_with(names, s, n, _SUFFIX_DELAY):
        block[B_KIND] = KIND_DELAY  # a task's delay line: its act is written between steps
        block[B_ACTIVATION] = i
        return INIT_OK, i
    if not _ends_with(names, s, n, _SUFFIX_ACTIVATION):
        return INIT_NAME, i
    nbase = n - _SUFFIX_ACTIVATION.shape[0]
    fid = find_named(names, name_actuator, s, nbase, _NONE)
    sid = find_named(names, name_actuator, s, nbase, _SUFFIX_STIMULATION)
    cid = find_named(names, name_actuator, s, nbase, _SUFFIX_CC)
    nid, k = find_numeric(names, name_numeric, s, nbase)
    if fid < 0:
        return INIT_NO_FORCE, i
    if sid < 0:
        return INIT_NO_STIMULATION, i
    if cid < 0:
        return INIT_NO_CC, i
    if nid < 0:
        return INIT_NO_NUMERIC, i
    if not (trntype[i] == _TRN_TENDON and actnum[i] == 1):
        return INIT_ACTIVATION_KIND, i
    t = trnid[2 * i]
    if not (
        trntype[fid] == _TRN_TENDON
        and trnid[2 * fid] == t
        and dyntype[fid] == _DYN_USER
        and gaintype[fid] == _GAIN_AFFINE
        and biastype[fid] == _BIAS_NONE
        and actearly[fid] != 0
        and actnum[fid] == 1
    ):
        return INIT_FORCE_KIND, i
    if gear[6 * fid] != 1.0:
        return INIT_GEAR, i
    for c in range(1, 6):
        if gear[6 * fid + c] != 0.0:
            return INIT_GEAR, i
    if not (
        trntype[cid] == _TRN_TENDON
        and trnid[2 * cid] == t
        and dyntype[cid] == _DYN_USER
        and actnum[cid] == 1
    ):
        return INIT_CC_KIND, i
    if nsize[nid] != NUMERIC_SIZE:
        return INIT_NUMERIC_SIZE, i
    adr = nadr[nid]
    tag = crc_tag(names, s + k, nbase - k)  # the muscle's name without the prefix
    header = ndata[adr + H_NPARAMS]
    if header != 0.0 and (header != N_PARAMS or ndata[adr + H_TAG] != tag):
        return INIT_NUMERIC_MUSCLE, i  # another muscle's numeric, or another layout
    block[B_KIND] = KIND_MUSCLE
    block[B_ACTIVATION], block[B_FORCE], block[B_STIMULATION], block[B_CC] = i, fid, sid, cid
    block[B_TENDON] = t
    block[B_ACT_A], block[B_ACT_CC], block[B_ACT_GAIN] = actadr[i], actadr[cid], actadr[fid]
    block[B_CTRL], block[B_OUT_FORCE] = ctrladr[sid], outadr[fid]
    block[B_NUMERIC], block[B_TAG] = adr, tag
    block[B_STATUS] = ACT_OK
    return INIT_OK, i


@njit(cache=True)
def _load(block, ndata):
    """Decodes the muscle's numeric into the block (an ACT_* code)."""
    adr = int(block[B_NUMERIC])
    for k in range(NUMERIC_SIZE):
        block[B_RAW + k] = ndata[adr + k]
    if ndata[adr + H_NPARAMS] == 0.0:
        return ACT_NO_PARAMETERS
    if ndata[adr + H_NPARAMS] != N_PARAMS or ndata[adr + H_TAG] != block[B_TAG]:
        return ACT_BAD_LAYOUT
    bits = block.view(np.int64)  # the parameters, then the length offset
    for j in range(N_PARAMS + 1):
        b = 0
        for c in range(CHUNKS):
            b |= np.int64(ndata[adr + H_PARAMS + CHUNKS * j + c]) << np.int64(16 * c)
        bits[B_PARAMS + j if j < N_PARAMS else B_OFFSET] = b
    return ACT_OK


@njit(cache=True)
def parameters_ready(block, ndata):
    """ACT_OK when the block holds the numeric's parameters (decoded again only when the
    numeric differs from the copy decoded last), else why not."""
    adr = int(block[B_NUMERIC])
    for k in range(NUMERIC_SIZE):
        if ndata[adr + k] != block[B_RAW + k]:
            return _load(block, ndata)
    if ndata[adr + H_NPARAMS] == 0.0:
        return ACT_NO_PARAMETERS
    if ndata[adr + H_NPARAMS] != N_PARAMS or ndata[adr + H_TAG] != block[B_TAG]:
        return ACT_BAD_LAYOUT
    return ACT_OK


@njit(cache=True)
def _fail(block, code):
    block[B_STATUS] = code
    block[B_FORCE_VALUE] = 0.0
    return code


@njit(cache=True)
def hill_rate(block, ndata, act, act_dot, ctrl, ten_length, ten_velocity, dt, integrator):
    """The plugin's ``actuator_act_dot`` for one muscle (see
    :mod:`forearm_sim.coupling.plugin`): writes the rates of its activation and CC
    length, and the rate that carries the force's velocity gain, into ``act_dot``; the
    force -F and the status into the block. Writes nothing else.

    Returns:
        An ACT_* code.
    """
    ia, ic, iv = int(block[B_ACT_A]), int(block[B_ACT_CC]), int(block[B_ACT_GAIN])
    act_dot[ia] = act_dot[ic] = act_dot[iv] = 0.0  # no implicit stiffness unless it steps
    if integrator == _RK4:
        return _fail(block, ACT_RK4)
    if not (0.0 < dt <= MAX_TIMESTEP):  # NaN fails too
        return _fail(block, ACT_BAD_TIMESTEP)
    code = parameters_ready(block, ndata)
    if code != ACT_OK:
        return _fail(block, code)
    p = block[B_PARAMS : B_PARAMS + N_PARAMS]
    t = int(block[B_TENDON])
    l_mtu = block[B_OFFSET] + ten_length[t]
    a, l_cc = act[ia], act[ic]
    if a == 0.0 and l_cc == 0.0:
        # Zeroed by mj_resetData or MuJoCo's auto-reset: the step starts from rest at this
        # posture (the state itself is MuJoCo's to write: its Euler update lands on it).
        l_cc, status = equilibrium_kernel(p, l_mtu, 0.0)
        if status != STATUS_OK:
            return _fail(block, ACT_RESET_FAILED)
    if not (l_cc > 0.0 and 0.0 <= a <= 1.0):
        return _fail(block, ACT_BAD_STATE)
    u = ctrl[int(block[B_CTRL])]
    if u != u:  # NaN: MuJoCo warns (mjWARN_BADCTRL) and zeroes ctrl; we refuse the step
        return _fail(block, ACT_BAD_STIMULATION)
    # A limited control, as MuJoCo treats one: clamped to ctrlrange [0, 1] where it is used
    # (a plain mj_step loop); forearm-sim's runs and tasks refuse it before stepping.
    u = min(max(u, 0.0), 1.0)
    out = block[B_OUT : B_OUT + N_OUT]
    half = block[B_OUT + N_OUT : B_OUT + 2 * N_OUT]
    full = block[B_OUT + 2 * N_OUT : B_OUT + 3 * N_OUT]
    l_end = l_mtu + dt * ten_velocity[t]
    extrapolated_step_into(p, a, l_cc, u, l_mtu, l_end, dt, out, half, full)
    if out[OUT_STATUS] != STATUS_OK:
        return _fail(block, ACT_STEP_FAILED)
    # The step's stiffness K = dF/dL at its end (SEC in series with the CC's F-V
    # response): the force actuator's velocity gain is its next act (actearly), the act
    # held at 0 (by the plugin's advance) plus dt times this rate: -K dt / 2.
    gain = -_IMPLICIT_SHARE * max(out[OUT_STIFFNESS], 0.0)
    act_dot[iv] = gain if act[iv] == 0.0 else (gain * dt - act[iv]) / dt
    block[B_FORCE_VALUE] = -force_kernel(p, a, l_cc, l_mtu)  # the force, for compute
    act_dot[ia] = (out[OUT_ACT] - a) / dt
    act_dot[ic] = (out[OUT_LCC] - act[ic]) / dt
    block[B_STATUS] = ACT_OK
    return ACT_OK
