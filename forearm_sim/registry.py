"""The muscle registry: every muscle forearm-sim models is one :class:`MuscleEntry` here.

An entry says what the muscle is (name, full name, the model and joints it spans), how
its parameters are built (FPL measured, ch. 2; every other muscle scaled from FPL by
:func:`forearm_sim.muscle.scaling.scale_muscle`, ch.3 §2.4), its path (centroid file and
one capstan per joint, :mod:`forearm_sim.geometry.paths`), its reference posture (where
its musculotendon length is the anchored ``reference_mtu_length()``) and the activation
preset its model carries. Everything else is derived from the registry: the CLI's
``--muscle`` choices and ``info``, the rigs (:class:`forearm_sim.coupling.simulation.Rig`),
the MJCF (:mod:`forearm_sim.geometry.modelgen`), the dm-control tasks, the backhand
replay's columns and the figures. Signs (which way a muscle turns a joint) come from the
model's tendon Jacobian, never from a name.

Adding a muscle is an entry (here, or :func:`register` at run time) plus its centroid
file, then ``python scripts/generate_models.py`` to rebuild the models.

Example:
    >>> from forearm_sim import registry
    >>> registry.names("wrist")
    ('ecrb', 'ecrl', 'ecu', 'fcr', 'fcu')
    >>> registry.muscle("ecrb").moment_arm("flexion")
    0.015
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import math
import typing
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Literal

from forearm_sim import thesis
from forearm_sim.geometry.paths import Capstan
from forearm_sim.muscle import prime_movers, reconstruction
from forearm_sim.muscle.parameters import ActivationPreset, MuscleParameters, fpl

if typing.TYPE_CHECKING:
    from forearm_sim.muscle.musculotendon import Musculotendon

ModelName = Literal["thumb", "wrist"]


class Model(str, enum.Enum):
    """The shipped MuJoCo models (``models/<file>``)."""

    THUMB = "thumb"
    WRIST = "wrist"

    @property
    def file(self) -> str:
        return {"thumb": "thumb_ip.xml", "wrist": "wrist.xml"}[self.value]

    @property
    def joints(self) -> tuple[str, ...]:
        """The model's hinges from proximal to distal."""
        return {"thumb": ("ip",), "wrist": ("deviation", "flexion")}[self.value]


@dataclasses.dataclass(frozen=True)
class MuscleEntry:
    """One muscle: what it is, how it is built and where it runs.

    Attributes:
        name: Short name, lower case: the tendon's, actuators' and columns' prefix.
        full_name: Anatomical name.
        model: The model the muscle belongs to.
        joint: The joint whose torque the single-joint experiments report (isometric
            hold, stretch): the muscle's main action.
        parameters: Builds the muscle's parameters (no arguments).
        rule: How the parameters are built, for ``info`` and the docs.
        centroids: Centroid file (:mod:`forearm_sim.geometry.centroids`): a file name in
            ``forearm_sim/data`` or a path.
        capstans: Joint name -> capstan the tendon wraps over, in path order (proximal
            first); its radius is the moment arm about that joint, m.
        moment_arm_labels: Joint name -> word in the model's named ``<numeric>`` of the
            moment arm (``<name>_<label>_moment_arm``; default the joint name).
        insertion: Insertion site on the most distal body, m (model frame of that body),
            or None (the path ends at the last capstan's anchor).
        reference_posture: Joint name -> angle, rad, at which the musculotendon has its
            reference length; joints not named are at 0.
        activation: Activation preset the shipped model and the tasks use.
        tendon_width: Drawn tendon radius in the model, m.
        rgba: Tendon colour in the model.
        stimulation_reference: Measured values the stimulation experiment reports beside
            the model's (summary key -> value).
    """

    name: str
    full_name: str
    model: Model
    joint: str
    parameters: Callable[[], MuscleParameters]
    rule: str
    centroids: str | Path
    capstans: Mapping[str, Capstan]
    reference_posture: Mapping[str, float]
    activation: ActivationPreset
    moment_arm_labels: Mapping[str, str] = dataclasses.field(default_factory=dict)
    insertion: tuple[float, float, float] | None = None
    tendon_width: float = 0.0015
    rgba: str = "0.9 0.3 0.3 1"
    stimulation_reference: Mapping[str, float] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        if not self.name.isidentifier() or self.name != self.name.lower():
            raise ValueError(f"muscle name must be a lower-case identifier, got {self.name!r}")
        joints = Model(self.model).joints
        for joint in (self.joint, *self.capstans, *self.reference_posture):
            if joint not in joints:
                raise ValueError(
                    f"muscle {self.name!r}: joint {joint!r} is not in the {Model(self.model).value}"
                    f" model (joints: {', '.join(joints)})"
                )
        if self.joint not in self.capstans:
            raise ValueError(f"muscle {self.name!r}: its joint {self.joint!r} has no capstan")
        for joint, angle in self.reference_posture.items():
            if not math.isfinite(angle):
                raise ValueError(f"muscle {self.name!r}: reference angle of {joint!r} is {angle!r}")

    def moment_arm(self, joint: str | None = None) -> float:
        """The path's moment arm about ``joint`` (default :attr:`joint`), m, > 0: the
        capstan radius. Its sign (whether the joint's positive turn lengthens the muscle)
        is the model's, read from the tendon Jacobian."""
        joint = joint or self.joint
        try:
            return self.capstans[joint].radius
        except KeyError:
            raise ValueError(f"muscle {self.name!r} does not span joint {joint!r}") from None

    def reference_angle(self, joint: str | None = None) -> float:
        """Reference angle of ``joint`` (default :attr:`joint`), rad."""
        return float(self.reference_posture.get(joint or self.joint, 0.0))

    def musculotendon(
        self,
        activation: ActivationPreset | str | None = None,
        *,
        changes: Mapping[str, float] | None = None,
        params: MuscleParameters | None = None,
    ) -> Musculotendon:
        """The muscle with an activation preset (default :attr:`activation`), its
        parameters ``params`` in place of :attr:`parameters` (e.g. a subject's, from a
        muscle file: :mod:`forearm_sim.io.muscle_file`) and parameter ``changes`` on top
        (:func:`forearm_sim.muscle.variation.with_changes`).

        ``params`` keep this muscle's geometry: their ``mtu_reference_length`` is set to
        :attr:`parameters`' own ``reference_mtu_length()``, whatever ``params`` say. The
        body does not change with the muscle in it — the path and reference posture are
        this entry's, so the musculotendon length there is too (as ``with_changes`` fixes
        it), and a stronger or longer-tendoned muscle moves its CC within the same path.

        Raises:
            ValueError: ``params`` are another muscle's (``params.name`` is not :attr:`name`).
        """
        # Here, not at the top: the registry (and so the CLI's parser) imports no numba.
        from forearm_sim.muscle.musculotendon import Musculotendon, reference_mtu_length

        if params is None:
            params = self.parameters()
        elif params.name != self.name:
            raise ValueError(f"muscle {self.name!r} cannot take the parameters of {params.name!r}")
        else:
            reference = reference_mtu_length(self.parameters())
            params = params.replace(mtu_reference_length=reference)
        muscle = Musculotendon(params, activation or self.activation)
        if changes:
            from forearm_sim.muscle.variation import with_changes

            muscle = with_changes(muscle, changes)
        return muscle

    def centroid_path(self) -> Path:
        """The centroid file's path."""
        if isinstance(self.centroids, Path) or "/" in str(self.centroids):
            return Path(self.centroids)
        from importlib import resources

        return Path(str(resources.files("forearm_sim.data") / str(self.centroids)))


