"""The Python view of a model's Hill muscles: each muscle's parts found by name
(:class:`HillActuator`), kept per model by weak reference; stepping never needs it."""

from __future__ import annotations

import dataclasses
import weakref

import mujoco
import numpy as np

from forearm_sim.coupling.layout import (
    _CODE_TEXT,
    ACT_BAD_LAYOUT,
    H_PARAMS,
    MARK,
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
    ROLE_ACTIVATION,
    ROLE_CC,
    ROLE_FORCE,
    decode,
    tag,
)
from forearm_sim.coupling.plugin import PLUGIN_NAME
from forearm_sim.errors import MuscleStateError
from forearm_sim.muscle.musculotendon import N_PARAMS, MuscleState, Musculotendon, force_kernel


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
