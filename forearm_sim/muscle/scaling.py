"""Building a muscle from FPL's relationships and its own morphometry (ch.3 §2.4).

The thesis scaled FPL to ECRB so that any muscle can be built from PCSA, optimal fibre
length and tendon dimensions:

* force axis by the PCSA ratio: Po and Hill's a (a/Po stays constant);
* velocity axis by the fibre-length ratio: Hill's b (b/Vmax stays constant), so
  Vmax = b Po / a scales with fibre length;
* SECf stiffness by PCSA ratio x FL_ref / FL (more sarcomeres in parallel are stiffer,
  in series more compliant);
* tendon: the same stress-strain material, with the muscle's own CSA and length;
* the normalised F-L curve and Ps/Po unchanged.
"""

from __future__ import annotations

import math

from forearm_sim import thesis
from forearm_sim.muscle import curves, reconstruction
from forearm_sim.muscle.parameters import MuscleParameters, Note, Provenance, fpl


def tendon_slack_length_for(
    reference: MuscleParameters,
    *,
    mtu_length: float,
    max_isometric_force: float,
    optimal_fiber_length: float,
    secf_stiffness_max: float,
    tendon_csa: float,
) -> float:
    """Tendon slack length such that, under MVC at ``mtu_length``, the CC sits at Lo.

    Solves L_mtu = Lo + Po/k_f(1) + L_slack (1 + ε(Po/A)) for L_slack, with the tendon
    law of ``reference`` (the digest's anchoring of absolute lengths).
    """
    strain = curves.tendon_strain(
        max_isometric_force / tendon_csa,
        int(reference.tendon_model),
        reference.tendon_line_modulus,
    )
    slack = (mtu_length - optimal_fiber_length - max_isometric_force / secf_stiffness_max) / (
        1.0 + strain
    )
    if not slack > 0:
        raise ValueError(
            f"mtu_length={mtu_length!r} m is too short for Lo={optimal_fiber_length!r} m "
            "plus the series stretch at Po: no positive tendon slack length"
        )
    return slack


def scale_muscle(
    reference: MuscleParameters,
    *,
    name: str,
    pcsa: float,
    optimal_fiber_length: float,
    tendon_slack_length: float,
    tendon_csa: float,
    pennation_angle: float = 0.0,
    source: str = "morphometry",
) -> MuscleParameters:
    """A muscle scaled from ``reference`` by its morphometry.

    Args:
        reference: The measured muscle (FPL).
        name: Short name of the new muscle.
        pcsa: Physiological cross-sectional area, m^2.
        optimal_fiber_length: Lo, m.
        tendon_slack_length: m.
        tendon_csa: m^2.
        pennation_angle: rad (morphometry only).
        source: Where the morphometry comes from (recorded in the notes).

    Returns:
        The scaled parameters, with notes giving each formula.
    """
    for arg, value in (
        ("pcsa", pcsa),
        ("optimal_fiber_length", optimal_fiber_length),
        ("tendon_slack_length", tendon_slack_length),
        ("tendon_csa", tendon_csa),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f"parameter {arg} must be a finite number > 0, got {value!r}")
    force_ratio = pcsa / reference.pcsa
    length_ratio = optimal_fiber_length / reference.optimal_fiber_length
    stiffness_ratio = force_ratio / length_ratio
    ref = reference.name.upper()
    d = Provenance.DERIVED
    notes = dict(reference.notes)
    notes.update(
        max_isometric_force=Note("N", d, f"specific tension x PCSA = {ref} Po x {force_ratio:.4f}"),
        optimal_fiber_length=Note("m", Provenance.STATED, source),
        pcsa=Note("m^2", Provenance.STATED, source),
        pennation_angle=Note("rad", Provenance.STATED, source),
        hill_a=Note("N", d, f"{ref} a x PCSA ratio {force_ratio:.4f}"),
        hill_b=Note("m/s", d, f"{ref} b x fibre-length ratio {length_ratio:.4f}"),
        max_shortening_velocity=Note("m/s", d, "b * Po / a"),
        secf_stiffness_passive=Note(
            "N/m", d, f"{ref} x PCSA ratio / fibre-length ratio = x {stiffness_ratio:.4f}"
        ),
        secf_stiffness_gain=Note(
            "N/m", d, f"{ref} x PCSA ratio / fibre-length ratio = x {stiffness_ratio:.4f}"
        ),
        secf_stiffness_max=Note("N/m", d, "passive + gain"),
        tendon_slack_length=Note("m", d, source),
        tendon_csa=Note("m^2", d, source),
        tendon_line_modulus=Note("Pa", d, f"same tendon material as {ref} (ch.3 §2.4)"),
        fl_width_short=Note("1", d, f"normalised F-L curve of {ref} (ch.3 §2.4)"),
        fl_width_long=Note("1", d, f"normalised F-L curve of {ref} (ch.3 §2.4)"),
        force_length_axis=Note("", d, f"as {ref}: the normalised F-L curve is kept (ch.3 §2.4)"),
    )
    return reference.replace(
        name=name,
        max_isometric_force=reference.specific_tension * pcsa,
        optimal_fiber_length=optimal_fiber_length,
        pcsa=pcsa,
        pennation_angle=pennation_angle,
        hill_a=reference.hill_a * force_ratio,
        hill_b=reference.hill_b * length_ratio,
        secf_stiffness_passive=reference.secf_stiffness_passive * stiffness_ratio,
        secf_stiffness_gain=reference.secf_stiffness_gain * stiffness_ratio,
        tendon_slack_length=tendon_slack_length,
        tendon_csa=tendon_csa,
        notes=notes,
    )


