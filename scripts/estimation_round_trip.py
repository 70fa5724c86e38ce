"""Round trips of the estimation: virtual subjects (the default FPL and changed ones) run
through every chapter-2 protocol into session folders, estimated back from the files, and
each estimate set beside the subject's true value with the issue's tolerances.

    python scripts/estimation_round_trip.py [--seed N] [--noise-torque-Nm S]

Prints one table per subject and the time each session took to record and to estimate.
Exits 1 if an estimate is outside its tolerance.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from forearm_sim import registry
from forearm_sim.experiments import estimation, stiffness, subject
from forearm_sim.io.session import read_session
from forearm_sim.muscle.variation import with_changes

SUBJECTS = {
    "default FPL": {},
    "Po +20 %": {"max_isometric_force": 0.2},
    "a -30 %": {"hill_a": -0.3},
    "b +25 %": {"hill_b": 0.25},
    "SECf x 0.6": {"k_secf": -0.4},
}
# Subjects that break an assumption of the estimate (here: the tendon, which the protocols
# do not identify and the estimate takes from the base muscle): reported, not judged.
ASSUMPTION_BROKEN = {"tendon modulus -20 %": {"tendon_line_modulus": -0.2}}
# name prefix -> (tolerance, relative?)
TOLERANCES = {
    "max_isometric_force": (0.02, True),
    "hill_a": (0.10, True),
    "hill_b": (0.10, True),
    "fl_at_0deg": (0.03, False),
    "fl_at_60deg": (0.03, False),
    "mvc_peak_angle_rad": (0.02, False),
    "secf_stiffness_at_hold": (0.15, True),
}


def tolerance(name):
    for prefix, tol in TOLERANCES.items():
        if name.startswith(prefix):
            return tol
    return None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument(
        "--noise-torque-Nm",
        type=float,
        default=subject.NOISE_TORQUE_NM,
        help=f"torque noise, N m (default {subject.NOISE_TORQUE_NM:g})",
    )
    args = parser.parse_args(argv)
    failed = 0
    base = registry.muscle("fpl").musculotendon()
    with tempfile.TemporaryDirectory() as tmp:
        for label, changes in {**SUBJECTS, **ASSUMPTION_BROKEN}.items():
            judged = label in SUBJECTS
            folder = Path(tmp) / label.replace(" ", "_")
            folder.mkdir()
            t0 = time.perf_counter()
            subject.write_session(
                folder, changes=changes, noise_torque_nm=args.noise_torque_Nm, seed=args.seed
            )
            t1 = time.perf_counter()
            result = estimation.estimate(read_session(folder))
            t2 = time.perf_counter()
            truth = estimation.true_values(
                with_changes(base, changes, relative=True) if changes else base, stiffness.TORQUES
            )
            judged_text = "" if judged else " (assumption broken: reported, not judged)"
            print(f"\n## {label}{judged_text}: session {t1 - t0:.1f} s, estimate {t2 - t1:.1f} s")
            print(
                f"{'quantity':42s} {'true':>10s} {'estimate':>10s} {'95 % CI':>21s} "
                f"{'error':>9s} {'tol':>6s}"
            )
            for e in result.entries:
                if e.name not in truth:
                    continue
                true = truth[e.name]
                tol = tolerance(e.name)
                rel = tol[1] if tol else True
                err = (e.value / true - 1.0) if rel else (e.value - true)
                ok = tol is None or abs(err) <= tol[0] or not judged
                failed += not ok
                err_text = f"{err * 100:+.2f} %" if rel else f"{err:+.4f}"
                tol_text = "" if tol is None else (f"{tol[0] * 100:g} %" if rel else f"{tol[0]:g}")
                ci = "" if e.ci_low is None else f"[{e.ci_low:.4g}, {e.ci_high:.4g}]"
                print(
                    f"{e.name:42s} {true:10.4g} {e.value:10.4g} {ci:>21s} {err_text:>9s} "
                    f"{tol_text:>6s}{'' if ok else '  FAIL'}"
                    + (f"  (raw {(e.raw / true - 1) * 100:+.1f} %)" if e.raw is not None else "")
                )
    print(f"\n{failed} estimate(s) outside tolerance")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
