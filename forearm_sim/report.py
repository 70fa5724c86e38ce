"""``forearm-sim reproduce``: every experiment on built-in data, figures and report.md."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from forearm_sim import figures, reconstruction
from forearm_sim.experiments import muscle as mx
from forearm_sim.musculotendon import Musculotendon
from forearm_sim.output import write_experiment, write_json
from forearm_sim.parameters import fpl
from forearm_sim.scaling import ecrb


def _row(quantity, ours, thesis_value, note=""):
    return f"| {quantity} | {ours} | {thesis_value} | {note} |"


def reproduce(out: Path, *, progress=lambda name, start: None) -> Path:
    """Runs the muscle-level experiments into ``out`` and writes ``out/report.md``.

    Returns:
        The report path.
    """
    start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.md"
    if report.exists():
        report.unlink()  # an old report must not outlive a failed run
    p_fpl, p_ecrb = fpl(), ecrb()
    rows = []

    progress("element curves (figs. 2.1, 2.3, 2.5, 2.9, 3.5)", start)
    curves = mx.element_curves(p_fpl, p_ecrb)
    fit = reconstruction.tendon_line_fit()
    curve_summary = {
        "fpl_max_shortening_velocity_m_per_s": p_fpl.max_shortening_velocity,
        "ecrb_max_shortening_velocity_m_per_s": p_ecrb.max_shortening_velocity,
        "secf_stiffness_passive_N_per_mm": p_fpl.secf_stiffness_passive / 1e3,
        "secf_stiffness_max_N_per_mm": p_fpl.secf_stiffness_max / 1e3,
        "tendon_line_slope_MPa_per_percent": fit.slope_mpa_per_percent,
        "tendon_line_intercept_MPa": fit.intercept_mpa,
        "tendon_strain_at_po_percent": float(
            reconstruction.thesis_strain(p_fpl.max_isometric_force / p_fpl.tendon_csa)[0] * 100
        ),
        "fl_points": [list(p) for p in curves.fl_points],
        "fl_width_short": p_fpl.fl_width_short,
        "fl_width_long": p_fpl.fl_width_long,
    }
    write_experiment(out, "element_curves", curve_summary, None, figures=[
        lambda d: figures.force_length(curves, d / "fig2_1_force_length.png"),
        lambda d: figures.force_velocity(curves, d / "fig2_3_force_velocity.png"),
        lambda d: figures.tendon_stress_strain(curves, d / "fig2_5_tendon_stress_strain.png"),
        lambda d: figures.secf_stiffness(curves, d / "fig2_9_secf_stiffness.png"),
        lambda d: figures.fv_ecrb_fpl(curves, d / "fig3_5_fv_ecrb_vs_fpl.png"),
    ])
    rows += [
        _row("FPL Vmax = b·Po/a (m/s)", f"{p_fpl.max_shortening_velocity:.3f}", "0.346 (derived)"),
        _row("ECRB Vmax (m/s)", f"{p_ecrb.max_shortening_velocity:.3f}", "1.003 (derived)"),
        _row("SECf stiffness, act 0 / 1 (N/mm)",
             f"{p_fpl.secf_stiffness_passive / 1e3:.2f} / {p_fpl.secf_stiffness_max / 1e3:.1f}",
             "2.79 / 28.2"),
        _row("tendon line fit σ = m·ε + c (MPa, %)",
             f"m = {fit.slope_mpa_per_percent:.2f}, c = {fit.intercept_mpa:.2f}",
             "lost (digest: ≈12.1, −6.7)", "reconstructed"),
        _row("ECRB Po, a, b", f"{p_ecrb.max_isometric_force:.1f} N, {p_ecrb.hill_a:.1f} N, "
             f"{p_ecrb.hill_b:.3f} m/s", "199.4 N, 173.6 N, 0.873 m/s",
             "a from PCSA ratio 1.236 (thesis rounds to 1.24)"),
    ]

    progress("MVC torque-angle (thumb)", start)
    ta = mx.mvc_torque_angle(Musculotendon(p_fpl))
    peak_angle = float(ta.angle[np.argmax(ta.torque)])
    ta_summary = {
        "peak_angle_rad": peak_angle,
        "peak_torque_Nm": float(ta.torque.max()),
        "torque_rel_at_0deg": ta.at(0.0),
        "torque_rel_at_60deg": ta.at(np.radians(60.0)),
    }
    write_experiment(
        out, "mvc_torque_angle", ta_summary,
        {"angle_rad": ta.angle, "force_N": ta.force, "torque_Nm": ta.torque,
         "cc_length_m": ta.cc_length},
        figures=[lambda d: figures.torque_angle(ta, d / "torque_angle.png")],
    )
    rows += [
        _row("MVC torque peak angle (rad)", f"{peak_angle:.3f}", "0.52"),
        _row("MVC torque at 0° / 60° (of peak)",
             f"{ta_summary['torque_rel_at_0deg']:.3f} / {ta_summary['torque_rel_at_60deg']:.3f}",
             "0.64 / 0.65"),
        _row("MVC peak torque (N m)", f"{ta.torque.max():.3f}", "1.39"),
    ]

    for shape in ("slow", "fast"):
        progress(f"isometric contraction, {shape.upper()} (figs. 3.6, 3.7)", start)
        res = mx.preset_isometric(shape)
        s = res.summary()
        write_experiment(out, res.name, s, res.columns(),
                         figures=[lambda d, r=res: figures.isometric(r, d / f"{r.name}.png")])
        rows.append(_row(
            f"isometric {shape.upper()}: peak force (N), time to peak (s)",
            f"{s['peak_force_N']:.1f}, {s['time_to_peak_s']:.3f}",
            "time courses only (EMG not published)",
            f"synthetic stimulation peak {s['peak_stimulation']:.2f}; act·FL(L_cc)·Po at "
            f"the peak = {s['isometric_capacity_at_peak_N']:.1f} N",
        ))

    lines = [
        "# forearm-sim reproduction report",
        "",
        "Our results beside the figures the thesis states (Riek 1996). Each experiment's "
        "directory holds `summary.json`, its data and figures.",
        "",
        "| quantity | ours | thesis | note |",
        "|---|---|---|---|",
        *rows,
        "",
    ]
    write_json(out / "reproduce.json", {"experiments": ["element_curves", "mvc_torque_angle",
                                                        "isometric_slow", "isometric_fast"],
                                        "elapsed_s": time.perf_counter() - start})
    report.write_text("\n".join(lines))
    progress("done", start)
    return report
