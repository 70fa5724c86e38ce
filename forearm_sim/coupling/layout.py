"""How a model stores its Hill muscles: the marks and roles in the actuators' ``dynprm``
and ``biasprm``, the layout of a muscle's custom numeric, the status codes the plugin
leaves, and the messages shared by the plugin and its checks.

See :mod:`forearm_sim.coupling.plugin` for the parts of a muscle and how the plugin steps
them.
"""

from __future__ import annotations

import zlib

import mujoco
import numpy as np

from forearm_sim.muscle.musculotendon import N_PARAMS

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
