"""Muscle and activation parameters, with units and provenance.

Every number the muscle model uses lives in a frozen dataclass here (FPL, measured) or is
computed from them by :mod:`forearm_sim.muscle.scaling` (ECRB and any other muscle). Each field
has a :class:`Note` giving its unit, provenance (stated / derived / reconstructed /
estimated) and source. Values the thesis lost are computed or chosen in
:mod:`forearm_sim.muscle.reconstruction`, the single place for reconstructions.

SI units throughout: N, m, s, Pa, rad.

References:
    Riek, S. (1996). A Model of Selected Human Forearm Muscles: Estimation, Scaling and
    Application. PhD thesis, Simon Fraser University. Chapter 2 (FPL), chapter 3 (ECRB).
    Pandy, M. G., Anderson, F. C. & Hull, D. G. (1992). A parameter optimization approach
    for the optimal control of large-scale musculoskeletal systems. J. Biomech. Eng. 114.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping

import numpy as np

from forearm_sim import thesis
from forearm_sim.muscle import reconstruction


class Provenance(str, enum.Enum):
    """Where a parameter value comes from."""

    STATED = "stated"
    DERIVED = "derived"
    RECONSTRUCTED = "reconstructed"
    ESTIMATED = "estimated"
    """Fitted to a subject's own measurements (muscle files: :mod:`forearm_sim.io.muscle_file`)."""


class ForceLengthAxis(enum.IntEnum):
    """Which length the CC force-length relation is read at. Values are kernel codes.

    The CC length always carries the dynamics (its velocity enters F-V, the SEC stretches
    follow from the force balance); this only chooses the argument of FL.
    """

    CC = 0
    """FL(L_cc / Lo): the modern reading (e.g. Zajac 1989); kept for comparison."""
    KINEMATIC = 1
    """FL(L_k / Lo) with L_k = fl_reference_length * Lo + (L_mtu - L_mtu,ref): the muscle
    length the thesis measured F-L on (joint angle x moment arm, ch.2 §3.2), independent of
    the SEC stretch. The thesis's reading, and the only one that satisfies its stated hold
    activations (0.18 / 0.54 / 0.90 for 0.25 / 0.75 / 1.25 N m, ch.2 §2.3) together with
    the 1.01 Lo resting length; the default."""


class TendonModel(enum.IntEnum):
    """Tendon (SECt) force-length law. Values are the codes the compiled kernel reads."""

    LINE = 0
    """Straight-line stress-strain fit of the thesis (fig. 2.5): the thesis's default."""
    CURVE = 1
    """Rack & Ross (1984) stiffness law integrated over force (fig. 2.4)."""


@dataclasses.dataclass(frozen=True)
class Note:
    """Unit, provenance and source of one parameter value."""

    unit: str
    provenance: Provenance
    source: str


def _check_positive(name: str, value: float) -> None:
    if not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
        raise ValueError(f"parameter {name} must be a finite number, got {value!r}")
    if value <= 0:
        raise ValueError(f"parameter {name} must be > 0, got {value!r}")


@dataclasses.dataclass(frozen=True)
class ActivationParameters:
    """First-order activation dynamics of Pandy et al. (1992).

    da/dt = (u - a) * (u / tau_rise + (1 - u) / tau_fall), with u delayed by a fixed
    electromechanical delay.

    Attributes:
        tau_rise: Activation time constant, s.
        tau_fall: Deactivation time constant, s.
        delay: Electromechanical delay applied to the stimulation, s (>= 0).
        name: Preset name.
    """

    tau_rise: float
    tau_fall: float
    delay: float
    name: str = "custom"

    def __post_init__(self):
        _check_positive("tau_rise", self.tau_rise)
        _check_positive("tau_fall", self.tau_fall)
        if not math.isfinite(self.delay) or self.delay < 0:
            raise ValueError(f"parameter delay must be a finite number >= 0, got {self.delay!r}")


class ActivationPreset(str, enum.Enum):
    """The two activation parameter sets stated in the thesis."""

    METHODS = "methods"
    """Chapter 3 §2.2 methods text: 45 ms rise, 90 ms fall, 50 ms delay."""
    ISOMETRIC = "isometric"
    """Chapter 3 §3.3 isometric evaluation: 30 ms rise, 180 ms fall (delay not restated;
    the methods' 50 ms is kept)."""


