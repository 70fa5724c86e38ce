"""Writes the shipped example centroid files (synthetic; the thesis's tables are unpublished).

    python scripts/make_example_centroids.py

How they are made: slices every 5.5 mm (5 mm + 0.5 mm gap) along the limb; muscle
centroids on a straight line whose lateral slope is solved so that the muscle length
along them is the target, then tendon centroids on a second straight line from the
musculotendinous junction (one slice shows both, at the same centroid) to a point near
the joint, its slope solved for the tendon length. Muscle areas follow a half-sine
profile scaled so that PCSA = volume cos(pennation) / fibre length gives the thesis's Po
at 51.4 N/cm^2; tendon areas vary ±5 % about the target mean CSA.

Targets:
* FPL (forearm supinated, thumb fully extended): belly 112.5 mm (Lo 27.0 mm / 0.24),
  tendon 131.7 mm, tendon CSA 8.42 mm^2, Po 161.3 N with 7 deg pennation.
* ECRB (forearm supinated, wrist neutral): belly 206.8 mm (Lo 78.6 mm / 0.38), tendon
  89.2 mm so that the musculotendon path is 0.296 m at neutral, tendon CSA 11.5 mm^2,
  Po 199.4 N (no pennation).
* ECRL, ECU, FCR, FCU (forearm supinated, wrist neutral; :mod:`forearm_sim.muscle.
  prime_movers`): belly = musculotendon length at neutral - tendon slack length, tendon
  = slack length - 45 mm (the path beyond the last slice, over the wrist), tendon CSA and
  Po of the scaled muscle, the source's pennation; the tendon ends on the muscle's side of
  the wrist (radial/ulnar, dorsal/palmar) at its deviation capstan's approach line
  (``forearm_sim.registry``), 30 mm proximal of the capitate.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np

from forearm_sim import thesis
from forearm_sim.geometry.centroids import write_centroids
from forearm_sim.muscle import reconstruction

PITCH = 5.5  # mm


def straight(start, direction, n_segments, length):
    """Points from ``start`` with axial step PITCH and a lateral slope giving ``length``."""
    axial = n_segments * PITCH
    lateral = math.sqrt(length**2 - axial**2)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    k = np.arange(n_segments + 1)
    return start[None, :] + np.outer(k / n_segments * lateral, d), k * PITCH


def make(
    name,
    *,
    posture,
    n_muscle,
    n_tendon,
    muscle_mm,
    tendon_mm,
    csa_mm2,
    po,
    fibre_mm,
    pennation,
    end_xy,
    muscle_dir,
    tendon_dir,
    end_position,
):
    # Tendon from the junction to end_xy; muscle from its origin to the junction.
    tendon_lat = math.sqrt(tendon_mm**2 - (n_tendon * PITCH) ** 2)
    t_dir = np.asarray(tendon_dir, float) / np.linalg.norm(tendon_dir)
    junction = np.asarray(end_xy, float) - t_dir * tendon_lat
    m_lat = math.sqrt(muscle_mm**2 - (n_muscle * PITCH) ** 2)
    m_dir = np.asarray(muscle_dir, float) / np.linalg.norm(muscle_dir)
    origin = junction - m_dir * m_lat
    muscle_xy, _ = straight(origin, m_dir, n_muscle, muscle_mm)
    tendon_xy, _ = straight(junction, t_dir, n_tendon, tendon_mm)
    n = n_muscle + n_tendon + 1
    position = end_position - (n - 1 - np.arange(n)) * PITCH
    volume_mm3 = po / (thesis.FPL_SPECIFIC_TENSION * 1e-6) * fibre_mm / math.cos(pennation)
    profile = np.sin(np.pi * (np.arange(n_muscle + 1) + 0.5) / (n_muscle + 1))
    m_area = profile / profile.sum() * volume_mm3 / PITCH
    t_area = csa_mm2 * (1 + 0.05 * np.sin(np.arange(n_tendon + 1)))
    t_area *= csa_mm2 / t_area.mean()
    nan = np.full(n, np.nan)
    mx, my, ma = nan.copy(), nan.copy(), nan.copy()
    tx, ty, ta = nan.copy(), nan.copy(), nan.copy()
    mx[: n_muscle + 1], my[: n_muscle + 1], ma[: n_muscle + 1] = *muscle_xy.T, m_area
    tx[n_muscle:], ty[n_muscle:], ta[n_muscle:] = *tendon_xy.T, t_area
    header = {
        "muscle": name,
        "posture": posture,
        "frame": "MRI x, y in the slice plane, slice position along the limb (distal +); "
        "model = (position, x, y) - joint_origin",
        "pitch_mm": PITCH,
        "joint_origin_mm": "0 0 0",
        "synthetic": "yes - made by scripts/make_example_centroids.py to reproduce the "
        "thesis's morphometry; not a subject's scan",
        "targets": f"muscle length {muscle_mm:.2f} mm, tendon length {tendon_mm:.2f} mm, "
        f"tendon CSA {csa_mm2} mm^2, PCSA for Po {po} N at 51.4 N/cm^2 with "
        f"fibre length {fibre_mm:.2f} mm and pennation "
        f"{math.degrees(pennation):.1f} deg",
    }
    out = resources.files("forearm_sim.data") / f"{name}_centroids.csv"
    write_centroids(
        out, header=header, position_mm=position, muscle=(mx, my, ma), tendon=(tx, ty, ta)
    )
    print(f"wrote {out}")


def main():
    lo_fpl = reconstruction.FPL_OPTIMAL_FIBER_LENGTH * 1e3
    make(
        "fpl",
        posture="forearm supinated, thumb fully extended",
        n_muscle=20,
        n_tendon=23,
        muscle_mm=lo_fpl / thesis.FPL_FIBER_TO_MUSCLE,
        tendon_mm=thesis.FPL_TENDON_LENGTH * 1e3,
        csa_mm2=thesis.FPL_TENDON_CSA * 1e6,
        po=thesis.FPL_MAX_ISOMETRIC_FORCE,
        fibre_mm=lo_fpl,
        pennation=thesis.FPL_PENNATION,
        # slice plane x -> model y (radial +), y -> model z (dorsal +): the tendon ends on
        # the palmar side of the IP joint, 8.6 mm from its axis, 25 mm proximal of it.
        end_xy=(0.0, -thesis.FPL_IP_MOMENT_ARM * 1e3),
        muscle_dir=(1.0, -0.5),
        tendon_dir=(-1.0, -0.35),
        end_position=-25.0,
    )
    lo_ecrb = thesis.ECRB_OPTIMAL_FIBER_LENGTH * 1e3
    belly = lo_ecrb / thesis.ECRB_FIBER_TO_MUSCLE
    make(
        "ecrb",
        posture="forearm supinated, wrist neutral (0 deg, 0 deg)",
        n_muscle=37,
        n_tendon=16,
        muscle_mm=belly,
        tendon_mm=reconstruction.ECRB_NEUTRAL_MTU_LENGTH * 1e3 - belly,
        csa_mm2=reconstruction.ECRB_TENDON_CSA * 1e6,
        po=thesis.ECRB_MAX_ISOMETRIC_FORCE,
        fibre_mm=lo_ecrb,
        pennation=0.0,
        # ends on the radial-dorsal side of the wrist, 30 mm proximal of the capitate.
        end_xy=(reconstruction.ECRB_RADIAL_MOMENT_ARM * 1e3, 10.0),
        muscle_dir=(-1.0, -0.4),
        tendon_dir=(-1.0, -0.3),
        end_position=-30.0,
    )

    from forearm_sim import registry
    from forearm_sim.muscle import prime_movers
    from forearm_sim.muscle.musculotendon import reference_mtu_length

    for name in prime_movers.NAMES:
        p = prime_movers.prime_mover(name)
        dev = registry.muscle(name).capstans["deviation"]
        approach = dev.approach_site()
        mtu_mm = reference_mtu_length(p) * 1e3
        belly = mtu_mm - p.tendon_slack_length * 1e3
        tendon = p.tendon_slack_length * 1e3 - 45.0
        side = 1.0 if approach[1] > 0 else -1.0  # radial +, ulnar -
        face = 1.0 if approach[2] > 0 else -1.0  # dorsal +, palmar -
        make(
            name,
            posture="forearm supinated, wrist neutral (0 deg, 0 deg)",
            n_muscle=int(0.9 * belly / PITCH),
            n_tendon=int(0.9 * tendon / PITCH),
            muscle_mm=belly,
            tendon_mm=tendon,
            csa_mm2=p.tendon_csa * 1e6,
            po=p.max_isometric_force,
            fibre_mm=p.optimal_fiber_length * 1e3,
            pennation=p.pennation_angle,
            end_xy=(approach[1] * 1e3, approach[2] * 1e3),
            muscle_dir=(-side, -0.4 * face),
            tendon_dir=(-side, -0.3 * face),
            end_position=-30.0,
        )


if __name__ == "__main__":
    main()
