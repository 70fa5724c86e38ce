"""The Python view of a model's Hill muscles: each muscle's parts found by name
(:class:`HillActuator`), kept per model by weak reference; stepping never needs it."""

from __future__ import annotations

import ctypes
import dataclasses
import weakref

import mujoco
import numpy as np

from forearm_sim.coupling.instance import B_STATUS
from forearm_sim.coupling.layout import (
    _CODE_TEXT,
    ACT_BAD_LAYOUT,
    H_NPARAMS,
    H_PARAMS,
    H_TAG,
    NUMERIC_PREFIX,
    NUMERIC_SIZE,
    decode,
    tag,
)
from forearm_sim.coupling.plugin import _POOL, PLUGIN_NAME, POOL_SIZE
from forearm_sim.errors import MuscleStateError
from forearm_sim.muscle.musculotendon import N_PARAMS, MuscleState, Musculotendon, force_kernel


@dataclasses.dataclass
class HillActuator:
    """One Hill muscle of a compiled model, its parts found by name.

    Attributes:
        name: Muscle name (its force actuator's; ``<name>_activation`` is the plugin
            instance, ``<name>_stimulation`` and ``<name>_cc_length`` the other parts).
        muscle: The musculotendon, if it was attached in this process (else None: the
            model came from elsewhere; its packed parameters are in ``packed``).
        tendon_id: Id of the tendon the muscle acts on.
        force_id, stimulation_id: Ids of the force actuator and of the stimulation actuator
            (whose ctrl is the neural stimulation u; the state lives in the rate actuators).
        rate_ids: Ids of the activation and CC-length actuators.
        act_adr: Addresses of activation and CC length in ``act``.
        length_offset: Muscle length minus MuJoCo tendon length, m.
        packed: Packed parameters, shape (N_PARAMS,).
        stimulation_ctrl: Index of the stimulation in ``ctrl`` (``actuator_ctrladr``: an
            actuator with several controls before it moves it off the actuator's id).
        force_out: Index of the force in ``actuator_force`` (``actuator_outadr``).
        instance: The plugin instance (``mjData.plugin_data[instance]`` is its block).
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
    stimulation_ctrl: int = -1
    force_out: int = -1
    instance: int = -1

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

    def code_address(self, data: mujoco.MjData, model: mujoco.MjModel | None = None) -> int:
        """Address of the ACT_* code the last forward left in this data (a float64 in the
        instance's block: the plugin writes nothing outside it, its rates and force).

        A data unpickled by MuJoCo's bindings holds the pickled data's ``plugin_data``
        until a callback finds its own block; with ``model`` given, a forward (which
        changes no state) finds it here.

        Raises:
            MuscleStateError: the data has no block for the muscle.
        """
        block = _block_address(data, self.instance)
        if block == 0 and model is not None:
            mujoco.mj_forward(model, data)
            block = _block_address(data, self.instance)
        if block == 0:
            raise MuscleStateError(
                f"muscle {self.name} has no plugin block in this data (an unpickled data "
                "before its first forward: call mujoco.mj_forward)"
            )
        return block + 8 * B_STATUS

    def code(self, data: mujoco.MjData, model: mujoco.MjModel | None = None) -> int:
        """The ACT_* code of the last forward (ACT_OK: it stepped)."""
        return int(ctypes.c_double.from_address(self.code_address(data, model)).value)


def _block_address(data: mujoco.MjData, instance: int) -> int:
    """The address of the block of plugin instance ``instance`` in ``data``, 0 if the
    data's plugin_data does not name one of its own in the pool."""
    value = int(data.plugin_data[instance])
    k = value & 0xFFFFFFFF
    if value >> 32 != _POOL[0] or not 1 <= k < POOL_SIZE or _POOL[2 * k] != data._address:
        return 0
    return int(_POOL[2 * k + 1])


_KNOWN_MUSCLES: dict[bytes, Musculotendon] = {}  # packed bytes -> the attached muscle


def _actuator(model, muscle, name, *, dyntype=None, biastype=None):
    try:
        i = model.actuator(name).id
    except KeyError:
        raise ValueError(f"muscle {muscle}: model has no actuator {name!r}") from None
    if dyntype is not None and model.actuator_dyntype[i] != dyntype:
        raise ValueError(f"muscle {muscle}: actuator {name!r} must have dyntype {dyntype.name}")
    if biastype is not None and model.actuator_biastype[i] != biastype:
        raise ValueError(f"muscle {muscle}: actuator {name!r} must have biastype {biastype.name}")
    return i


def numeric_name(model: mujoco.MjModel, name: str) -> tuple[str, str]:
    """(the numeric's name, the muscle's name without a prefix) for muscle ``name``:
    ``forearm_sim:<name>``, or with a prefix P that an attach gave every element
    (muscle ``P<rest>``), ``P forearm_sim:<rest>``.

    Raises:
        ValueError: the model has no such numeric (named).
    """
    for k in range(len(name) + 1):
        key = name[:k] + NUMERIC_PREFIX + name[k:]
        try:
            model.numeric(key)
        except KeyError:
            continue
        return key, name[k:]
    raise ValueError(
        f"muscle {name}: model has no custom numeric {NUMERIC_PREFIX + name!r} (its "
        "parameters): build it with coupling.add_muscle or regenerate the model "
        "(scripts/generate_models.py)"
    )


def _numeric(model, name, check=True):
    key, bare = numeric_name(model, name)
    nid = model.numeric(key).id
    size = int(model.numeric_size[nid])
    if size != NUMERIC_SIZE:
        raise ValueError(
            f"muscle {name}: custom numeric {key!r} has size {size}, expected {NUMERIC_SIZE} "
            f"({N_PARAMS} parameters in this forearm-sim, header and length offset): "
            "regenerate the model"
        )
    adr = int(model.numeric_adr[nid])
    header = model.numeric_data[adr : adr + H_PARAMS]
    if (
        check
        and header[H_NPARAMS] != 0.0
        and (header[H_NPARAMS] != N_PARAMS or header[H_TAG] != tag(bare))
    ):
        raise MuscleStateError(f"muscle {name} {_CODE_TEXT[ACT_BAD_LAYOUT]}")
    return nid, adr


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
    def of(cls, model, name, *, check_parameters=True):
        nid, adr = _numeric(model, name, check_parameters)
        user_dyn, none = mujoco.mjtDyn.mjDYN_USER, mujoco.mjtBias.mjBIAS_NONE
        activation = _actuator(model, name, f"{name}_activation")
        if model.actuator_trntype[activation] != mujoco.mjtTrn.mjTRN_TENDON:
            raise ValueError(f"muscle {name}: actuator {name}_activation must act on a tendon")
        layout = cls(
            name=name,
            numeric_id=nid,
            numeric_adr=adr,
            tendon_id=int(model.actuator_trnid[activation, 0]),
            force_id=_actuator(model, name, name, dyntype=user_dyn, biastype=none),
            stimulation_id=_actuator(model, name, f"{name}_stimulation"),
            activation_id=activation,
            cc_id=_actuator(model, name, f"{name}_cc_length", dyntype=user_dyn),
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
        if model.actuator_gaintype[layout.force_id] != mujoco.mjtGain.mjGAIN_AFFINE:
            raise ValueError(f"actuator {name!r} must have gaintype affine (gainprm 0 0 1)")
        if not model.actuator_actearly[layout.force_id]:
            raise ValueError(
                f'actuator {name!r} must have actearly="true" (its next act carries the '
                "muscle's stiffness to implicitfast): regenerate the model"
            )
        for i in (layout.force_id, layout.cc_id):
            if model.actuator_trnid[i, 0] != layout.tendon_id:
                raise ValueError(
                    f"actuator {model.actuator(i).name!r} must act on the tendon of "
                    f"{name}_activation ({model.tendon(layout.tendon_id).name!r})"
                )
        return layout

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
            stimulation_ctrl=int(model.actuator_ctrladr[self.stimulation_id]),
            force_out=int(model.actuator_outadr[self.force_id]),
            instance=int(model.actuator_plugin[self.activation_id]),
        )


ACTIVATION_SUFFIX, DELAY_SUFFIX = "_activation", "_delay"


def _plugin_actuators(model) -> list[int]:
    return [int(i) for i in np.flatnonzero(model.actuator_plugin >= 0)]


def muscle_names(model: mujoco.MjModel) -> list[str]:
    """Names of the muscles a model carries: its plugin actuators named
    ``<muscle>_activation``, in actuator order."""
    names = (model.actuator(i).name for i in _plugin_actuators(model))
    return [n[: -len(ACTIVATION_SUFFIX)] for n in names if n.endswith(ACTIVATION_SUFFIX)]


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
            muscles.append(_Layout.of(model, name).actuator(model))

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
            ours = np.array(
                [
                    i
                    for i in _plugin_actuators(model)
                    if model.actuator(i).name.endswith((ACTIVATION_SUFFIX, DELAY_SUFFIX))
                ],
                dtype=np.int64,
            )
            tables["instances"] = (ours, model.actuator_plugin[ours].copy())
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


def detach(model: mujoco.MjModel) -> None:
    """Forgets the Python view of a model's muscles (the model keeps its muscles)."""
    _REGISTRY.forget(model)


def muscles_of(model: mujoco.MjModel) -> list[HillActuator]:
    """The muscles a model carries (empty if none).

    Raises:
        ValueError, MuscleStateError: a muscle's parts are missing, of the wrong kind, or
            its numeric holds another muscle's parameters (the message names it).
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
