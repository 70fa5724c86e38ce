"""What ``forearm-sim estimate`` writes: the subject's muscle file, the estimates as JSON,
the chapter-2 fit figures and a report beside the thesis's values."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from forearm_sim import registry, thesis
from forearm_sim.experiments import estimation
from forearm_sim.io.muscle_file import write_muscle_file
from forearm_sim.io.output import write_json
from forearm_sim.io.session import Session
from forearm_sim.muscle import curves
from forearm_sim.reporting import figures

MUSCLE_FILE = "muscle.toml"
ESTIMATE = "estimate.json"
DIAGNOSTICS = "diagnostics.csv"
FIGURES = {
    "record": "fig2_2_quick_release.png",
    "fl": "fig2_1_force_length.png",
    "fv": "fig2_3_force_velocity.png",
    "stiffness": "fig2_6_stiffness_force.png",
    "secf": "fig2_9_secf_activation.png",
}


def write(out: Path, result: estimation.Result, session: Session, *, command: str) -> None:
    """Writes muscle.toml, estimate.json, diagnostics.csv, the figures and report.md into
    ``out``."""
    write_muscle_file(
        out / MUSCLE_FILE,
        result.params,
        comment=f"estimated from {session.folder} by {command}",
    )
    write_json(
        out / ESTIMATE,
        {
            "session": str(session.folder),
            "muscle": result.params.name,
            "moment_arm_m": result.points["moment_arm_m"],
            "estimates": [e.to_json() for e in result.entries],
            "notes": list(result.notes),
        },
    )
    write_diagnostics(out / DIAGNOSTICS, result.diagnostics)
    drawn = [*_figures(out, result), *_record_figure(out, result, session)]
    (out / "report.md").write_text(
        report(result, session, command=command, figures=drawn), encoding="utf-8"
    )


def write_diagnostics(path: Path, diagnostics) -> None:
    """diagnostics.csv: trial, protocol, used (yes/no), reason; one row per trial."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["trial", "protocol", "used", "reason"])
        for d in diagnostics:
            w.writerow([d.trial, d.protocol.value, "yes" if d.used else "no", d.reason])


def _figures(out: Path, result: estimation.Result) -> list[str]:
    """Draws the fit figures the data have; returns the names of those drawn."""
    p = result.params
    pts = result.points
    mvc = pts["mvc"]
    r, theta_ref, lo = pts["moment_arm_m"], pts["theta_ref_rad"], p.optimal_fiber_length
    x = estimation.kinematic_length(
        mvc["angle_rad"], r=r, lo=lo, theta_ref=theta_ref, fl_ref=p.fl_reference_length
    )
    base = registry.muscle(p.name).parameters()
    xs = np.linspace(min(x.min(), 0.8), max(x.max(), 1.2), 200)

    def fl_curve(q):
        return xs, [curves.force_length(float(v), q.fl_width_short, q.fl_width_long)[0] for v in xs]

    figures.estimated_force_length(
        {"x": x, "f": mvc["force_N"] / p.max_isometric_force},
        fl_curve(p),
        fl_curve(base),
        out / FIGURES["fl"],
    )
    drawn = [FIGURES["fl"]]
    if pts["release"] is not None:
        drawn.append(FIGURES["fv"])
        figures.estimated_force_velocity(
            pts["release"],
            po=p.max_isometric_force,
            a=p.hill_a,
            b=p.hill_b,
            saturation=p.eccentric_saturation,
            path=out / FIGURES["fv"],
        )
    if pts["stiffness"] is not None and (~pts["stiffness"]["relaxed"]).any():
        figures.estimated_stiffness_force(
            pts["stiffness"], thesis.FIG2_6_SECF_LINES, pts["secf"], out / FIGURES["stiffness"]
        )
        drawn.append(FIGURES["stiffness"])
        if pts["secf"] is not None:
            drawn.append(FIGURES["secf"])
            po_t = thesis.FPL_MAX_ISOMETRIC_FORCE
            figures.estimated_secf(
                pts["secf"],
                law=lambda a: curves.secf_stiffness(
                    a, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
                ),
                thesis_law=lambda a: curves.secf_stiffness(
                    a,
                    thesis.SECF_PASSIVE_PER_PO * po_t,
                    thesis.SECF_GAIN_PER_PO * po_t,
                    thesis.SECF_ACTIVATION_EXPONENT,
                ),
                path=out / FIGURES["secf"],
            )
    return drawn


