"""The other wrist prime movers (ECRL, ECU, FCR, FCU), scaled by the thesis's rule.

The thesis built ECRB by scaling FPL's relationships with PCSA and fibre length (ch.3
§2.4) so that any muscle can be built from morphometry. The morphometry of the other
prime movers comes from one source that carries all of them, architecture and paths
alike: the OpenSim wrist model of Gonzalez, Buchanan & Delp (1997, J Biomech 30:705),
whose architecture is Lieber et al.'s (1990, J Hand Surg 15A:244); the numbers read from
it are in ``forearm_sim/data/wrist_prime_movers.toml`` with their provenance.

That model's subject is not the thesis's: its ECRB has Po 122.9 N, Lo 58.5 mm, a 0.282 m
musculotendon and moment arms 16.3 mm (extension) / 13.9 mm (radial) at neutral, the
thesis's ECRB 199.4 N, 78.6 mm, 0.296 m (reconstruction 6) and 15.0 / 11.7 mm. So each
muscle keeps its *ratios to ECRB in that source*, applied to the thesis's ECRB — the
thesis's own subject, scaled muscle by muscle as the thesis scaled FPL to ECRB:

* PCSA = PCSA_ECRB x Fmax / Fmax_ECRB (the source's forces are its PCSAs times one
  specific tension; only their ratio is used), so Po = 51.4 N/cm^2 x PCSA as for ECRB;
* Lo = 78.6 mm x Lo / Lo_ECRB; musculotendon length at neutral = 0.296 m x L / L_ECRB;
* tendon CSA: none in the source; the tendon carries the same stress at Po as ECRB's
  (17.3 MPa = 199.4 N / 11.5 mm^2), i.e. CSA = 11.5 mm^2 x PCSA ratio — a choice by
  analogy, not a measurement;
* tendon slack length: as for ECRB, the CC is at Lo under MVC at the neutral wrist
  (:func:`forearm_sim.muscle.scaling.tendon_slack_length_for`);
* moment arms: the source's values at neutral, kept constant over the range (capstans,
  as the thesis did for ECRB); ECRB itself keeps the thesis's 15.0 / 11.7 mm.

The activation dynamics, F-L shape, Ps/Po and tendon material are FPL's (the scaling rule).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from importlib import resources

from forearm_sim import thesis
from forearm_sim.errors import InputFileError
from forearm_sim.muscle import reconstruction
from forearm_sim.muscle.parameters import MuscleParameters, Note, Provenance, fpl

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DATA_FILE = "wrist_prime_movers.toml"
SOURCE = (
    "OpenSim wrist model (Gonzalez, Buchanan & Delp 1997, J Biomech 30:705; architecture "
    "Lieber et al. 1990, J Hand Surg 15A:244)"
)
NAMES = ("ecrl", "ecu", "fcr", "fcu")
"""The prime movers built here (ECRB is built in :mod:`forearm_sim.muscle.scaling`)."""


@dataclasses.dataclass(frozen=True)
class SourceMuscle:
    """One muscle of the source at the neutral wrist, SI (``wrist_prime_movers.toml``)."""

    name: str
    full_name: str
    max_isometric_force: float  # N
    optimal_fiber_length: float  # m
    tendon_slack_length: float  # m
    pennation_angle: float  # rad
    mtu_length: float  # m
    dl_dflexion: float  # m/rad: dL/dq, positive when flexion lengthens the muscle
    dl_ddeviation: float  # m/rad: positive when ulnar deviation lengthens it


@functools.lru_cache(maxsize=1)
def source_table() -> dict[str, SourceMuscle]:
    """The source's muscles by name (ECRB included, as the anchor of the ratios).

    Raises:
        InputFileError: the data file is not TOML or a section lacks or adds a field.
    """
    path = resources.files("forearm_sim.data") / DATA_FILE
    try:
        tables = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputFileError(DATA_FILE, f"not valid TOML: {exc}") from None
    fields = {f.name for f in dataclasses.fields(SourceMuscle)} - {"name"}
    out = {}
    for name, row in tables.items():
        if not isinstance(row, dict) or set(row) != fields:
            got = sorted(row) if isinstance(row, dict) else row
            raise InputFileError(DATA_FILE, f"[{name}] must hold {sorted(fields)}, got {got}")
        out[name] = SourceMuscle(name=name, **row)
    return out


def prime_mover(name: str, reference: MuscleParameters | None = None) -> MuscleParameters:
    """ECRL, ECU, FCR or FCU, scaled from FPL through its ratios to ECRB in the source.

    Args:
        name: ``"ecrl"``, ``"ecu"``, ``"fcr"`` or ``"fcu"``.
        reference: The measured muscle the scaling starts from (default: :func:`fpl`).
    """
    from forearm_sim.muscle import scaling  # numba (curves): imported where it is used

    if name not in NAMES:
        raise ValueError(f"unknown prime mover {name!r}; choose one of {', '.join(NAMES)}")
    reference = reference or fpl()
    row, anchor = source_table()[name], source_table()["ecrb"]
    ecrb = scaling.ecrb(reference)
    force_ratio = row.max_isometric_force / anchor.max_isometric_force
    pcsa = ecrb.pcsa * force_ratio
    lo = thesis.ECRB_OPTIMAL_FIBER_LENGTH * row.optimal_fiber_length / anchor.optimal_fiber_length
    mtu_length = reconstruction.ECRB_NEUTRAL_MTU_LENGTH * row.mtu_length / anchor.mtu_length
    tendon_csa = reconstruction.ECRB_TENDON_CSA * force_ratio
    params = scaling.anchored_muscle(
        reference,
        name=name,
        pcsa=pcsa,
        optimal_fiber_length=lo,
        mtu_length=mtu_length,
        tendon_csa=tendon_csa,
        pennation_angle=row.pennation_angle,
        source=SOURCE,
    )
    d = Provenance.DERIVED
    notes = dict(params.notes)
    notes.update(
        pcsa=Note(
            "m^2",
            d,
            f"ECRB PCSA x source force ratio {row.max_isometric_force:g} / "
            f"{anchor.max_isometric_force:g} N = x {force_ratio:.4f} ({SOURCE})",
        ),
        optimal_fiber_length=Note(
            "m",
            d,
            f"ECRB Lo 78.6 mm x source ratio {row.optimal_fiber_length * 1e3:g} / "
            f"{anchor.optimal_fiber_length * 1e3:g} mm ({SOURCE})",
        ),
        pennation_angle=Note("rad", Provenance.STATED, f"{SOURCE} (morphometry only)"),
        tendon_csa=Note(
            "m^2",
            Provenance.RECONSTRUCTED,
            "by analogy: the stress at Po of ECRB's tendon (199.4 N / 11.5 mm^2), "
            f"CSA = 11.5 mm^2 x {force_ratio:.4f}",
        ),
        tendon_slack_length=Note(
            "m",
            d,
            f"CC at Lo under MVC at the neutral wrist, where the musculotendon is "
            f"0.296 m x {row.mtu_length:.4f} / {anchor.mtu_length:.4f} = {mtu_length:.4f} m",
        ),
        mtu_reference_length=Note(
            "m", d, f"anchored: {mtu_length:.4f} m at the neutral wrist (as ECRB)"
        ),
        fl_reference_length=Note(
            "1",
            Provenance.RECONSTRUCTED,
            "by analogy with FPL and ECRB: 1.01 Lo at the reference posture (neutral wrist)",
        ),
    )
    return params.replace(notes=notes)


def moment_arms(name: str) -> tuple[float, float]:
    """Constant dL/d(flexion), dL/d(deviation) of a prime mover, m/rad: the source's
    values at the neutral wrist (ECRB: the thesis's 15.0 / 11.7 mm, reconstruction 5)."""
    if name == "ecrb":
        return reconstruction.ECRB_EXTENSION_MOMENT_ARM, reconstruction.ECRB_RADIAL_MOMENT_ARM
    if name not in NAMES:
        raise ValueError(f"unknown prime mover {name!r}; choose one of ecrb, {', '.join(NAMES)}")
    row = source_table()[name]
    return row.dl_dflexion, row.dl_ddeviation