MUSCLES: dict[str, MuscleEntry] = {}


def register(entry: MuscleEntry) -> MuscleEntry:
    """Adds a muscle (after the others of its model). Raises ValueError on a taken name."""
    if entry.name in MUSCLES:
        raise ValueError(f"a muscle named {entry.name!r} is already registered")
    MUSCLES[entry.name] = entry
    return entry


@contextlib.contextmanager
def registered(entry: MuscleEntry) -> Iterator[MuscleEntry]:
    """Registers ``entry`` for the duration of a ``with`` block (tests, one-off studies)."""
    register(entry)
    try:
        yield entry
    finally:
        MUSCLES.pop(entry.name, None)


def muscle(name: str) -> MuscleEntry:
    """A registered muscle by name (case-insensitive).

    Raises:
        ValueError: No such muscle (the message lists the registered ones).
    """
    try:
        return MUSCLES[str(name).lower()]
    except KeyError:
        raise ValueError(f"unknown muscle {name!r}; choose one of {', '.join(MUSCLES)}") from None


def names(model: Model | ModelName | None = None) -> tuple[str, ...]:
    """Registered muscle names (of one model), in registration order."""
    if model is None:
        return tuple(MUSCLES)
    model = Model(model)
    return tuple(n for n, e in MUSCLES.items() if e.model is model)


def of_model(model: Model | ModelName) -> tuple[MuscleEntry, ...]:
    """The entries of one model, in path-generation order."""
    return tuple(MUSCLES[n] for n in names(model))


def parameters(name: str) -> MuscleParameters:
    """A registered muscle's parameters."""
    return muscle(name).parameters()


# --- The built-in muscles ----------------------------------------------------------------


def _ecrb() -> MuscleParameters:
    """ECRB scaled from FPL (:func:`forearm_sim.muscle.scaling.ecrb`), imported on use."""
    from forearm_sim.muscle.scaling import ecrb

    return ecrb()


register(
    MuscleEntry(
        name="fpl",
        full_name="flexor pollicis longus",
        model=Model.THUMB,
        joint="ip",
        parameters=fpl,
        rule="measured (ch. 2)",
        centroids="fpl_centroids.csv",
        capstans={
            "ip": Capstan(
                name="fpl_ip",
                radius=thesis.FPL_IP_MOMENT_ARM,
                e1=(1, 0, 0),
                e2=(0, 0, -1),
                axial=0.0,
                arc0=math.radians(130.0),
                approach=0.015,
            )
        },
        reference_posture={"ip": thesis.FPL_OPTIMAL_ANGLE},
        activation=ActivationPreset.METHODS,
        tendon_width=0.0012,
    )
)

