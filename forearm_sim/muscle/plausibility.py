"""Plausible ranges of a human forearm muscle's parameters, and the check against them.

A muscle file (a subject's estimate, a hand-edited copy) can hold any positive number;
a value in the wrong unit (kN for N, N/mm for N/m) or typed with a wrong exponent is still
positive, and the simulation then runs on it and writes a result that looks like one
(a "maximum force" of 0.19 N gave an isometric peak of 0.13 N). :func:`problems` lists
every value outside the ranges below, each naming the parameter, its value and the range
with units, so that a reader refuses the file (``--allow-implausible`` lets a deliberate
case through, :func:`forearm_sim.io.muscle_file.read_muscle_file`).

The ranges are wide: they hold every forearm muscle of the thesis and of the cadaver
and in vivo literature, for strong and weak adults, by a factor of about three or more.
A value outside is far more likely a unit or typing error than a person. Ratios are used
where a value scales with the muscle's size: Hill's a with Po, b and the SECf
stiffnesses with the fibre length (so a small muscle's values are not refused).

References:
    Riek S (1996) A model of selected human forearm muscles. PhD thesis, Simon Fraser
    University (FPL: Po 161.3 N, Lo 27 mm, a/Po 0.87, b 11 Lo/s, Ps/Po 1.72).
    Lieber RL, Jacobson MD, Fazeli BM, Abrams RA, Botte MJ (1992) Architecture of
    selected muscles of the arm and forearm. J Hand Surg 17A:787-798 (fibre lengths
    2-13 cm, pennation 0-20 deg).
    Holzbaur KRS, Murray WM, Delp SL (2005) A model of the upper extremity for
    simulating musculoskeletal surgery. Ann Biomed Eng 33:829-840 (forearm Po 60-480 N).
    Zajac FE (1989) Muscle and tendon: properties, models, scaling. Crit Rev Biomed Eng
    17:359-411 (a/Po 0.1-1, Vmax ~10 Lo/s, tendon stress at Po ~32 MPa).
    Maganaris CN, Paul JP (1999) In vivo human tendon mechanical properties. J Physiol
    521:307-313 (Young's modulus ~1.2 GPa, failure near 100 MPa).
"""

from __future__ import annotations

import dataclasses
import math

from forearm_sim.muscle.parameters import MuscleParameters


@dataclasses.dataclass(frozen=True)
class Range:
    """A plausible range of one parameter, or of its ratio to another.

    Attributes:
        low, high: The bounds, inclusive, in ``unit``.
        unit: The unit of the bounds (SI, or a ratio such as ``"Po"``).
        per: Field the value is divided by before the comparison (None: the value).
        why: The source or reason, for the docs.
    """

    low: float
    high: float
    unit: str
    per: str | None = None
    why: str = ""


RANGES: dict[str, Range] = {
    "max_isometric_force": Range(10.0, 3000.0, "N", why="forearm Po 60-480 N (Holzbaur 2005)"),
    "optimal_fiber_length": Range(0.005, 0.3, "m", why="fibres 2-13 cm (Lieber 1992)"),
    "pcsa": Range(1e-5, 5e-3, "m^2", why="0.1-50 cm^2; forearm muscles 1-7 cm^2"),
    "specific_tension": Range(5e4, 2e6, "Pa", why="5-200 N/cm^2; reported 15-100"),
    "pennation_angle": Range(0.0, 0.7, "rad", why="0-40 deg; forearm 0-20 (Lieber 1992)"),
    "hill_a": Range(0.05, 5.0, "Po", per="max_isometric_force", why="a/Po 0.1-1 (Zajac 1989)"),
    "hill_b": Range(0.1, 100.0, "Lo/s", per="optimal_fiber_length", why="thesis 11 Lo/s"),
    # Vmax = b Po / a (a property of the parameters): a and b within their ranges can still
    # make a muscle too slow to reach its force in a contraction (b 0.6 Lo/s with the
    # thesis's a/Po reaches half its force only after 0.5 s).
    "max_shortening_velocity": Range(
        1.0, 40.0, "Lo/s", per="optimal_fiber_length", why="b Po / a; 2-20 Lo/s, thesis 12.8"
    ),
    "eccentric_saturation": Range(1.0, 2.5, "Po", why="Ps/Po 1.3-1.8; thesis 1.72"),
    "secf_stiffness_passive": Range(
        0.005, 50.0, "Po/Lo", per="po_per_lo", why="thesis 0.47 Po/Lo"
    ),
    "secf_stiffness_gain": Range(1.0, 500.0, "Po/Lo", per="po_per_lo", why="thesis 4.3 Po/Lo"),
    "secf_activation_exponent": Range(0.05, 3.0, "1", why="thesis 0.399"),
    "tendon_slack_length": Range(0.005, 0.5, "m", why="forearm tendons 5-30 cm"),
    "tendon_csa": Range(1e-7, 1e-4, "m^2", why="0.1-100 mm^2; forearm 5-20 mm^2"),
    "tendon_line_modulus": Range(1e8, 5e9, "Pa", why="tendon 0.5-2 GPa (Maganaris 1999)"),
    "fl_width_short": Range(0.05, 1.5, "1", why="thesis 0.24"),
    "fl_width_long": Range(0.05, 1.5, "1", why="thesis 0.26"),
    "fl_reference_length": Range(0.5, 1.8, "Lo", why="thesis 1.01"),
    "mtu_reference_length": Range(0.01, 1.0, "m", why="forearm musculotendons 10-40 cm"),
}
"""Field -> its plausible range (``mtu_reference_length`` only when not anchored)."""

MAX_TENDON_STRESS_PA = 100e6
"""The tendon stress at Po, Po / tendon CSA, must stay below where tendons fail
(~100 MPa; at Po they carry ~30 MPa, Zajac 1989): above it the tendon of the file would
tear before the muscle reached its maximum force, so a force or a cross-section is in the
wrong unit."""


def _per(params: MuscleParameters, per: str | None) -> float:
    if per is None:
        return 1.0
    if per == "po_per_lo":
        return params.max_isometric_force / params.optimal_fiber_length
    return getattr(params, per)


def _number(x: float) -> str:
    return f"{x:.4g}"


def problems(params: MuscleParameters) -> list[str]:
    """Every parameter of ``params`` outside its plausible range (:data:`RANGES`,
    :data:`MAX_TENDON_STRESS_PA`), each as ``"NAME = VALUE UNIT is outside ..."``;
    empty if all are plausible."""
    out = []
    units = params.notes
    for name, r in RANGES.items():
        value = getattr(params, name)
        if value is None:
            continue  # an anchored reference length: computed, not given
        ratio = value / _per(params, r.per)
        if math.isfinite(ratio) and r.low <= ratio <= r.high:
            continue
        unit = units[name].unit if name in units else r.unit
        text = f"{name} = {_number(value)} {unit}".rstrip()
        if r.per is not None:
            text += f" ({_number(ratio)} {r.unit})"
        out.append(
            f"{text} is outside the plausible range {_number(r.low)}-{_number(r.high)} {r.unit}"
        )
    stress = params.max_isometric_force / params.tendon_csa
    if not stress <= MAX_TENDON_STRESS_PA:
        out.append(
            f"max_isometric_force / tendon_csa = {_number(stress / 1e6)} MPa at Po is above "
            f"{MAX_TENDON_STRESS_PA / 1e6:g} MPa, where tendons fail (they carry ~30 MPa at Po)"
        )
    return out