def anchored_muscle(
    reference: MuscleParameters,
    *,
    name: str,
    pcsa: float,
    optimal_fiber_length: float,
    mtu_length: float,
    tendon_csa: float,
    pennation_angle: float,
    source: str,
) -> MuscleParameters:
    """:func:`scale_muscle` with the tendon slack length from the anchoring: the CC at Lo
    under MVC at the reference posture, where the musculotendon is ``mtu_length``, m
    (:func:`tendon_slack_length_for`). Every wrist muscle is built this way."""
    stiffness_ratio = (pcsa / reference.pcsa) / (
        optimal_fiber_length / reference.optimal_fiber_length
    )
    slack = tendon_slack_length_for(
        reference,
        mtu_length=mtu_length,
        max_isometric_force=reference.specific_tension * pcsa,
        optimal_fiber_length=optimal_fiber_length,
        secf_stiffness_max=reference.secf_stiffness_max * stiffness_ratio,
        tendon_csa=tendon_csa,
    )
    return scale_muscle(
        reference,
        name=name,
        pcsa=pcsa,
        optimal_fiber_length=optimal_fiber_length,
        tendon_slack_length=slack,
        tendon_csa=tendon_csa,
        pennation_angle=pennation_angle,
        source=source,
    )


def ecrb(reference: MuscleParameters | None = None) -> MuscleParameters:
    """Extensor carpi radialis brevis scaled from FPL (chapter 3).

    Morphometry: PCSA = Po / specific tension with the stated Po 199.4 N (the thesis
    prints the PCSA ratio rounded to 1.24; 199.4/161.3 = 1.236), Lo = 78.6 mm, tendon CSA
    11.5 mm^2 and a musculotendon length of 0.296 m at the neutral wrist (reconstruction
    6) from which the tendon slack length follows.
    """
    reference = reference or fpl()
    params = anchored_muscle(
        reference,
        name="ecrb",
        pcsa=thesis.ECRB_MAX_ISOMETRIC_FORCE / reference.specific_tension,
        optimal_fiber_length=thesis.ECRB_OPTIMAL_FIBER_LENGTH,
        mtu_length=reconstruction.ECRB_NEUTRAL_MTU_LENGTH,
        tendon_csa=reconstruction.ECRB_TENDON_CSA,
        pennation_angle=0.0,
        source="ch.3 table 3.1 (MRI)",
    )
    notes = dict(params.notes)
    notes.update(
        max_isometric_force=Note(
            "N", Provenance.STATED, "ch.3 §3.2: 199.4 N (the source; PCSA follows from it)"
        ),
        pcsa=Note("m^2", Provenance.DERIVED, "stated Po 199.4 N / specific tension 51.4 N/cm^2"),
        optimal_fiber_length=Note("m", Provenance.STATED, "ch.3 table 3.1: 7.86 cm"),
        tendon_csa=Note("m^2", Provenance.RECONSTRUCTED, "reconstruction 7: 11.5 mm^2"),
        tendon_slack_length=Note(
            "m",
            Provenance.DERIVED,
            "from the reconstructed 0.296 m MTU length at neutral (reconstruction 6), "
            "CC at Lo under MVC there",
        ),
        pennation_angle=Note(
            "rad",
            Provenance.RECONSTRUCTED,
            "not given by the thesis; 0 (morphometry only: the lumped model ignores pennation)",
        ),
        mtu_reference_length=Note(
            "m", Provenance.DERIVED, "anchored: 0.296 m at the neutral wrist (reconstruction 6)"
        ),
        fl_reference_length=Note(
            "1",
            Provenance.RECONSTRUCTED,
            "by analogy with FPL: the kinematic muscle length is 1.01 Lo at the reference "
            "posture, for ECRB the neutral wrist (0.296 m musculotendon)",
        ),
    )
    return params.replace(notes=notes)


