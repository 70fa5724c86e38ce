"""``forearm-sim reproduce``: every experiment on built-in data, figures and report.md."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from forearm_sim import figures, reconstruction, signals
from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.experiments import muscle as mx
from forearm_sim.musculotendon import Musculotendon
from forearm_sim.output import run_output, write_csv, write_experiment, write_json
from forearm_sim.parameters import fpl
from forearm_sim.scaling import ecrb


def _row(quantity, ours, thesis_value, note=""):
    return f"| {quantity} | {ours} | {thesis_value} | {note} |"


def _run(out: Path, run, quick: bool, figs=()):
    """Runs one experiment into ``out`` (summary, series, figures, recording unless quick)."""
    with run_output(out) as d:
        result = run(None if quick else d / "run.rrd")
        write_csv(d / "timeseries.csv", result.columns)
        for fig in figs:
            fig(d, result)
        write_json(d / "summary.json", result.summary)
    return result


def stiffness_protocol(out: Path, *, progress=None, quick: bool = False) -> list[dict]:
    """The series-stiffness protocol into ``out``: stiffness.csv, summary.json, figures."""
    from forearm_sim import curves
    from forearm_sim.experiments import stiffness

    kwargs = {"rotations": stiffness.ROTATIONS[:1]} if quick else {}
    p = fpl()

    def law(a):
        return curves.secf_stiffness(
            a, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
        )

    with run_output(out) as d:
        rows, series = stiffness.protocol(
            progress=progress, rrd=None if quick else d / "run.rrd", **kwargs
        )
        write_csv(d / "timeseries.csv", series)
        cols = stiffness.table_columns(rows)
        cols["direction"] = [1.0 if v == "stretch" else -1.0 for v in cols["direction"]]
        write_csv(
            d / "stiffness.csv",
            {
                ("direction_stretch1_release-1" if k == "direction" else k): v
                for k, v in cols.items()
            },
        )
        figures.stiffness_force(rows, d / "fig2_6_stiffness_force.png")
        figures.recovered_secf(rows, law, d / "fig2_10_recovered_secf.png")
        write_json(
            d / "summary.json",
            {
                "experiment": "stiffness_protocol",
                "trials": rows,
                "repeats_note": "deterministic model: the thesis's 5 "
                "repeats per condition are identical, run once",
                "recording": "run.rrd holds the 10 deg / 30 ms stretch from 0.75 N m",
            },
        )
    return rows


def backhand(
    out: Path,
    *,
    group=None,
    input=None,
    emg=None,
    variants=None,
    flexion_column="flexion",
    deviation_column="deviation",
    emg_max=None,
    record: bool = True,
    max_duration=None,
):
    """Replays one stroke into ``out``: summary.json (per variant), timeseries.csv,
    run.rrd and figures 4.1-4.7. Returns (stroke, replays)."""
    from forearm_sim.experiments import backhand as bh

    variants = list(bh.Variant) if variants is None else [bh.Variant(v) for v in variants]
    with run_output(out) as d:
        if callable(emg_max):  # read inside the scratch: a bad file clears old results too
            emg_max = emg_max()
        stroke = (
            bh.builtin_stroke(group)
            if group is not None
            else bh.load_stroke(
                input,
                emg=emg,
                flexion_column=flexion_column,
                deviation_column=deviation_column,
                emg_max=emg_max,
                max_duration=max_duration,
            )
        )
        replays = bh.replay(stroke, variants)
        write_csv(d / "timeseries.csv", bh.columns(replays))
        if record:
            bh.record(replays, d / "run.rrd")
        name = group or stroke.source
        first = next(iter(replays.values()))
        figures.backhand_inputs({name: first}, d / "fig4_1_inputs.png")
        figures.backhand_force(
            {name: replays.get(bh.Variant.DYNAMIC, first)}, d / "fig4_2_force.png"
        )
        figures.backhand_length_change({name: first}, d / "fig4_3_length_change.png")
        figures.backhand_variants(
            replays, f"ECRB force by variant ({name})", d / "fig4_4_variants.png"
        )
        figures.backhand_elements(
            replays.get(bh.Variant.DYNAMIC, first),
            f"ECRB element lengths ({name})",
            d / "fig4_6_elements.png",
        )
        write_json(d / "summary.json", bh.summary(replays, stroke))
    return stroke, replays


def reproduce(
    out: Path, *, progress=lambda name, start: None, quick: bool = False, bar=None
) -> Path:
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
    write_experiment(
        out / "element_curves",
        curve_summary,
        None,
        figures=[
            lambda d: figures.force_length(curves, d / "fig2_1_force_length.png"),
            lambda d: figures.force_velocity(curves, d / "fig2_3_force_velocity.png"),
            lambda d: figures.tendon_stress_strain(curves, d / "fig2_5_tendon_stress_strain.png"),
            lambda d: figures.secf_stiffness(curves, d / "fig2_9_secf_stiffness.png"),
            lambda d: figures.fv_ecrb_fpl(curves, d / "fig3_5_fv_ecrb_vs_fpl.png"),
        ],
    )
    rows += [
        _row("FPL Vmax = b·Po/a (m/s)", f"{p_fpl.max_shortening_velocity:.3f}", "0.346 (derived)"),
        _row("ECRB Vmax (m/s)", f"{p_ecrb.max_shortening_velocity:.3f}", "1.003 (derived)"),
        _row(
            "SECf stiffness, act 0 / 1 (N/mm)",
            f"{p_fpl.secf_stiffness_passive / 1e3:.2f} / {p_fpl.secf_stiffness_max / 1e3:.1f}",
            "2.79 / 28.2",
        ),
        _row(
            "tendon line fit σ = m·ε + c (MPa, %)",
            f"m = {fit.slope_mpa_per_percent:.2f}, c = {fit.intercept_mpa:.2f}",
            "lost (digest: ≈12.1, −6.7)",
            "reconstructed",
        ),
        _row(
            "ECRB Po, a, b",
            f"{p_ecrb.max_isometric_force:.1f} N, {p_ecrb.hill_a:.1f} N, {p_ecrb.hill_b:.3f} m/s",
            "199.4 N, 173.6 N, 0.873 m/s",
            "a from PCSA ratio 1.236 (thesis rounds to 1.24)",
        ),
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
        out / "mvc_torque_angle",
        ta_summary,
        {
            "angle_rad": ta.angle,
            "force_N": ta.force,
            "torque_Nm": ta.torque,
            "cc_length_m": ta.cc_length,
        },
        figures=[lambda d: figures.torque_angle(ta, d / "torque_angle.png")],
    )
    rows += [
        _row("MVC torque peak angle (rad)", f"{peak_angle:.3f}", "0.52"),
        _row(
            "MVC torque at 0° / 60° (of peak)",
            f"{ta_summary['torque_rel_at_0deg']:.3f} / {ta_summary['torque_rel_at_60deg']:.3f}",
            "0.64 / 0.65",
        ),
        _row("MVC peak torque (N m)", f"{ta.torque.max():.3f}", "1.39"),
    ]

    for shape in ("slow", "fast"):
        progress(f"isometric contraction in MuJoCo, {shape.upper()} (figs. 3.6, 3.7)", start)
        t, u = signals.isometric_stimulation(shape)
        name = f"isometric_{shape}"
        res = _run(
            out / name,
            lambda rrd, t=t, u=u, name=name: X.isometric(t, u, name=name, rrd=rrd),
            quick,
            [
                lambda d, r, name=name: figures.contraction(
                    r.columns, "fpl", name, d / f"{name}.png"
                )
            ],
        )
        alone = mx.preset_isometric(shape).summary()
        s = res.summary
        rows.append(
            _row(
                f"isometric {shape.upper()}: peak force (N), time to peak (s)",
                f"{s['peak_force_N']:.1f}, {s['time_to_peak_s']:.3f}",
                "time courses only (EMG not published)",
                f"synthetic stimulation; muscle alone (no MuJoCo): {alone['peak_force_N']:.1f} N",
            )
        )

    inertia_results = []
    for load in X.LOAD_NAMES:
        progress(f"inertial load {load} (figs. 3.12-3.14)", start)
        inertia_results.append(
            _run(out / f"inertia_{load}", lambda rrd, load=load: X.inertia(load, rrd=rrd), quick)
        )
    figures.inertia_kinematics(inertia_results, out / "fig3_12_14_inertia.png")
    rows.append(
        _row(
            "inertia small / medium / large: peak velocity (rad/s) at time (s)",
            " / ".join(
                "{:.1f} at {:.3f}".format(
                    r.summary["peak_velocity_rad_s"], r.summary["time_of_peak_velocity_s"]
                )
                for r in inertia_results
            ),
            "peak velocity falls, its time rises with inertia (model ran ahead of the data)",
            "largest MuJoCo vs impulse-momentum angle difference: "
            + ", ".join(
                f"{r.summary['impulse_momentum_max_angle_diff_rad']:.2e} rad"
                for r in inertia_results
            ),
        )
    )

    progress("series-stiffness protocol (figs. 2.6, 2.10)", start)
    table = stiffness_protocol(out / "stiffness_protocol", progress=bar, quick=quick)
    small = [
        r
        for r in table
        if r["amplitude_deg"] == min(x["amplitude_deg"] for x in table)
        and r["direction"] == "stretch"
    ]
    rows.append(
        _row(
            "smallest stretch: static / model series stiffness (N/mm) at 0.25, 0.75, 1.25 N m",
            ", ".join(
                f"{r['static_stiffness_N_per_mm']:.1f}/{r['model_series_stiffness_N_per_mm']:.1f}"
                for r in small
            ),
            "passive 2.79 N/mm; stiffness rises with force (fig. 2.6)",
            "static < series: the CC lengthens during and after the ramp (F-V)",
        )
    )

    progress("ECRB stimulation train (fig. 3.15)", start)
    stim = _run(
        out / "stimulate_ecrb",
        lambda rrd: X.stimulate(rrd=rrd),
        quick,
        [lambda d, r: figures.stimulation_torques(r, d / "fig3_15_torques.png")],
    )
    rows.append(
        _row(
            "ECRB extension / radial-deviation torque ratio",
            f"{stim.summary['torque_ratio']:.3f} (peak), "
            f"{stim.summary['torque_ratio_end_of_train']:.3f} (end)",
            "measured 1.6 (peak), 1.46 (end); model = moment-arm ratio 1.28",
            "reconstructed moment arms 15.0 / 11.7 mm",
        )
    )

    stretches = []
    for amp in (3.0, 10.0):
        progress(f"ECRB quick stretch {amp:g} deg in 100 ms (fig. 3.16)", start)
        stretches.append(
            _run(
                out / f"stretch_ecrb_{amp:g}deg",
                lambda rrd, amp=amp: X.stretch(
                    muscle="ecrb", amplitude_deg=amp, duration_ms=100.0, torque_nm=0.3, rrd=rrd
                ),
                quick,
            )
        )
    figures.quick_stretch(stretches, out / "fig3_16_quick_stretch.png")
    rows.append(
        _row(
            "ECRB quick stretch 3° / 10° from 0.3 N m: static stiffness (N m/rad)",
            " / ".join(f"{r.summary['static_stiffness_Nm_per_rad']:.3f}" for r in stretches),
            "time courses only (inertia, passive stiffness not printed)",
            "total torque incl. hand inertia 3.0e-3 kg m² and passive 0.5 N m/rad (reconstructed)",
        )
    )

    strokes = {}
    for group in ("novice", "advanced"):
        progress(f"backhand replay, {group} (figs. 4.1-4.7)", start)
        _, replays = backhand(out / f"backhand_{group}", group=group, record=not quick)
        strokes[group] = replays
        s = {v.value: r.summary() for v, r in replays.items()}
        rows.append(
            _row(
                f"backhand {group}: peak ECRB force (N), dynamic / isometric / FE only / RUD only",
                " / ".join(f"{s[v]['peak_force_N']:.1f}" for v in s),
                f"{ {'novice': 65.33, 'advanced': 89.9}[group] } (dynamic)",
                "dynamic peak is the calibration target of the reconstructed EMG amplitude; "
                f"peak {s['dynamic']['peak_force_time_rel_impact_s'] * 1e3:.0f} ms after impact, "
                f"length change at impact {s['dynamic']['mtu_length_change_at_impact_mm']:.1f} mm",
            )
        )
    figures.backhand_force(
        {g: r[next(iter(r))] for g, r in strokes.items()}, out / "fig4_2_backhand_force.png"
    )
    figures.backhand_length_change(
        {g: r[next(iter(r))] for g, r in strokes.items()}, out / "fig4_3_backhand_length_change.png"
    )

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
    lines += [
        "Figures: `element_curves/` (2.1, 2.3, 2.5, 2.9, 3.5), `mvc_torque_angle/`, "
        "`isometric_*/` (3.6, 3.7), `fig3_12_14_inertia.png`, `stiffness_protocol/` (2.6, "
        "2.10), `stimulate_ecrb/` (3.15), `fig3_16_quick_stretch.png`, `backhand_*/`, "
        "`fig4_2_backhand_force.png` and `fig4_3_backhand_length_change.png` (4.1-4.7). "
        + (
            "Recordings were skipped (--quick)."
            if quick
            else "Each MuJoCo run has a rerun recording `run.rrd` (open with `rerun run.rrd`)."
        ),
        "",
    ]
    report.write_text("\n".join(lines))
    progress("done", start)
    return report
