"""The plugin's words: what ``init`` says when it refuses an instance, and what a step
says on the first count of MuJoCo's ``mjWARN_BADCTRL`` for a muscle that exerted no force
(``mju_warning``: MuJoCo's warning handler, or its stderr and ``MUJOCO_LOG.TXT``; inside
``MjModel.from_xml_*`` and ``MjSpec.compile`` MuJoCo appends it to the compiler's error).
Each names the muscle through the address of a name in ``mjModel.names``."""

from __future__ import annotations

from numba import njit

from forearm_sim.coupling.instance import (
    INIT_ACTIVATION_KIND,
    INIT_CC_KIND,
    INIT_FORCE_KIND,
    INIT_GEAR,
    INIT_NAME,
    INIT_NO_CC,
    INIT_NO_FORCE,
    INIT_NO_NUMERIC,
    INIT_NO_STIMULATION,
    INIT_NUMERIC_MUSCLE,
    INIT_NUMERIC_SIZE,
)
from forearm_sim.coupling.layout import (
    ACT_BAD_STIMULATION,
    ACT_BAD_TIMESTEP,
    ACT_NO_PARAMETERS,
    ACT_RK4,
)
from forearm_sim.coupling.native import _mju_warning_s


@njit(inline="always")
def refuse(code, name):
    """init's warning for an INIT_* code, naming the instance's actuator (``name``: the
    address of its name); MuJoCo's mj_makeData then fails ("plugin->init failed")."""
    if code == INIT_NAME:
        _mju_warning_s(
            "forearm-sim: actuator %s is an instance of the plugin forearm_sim.hill but is "
            "named neither <muscle>_activation (a Hill muscle) nor <muscle>_delay",
            name,
        )
    elif code == INIT_NO_FORCE:
        _mju_warning_s(
            "forearm-sim: the Hill muscle of actuator %s has no force actuator: the model "
            "needs an actuator named as the muscle (the name without _activation)",
            name,
        )
    elif code == INIT_NO_STIMULATION:
        _mju_warning_s(
            "forearm-sim: the Hill muscle of actuator %s has no actuator <muscle>_stimulation",
            name,
        )
    elif code == INIT_NO_CC:
        _mju_warning_s(
            "forearm-sim: the Hill muscle of actuator %s has no actuator <muscle>_cc_length",
            name,
        )
    elif code == INIT_NO_NUMERIC:
        _mju_warning_s(
            "forearm-sim: the Hill muscle of actuator %s has no custom numeric "
            "forearm_sim:<muscle> (its parameters): coupling.add_muscle writes one",
            name,
        )
    elif code == INIT_FORCE_KIND:
        _mju_warning_s(
            "forearm-sim: the force actuator of the Hill muscle of actuator %s must act on "
            "the same tendon with gaintype affine, dyntype user, biastype none and "
            'actearly="true"',
            name,
        )
    elif code == INIT_CC_KIND:
        _mju_warning_s(
            "forearm-sim: the <muscle>_cc_length actuator of the Hill muscle of actuator %s "
            "must act on the same tendon with dyntype user",
            name,
        )
    elif code == INIT_ACTIVATION_KIND:
        _mju_warning_s(
            "forearm-sim: the Hill muscle actuator %s must act on a tendon with actdim 1",
            name,
        )
    elif code == INIT_NUMERIC_SIZE:
        _mju_warning_s(
            "forearm-sim: the custom numeric of the Hill muscle of actuator %s has another "
            "size than this forearm-sim's: regenerate the model",
            name,
        )
    elif code == INIT_NUMERIC_MUSCLE:
        _mju_warning_s(
            "forearm-sim: the custom numeric of the Hill muscle of actuator %s holds another "
            "muscle's parameters or another layout (copied from another muscle?): "
            "coupling.attach writes this muscle's",
            name,
        )
    elif code == INIT_GEAR:
        _mju_warning_s(
            "forearm-sim: the force actuator of the Hill muscle of actuator %s must have "
            "gear 1 (the force is the muscle's, in N, along its tendon)",
            name,
        )
    else:
        _mju_warning_s(
            "forearm-sim: no memory for the Hill muscle of actuator %s",
            name,
        )


@njit(inline="always")
def warn(code, name):
    """What MuJoCo's mj_warning prints on a warning's first count, for a muscle's code
    (``name``: the address of the muscle's name, its force actuator's)."""
    if code == ACT_RK4:
        _mju_warning_s(
            "forearm-sim: the Hill muscle %s cannot be integrated with RK4 and "
            "exerts no force; use implicitfast, implicit or Euler",
            name,
        )
    elif code == ACT_BAD_TIMESTEP:
        _mju_warning_s(
            "forearm-sim: the Hill muscle %s needs a timestep > 0 and at most 0.016 s "
            "(16 ms) and exerts no force",
            name,
        )
    elif code == ACT_BAD_STIMULATION:
        _mju_warning_s(
            "forearm-sim: NaN stimulation of the Hill muscle %s: no force this step",
            name,
        )
    elif code == ACT_NO_PARAMETERS:
        _mju_warning_s(
            "forearm-sim: the Hill muscle %s has no parameters yet and exerts no force: "
            "call forearm_sim.coupling.attach",
            name,
        )
    else:
        _mju_warning_s(
            "forearm-sim: the Hill muscle %s failed and exerts no force this step "
            "(forearm_sim.coupling.check names the cause)",
            name,
        )
