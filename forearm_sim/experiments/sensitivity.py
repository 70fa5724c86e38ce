"""Appendix A: one-at-a-time sensitivity of the peak isometric force.

The thesis's protocol: "The activation time constant, deactivation time constant, muscle
fibre stiffness, and the force-velocity parameters a and b were each altered by plus or
minus 5, 10, 25 and 50 % of their initial value while every other parameter was held
constant. The peak force predicted by the model during a single isometric contraction
was compared." Here: FPL held at 0.52 rad (muscle alone: an isometric contraction needs
no MuJoCo), driven by the reconstructed twitch-like contraction of
:data:`forearm_sim.muscle.reconstruction.APPENDIX_A_TWITCH_AMPLITUDE` (base peak 0.557 Po) or
any stimulation trace; parameters changed by :func:`forearm_sim.muscle.variation.with_changes`.
``k_secf`` scales both SECf terms (passive and activation-dependent).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from forearm_sim import registry
from forearm_sim.errors import MuscleStateError, ParameterError
from forearm_sim.experiments.muscle import isometric_contraction
from forearm_sim.io.muscle_file import read_muscle_file
from forearm_sim.muscle import reconstruction, signals
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import fpl
from forearm_sim.muscle.variation import base_value, with_changes

PARAMETERS = ("tau_rise", "tau_fall", "k_secf", "hill_a", "hill_b")
CHANGES_PCT = (5.0, 10.0, 25.0, 50.0)
CSV_COLUMNS = ("parameter", "change_pct", "peak_force_rel", "peak_change_pct")
BASE = "base"


def base_stimulation():
    """The reconstructed appendix-A contraction: (time s, stimulation), 2 kHz, 1 s."""
    return signals.twitch_stimulation(amplitude=reconstruction.APPENDIX_A_TWITCH_AMPLITUDE)


def base_muscle(*, muscle_file: str | Path | None = None) -> Musculotendon:
    """FPL with the thesis's methods activation constants (45 / 90 ms, 50 ms delay), or
    the FPL of a muscle file (:mod:`forearm_sim.io.muscle_file`) in FPL's body (geometry
    kept, :meth:`forearm_sim.registry.MuscleEntry.musculotendon`).

    Raises:
        ParameterError: the ``muscle_file``'s muscle is not FPL.
        InputFileError: ``muscle_file`` cannot be read or is malformed.
    """
    if muscle_file is None:
        return Musculotendon(fpl(), "methods")
    params = read_muscle_file(muscle_file)
    if params.name != "fpl":
        raise ParameterError(
            f"muscle_file {str(muscle_file)!r} holds {params.name}; the sensitivity "
            "contraction is FPL's (the thumb at 0.52 rad)",
            "muscle_file",
        )
    return registry.muscle("fpl").musculotendon("methods", params=params)


@dataclasses.dataclass(frozen=True)
class Row:
    """One run: which parameter changed by how much, and the peak force.

    Attributes:
        parameter: The changed parameter (``"base"`` for the unchanged run).
        change_pct: Its change, % of the initial value (0 for the base run).
        peak_force_rel: Peak force over Po of the base muscle.
        peak_change_pct: Change of the peak from the base run, %.
        used: Every parameter of :data:`PARAMETERS` as the run used it (SI; k_secf a factor).
        time: Sample times, s, shape (n,).
        force: Force, N, shape (n,).
    """

    parameter: str
    change_pct: float
    peak_force_rel: float
    peak_change_pct: float
    used: dict = dataclasses.field(repr=False)
    muscle: str = dataclasses.field(repr=False)
    time: np.ndarray = dataclasses.field(repr=False)
    force: np.ndarray = dataclasses.field(repr=False)


def one_at_a_time(
    *,
    muscle: Musculotendon | None = None,
    time=None,
    stimulation=None,
    parameters=PARAMETERS,
    changes_pct=CHANGES_PCT,
) -> list[Row]:
    """Runs the base contraction and every parameter x (+/-) change.

    Args:
        muscle: Base muscle; default :func:`base_muscle`.
        time, stimulation: Stimulation trace (processed, 0-1); default
            :func:`base_stimulation`.
        parameters: Names from :data:`forearm_sim.muscle.variation.PARAMETERS`.
        changes_pct: Positive changes, %; each is applied up and down.

    Returns:
        The base row first, then for each parameter its rows from -max to +max change.
    """
    muscle = muscle or base_muscle()
    if time is None:
        time, stimulation = base_stimulation()
    changes = sorted({float(c) for c in changes_pct})
    if not changes or changes[0] <= 0 or changes[-1] >= 100:
        raise ValueError(f"changes must be percentages in (0, 100), got {list(changes_pct)!r}")
    po = muscle.params.max_isometric_force

    def run(m, parameter, pct):
        r = isometric_contraction(time, stimulation, muscle=m, name="sensitivity")
        tr = r.trajectory
        return (
            parameter,
            pct,
            float(tr.force.max() / po),
            tr,
            _used(m, muscle, parameters),
        )

    results = [run(muscle, BASE, 0.0)]
    base_peak = results[0][2]
    if not base_peak > 0:
        raise ValueError(
            "the base contraction produces no force (its stimulation is zero everywhere?): "
            "the changes of its peak, in %, are undefined"
        )
    for name in parameters:
        for pct in [-c for c in reversed(changes)] + changes:
            try:
                changed = with_changes(muscle, {name: pct / 100.0}, relative=True)
                results.append(run(changed, name, pct))
            except (ValueError, MuscleStateError) as exc:
                raise ValueError(f"{name} changed by {pct:+g} %: {exc}") from None
    return [
        Row(
            parameter=p,
            change_pct=pct,
            peak_force_rel=peak,
            peak_change_pct=100.0 * (peak / base_peak - 1.0),
            used=used,
            muscle=muscle.params.name,
            time=tr.time,
            force=tr.force,
        )
        for p, pct, peak, tr, used in results
    ]


def _used(m: Musculotendon, base: Musculotendon, parameters) -> dict[str, float]:
    """The parameters as a run used them; k_secf as the SECf stiffness over the base's
    (checked to be the same factor on both SECf terms)."""
    used = {}
    for name in parameters:
        if name == "k_secf":
            f_passive = m.params.secf_stiffness_passive / base.params.secf_stiffness_passive
            f_gain = m.params.secf_stiffness_gain / base.params.secf_stiffness_gain
            if abs(f_passive - f_gain) > 1e-12:
                raise RuntimeError("k_secf must scale both SECf terms alike")
            used[name] = f_passive
        else:
            used[name] = base_value(m, name)
    return used


def table(rows: list[Row]) -> dict[str, list]:
    """The rows as CSV columns :data:`CSV_COLUMNS`."""
    return {c: [getattr(r, c) for r in rows] for c in CSV_COLUMNS}


def summary(rows: list[Row]) -> dict:
    base = rows[0]
    out = {
        "experiment": "sensitivity_one_at_a_time",
        "muscle": rows[0].muscle,
        "base_peak_force_rel": base.peak_force_rel,
        "thesis_base_peak_force_rel": reconstruction.APPENDIX_A_BASE_PEAK,
        "parameters": list(dict.fromkeys(r.parameter for r in rows[1:])),
        "changes_pct": sorted({abs(r.change_pct) for r in rows[1:]}),
        "base_parameters": base.used,
    }
    # Largest |change of peak| per parameter, the tornado's bar lengths.
    out["largest_peak_change_pct"] = {
        p: max((r.peak_change_pct for r in rows if r.parameter == p), key=abs)
        for p in out["parameters"]
    }
    return out