def _record_figure(out: Path, result: estimation.Result, session: Session) -> list[str]:
    """Fig. 2.2: the concentric release nearest the middle of the points' velocities (none
    without one); returns the names drawn."""
    rp = result.points["release"]
    if rp is None or rp["force"].size == 0:
        return []
    conc = np.flatnonzero(rp["direction"] == "concentric")
    if conc.size == 0:
        return []
    k = conc[np.argsort(rp["velocity"][conc])[conc.size // 2]]
    trial = next(t for t in session.trials if t.name == rp["trial"][k])
    point = {key: float(rp[key][k]) for key in ("time", "force", "velocity")}
    figures.quick_release_record(trial, point, out / FIGURES["record"])
    return [FIGURES["record"]]


def _num(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    return f"{value:.4g}"


IDENTIFIABILITY = """\
## What these protocols can and cannot identify

* **Identified**: Po, the force-length widths and peak angle (MVCs); Hill's a and b and
  Ps/Po (quick releases at two or more efforts); the SECf stiffness at each hold and its
  law's gain and exponent (quick stretches at three holds).
* **Not identified, kept from the base muscle** (each with its own provenance in
  `muscle.toml`): the activation time constants and the electromechanical delay (every
  protocol holds a constant effort, so the data carry no activation dynamics); the optimal
  fibre length Lo (only its ratio to the moment arm enters the MVC angles; Lo comes from
  morphometry); the tendon (its stiffness is removed *with* its stated law, as the thesis
  did); the passive SECf stiffness unless relaxed stretches measure a stiffness above the
  apparatus's (the model has no parallel elastic element, so a virtual subject's do not).
"""


def report(
    result: estimation.Result, session: Session, *, command: str, figures: list[str] = ()
) -> str:
    """report.md: every estimate beside the thesis's value; ``figures``: those drawn."""
    lines = [
        f"# Estimated {result.params.name.upper()} from `{session.folder}`",
        "",
        f"Command: `{command}`. Moment arm {result.points['moment_arm_m'] * 1e3:g} mm. "
        f"{len(session.trials)} trials: "
        + ", ".join(f"{len(session.of(p))} {p.value}" for p in type(session.trials[0].protocol))
        + ".",
        "",
        "| quantity | estimate | 95 % CI (bootstrap) | raw (before bias correction) | thesis "
        "| unit | trials | method |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in result.entries:
        ci = "—" if e.ci_low is None else f"{_num(e.ci_low)} – {_num(e.ci_high)}"
        lines.append(
            f"| `{e.name}` | {_num(e.value)} | {ci} | {_num(e.raw)} | {_num(e.thesis)} | {e.unit} "
            f"| {e.n_trials} | {e.method} |"
        )
    lines += ["", "## Notes: what was kept from the base muscle, what gave no data point", ""]
    lines += [f"* {n}" for n in result.notes] or ["* nothing"]
    lines += [
        "",
        "The thesis column: FPL of the thesis (Po 161.3 N, a 140 N, b 0.30 m/s, Ps 1.72 Po, "
        "SECf (17.32 + 157.82 act^0.399) Po/m; the SECf stiffness at a hold is the thesis law "
        "at the activation that hold has on the thesis's FPL; the F-L end points 0.64 / 0.65 "
        "and the peak angle 0.52 rad are stated (the project's kinematic reading of the "
        "thesis's FPL peaks at 0.551 rad: docs/model.md, the operating point); the widths are the "
        "project's reconstruction).",
        "",
        IDENTIFIABILITY,
        f"Files: `{MUSCLE_FILE}` (use it with `--muscle-file`), `{ESTIMATE}`, `{DIAGNOSTICS}` "
        "(each trial: used or not, and why)" + "".join(f", `{f}`" for f in figures) + ".",
        "",
    ]
    return "\n".join(lines)
