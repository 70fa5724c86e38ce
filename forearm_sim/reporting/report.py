"""``forearm-sim reproduce``: every experiment on built-in data, figures and report.md."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from forearm_sim import thesis
from forearm_sim.experiments import mujoco_runs
from forearm_sim.experiments import muscle as muscle_experiments
from forearm_sim.io.output import (
    RunResult,
    run_output,
    write_csv,
    write_json,
    write_run,
)
from forearm_sim.muscle import reconstruction, signals
from forearm_sim.muscle.musculotendon import Musculotendon, reference_mtu_length
from forearm_sim.muscle.parameters import ForceLengthAxis, fpl
from forearm_sim.muscle.scaling import ecrb
from forearm_sim.reporting import figures
from forearm_sim.reporting import verdict as v


def _row(quantity, ours, thesis_value, source, verdict, note=""):
    return f"| {quantity} | {ours} | {thesis_value} | {source} | {verdict} | {note} |"


def _stiffness_section(table: list[dict]) -> list[str]:
    """The report's per-condition fibre-stiffness table (stretches) and what it shows."""
    from forearm_sim.experiments.mujoco_runs import LATE_WINDOW

    stretches = [r for r in table if r["direction"] == "stretch"]
    window = (stretches[0]["static_window_start_ms"], stretches[0]["static_window_end_ms"])
    late_ms = f"{LATE_WINDOW[0] * 1e3:g}-{LATE_WINDOW[1] * 1e3:g} ms"
    settle = max(r["motor_settle_ms"] for r in table)
    holds = " / ".join(f"{a:.3f}" for a in sorted({r["activation"] for r in stretches}))
    fl_slope = max(abs(r["fl_slope_N_per_mm"]) for r in stretches)
    lines = [
        "## Fibre stiffness (fig. 2.6): the model's recovered kf beside the thesis's",
        "",
        "Per condition (stretches), kf = kt·kT/(kt − kT) recovered from the model's static "
        f"stiffness kT read {window[0]:g}-{window[1]:g} ms after the ramp, once the model's "
        f"motor has settled (within {settle:.2f} ms of the ramp's end in every trial); "
        f"beside it kf at the ramp's end and {late_ms} after it, the thesis's fig. 2.6 line "
        "(ch. 2 §3.5) at the same force and the model's SECf law (fig. 2.9) at the hold "
        "activation. Nothing is fitted to fig. 2.6. The verdict is on the static kf, with a "
        f"tolerance of {FIG2_6_TOLERANCE:.0%} beyond the printed digits (our choice: the "
        "thesis's lines are fits to five repeats whose scatter it does not print). All "
        "trials, releases too, are in `stiffness_protocol/stiffness.csv`.",
        "",
        f"| hold (N m) | activation | rotation | kf static (N/mm) | kf ramp end | kf {late_ms} "
        "| thesis fig. 2.6 | model SECf law | CC share of stretch (static) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in stretches:
        fig26 = r["thesis_fig2_6_secf_stiffness_N_per_mm"]
        kf = r["recovered_secf_stiffness_N_per_mm"]
        lines.append(
            f"| {r['torque_Nm']:g} | {r['activation']:.3f} | {r['amplitude_deg']:g}° in "
            f"{r['duration_ms']:g} ms | {kf:.1f} | "
            f"{r['recovered_secf_stiffness_ramp_end_N_per_mm']:.1f} | "
            f"{r['recovered_secf_stiffness_late_N_per_mm']:.1f} | {fig26:.1f} | "
            f"{r['secf_stiffness_N_per_mm']:.1f} | {r['cc_share_of_stretch_static']:.0%} | "
            f"{v.compare(kf, f'{fig26:.1f}', tolerance=FIG2_6_TOLERANCE)} |"
        )
    late = [r["cc_share_of_stretch_late"] for r in stretches]
    ratio = [
        r["secf_stiffness_N_per_mm"] / r["recovered_secf_stiffness_late_N_per_mm"]
        for r in stretches
    ]
    above = max(
        stretches,
        key=lambda r: r["thesis_fig2_6_secf_stiffness_N_per_mm"] / r["secf_stiffness_N_per_mm"],
    )
    largest = max(r["amplitude_deg"] for r in stretches)
    ramp_end_gap = max(
        abs(
            r["recovered_secf_stiffness_ramp_end_N_per_mm"]
            / r["thesis_fig2_6_secf_stiffness_N_per_mm"]
            - 1
        )
        for r in stretches
        if r["amplitude_deg"] == largest
    )
    lines += [
        "",
        "Why they differ. (1) *The CC yields*: under the stretch the CC force rises above "
        "its isometric value and the eccentric F-V branch lets the CC lengthen, so part of "
        "the imposed length change is not in the springs and the recovered kf is below the "
        "SECf law, the more so the later it is read and the larger the rotation: "
        f"{late_ms} after the ramp the CC takes {min(late):.0%}-{max(late):.0%} of the "
        f"stretch and kf is {min(ratio):.1f}-{max(ratio):.1f}x below the law. Reading the "
        "static stiffness as soon as the motor has settled keeps this part small. (2) *The "
        f"hold activations* are {holds} (stated 0.18 / 0.54 / 0.90), so the SECf law is "
        "evaluated where the thesis's was; on the kinematic axis F-L also answers the "
        f"stretch at once, by at most {fl_slope:.2f} N/mm (its slope near 1.01 Lo), which "
        "the recovered kf includes. (3) *The thesis's own lines*: its fig. 2.6 lines rise "
        "above its fig. 2.9 SECf law at small rotations and high forces "
        f"(e.g. {above['thesis_fig2_6_secf_stiffness_N_per_mm']:.1f} against "
        f"{above['secf_stiffness_N_per_mm']:.1f} N/mm at {above['initial_force_N']:.0f} N, "
        f"{above['amplitude_deg']:g}°); the model uses the fig. 2.9 law as stated, and a "
        "kf recovered from it cannot exceed it."
        + (
            f" For the largest rotation ({largest:g}°) the ramp-end value is within "
            f"{ramp_end_gap:.0%} of the fig. 2.6 line at every force."
            if len({r["amplitude_deg"] for r in stretches}) > 1
            else ""
        ),
        "",
    ]
    return lines


def sensitivity(
    out: Path, *, stim=None, changes_pct=None, emg_max=None, max_duration=None, muscle_file=None
):
    """Appendix A into ``out``: sensitivity.csv, summary.json, figures. Returns the rows.

    ``muscle_file``: an FPL muscle file to start from (:func:`sensitivity.base_muscle`).
    """
    from forearm_sim.experiments import sensitivity as sa
    from forearm_sim.io import tables

    changes_pct = sa.CHANGES_PCT if changes_pct is None else changes_pct
    with run_output(out) as d:
        muscle = sa.base_muscle(muscle_file=muscle_file)
        if stim is not None:  # read inside the scratch: a bad file leaves no results
            if callable(emg_max):
                emg_max = emg_max()
            kwargs = {} if max_duration is None else {"max_duration": max_duration}
            t, u = tables.read_stimulation(stim, emg_max=emg_max, **kwargs)
            rows = sa.one_at_a_time(muscle=muscle, time=t, stimulation=u, changes_pct=changes_pct)
        else:
            rows = sa.one_at_a_time(muscle=muscle, changes_pct=changes_pct)
        write_csv_rows(d / "sensitivity.csv", sa.table(rows))
        figures.sensitivity_force_time(rows, d / "figA_force_time.png")
        figures.sensitivity_peak_change(rows, d / "figA_peak_change.png")
        summary = sa.summary(rows)
        largest = max(abs(c) for c in summary["changes_pct"])
        figures.tornado(
            {
                p: tuple(
                    next(r.peak_change_pct for r in rows if r.parameter == p and r.change_pct == c)
                    for c in (-largest, largest)
                )
                for p in summary["parameters"]
            },
            xlabel=f"Change in peak force for a ±{largest:g} % change (%)",
            title="Appendix A: one-at-a-time sensitivity (tornado)",
            path=d / "tornado.png",
        )
        summary["stimulation"] = str(stim) if stim is not None else "reconstructed twitch"
        if muscle_file is not None:
            summary["muscle_file"] = str(muscle_file)
        write_json(d / "summary.json", summary)
    return rows


def write_csv_rows(path: Path, columns: dict[str, list]) -> None:
    """A CSV whose columns may hold text (names) as well as numbers."""
    names = list(columns)
    lines = [",".join(names)]
    for row in zip(*columns.values()):
        lines.append(",".join(v if isinstance(v, str) else f"{v:.10g}" for v in row))
    Path(path).write_text("\n".join(lines) + "\n")


def _sensitivity_section(rows) -> list[str]:
    base = rows[0]
    largest = max(abs(r.change_pct) for r in rows)
    params = list(dict.fromkeys(r.parameter for r in rows[1:]))
    lines = [
        "## Sensitivity (appendix A): one parameter at a time",
        "",
        f"FPL isometric at 0.52 rad, the reconstructed twitch-like contraction: base peak "
        f"{base.peak_force_rel:.4f} Po against 0.557 Po, appendix A's base value as "
        "given to this project with the appendix's protocol (the excerpt itself withholds "
        "the appendix's results): "
        + v.compare(base.peak_force_rel, "0.557", construction=True)
        + " (the contraction's amplitude is calibrated to it, reconstruction 11). Each "
        "parameter is changed by ±5, 10, 25, 50 % with all else fixed. The changes of the "
        "peak: "
        + v.no_number(
            "the thesis's (appendix A, tables A1-A3, figs. A1-A8) are withheld from the excerpt"
        )
        + ". Figures in `sensitivity/`.",
        "",
        "| parameter | "
        + " | ".join(f"{c:+g} %" for c in sorted({r.change_pct for r in rows[1:]}))
        + " |",
        "|---|" + "---|" * len({r.change_pct for r in rows[1:]}),
    ]
    for p in params:
        sel = sorted((r for r in rows if r.parameter == p), key=lambda r: r.change_pct)
        lines.append(f"| {p} | " + " | ".join(f"{r.peak_change_pct:+.2f}" for r in sel) + " |")
    order = sorted(
        params,
        key=lambda p: -max(abs(r.peak_change_pct) for r in rows if r.parameter == p),
    )
    lines += [
        "",
        f"Change of the peak force, %. Largest effect at ±{largest:g} %: "
        + ", ".join(order)
        + " (most to least).",
        "",
    ]
    return lines


def stiffness_protocol(out: Path, *, progress=None, quick: bool = False) -> list[dict]:
    """The series-stiffness protocol into ``out``: stiffness.csv, summary.json, figures."""
    from forearm_sim.experiments import stiffness
    from forearm_sim.muscle import curves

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


@dataclasses.dataclass(frozen=True)
class _Backhand:
    """A replay as :func:`forearm_sim.io.output.write_run` writes it, with its inputs."""

    name: str
    summary: dict
    columns: dict
    stroke: object  # backhand.Stroke
    replays: dict  # Variant -> backhand.Replay, of the figures' muscle
    muscle: str  # the first driven muscle (ECRB for the thesis's strokes)
    every: dict  # muscle -> Variant -> backhand.Replay, every wrist muscle


def backhand(
    out: Path,
    *,
    group=None,
    input=None,
    emg=None,
    emg_column=None,
    variants=None,
    flexion_column="flexion",
    deviation_column="deviation",
    emg_max=None,
    record: bool = True,
    relaxed_start: bool = False,
    max_duration=None,
    formats=("csv",),
):
    """Replays one stroke into ``out``: summary.json (per muscle and variant),
    timeseries.csv, run.rrd and figures 4.1-4.7 (of the first driven muscle, ECRB for the
    thesis's strokes). Returns (stroke, that muscle's replays by variant)."""
    from forearm_sim.experiments import backhand as replay

    variants = list(replay.Variant) if variants is None else [replay.Variant(v) for v in variants]

    def run(rrd):
        # Files are read here, inside the scratch: a bad file clears old results too.
        stroke = (
            replay.builtin_stroke(group)
            if group is not None
            else replay.load_stroke(
                input,
                emg=emg,
                emg_column=emg_column,
                flexion_column=flexion_column,
                deviation_column=deviation_column,
                emg_max=emg_max() if callable(emg_max) else emg_max,
                max_duration=max_duration,
            )
        )
        every = replay.replay_all(stroke, variants, relaxed_start=relaxed_start)
        if rrd is not None:
            replay.record(every, rrd)
        name = f"backhand {group or stroke.source}"
        muscle = next(m for m, r in every.items() if next(iter(r.values())).driven)
        return _Backhand(
            name,
            replay.summary(every, stroke),
            replay.columns(every),
            stroke,
            every[muscle],
            muscle,
            every,
        )

    def draw(d: Path, r: _Backhand) -> None:
        replays, name, label = r.replays, group or r.stroke.source, r.muscle.upper()
        first = next(iter(replays.values()))
        dynamic = replays.get(replay.Variant.DYNAMIC, first)
        # Thesis figure numbers only for the thesis's (reconstructed) strokes.
        fig = "Fig. 4.{} " if group is not None else ""
        what = f"({name}, reconstructed)" if group is not None else f"({name})"
        figures.backhand_inputs(
            {name: first}, d / "fig4_1_inputs.png", title=f"{fig.format(1)}backhand inputs {what}"
        )
        figures.backhand_force(
            {name: dynamic}, d / "fig4_2_force.png", title=f"{fig.format(2)}{label} force {what}"
        )
        figures.backhand_length_change(
            {name: first},
            d / "fig4_3_length_change.png",
            title=f"{fig.format(3)}{label} length change {what}",
        )
        figures.backhand_length_change(
            {
                m.upper(): by.get(replay.Variant.DYNAMIC, next(iter(by.values())))
                for m, by in r.every.items()
            },
            d / "fig4_3_all_muscles.png",
            title=f"{fig.format(3)}length change of every wrist muscle\n{what}",
        )
        figures.backhand_variants(
            replays,
            f"{fig.format(VARIANTS_FIGURE.get(group, 4))}{label} force by variant {what}",
            d / "fig4_4_variants.png",
        )
        figures.backhand_elements(
            dynamic,
            f"{fig.format(ELEMENTS_FIGURE.get(group, 6))}{label} element lengths {what}",
            d / "fig4_6_elements.png",
        )

    r = write_run(out, run, figures=[draw], record=record, formats=formats)
    return r.stroke, r.replays


ISOMETRIC_SHAPES = ("slow", "fast")
OCR_VELOCITY_TICK = 20.0  # rad/s: the largest tick on figs. 3.12-3.14's velocity axes (OCR)
FIG2_6_TOLERANCE = 0.10  # relative; the report's stiffness section says why
MVC_ANGLE_SPACING = np.radians(6.0)  # rad: the 11 MVC angles over 0-60 deg, ch. 2 §2.2
STRETCH_AMPLITUDES_DEG = (3.0, 10.0)
BACKHAND_GROUPS = ("novice", "advanced")
# The thesis's figure of each group (the files keep one name for both groups).
VARIANTS_FIGURE = {"advanced": 4, "novice": 5}
ELEMENTS_FIGURE = {"novice": 6, "advanced": 7}


def strength(out: Path, *, step_deg: float = 5.0, **folder):
    """The wrist strength map into ``out``: strength.csv (one row per posture),
    summary.json, the map's figure and the prime movers' moment arms beside the source's.
    ``folder``: :func:`forearm_sim.io.output.write_run`'s ``command``, ``inputs`` and
    ``force``. Returns the :class:`forearm_sim.experiments.strength.StrengthMap`."""
    from forearm_sim.experiments import strength as st
    from forearm_sim.io.output import write_csv

    muscles = st.wrist_muscles()
    smap = st.wrist_strength_map(step_deg, muscles)
    arms = {m.name: m.dl_dq for m in muscles}
    source = st.moment_arm_sources()
    summary = {"experiment": "strength", "step_deg": step_deg, **smap.to_json()}
    summary["published"] = {
        g: {"mean_Nm": v.mean, "sd_Nm": v.sd, "where": v.where} for g, v in st.DELP_1996.items()
    }
    write_run(
        out,
        lambda rrd: RunResult("strength", summary),
        record=False,
        **folder,
        figures=[
            lambda d, r: write_csv(d / "strength.csv", smap.columns),
            lambda d, r: figures.strength_map(smap, st.DELP_1996, d / "strength_map.png"),
            lambda d, r: figures.wrist_moment_arms(
                {m: a for m, a in arms.items() if m in source["flexion"][1]},
                source,
                d / "moment_arms.png",
            ),
        ],
    )
    return smap


# What the measured moments of each group include that the five-muscle map lacks (the
# muscles crossing the wrist beyond the prime movers, by their main actions).
MISSING = {
    "flexors": "FDS, FDP, FPL and PL",
    "extensors": "EDC, EDM, EIP and EPL",
    "radial_deviators": "APL, EPB and EPL",
    "ulnar_deviators": "EDM's and EDC's share",
}


def _strength_section(smap) -> list[str]:
    from forearm_sim.experiments import strength as st

    lines = [
        "## Wrist strength map: the five prime movers at MVC",
        "",
        "ECRL, ECU, FCR and FCU are scaled from FPL by the thesis's rule with the OpenSim "
        "wrist model's architecture as ratios to its ECRB (Gonzalez, Buchanan & Delp 1997; "
        "Lieber et al. 1990), on capstans at that model's neutral-wrist moment arms "
        "(`strength/moment_arms.png` sets them beside the source's over the range). Group "
        "torques are the sums of the fully active members' torques (`strength/`). The "
        "published values are maximal moments of 10 healthy adult males (Delp, Grierson & "
        "Buchanan 1996, J Biomech 29:1371): the moments of *every* muscle crossing the "
        "wrist, the finger and thumb flexors and extensors included, which the map lacks; "
        "those add most to flexion (FDS, FDP, FPL, PL). Our subject is the thesis's (ECRB Po "
        "199.4 N at 51.4 N/cm^2), theirs are ten men measured in vivo.",
        "",
        "| group (members) | ours: peak (posture) | ours: neutral | Delp et al. 1996: "
        "mean ± SD | verdict |",
        "|---|---|---|---|---|",
    ]
    summary = smap.to_json()["groups"]
    for g, m in st.DELP_1996.items():
        s = summary[g]
        lines.append(
            f"| {g.replace('_', ' ')} ({', '.join(x.upper() for x in s['members'])}) | "
            f"{s['peak_torque_Nm']:.2f} N m ({s['peak_flexion_deg']:+.0f}° flexion, "
            f"{s['peak_deviation_deg']:+.0f}° ulnar) | {s['neutral_torque_Nm']:.2f} N m | "
            f"{m.mean} ± {m.sd} N m ({m.where}) | "
            + v.within_sd(
                s["peak_torque_Nm"],
                m.mean,
                m.sd,
                reason=f"the measurement also includes {MISSING[g]}, which the map lacks, "
                "so ours should be lower and an agreement is partly by chance",
            )
            + " |"
        )
    lines.append("")
    return lines


# reproduce's steps in the order it runs them, so a progress display knows the total.
REPRODUCE_STEPS = (
    "element curves (figs. 2.1, 2.3, 2.5, 2.9, 3.5)",
    "MVC torque-angle (thumb)",
    *(f"isometric contraction in MuJoCo, {s.upper()} (figs. 3.6, 3.7)" for s in ISOMETRIC_SHAPES),
    *(f"inertial load {load} (figs. 3.12-3.14)" for load in mujoco_runs.LOAD_NAMES),
    "sensitivity, one at a time (appendix A)",
    "series-stiffness protocol (figs. 2.6, 2.10)",
    "ECRB stimulation train (fig. 3.15)",
    *(f"ECRB quick stretch {a:g} deg in 100 ms (fig. 3.16)" for a in STRETCH_AMPLITUDES_DEG),
    *(f"backhand replay, {g} (figs. 4.1-4.7)" for g in BACKHAND_GROUPS),
    "wrist strength map (five prime movers)",
)
DONE = "done"  # reproduce's last progress call


def reproduce(out: Path, *, progress=lambda name: None, quick: bool = False, trials=None) -> Path:
    """Runs the muscle-level experiments into ``out`` and writes ``out/report.md``.

    Args:
        progress: ``progress(name)``, called as each of :data:`REPRODUCE_STEPS` starts,
            and with :data:`DONE` at the end.
        quick: Fewer stiffness trials, no recordings.
        trials: ``trials(done, total)``, called as the stiffness protocol's trials end.

    Returns:
        The report path.
    """
    steps = iter(REPRODUCE_STEPS)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = out / "report.md"
    if report.exists():
        report.unlink()  # an old report must not outlive a failed run
    p_fpl, p_ecrb = fpl(), ecrb()
    rows = []

    progress(next(steps))  # element curves
    curves = muscle_experiments.element_curves(p_fpl, p_ecrb)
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
    write_run(
        out / "element_curves",
        lambda rrd: RunResult("element_curves", curve_summary),
        record=False,
        figures=[
            lambda d, r: figures.force_length(curves, d / "fig2_1_force_length.png"),
            lambda d, r: figures.force_velocity(curves, d / "fig2_3_force_velocity.png"),
            lambda d, r: figures.tendon_stress_strain(
                curves, d / "fig2_5_tendon_stress_strain.png"
            ),
            lambda d, r: figures.secf_stiffness(curves, d / "fig2_9_secf_stiffness.png"),
            lambda d, r: figures.fv_ecrb_fpl(curves, d / "fig3_5_fv_ecrb_vs_fpl.png"),
        ],
    )
    ref = Musculotendon(p_fpl)
    l_ref = ref.reference_mtu_length()
    relaxed = ref.equilibrium(l_ref, 0.0).cc_length
    rest = float(ref.force_length_position(relaxed, l_ref)[0])

    def holds(m):
        return [
            mujoco_runs.activation_for_torque(m, l_ref, t, thesis.FPL_IP_MOMENT_ARM)
            for t in (0.25, 0.75, 1.25)
        ]

    cc_ref = Musculotendon(fpl(force_length_axis=ForceLengthAxis.CC))
    fl_rest = ref.force_length_factor(relaxed, l_ref)
    pcsa_ratio = p_ecrb.max_isometric_force / p_fpl.max_isometric_force
    pcsa_rounding = abs(thesis.ECRB_PCSA_RATIO / pcsa_ratio - 1)
    rows += [
        _row(
            "the length force-length is read at",
            "the joint-angle (kinematic) muscle length"
            if p_fpl.force_length_axis == ForceLengthAxis.KINEMATIC
            else "the CC length",
            "F-L measured against the muscle length from the joint angle",
            "ch. 2 §2.2, §3.2",
            f"{v.BY_CONSTRUCTION}: the one reading that satisfies the next two rows "
            "(`docs/model.md`)",
        ),
        _row(
            "FPL rest length on the F-L axis at 0.52 rad (L/Lo)",
            f"{rest:.3f}",
            "1.01",
            "ch. 2 §3.2",
            v.compare(rest, "1.01", construction=True),
            "an input of the kinematic axis (relaxed muscle at the reference posture)",
        ),
        _row(
            "activation holding 0.25 / 0.75 / 1.25 N m at 0.52 rad",
            " / ".join(f"{a:.3f}" for a in holds(ref)),
            "0.18 / 0.54 / 0.90",
            "ch. 2 §2.3",
            v.compare(holds(ref), ["0.18", "0.54", "0.90"], construction=True),
            f"follows from the kinematic reading (FL at rest = {fl_rest:.4f}); on the CC "
            "axis it would be " + " / ".join(f"{a:.3f}" for a in holds(cc_ref)),
        ),
        _row(
            "FPL Vmax = b·Po/a (m/s)",
            f"{p_fpl.max_shortening_velocity:.3f}",
            "0.346 (from the stated a, b, Po)",
            "ch. 2 §3.1, §3.3",
            v.compare(p_fpl.max_shortening_velocity, "0.346", construction=True),
        ),
        _row(
            "ECRB Vmax (m/s)",
            f"{p_ecrb.max_shortening_velocity:.3f}",
            "1.003 (b·Po/a of the stated ECRB values)",
            "ch. 3 §3.2",
            v.compare(
                p_ecrb.max_shortening_velocity,
                "1.003",
                construction=True,
                tolerance=pcsa_rounding,
                reason=f"tolerance {pcsa_rounding:.2%} beyond the printed digits, the "
                "thesis's rounding of the PCSA ratio (1.24 for 199.4 / 161.3)",
            ),
            "the scaling rule",
        ),
        _row(
            "SECf stiffness at activation 0 (N/mm)",
            f"{p_fpl.secf_stiffness_passive / 1e3:.2f}",
            "2.79",
            "ch. 2 §3.5",
            v.compare(p_fpl.secf_stiffness_passive / 1e3, "2.79", construction=True),
            f"the fig. 2.9 law as stated; at activation 1 it gives "
            f"{p_fpl.secf_stiffness_max / 1e3:.2f} N/mm",
        ),
        _row(
            "tendon line fit σ = m·ε + c (MPa, %)",
            f"m = {fit.slope_mpa_per_percent:.2f}, c = {fit.intercept_mpa:.2f}",
            "lost",
            "ch. 2 §3.4, fig. 2.5",
            v.no_number("the equation is lost in the OCR"),
            "reconstructions 1-3 (`forearm_sim/muscle/reconstruction.py`) aim at ≈12.1, "
            "−6.7: " + v.compare([fit.slope_mpa_per_percent, fit.intercept_mpa], ["12.1", "-6.7"]),
        ),
        _row(
            "tendon strain at Po (%)",
            f"{curve_summary['tendon_strain_at_po_percent']:.2f}",
            "≈2.1, the reconstruction's target",
            "ch. 2 §3.4 (exponent p lost)",
            v.compare(curve_summary["tendon_strain_at_po_percent"], "2.1", construction=True),
            "the Rack & Ross exponent p = 0.30 was chosen for it",
        ),
        _row(
            "ECRB Po, a, b",
            f"{p_ecrb.max_isometric_force:.1f} N, {p_ecrb.hill_a:.1f} N, {p_ecrb.hill_b:.3f} m/s",
            "199.4 N, 173.6 N, 0.873 m/s",
            "ch. 3 §3.2",
            v.compare(
                [p_ecrb.max_isometric_force, p_ecrb.hill_a, p_ecrb.hill_b],
                ["199.4", "173.6", "0.873"],
                construction=True,
                tolerance=pcsa_rounding,
                reason=f"tolerance {pcsa_rounding:.2%} beyond the printed digits, the "
                "thesis's rounding of the PCSA ratio, by which a is scaled",
            ),
            "the scaling rule; a from the PCSA ratio 199.4 / 161.3 = 1.236",
        ),
    ]

    progress(next(steps))  # MVC torque-angle
    ta = muscle_experiments.mvc_torque_angle(Musculotendon(p_fpl))
    peak_angle = float(ta.angle[np.argmax(ta.torque)])
    ta_summary = {
        "peak_angle_rad": peak_angle,
        "peak_torque_Nm": float(ta.torque.max()),
        "torque_rel_at_0deg": ta.at(0.0),
        "torque_rel_at_60deg": ta.at(np.radians(60.0)),
    }
    ta_columns = {
        "angle_rad": ta.angle,
        "force_N": ta.force,
        "torque_Nm": ta.torque,
        "cc_length_m": ta.cc_length,
    }
    write_run(
        out / "mvc_torque_angle",
        lambda rrd: RunResult("mvc_torque_angle", ta_summary, ta_columns),
        record=False,
        figures=[lambda d, r: figures.torque_angle(ta, d / "torque_angle.png")],
    )
    lk_peak = (
        thesis.FPL_OPTIMAL_ANGLE
        + (p_fpl.fl_reference_length - 1.0) * p_fpl.optimal_fiber_length / thesis.FPL_IP_MOMENT_ARM
    )
    rows += [
        _row(
            "MVC torque at 0° / 60° (of peak)",
            f"{ta_summary['torque_rel_at_0deg']:.3f} / {ta_summary['torque_rel_at_60deg']:.3f}",
            "0.64 / 0.65",
            "ch. 2 §3.2, fig. 2.1",
            v.compare(
                [ta_summary["torque_rel_at_0deg"], ta_summary["torque_rel_at_60deg"]],
                ["0.64", "0.65"],
                construction=True,
            ),
            "F-L widths fitted to them (reconstruction 4)",
        ),
        _row(
            "MVC peak torque (N m)",
            f"{ta.torque.max():.3f}",
            "1.39",
            "ch. 2 §2.1",
            v.compare(float(ta.torque.max()), "1.39", construction=True),
            "Po = 1.39 N m / 8.6 mm",
        ),
        _row(
            "MVC torque peak angle (rad)",
            f"{peak_angle:.3f}",
            "0.52, the rest angle, which ch. 3 calls the optimal joint angle",
            "ch. 2 §3.2; ch. 3 §2.5.1",
            v.within(
                np.degrees(peak_angle),
                np.degrees(thesis.FPL_OPTIMAL_ANGLE),
                np.degrees(MVC_ANGLE_SPACING) / 2,
                unit="°",
                reason="half the spacing of the thesis's 11 MVC angles",
            ),
            f"the peak is where the kinematic length is Lo: 0.52 rad + (1.01 - 1) Lo / r = "
            f"{lk_peak:.4f} rad (0.1° grid)",
        ),
    ]

    for shape in ISOMETRIC_SHAPES:
        progress(next(steps))  # isometric contraction
        t, u = signals.isometric_stimulation(shape)
        name = f"isometric_{shape}"
        res = write_run(
            out / name,
            lambda rrd, t=t, u=u, name=name: mujoco_runs.isometric(t, u, name=name, rrd=rrd),
            record=not quick,
            figures=[
                lambda d, r, name=name: figures.contraction(
                    r.columns, "fpl", name, d / f"{name}.png"
                )
            ],
        )
        alone = muscle_experiments.preset_isometric(shape).summary()
        s = res.summary
        peak_u = float(np.max(u))
        thesis_slope = {"slow": "0.917", "fast": "0.684"}[shape]
        rows.append(
            _row(
                f"isometric {shape.upper()}: peak force / Po per peak stimulation",
                f"{s['peak_force_rel'] / peak_u:.3f} (peak {s['peak_force_N']:.1f} N at u "
                f"{peak_u:.2f}; 10-90 % rise {s['rise_time_10_90_s']:.3f} s, 99 % of peak "
                f"at {s['time_to_99pct_peak_s']:.3f} s)",
                f"the thesis's model: slope {thesis_slope}",
                {"slow": "ch. 3 §3.3.1, fig. 3.8", "fast": "ch. 3 §3.3.1, fig. 3.10"}[shape],
                v.compare(
                    s["peak_force_rel"] / peak_u,
                    thesis_slope,
                    reason="likely because our stimulation is held at its peak until the "
                    "force plateaus, while the thesis drove its model with each contraction's "
                    "EMG, whose peak is brief (the more so for FAST), so its force stays below "
                    "the peak stimulation; the EMG is not published to check",
                ),
                "synthetic raised-cosine stimulation; muscle alone (no MuJoCo): "
                f"{alone['peak_force_N']:.1f} N",
            )
        )

    inertia_results = []
    for load in mujoco_runs.LOAD_NAMES:
        progress(next(steps))  # inertial load
        inertia_results.append(
            write_run(
                out / f"inertia_{load}",
                lambda rrd, load=load: mujoco_runs.inertia(load, rrd=rrd),
                record=not quick,
            )
        )
    figures.inertia_kinematics(inertia_results, out / "fig3_12_14_inertia.png")
    integration_gap = max(r.summary["impulse_momentum_max_angle_diff_rad"] for r in inertia_results)
    faster = [r.summary["peak_velocity_rad_s"] / OCR_VELOCITY_TICK - 1 for r in inertia_results]
    rows += [
        _row(
            "inertia small / medium / large: peak velocity (rad/s) at time (s)",
            " / ".join(
                "{:.1f} at {:.3f}".format(
                    r.summary["peak_velocity_rad_s"], r.summary["time_of_peak_velocity_s"]
                )
                for r in inertia_results
            ),
            "curves only; the model ran ahead of the data as inertia grew",
            "ch. 3 §3.3.2, figs. 3.12-3.14; §4.2.2",
            v.no_number(
                "the curves are lost in the OCR, which keeps the velocity axes' ticks up to "
                f"{OCR_VELOCITY_TICK:g} rad/s; if the thesis's peaks lie below that, ours "
                f"are {min(faster):.0%}-{max(faster):.0%} faster, driven by the built-in "
                "maximal stimulation rather than its averaged EMG"
            ),
            "built-in maximal stimulation (0→1 in 50 ms), not the thesis's averaged EMG; "
            "start at full extension, relaxed",
        ),
        _row(
            "inertia small / medium / large: largest angle (deg), stop at 100°",
            " / ".join(f"{np.degrees(r.summary['max_angle_rad']):.2f}" for r in inertia_results),
            "—",
            "ch. 3 §2.5.2 (the method)",
            v.no_number(
                "a check of the method instead: MuJoCo's joint against the thesis's "
                "impulse-momentum integration of the same torques, "
                + v.within(
                    np.degrees(integration_gap),
                    0.0,
                    0.1,
                    unit="°",
                    reason="our choice; the largest gap up to 90° over the three loads",
                )
            ),
            "MuJoCo's joint has a hard stop at 100°, the thesis's integration none",
        ),
    ]
    progress(next(steps))  # sensitivity
    sensitivity_lines = _sensitivity_section(sensitivity(out / "sensitivity"))

    progress(next(steps))  # series-stiffness protocol
    table = stiffness_protocol(out / "stiffness_protocol", progress=trials, quick=quick)
    stiffness_lines = _stiffness_section(table)

    progress(next(steps))  # ECRB stimulation train
    stim = write_run(
        out / "stimulate_ecrb",
        lambda rrd: mujoco_runs.stimulate(rrd=rrd),
        record=not quick,
        figures=[lambda d, r: figures.stimulation_torques(r, d / "fig3_15_torques.png")],
    )
    rows.append(
        _row(
            "ECRB extension / radial-deviation torque ratio",
            f"{stim.summary['torque_ratio']:.3f} (peak), "
            f"{stim.summary['torque_ratio_end_of_train']:.3f} (end)",
            "measured 1.6 (peak), 1.46 (end); the thesis's model 1.28",
            "ch. 3 §3.3.3, fig. 3.15",
            v.compare(stim.summary["torque_ratio"], "1.28")
            + " of the thesis's model; against the measurement "
            + v.compare(
                [stim.summary["torque_ratio"], stim.summary["torque_ratio_end_of_train"]],
                ["1.6", "1.46"],
                reason="the model's ratio is its moment-arm ratio; the thesis (§4.2.3) puts "
                "the measured excess down to stimulation overflowing to the finger extensors, "
                "and accommodation during the train",
            ),
            "the reconstructed moment arms 15.0 / 11.7 mm",
        )
    )
    stretches = []
    for amp in STRETCH_AMPLITUDES_DEG:
        progress(next(steps))  # ECRB quick stretch
        stretches.append(
            write_run(
                out / f"stretch_ecrb_{amp:g}deg",
                lambda rrd, amp=amp: mujoco_runs.stretch(
                    muscle="ecrb", amplitude_deg=amp, duration_ms=100.0, torque_nm=0.3, rrd=rrd
                ),
                record=not quick,
            )
        )
    figures.quick_stretch(stretches, out / "fig3_16_quick_stretch.png")
    rows.append(
        _row(
            "ECRB quick stretch 3° / 10° from 0.3 N m: static stiffness (N m/rad)",
            " / ".join(f"{r.summary['static_stiffness_Nm_per_rad']:.3f}" for r in stretches),
            "time courses only",
            "ch. 3 §3.3.3, fig. 3.16",
            v.no_number("the hand's inertia and passive stiffness were measured, not printed"),
            "total torque incl. hand inertia 3.0e-3 kg m² and passive 0.5 N m/rad (reconstructed)",
        )
    )
    strokes = {}
    for group in BACKHAND_GROUPS:
        progress(next(steps))  # backhand replay
        _, replays = backhand(out / f"backhand_{group}", group=group, record=not quick)
        strokes[group] = replays
        s = {variant.value: r.summary() for variant, r in replays.items()}
        dyn = s["dynamic"]
        rows += [
            _row(
                f"backhand {group}: peak ECRB force, dynamic (N)",
                f"{dyn['peak_force_N']:.2f}",
                {"novice": "65.33", "advanced": "89.9"}[group],
                "ch. 4 §3.2, fig. 4.2",
                v.compare(
                    dyn["peak_force_N"],
                    {"novice": "65.33", "advanced": "89.9"}[group],
                    construction=True,
                ),
                "the calibration target of the reconstructed EMG amplitude",
            ),
            _row(
                f"backhand {group}: peak force isometric / FE only / RUD only (N)",
                " / ".join(
                    f"{s[x]['peak_force_N']:.1f}"
                    for x in ("isometric", "flexion-extension", "deviation")
                ),
                "curves",
                {"novice": "ch. 4 fig. 4.5", "advanced": "ch. 4 fig. 4.4"}[group],
                v.no_number("the excerpt does not give the figure's values"),
                "reconstructed strokes",
            ),
            _row(
                f"backhand {group}: dynamic peak after impact (ms); MTU change at impact (mm); "
                "F-L position at impact (L/Lo)",
                f"{dyn['peak_force_time_rel_impact_s'] * 1e3:.0f}; "
                f"{dyn['mtu_length_change_at_impact_mm']:.1f}; {dyn['fl_position_at_impact']:.3f}",
                "curves",
                "ch. 4 figs. 4.2, 4.3, 4.6, 4.7",
                v.no_number("the excerpt does not give the figures' values"),
                "reconstructed strokes; F-L position on the kinematic axis",
            ),
        ]
    rest_elements = Musculotendon(p_ecrb, "methods").simulate(
        np.arange(0.0, 0.2, 5e-4), np.full(400, 0.05), reference_mtu_length(p_ecrb)
    )
    rows.append(
        _row(
            "ECRB tendon / fibre length at the neutral wrist, u = 0.05 (m)",
            f"{rest_elements.tendon_length[-1]:.4f} / {rest_elements.fiber_length[-1]:.4f}",
            "the axes of the tendon and fibre panels: 0.196-0.206 / ≈0.09-0.10",
            "ch. 4 fig. 4.7 (b, c)",
            v.within_range(rest_elements.tendon_length[-1], 0.196, 0.206, what="the tendon axis")
            + "; "
            + v.within_range(rest_elements.fiber_length[-1], 0.09, 0.10, what="the fibre axis"),
            "their sum, 0.296 m, is reconstructed from the same axes (reconstruction 6); "
            "the split between tendon and fibre is not fitted: the anchoring (CC at Lo "
            "carrying Po) sets it",
        )
    )
    figures.backhand_force(
        {g: r[next(iter(r))] for g, r in strokes.items()}, out / "fig4_2_backhand_force.png"
    )
    figures.backhand_length_change(
        {g: r[next(iter(r))] for g, r in strokes.items()}, out / "fig4_3_backhand_length_change.png"
    )

    progress(next(steps))  # wrist strength map
    strength_lines = _strength_section(strength(out / "strength"))

    lines = [
        "# forearm-sim reproduction report",
        "",
        "Our results beside the figures the thesis states (Riek 1996). Each experiment's "
        "directory holds `summary.json`, its data and figures.",
        "",
        "The *verdict* column begins with one of four words. **by construction**: the "
        "thesis's number is an input of ours, a reconstruction fitted to it or a "
        "calibration target, so agreement is expected and the verdict says how close. "
        "**agrees within** / **disagrees by**: nothing was fitted to it; the tolerance is "
        "the thesis's printed precision (half a unit in its last digit) plus any the "
        "verdict states, and a disagreement comes with its known reason. **no thesis "
        "number**: the thesis shows it as a curve only, or its values are left out of the "
        "thesis excerpt this project works from. *Source* is where the thesis states the "
        "number (chapter, section, figure).",
        "",
        "| quantity | ours | thesis | source | verdict | note |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        *stiffness_lines,
        *sensitivity_lines,
        *strength_lines,
    ]
    lines += [
        "Figures: `element_curves/` (2.1, 2.3, 2.5, 2.9, 3.5), `mvc_torque_angle/`, "
        "`isometric_*/` (3.6, 3.7), `fig3_12_14_inertia.png`, `stiffness_protocol/` (2.6, "
        "2.10), `stimulate_ecrb/` (3.15), `fig3_16_quick_stretch.png`, `backhand_*/`, "
        "`fig4_2_backhand_force.png` and `fig4_3_backhand_length_change.png` (4.1-4.7), "
        "`sensitivity/` (appendix A), `strength/` (the wrist strength map). Global "
        "sensitivity (Sobol, Morris) is `forearm-sim sweep`, which writes its own "
        "`report.md`. "
        + (
            "Recordings were skipped (--quick)."
            if quick
            else "Each MuJoCo run has a rerun recording `run.rrd` (open with `rerun run.rrd`)."
        ),
        "",
    ]
    report.write_text("\n".join(lines))
    progress(DONE)
    return report
