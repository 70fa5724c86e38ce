"""Every value the thesis lost, in one place, with the stated facts it must satisfy.

Each reconstruction below says what was lost, what was chosen, and which stated facts the
choice satisfies; ``tests/test_reconstruction.py`` checks each fact. Nothing else in the
package invents a number.

Facts and choices:

1. Rack & Ross tendon exponent ``p`` (printed as "Force^?.???"): **p = 0.30**. Satisfies:
   tendon linear-region modulus ~1.2 GPa (usual tendon value) and ~2.1 % strain at Po
   (digest §1).
2. Start of the compliance integration, ``RACK_ROSS_REFERENCE_FORCE``: the Rack & Ross law
   k = c (F^p - 1) is zero at F = 1 N and negative below, so 1/k cannot be integrated from
   zero force. The thesis's strain axis starts where the law is usable; **2 N** on the
   Rack & Ross tendon (0.22 MPa) reproduces the digest's line fit (slope 12.1 MPa/%,
   intercept -6.7 MPa over 30 N..Po) and 2.1 % strain at Po. Below it the curve model
   has a linear toe (stiffness of the law at 2 N) down to zero force; the toe's zero is
   the curve model's slack length.
3. Straight-line stress-strain fit (equation lost): fitted here by least squares over
   30 N..Po of the FPL MRI tendon, see :func:`tendon_line_fit`. Its slope is the line
   model's modulus; the line model's slack length is where the line crosses zero stress.
4. CC force-length curve (4th-order polynomial, coefficients lost): an asymmetric
   Gaussian FL(x) = exp(-((x - 1)/w)^2), w = w_short for x < 1, w_long for x > 1, with
   FL(1) = 1 the maximum, never negative, never rising away from Lo. The widths put it
   through the thesis's MVC end points on the axis F-L is read on
   (:func:`force_length_widths`):

   * ``kinematic`` (the thesis's reading, the default): x is the kinematic muscle length
     L_k / Lo = 1.01 + (L_mtu - L_mtu,ref) / Lo, from the joint angle by E = r θ, with
     1.01 at 0.52 rad (stated resting length). The end points are then stated values
     only: x = 1.01 + r (0.52 rad - θ) / Lo, i.e. 1.176 -> 0.64 at 0 deg and
     0.842 -> 0.65 at 60 deg. Facts satisfied: the hold activations 0.18 / 0.54 / 0.90
     for 0.25 / 0.75 / 1.25 N m at 0.52 rad (FL(1.01) = 0.9985, so activation = F/Po
     within 0.003), MVC torque 0.64 / 0.65 of peak at 0 / 60 deg, peak Po r = 1.39 N m
     (at 0.551 rad, where L_k = Lo), rest 1.01 Lo at 0.52 rad.
   * ``cc`` (the session-1 reading, kept for comparison): x = L_cc / Lo, widths computed
     from the model's own SEC laws so that the MVC torque-angle curve peaks at 0.52 rad
     (CC at Lo under MVC there) and is 0.64 / 0.65 of peak at 0 / 60 deg; points
     0.93 / 1.27 Lo. It contradicts the hold activations (0.238 / 0.581 / 0.904) and
     puts the relaxed CC at 1.29 Lo at 0.52 rad.
5. ECRB moment arms, extension : radial deviation stated as 1.28 : 1, values unreadable:
   **15.0 mm and 11.7 mm** (ratio 1.282).
6. ECRB musculotendon length at the neutral wrist: **0.296 m** (fig. 4.7 axes). The
   tendon's slack length follows from it
   (:func:`forearm_sim.muscle.scaling.tendon_slack_length_for`).
7. ECRB tendon CSA: **11.5 mm^2** (derived in the digest from chapter 4's stress and force
   figures; no MRI value printed).
8-10. Wrist apparatus and distal phalanx split: see the constants below.
11. Appendix A's base contraction ("a single isometric contraction" of FPL, its EMG
    unpublished): a twitch-like processed-EMG bump
    (:func:`forearm_sim.muscle.signals.twitch_stimulation`, a 100 ms burst through the 3 Hz
    filter) of amplitude **0.7274**, chosen so that the default FPL model (methods
    activation constants 45 / 90 ms, 50 ms delay, isometric at 0.52 rad) peaks at
    **0.557 Po**, the thesis's initial value. A calibration to a thesis output, like the
    backhand EMG amplitudes; nothing else of the sensitivity analysis is tuned.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from forearm_sim import thesis

# 1-2. Tendon material ------------------------------------------------------------------
RACK_ROSS_EXPONENT = 0.30
RACK_ROSS_REFERENCE_FORCE = 2.0  # N on the MRI FPL tendon (8.42 mm^2)

# 5-7. ECRB geometry ----------------------------------------------------------------------
ECRB_EXTENSION_MOMENT_ARM = 15.0e-3  # m
ECRB_RADIAL_MOMENT_ARM = 11.7e-3  # m
ECRB_NEUTRAL_MTU_LENGTH = 0.296  # m
ECRB_TENDON_CSA = 11.5e-6  # m^2

# FPL optimal fibre length is *derived*: ECRB's stated 78.6 mm / fibre ratio 2.91.
FPL_OPTIMAL_FIBER_LENGTH = thesis.ECRB_OPTIMAL_FIBER_LENGTH / thesis.ECRB_FIBER_RATIO


TENDON_STIFFNESS_SCALE = (thesis.RACK_ROSS_LENGTH / thesis.FPL_TENDON_LENGTH) * (
    thesis.FPL_TENDON_CSA / thesis.RACK_ROSS_CSA
)  # 0.7026: the thesis's scaling of Rack & Ross's stiffness to the MRI tendon (ch.2 §3.4)


def tendon_modulus(stress):
    """Tangent modulus of tendon material, from the Rack & Ross law scaled to the MRI FPL.

    The thesis scaled the stiffness at each *force* by the length and CSA ratios,
    k_MRI(F) = 0.7026 (39.06 F^p - 39.06) N/mm, then expressed the MRI tendon as stress
    and strain; that stress-strain curve is the tendon material of every muscle (ch.3
    §2.4). Here E(σ) = k_MRI(σ A_MRI) L_MRI / A_MRI.

    Args:
        stress: Tendon stress, Pa (scalar or array), above the law's zero at 1 N.

    Returns:
        Tangent modulus dσ/dε, Pa.
    """
    force = np.asarray(stress) * thesis.FPL_TENDON_CSA
    k = TENDON_STIFFNESS_SCALE * thesis.RACK_ROSS_COEFFICIENT * (force**RACK_ROSS_EXPONENT - 1.0)
    return k * thesis.FPL_TENDON_LENGTH / thesis.FPL_TENDON_CSA


REFERENCE_STRESS = RACK_ROSS_REFERENCE_FORCE / thesis.FPL_TENDON_CSA  # Pa


def thesis_strain(stress):
    """Strain on the thesis's axis (from the integration start) at a stress, dimensionless.

    ε(σ) = ∫_{σ_ref}^{σ} dσ'/E(σ') for σ >= σ_ref; linear toe (E(σ_ref)) below.
    """
    from scipy import integrate  # here: the package's import stays light (CLI start-up)

    stress = np.atleast_1d(np.asarray(stress, dtype=float))
    e_ref = float(tendon_modulus(REFERENCE_STRESS))
    out = np.empty_like(stress)
    for i, s in enumerate(stress):
        if s <= REFERENCE_STRESS:
            out[i] = (s - REFERENCE_STRESS) / e_ref
        else:
            out[i] = integrate.quad(lambda x: 1.0 / tendon_modulus(x), REFERENCE_STRESS, s)[0]
    return out


def toe_strain() -> float:
    """Strain from the curve model's slack (zero force) to the thesis's strain origin."""
    return REFERENCE_STRESS / float(tendon_modulus(REFERENCE_STRESS))


def tendon_curve_table(n: int = 600, max_stress: float = 200e6) -> np.ndarray:
    """Nodes of the integrated Rack & Ross curve that :mod:`forearm_sim.muscle.curves`
    interpolates, shape (3, n + 1): strain, stress (Pa) and tangent modulus (Pa).

    Strain is measured from the curve model's slack length (zero force), i.e. the thesis
    axis shifted by the toe strain. Stored in ``forearm_sim/data/tendon_curve.npy`` by
    ``scripts/generate_tendon_curve.py`` (run it after changing reconstructions 1-2).
    """
    s_ref = REFERENCE_STRESS
    stress = np.concatenate(([0.0], s_ref + (max_stress - s_ref) * np.linspace(0, 1, n) ** 3))
    strain = thesis_strain(stress) + toe_strain()
    modulus = np.where(stress <= s_ref, tendon_modulus(s_ref), tendon_modulus(stress))
    modulus = np.maximum(modulus, tendon_modulus(s_ref))
    return np.array([strain, stress, modulus])


@dataclasses.dataclass(frozen=True)
class LineFit:
    """Straight-line stress-strain fit, in the thesis's units (fig. 2.5).

    Attributes:
        slope_mpa_per_percent: Stress per strain, N/mm^2 per %.
        intercept_mpa: Stress at zero strain on the thesis's axis, N/mm^2.
        modulus: The slope in SI, Pa.
        zero_strain: Strain (dimensionless, thesis axis) where the line crosses zero stress.
    """

    slope_mpa_per_percent: float
    intercept_mpa: float

    @property
    def modulus(self) -> float:
        return self.slope_mpa_per_percent * 1e6 * 100.0

    @property
    def zero_strain(self) -> float:
        return -self.intercept_mpa / self.slope_mpa_per_percent / 100.0


@functools.cache
def tendon_line_fit(fit_from_force: float = 30.0) -> LineFit:
    """Least-squares line through the integrated FPL MRI tendon curve, 30 N..Po.

    Returns:
        The fitted line (reconstruction 3).
    """
    force = np.linspace(fit_from_force, thesis.FPL_MAX_ISOMETRIC_FORCE, 200)
    stress = force / thesis.FPL_TENDON_CSA
    strain = thesis_strain(stress)
    slope, intercept = np.polyfit(strain * 100.0, stress / 1e6, 1)
    return LineFit(float(slope), float(intercept))


FORCE_LENGTH_AXES = ("kinematic", "cc")


def _kinematic_fl_point(angle: float) -> float:
    """L_k / Lo of FPL at an IP angle: 1.01 at 0.52 rad, E = r θ (stated values only)."""
    return (
        thesis.FPL_RESTING_LENGTH_RATIO
        - thesis.FPL_IP_MOMENT_ARM * (angle - thesis.FPL_OPTIMAL_ANGLE) / FPL_OPTIMAL_FIBER_LENGTH
    )


def _cc_fl_point(angle: float, f: float) -> float:
    """L_cc / Lo of FPL under MVC at an IP angle where the SEC carries f Po.

    Under MVC the CC is at Lo at 0.52 rad, where the series elasticity carries Po. At
    another angle θ the musculotendon is shorter by r (θ - 0.52) and the SEC carries
    f Po, so the CC sits at x = 1 + [s(Po) - s(f Po) - r (θ - 0.52)] / Lo, where s(F) is
    the stretch of SECf (act = 1) plus the tendon line model.
    """
    po = thesis.FPL_MAX_ISOMETRIC_FORCE
    k_f = (thesis.SECF_PASSIVE_PER_PO + thesis.SECF_GAIN_PER_PO) * po
    k_t = tendon_line_fit().modulus * thesis.FPL_TENDON_CSA / thesis.FPL_TENDON_LENGTH
    compliance = 1.0 / k_f + 1.0 / k_t  # m/N, both laws linear above slack
    return (
        1.0
        + (
            compliance * po * (1.0 - f)
            - thesis.FPL_IP_MOMENT_ARM * (angle - thesis.FPL_OPTIMAL_ANGLE)
        )
        / FPL_OPTIMAL_FIBER_LENGTH
    )


def force_length_points(axis: str = "kinematic") -> tuple[tuple[float, float], tuple[float, float]]:
    """The two MVC end points ((x_short, 0.65), (x_long, 0.64)) on an F-L axis.

    Args:
        axis: ``"kinematic"`` or ``"cc"`` (reconstruction 4).
    """
    if axis not in FORCE_LENGTH_AXES:
        raise ValueError(f"unknown force-length axis {axis!r}; choose one of {FORCE_LENGTH_AXES}")
    f_s, f_l = thesis.FL_FORCE_AT_SHORTEST, thesis.FL_FORCE_AT_LONGEST
    if axis == "kinematic":
        xs, xl = (
            _kinematic_fl_point(thesis.FL_SHORTEST_ANGLE),
            _kinematic_fl_point(thesis.FL_LONGEST_ANGLE),
        )
    else:
        xs = _cc_fl_point(thesis.FL_SHORTEST_ANGLE, f_s)
        xl = _cc_fl_point(thesis.FL_LONGEST_ANGLE, f_l)
    return (xs, f_s), (xl, f_l)


@functools.cache
def force_length_widths(axis: str = "kinematic") -> tuple[float, float]:
    """Widths (w_short, w_long), in Lo, of the asymmetric-Gaussian F-L curve.

    Through a point (x, f) the Gaussian's width is |x - 1| / sqrt(-ln f).

    Args:
        axis: ``"kinematic"`` or ``"cc"`` (reconstruction 4).
    """
    (xs, f_s), (xl, f_l) = force_length_points(axis)
    return (1.0 - xs) / math.sqrt(-math.log(f_s)), (xl - 1.0) / math.sqrt(-math.log(f_l))


# 8-9. Wrist apparatus (ch.3 §2.5.3): measured in the thesis (inertia by 20 Hz
# oscillation), values not printed. Chosen from typical hand data: a 0.4 kg hand-and-
# apparatus with its centre of mass 6 cm distal of the capitate and 3.0e-3 kg m^2 about
# both wrist axes; passive wrist-extensor stiffness 0.5 N m/rad about flexion-extension.
# Facts they must satisfy: positive, and small beside ECRB's isometric torque so the
# thesis's quick-stretch correction (inertia x acceleration + stiffness x angle) is a
# correction: 0.5 N m/rad x 10 deg = 0.087 N m against a 0.3 N m hold.
WRIST_HAND_MASS = 0.4  # kg
WRIST_HAND_COM = 0.06  # m distal of the capitate
WRIST_HAND_INERTIA = 3.0e-3  # kg m^2 about each wrist axis
WRIST_PASSIVE_STIFFNESS = 0.5  # N m / rad, flexion-extension

# 10. Thumb distal phalanx: 7.5 g cm^2 about the IP axis is stated; its split into mass
# and centre of mass is chosen (5 g at 1 cm) and does not change the inertia.
DISTAL_PHALANX_MASS = 0.005  # kg
DISTAL_PHALANX_COM = 0.010  # m

# 11. Appendix A's base contraction (see the module docstring).
APPENDIX_A_TWITCH_AMPLITUDE = 0.727426  # peak of the processed EMG, of maximum
APPENDIX_A_BASE_PEAK = 0.557  # Po, the thesis's initial value (appendix A)
