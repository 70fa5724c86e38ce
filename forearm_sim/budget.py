"""The memory a run may allocate for its time series, checked before it starts.

A run's series are arrays of (steps x quantities) float64 numbers, allocated at once. A
timestep of 1 ns or an input spanning 1e5 s would ask for gigabytes and fail (or swap)
mid-way; :func:`check` refuses such a run first, naming what to change.
"""

from __future__ import annotations

DEFAULT_BYTES = 4 * 2**30
"""The budget for one run's series: 4 GiB (``--max-memory-gb`` on the command line)."""

_budget = [DEFAULT_BYTES]


def limit() -> int:
    """The budget now, bytes."""
    return _budget[0]


def set_limit(nbytes: float) -> None:
    """Sets the budget, bytes (``--max-memory-gb`` does this for a command)."""
    if not nbytes > 0:
        raise ValueError(f"the memory budget must be > 0 bytes, got {nbytes!r}")
    _budget[0] = int(nbytes)


def check(steps: int, quantities: int, *, what: str) -> None:
    """A ValueError if ``steps`` x ``quantities`` float64 values exceed the budget."""
    need = 8 * int(steps) * int(quantities)
    if need > _budget[0]:
        raise ValueError(
            f"{what}: {steps} steps x {quantities} series need {need / 2**30:.3g} GiB, over "
            f"the {_budget[0] / 2**30:.3g} GiB budget for a run's series; shorten the run, "
            "lengthen the timestep, or raise the budget (--max-memory-gb)"
        )
