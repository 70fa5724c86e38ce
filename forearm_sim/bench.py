"""Benchmarks (never run as tests). ``forearm-sim bench --json`` prints the figures."""

from __future__ import annotations

import platform
import time

import numpy as np

from forearm_sim.musculotendon import N_OUT, OUT_ACT, OUT_LCC, Musculotendon, step_kernel
from forearm_sim.parameters import fpl


def muscle_step_us(steps: int = 200_000, batch: int = 1000) -> dict:
    """Median wall time of one implicit muscle step called from Python, µs.

    The FPL musculotendon is stimulated (u = 0.5 + 0.4 sin 2π·3t) and moved
    (±2 mm at 5 Hz) with dt = 0.5 ms; each step is one call of the compiled kernel from a
    Python loop, as a MuJoCo control callback makes it. Timed in batches of ``batch``
    steps; the median over batches is reported.
    """
    muscle = Musculotendon(fpl())
    p = muscle.packed
    dt = 5e-4
    l0 = muscle.reference_mtu_length()
    state = muscle.equilibrium(l0, 0.0)
    out = np.zeros(N_OUT)
    a, lcc = state.activation, state.cc_length
    t = np.arange(steps) * dt
    u = 0.5 + 0.4 * np.sin(2 * np.pi * 3 * t)
    lm = l0 + 2e-3 * np.sin(2 * np.pi * 5 * t)
    step_kernel(p, a, lcc, 0.5, l0, dt, out)  # compile / load from cache
    per_batch = []
    iters = 0
    for start in range(0, steps, batch):
        t0 = time.perf_counter_ns()
        for i in range(start, min(start + batch, steps)):
            step_kernel(p, a, lcc, u[i], lm[i], dt, out)
            a = out[OUT_ACT]
            lcc = out[OUT_LCC]
        per_batch.append((time.perf_counter_ns() - t0) / 1e3 / batch)
        iters += int(out[6])
    return {
        "muscle_step_us": float(np.median(per_batch)),
        "muscle_step_us_p90": float(np.percentile(per_batch, 90)),
        "steps": steps,
    }


def machine() -> dict:
    return {
        "machine": platform.machine(),
        "processor": platform.processor() or "",
        "python": platform.python_version(),
        "system": platform.system(),
    }


def run() -> dict:
    result = muscle_step_us()
    result["machine"] = machine()
    return result
