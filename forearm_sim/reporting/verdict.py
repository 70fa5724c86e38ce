"""The verdict a report gives each comparison of ours with a thesis or published number.

Four kinds, always the first words of the verdict so a reader (and a test) can sort them:

* ``by construction``: the number is a stated input, a reconstruction fitted to it or a
  calibration target. It must agree; the verdict says how closely.
* ``agrees within X``: nothing was fitted to it and it lies within the tolerance: the
  thesis's printed precision (half a unit in the last digit) plus any the verdict states.
* ``disagrees by X``: outside the tolerance, followed by the known reason.
* ``no thesis number``: the thesis shows it only as a curve, or its values are left out of
  the excerpt, followed by where it is.
"""

from __future__ import annotations

from collections.abc import Sequence

BY_CONSTRUCTION = "by construction"
AGREES = "agrees within"
DISAGREES = "disagrees by"
NO_NUMBER = "no thesis number"
KINDS = (BY_CONSTRUCTION, AGREES, DISAGREES, NO_NUMBER)


def printed_tolerance(printed: str) -> float:
    """Half a unit in the last printed digit, relative: ``"1.39"`` gives 0.005 / 1.39."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return 0.5 * 10.0**-decimals / abs(float(printed))


def _percent(x: float) -> str:
    return "< 0.01 %" if x < 1e-4 else f"{100 * x:.2g} %"


def _signed(x: float) -> str:
    return ("+" if x > 0 else "-") + _percent(abs(x))


def compare(
    ours: float | Sequence[float],
    printed: str | Sequence[str],
    *,
    construction: bool = False,
    tolerance: float | None = None,
    reason: str = "",
) -> str:
    """The verdict on ``ours`` against the thesis's ``printed`` values (one or several).

    Args:
        ours: our value(s), unrounded.
        printed: the thesis's value(s) as printed, e.g. ``"0.64"``; their digits set the
            default tolerance.
        construction: the thesis value is an input or target of ours.
        tolerance: a relative tolerance added to the printed precision (say what it
            stands for in ``reason``).
        reason: why a disagreement is expected, or what the tolerance stands for.
    """
    ours = [ours] if isinstance(ours, (int, float)) else list(ours)
    printed = [printed] if isinstance(printed, str) else list(printed)
    if len(ours) != len(printed):
        raise ValueError(f"{len(ours)} values of ours against {len(printed)} printed")
    gaps = [o / float(p) - 1.0 for o, p in zip(ours, printed)]
    tols = [printed_tolerance(p) + (tolerance or 0.0) for p in printed]
    worst = max(gaps, key=abs)
    inside = all(abs(g) <= t for g, t in zip(gaps, tols))
    if inside:
        verdict = f"{AGREES} {_percent(abs(worst))}"
        if construction:
            verdict = f"{BY_CONSTRUCTION}: {verdict}"
    else:
        verdict = f"{DISAGREES} {' / '.join(_signed(g) for g in gaps)}"
        if construction:  # a test keeps this from happening; the report must not hide it
            verdict = f"{verdict}, though {BY_CONSTRUCTION}"
    if reason:
        verdict += f": {reason}"
    return verdict


def within_range(ours: float, low: float, high: float, *, what: str) -> str:
    """The verdict on ``ours`` against a range the thesis shows (e.g. a figure's axis)."""
    if low <= ours <= high:
        return f"{AGREES} {what} {low:g}-{high:g}"
    gap = ours / (low if ours < low else high) - 1.0
    return f"{DISAGREES} {_signed(gap)} beyond {what} {low:g}-{high:g}"


def within_sd(ours: float, mean: float, sd: float, *, reason: str = "") -> str:
    """The verdict on ``ours`` against a published mean ± SD: agreement is within one SD."""
    gap = ours / mean - 1.0
    z = (ours - mean) / sd
    if abs(z) <= 1.0:
        verdict = f"{AGREES} 1 SD ({_signed(gap)}, {_sd(z)})"
    else:
        verdict = f"{DISAGREES} {_signed(gap)} ({_sd(z)})"
    return f"{verdict}: {reason}" if reason else verdict


def within(ours: float, theirs: float, atol: float, *, unit: str, reason: str) -> str:
    """The verdict on ``ours`` against ``theirs`` with an absolute tolerance ``atol``."""
    gap = ours - theirs
    kind = AGREES if abs(gap) <= atol else DISAGREES
    sep = "" if unit == "°" else " "
    return f"{kind} {abs(gap):.2g}{sep}{unit} (tolerance {atol:.2g}{sep}{unit}, {reason})"


def _sd(z: float) -> str:
    return f"{'+' if z > 0 else '-'}{abs(z):.1f} SD"


def no_number(where: str) -> str:
    """The verdict where the thesis gives no number to compare with."""
    return f"{NO_NUMBER}: {where}"
