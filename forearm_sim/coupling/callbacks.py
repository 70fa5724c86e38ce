"""The coupling's names before its split into modules (issue 30), kept for the code and the
scripts that import them from here: :mod:`~forearm_sim.coupling.plugin` (the plugin's entry
points and registration), :mod:`~forearm_sim.coupling.instance` (an instance's memory, its
parts found by name, the muscle step), :mod:`~forearm_sim.coupling.messages` (the
plugin's warnings), :mod:`~forearm_sim.coupling.native` (struct layouts),
:mod:`~forearm_sim.coupling.layout` (how a model stores a muscle),
:mod:`~forearm_sim.coupling.muscles` (the Python view of a model's muscles),
:mod:`~forearm_sim.coupling.editing` (model and spec editing),
:mod:`~forearm_sim.coupling.checks` and :mod:`~forearm_sim.coupling.readings`.
"""

# ruff: noqa: F401

from forearm_sim.coupling.checks import (
    STEP_CODE,
    STEP_OK,
    STEP_PLUGIN,
    STEP_RESET,
    STEP_TIMESTEP,
    STEP_WARNING,
    StepGuard,
    check,
    check_codes,
    check_plugin,
    plugin_problem,
    step_status,
    timestep_problem,
)
from forearm_sim.coupling.editing import (
    add_muscle,
    attach,
    attach_spec,
    length_offset,
    make_plugin_instance,
    muscle_numeric,
    reference_path_length,
    remove_muscle,
)
from forearm_sim.coupling.instance import (
    MAX_TIMESTEP,
    hill_rate,
)
from forearm_sim.coupling.layout import (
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
    NUMERIC_PREFIX,
    NUMERIC_SIZE,
    P_CC,
    P_FORCE,
    P_MARK,
    P_NUMERIC,
    P_ROLE,
    P_STIM,
    P_TAG,
    RK4_MESSAGE,
    ROLE_ACTIVATION,
    ROLE_CC,
    ROLE_DELAY,
    ROLE_FORCE,
    STIMULATION_MESSAGE,
    decode,
    encode,
    tag,
)
from forearm_sim.coupling.muscles import (
    _REGISTRY,
    HillActuator,
    detach,
    model_name,
    muscle,
    muscle_names,
    muscles_of,
    numeric_name,
)
from forearm_sim.coupling.native import (
    _LIBRARY,
)
from forearm_sim.coupling.plugin import (
    MISSING_PLUGIN_HINT,
    PLUGIN_NAME,
    PLUGIN_SLOT,
    explain_missing_plugin,
    register,
)
from forearm_sim.coupling.readings import (
    TIME_OFFSET,
    WARNING_OFFSET,
    MuscleReading,
    Reader,
    activations,
    exchange,
    initialize,
    joint_torques,
    read,
    read_series,
    readings,
)