def muscle_from_centroids(
    centroid_file,
    *,
    name: str | None = None,
    fiber_to_muscle: float,
    pennation: float = 0.0,
    reference: MuscleParameters | None = None,
    anchor_at_path_length: bool = False,
) -> MuscleParameters:
    """A muscle built from its MRI centroids and FPL's relationships.

    Fibre length = ``fiber_to_muscle`` x muscle length along the centroids; PCSA = volume
    cos(pennation) / fibre length; tendon CSA = mean tendon area. The tendon slack length
    is the measured tendon length (as the thesis did for FPL), or, with
    ``anchor_at_path_length``, follows from the musculotendon path length of the scan
    posture with the CC at Lo under MVC there (as for ECRB at the neutral wrist; the
    lumped model has no aponeurosis, so the belly's extra length goes to the tendon).

    Args:
        centroid_file: Path of a centroid CSV (:mod:`forearm_sim.geometry.centroids`).
        name: Muscle name; default the file's ``muscle`` header.
        fiber_to_muscle: Fibre : muscle length ratio (FPL 0.24, ECRB 0.38, Lieber).
        pennation: rad.
        reference: Muscle to scale from; default FPL.
        anchor_at_path_length: See above.
    """
    from forearm_sim.geometry import centroids

    if not 0 < fiber_to_muscle <= 1:
        raise ValueError(f"fiber_to_muscle must be in (0, 1], got {fiber_to_muscle!r}")
    c = centroids.check_defines_a_muscle(centroids.read_centroids(centroid_file))
    reference = reference or fpl()
    lo = fiber_to_muscle * centroids.muscle_length(c)
    pcsa = centroids.pcsa(c, fiber_length=lo, pennation=pennation)
    csa = centroids.tendon_mean_csa(c)
    if anchor_at_path_length:
        stiffness_ratio = (pcsa / reference.pcsa) / (lo / reference.optimal_fiber_length)
        slack = tendon_slack_length_for(
            reference,
            mtu_length=centroids.path_length(c),
            max_isometric_force=reference.specific_tension * pcsa,
            optimal_fiber_length=lo,
            secf_stiffness_max=reference.secf_stiffness_max * stiffness_ratio,
            tendon_csa=csa,
        )
    else:
        slack = centroids.tendon_length(c)
    return scale_muscle(
        reference,
        name=name or c.muscle,
        pcsa=pcsa,
        optimal_fiber_length=lo,
        tendon_slack_length=slack,
        tendon_csa=csa,
        pennation_angle=pennation,
        source=f"MRI centroids {c.path.name}",
    )