def activation_preset(preset: ActivationPreset | str) -> ActivationParameters:
    """Returns the named activation preset (``"methods"`` or ``"isometric"``)."""
    try:
        preset = ActivationPreset(preset)
    except ValueError:
        names = ", ".join(p.value for p in ActivationPreset)
        raise ValueError(f"unknown activation preset {preset!r}; choose one of {names}") from None
    if preset is ActivationPreset.METHODS:
        return ActivationParameters(
            thesis.METHODS_TAU_RISE, thesis.METHODS_TAU_FALL, thesis.METHODS_DELAY, name="methods"
        )
    return ActivationParameters(
        thesis.ISOMETRIC_TAU_RISE,
        thesis.ISOMETRIC_TAU_FALL,
        thesis.METHODS_DELAY,
        name="isometric",
    )


ACTIVATION_NOTES: Mapping[str, Note] = {
    "tau_rise": Note("s", Provenance.STATED, "ch.3 §2.2 (45 ms) / §3.3 (30 ms)"),
    "tau_fall": Note("s", Provenance.STATED, "ch.3 §2.2 (90 ms) / §3.3 (180 ms)"),
    "delay": Note("s", Provenance.STATED, "ch.3 §2.2: fixed delay 50 ms (not restated in §3.3)"),
}


@dataclasses.dataclass(frozen=True)
class MuscleParameters:
    """Parameters of the three-element Hill musculotendon (CC - SECf - SECt in series).

    Build one with :func:`fpl` or :func:`forearm_sim.muscle.scaling.scale_muscle`; ``notes`` maps
    every numeric field to its :class:`Note`.

    Attributes:
        name: Short muscle name, e.g. ``"fpl"``.
        max_isometric_force: Po, N.
        optimal_fiber_length: Lo, CC length at which F-L peaks, m.
        pcsa: Physiological cross-sectional area, m^2.
        specific_tension: Po / PCSA, Pa.
        pennation_angle: Fibre pennation, rad (morphometry only; the lumped model ignores it).
        hill_a: Hill's constant a, N.
        hill_b: Hill's constant b, m/s.
        eccentric_saturation: Ps / Po, the eccentric force plateau ratio (dimensionless).
        secf_stiffness_passive: SECf stiffness at activation 0, N/m.
        secf_stiffness_gain: SECf stiffness added at activation 1, N/m
            (k_f(act) = passive + gain * act**secf_activation_exponent).
        secf_activation_exponent: Exponent of activation in the SECf law.
        tendon_slack_length: SECt length at which tendon force becomes zero, m.
        tendon_csa: Tendon cross-sectional area, m^2.
        tendon_line_modulus: Slope of the straight-line stress-strain fit, Pa.
        tendon_model: Which tendon law the muscle uses.
        fl_width_short: Width of the ascending (L < Lo) limb of the F-L Gaussian, in Lo.
        fl_width_long: Width of the descending (L > Lo) limb of the F-L Gaussian, in Lo.
        force_length_axis: Which length F-L is read at (:class:`ForceLengthAxis`).
        fl_reference_length: With the kinematic axis, L_k / Lo at the reference posture
            (the musculotendon length
            :func:`forearm_sim.muscle.musculotendon.reference_mtu_length`),
            dimensionless: 1.01, the thesis's resting length (ch.2 §3.2).
        mtu_reference_length: Musculotendon length at the reference posture, m — geometry,
            not muscle. ``None`` (the built-in muscles): anchored, i.e. the length at which
            the CC is at Lo carrying Po. :func:`forearm_sim.muscle.variation.with_changes` fixes it
            at the original muscle's value, so a changed muscle sits in the same body.
        notes: Unit, provenance and source of each numeric field.
    """

    name: str
    max_isometric_force: float
    optimal_fiber_length: float
    pcsa: float
    specific_tension: float
    pennation_angle: float
    hill_a: float
    hill_b: float
    eccentric_saturation: float
    secf_stiffness_passive: float
    secf_stiffness_gain: float
    secf_activation_exponent: float
    tendon_slack_length: float
    tendon_csa: float
    tendon_line_modulus: float
    tendon_model: TendonModel
    fl_width_short: float
    fl_width_long: float
    force_length_axis: ForceLengthAxis = ForceLengthAxis.KINEMATIC
    fl_reference_length: float = thesis.FPL_RESTING_LENGTH_RATIO
    mtu_reference_length: float | None = None
    notes: Mapping[str, Note] = dataclasses.field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        for field in dataclasses.fields(self):
            if field.name in (
                "name",
                "notes",
                "tendon_model",
                "force_length_axis",
                "pennation_angle",
            ):
                continue
            if field.name == "mtu_reference_length" and self.mtu_reference_length is None:
                continue
            _check_positive(field.name, getattr(self, field.name))
        if not math.isfinite(self.pennation_angle) or not 0 <= self.pennation_angle < math.pi / 2:
            raise ValueError(
                f"parameter pennation_angle must be in [0, pi/2) rad, got {self.pennation_angle!r}"
            )
        if self.eccentric_saturation <= 1:
            raise ValueError(
                "parameter eccentric_saturation (Ps/Po) must be > 1, "
                f"got {self.eccentric_saturation!r}"
            )
        object.__setattr__(self, "tendon_model", TendonModel(self.tendon_model))
        object.__setattr__(self, "force_length_axis", ForceLengthAxis(self.force_length_axis))

    # Derived quantities (one formula each).
    @property
    def max_shortening_velocity(self) -> float:
        """Vmax = b * Po / a at full activation and Lo, m/s."""
        return self.hill_b * self.max_isometric_force / self.hill_a

    @property
    def secf_stiffness_max(self) -> float:
        """SECf stiffness at activation 1, N/m."""
        return self.secf_stiffness_passive + self.secf_stiffness_gain

    @property
    def tendon_stiffness_line(self) -> float:
        """Tendon stiffness of the line model, N/m (E * A / L_slack)."""
        return self.tendon_line_modulus * self.tendon_csa / self.tendon_slack_length

    def replace(self, **changes) -> MuscleParameters:
        """Returns a copy with fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def info(self) -> dict[str, dict]:
        """Every parameter as ``{name: {value, unit, provenance, source}}`` (SI units)."""
        out = {}
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        values.update(
            max_shortening_velocity=self.max_shortening_velocity,
            secf_stiffness_max=self.secf_stiffness_max,
        )
        for name, value in values.items():
            if name in ("name", "notes"):
                continue
            note = self.notes.get(name)
            if name == "tendon_model":
                value = TendonModel(value).name.lower()
            if name == "force_length_axis":
                value = ForceLengthAxis(value).name.lower()
            if name == "mtu_reference_length" and value is None:
                # Anchored: the length is computed (the note says how); show it.
                from forearm_sim.muscle.musculotendon import reference_mtu_length

                value = reference_mtu_length(self)
            out[name] = {
                "value": value if isinstance(value, str) else float(value),
                "unit": note.unit if note else "",
                "provenance": note.provenance.value if note else Provenance.DERIVED.value,
                "source": note.source if note else "",
            }
        return out


# FPL: measured in chapter 2 of the thesis. -------------------------------------------------


def fpl(
    *,
    tendon_model: TendonModel = TendonModel.LINE,
    force_length_axis: ForceLengthAxis = ForceLengthAxis.KINEMATIC,
) -> MuscleParameters:
    """Flexor pollicis longus as measured in chapter 2 of the thesis.

    Args:
        tendon_model: Tendon law; the thesis used the straight-line fit (default).
        force_length_axis: Where F-L is read; the thesis's kinematic length (default) or
            the CC length, each with its own reconstructed F-L widths.

    Returns:
        The FPL parameters with their notes.
    """
    po = thesis.FPL_MAX_ISOMETRIC_FORCE
    axis = ForceLengthAxis(force_length_axis)
    widths = reconstruction.force_length_widths(axis.name.lower())
    widths_source = f"reconstruction.force_length_widths({axis.name.lower()!r})"
    notes = {
        "max_isometric_force": Note("N", Provenance.STATED, "ch.2 §3.1: 1.39 N m / 8.6 mm"),
        "optimal_fiber_length": Note(
            "m", Provenance.DERIVED, "ECRB Lo 78.6 mm / fibre-length ratio 2.91 (ch.3 §3.2)"
        ),
        "pcsa": Note("m^2", Provenance.DERIVED, "Po / specific tension = 161.3 N / 51.4 N/cm^2"),
        "specific_tension": Note("Pa", Provenance.STATED, "ch.2 §3.1: 51.4 N/cm^2"),
        "pennation_angle": Note("rad", Provenance.STATED, "ch.2 table 2.1: 7 deg (Lieber 1992)"),
        "hill_a": Note("N", Provenance.STATED, "ch.2 §3.3: a = 140.0 N"),
        "hill_b": Note("m/s", Provenance.STATED, "ch.2 §3.3: b = 0.30 m/s"),
        "max_shortening_velocity": Note("m/s", Provenance.DERIVED, "b * Po / a"),
        "eccentric_saturation": Note("1", Provenance.STATED, "ch.2 §3.3: Ps = 1.72 Po"),
        "secf_stiffness_passive": Note(
            "N/m", Provenance.STATED, "ch.2 §3.5: 17.32 Po/m = 2.79 N/mm (fig. 2.9)"
        ),
        "secf_stiffness_gain": Note("N/m", Provenance.STATED, "ch.2 §3.5: 157.82 Po/m (fig. 2.9)"),
        "secf_stiffness_max": Note(
            "N/m", Provenance.DERIVED, "(17.32 + 157.82) * Po = 28.2 N/mm at activation 1"
        ),
        "secf_activation_exponent": Note("1", Provenance.STATED, "ch.2 §3.5: act^0.399"),
        "tendon_slack_length": Note("m", Provenance.STATED, "ch.2 MRI tendon length 131.7 mm"),
        "tendon_csa": Note("m^2", Provenance.STATED, "ch.2 MRI tendon CSA 8.42 mm^2"),
        "tendon_line_modulus": Note(
            "Pa",
            Provenance.RECONSTRUCTED,
            "slope of the line fitted to the integrated Rack & Ross curve, 30 N..Po "
            "(reconstruction.tendon_line_fit)",
        ),
        "tendon_model": Note("", Provenance.STATED, "ch.2 §3.4: line fit used by the model"),
        "fl_width_short": Note("1", Provenance.RECONSTRUCTED, widths_source),
        "fl_width_long": Note("1", Provenance.RECONSTRUCTED, widths_source),
        "force_length_axis": Note(
            "",
            Provenance.STATED if axis is ForceLengthAxis.KINEMATIC else Provenance.RECONSTRUCTED,
            "ch.2 §2.2-2.3, §3.2: F-L measured on the joint-angle muscle length; holds of "
            "0.25/0.75/1.25 N m = activation 0.18/0.54/0.90"
            if axis is ForceLengthAxis.KINEMATIC
            else "modern reading (CC length); contradicts the stated hold activations",
        ),
        "fl_reference_length": Note(
            "1", Provenance.STATED, "ch.2 §3.2: resting length 1.01 Lo at 0.52 rad (kinematic axis)"
        ),
        "mtu_reference_length": Note(
            "m",
            Provenance.DERIVED,
            "anchored: the length at 0.52 rad where the CC is at Lo carrying Po "
            "(musculotendon.reference_mtu_length)",
        ),
    }
    return MuscleParameters(
        name="fpl",
        max_isometric_force=po,
        optimal_fiber_length=reconstruction.FPL_OPTIMAL_FIBER_LENGTH,
        pcsa=po / thesis.FPL_SPECIFIC_TENSION,
        specific_tension=thesis.FPL_SPECIFIC_TENSION,
        pennation_angle=thesis.FPL_PENNATION,
        hill_a=thesis.FPL_HILL_A,
        hill_b=thesis.FPL_HILL_B,
        eccentric_saturation=thesis.ECCENTRIC_SATURATION,
        secf_stiffness_passive=thesis.SECF_PASSIVE_PER_PO * po,
        secf_stiffness_gain=thesis.SECF_GAIN_PER_PO * po,
        secf_activation_exponent=thesis.SECF_ACTIVATION_EXPONENT,
        tendon_slack_length=thesis.FPL_TENDON_LENGTH,
        tendon_csa=thesis.FPL_TENDON_CSA,
        tendon_line_modulus=reconstruction.tendon_line_fit().modulus,
        tendon_model=tendon_model,
        fl_width_short=widths[0],
        fl_width_long=widths[1],
        force_length_axis=axis,
        notes=notes,
    )