# Deviation capstan on the forearm, in the plane 10 mm dorsal of the capitate; flexion
# capstan on the carpal body, in the plane 10 mm radial of it. ECRB runs radially (+y)
# and dorsally (+z); ulnar deviation (axis -z) and flexion (axis +y) both lengthen it.
register(
    MuscleEntry(
        name="ecrb",
        full_name="extensor carpi radialis brevis",
        model=Model.WRIST,
        joint="flexion",
        parameters=_ecrb,
        rule="scaled from FPL by PCSA and fibre length (scaling.scale_muscle, ch.3 §2.4)",
        centroids="ecrb_centroids.csv",
        capstans={
            "deviation": Capstan(
                name="ecrb_rud",
                radius=reconstruction.ECRB_RADIAL_MOMENT_ARM,
                e1=(1, 0, 0),
                e2=(0, 1, 0),
                axial=0.010,
                arc0=math.radians(80.0),
                approach=0.025,
            ),
            "flexion": Capstan(
                name="ecrb_fe",
                radius=reconstruction.ECRB_EXTENSION_MOMENT_ARM,
                e1=(1, 0, 0),
                e2=(0, 0, 1),
                axial=-0.010,
                arc0=math.radians(90.0),
                approach=0.005,
            ),
        },
        moment_arm_labels={"flexion": "extension", "deviation": "radial"},
        insertion=(0.035, 0.006, 0.010),  # base of the 3rd metacarpal, dorsal
        reference_posture={"flexion": 0.0, "deviation": 0.0},
        activation=ActivationPreset.ISOMETRIC,
        stimulation_reference={  # fig. 3.15, ch.3 §3.4
            "thesis_measured_torque_ratio_peak": 1.6,
            "thesis_measured_torque_ratio_end": 1.46,
        },
    )
)

# The other prime movers (issue 13): parameters scaled by the thesis's rule from the
# OpenSim wrist model's architecture (forearm_sim.muscle.prime_movers), constant moment
# arms at that model's neutral-wrist values (capstans, as the thesis did for ECRB). Each
# capstan pair puts the tendon on the muscle's side of the wrist: e2 of the deviation
# capstan radial (+y) or ulnar (-y), of the flexion capstan dorsal (+z) or palmar (-z);
# ``axial`` moves the tendon's plane to the muscle's other side (dorsal/palmar on the
# deviation capstan, radial/ulnar on the flexion capstan). Signs follow from the
# geometry: the flexors' flexion capstans and the ulnar deviators' deviation capstans
# turn with the joint's axis, so those angles shorten them.
_SIDES = {  # name: (deviation e2_y, deviation axial, flexion e2_z, flexion axial, insertion)
    "ecrl": (+1.0, 0.010, +1.0, -0.018, (0.035, 0.012, 0.010)),  # base of MC2, dorsal
    "ecu": (-1.0, -0.010, +1.0, 0.014, (0.030, -0.014, 0.008)),  # base of MC5, dorsal
    "fcr": (+1.0, -0.010, -1.0, 0.010, (0.035, 0.010, -0.010)),  # base of MC2, palmar
    "fcu": (-1.0, 0.010, -1.0, -0.012, (0.015, -0.012, -0.010)),  # pisiform, palmar
}
_COLOURS = {
    "ecrl": "0.9 0.55 0.2 1",
    "ecu": "0.8 0.3 0.7 1",
    "fcr": "0.25 0.5 0.9 1",
    "fcu": "0.2 0.7 0.45 1",
}

for _name in prime_movers.NAMES:
    _dev_y, _dev_axial, _fe_z, _fe_axial, _insertion = _SIDES[_name]
    _dl_dfe, _dl_ddev = prime_movers.moment_arms(_name)
    register(
        MuscleEntry(
            name=_name,
            full_name=prime_movers.source_table()[_name].full_name,
            model=Model.WRIST,
            joint="flexion",
            parameters=functools.partial(prime_movers.prime_mover, _name),
            rule=(
                "scaled from FPL by PCSA and fibre length (ch.3 §2.4), morphometry from "
                "the OpenSim wrist model as ratios to ECRB (muscle.prime_movers)"
            ),
            centroids=f"{_name}_centroids.csv",
            capstans={
                "deviation": Capstan(
                    name=f"{_name}_rud",
                    radius=abs(_dl_ddev),
                    e1=(1, 0, 0),
                    e2=(0, _dev_y, 0),
                    axial=_dev_axial,
                    arc0=math.radians(80.0),
                    approach=0.025,
                ),
                "flexion": Capstan(
                    name=f"{_name}_fe",
                    radius=abs(_dl_dfe),
                    e1=(1, 0, 0),
                    e2=(0, 0, _fe_z),
                    axial=_fe_axial,
                    arc0=math.radians(90.0),
                    approach=0.005,
                ),
            },
            insertion=_insertion,
            reference_posture={"flexion": 0.0, "deviation": 0.0},
            activation=ActivationPreset.ISOMETRIC,
            rgba=_COLOURS[_name],
        )
    )
