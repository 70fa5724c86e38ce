"""Figures in the style of the thesis's, one function each (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402

TITLE_WIDTH = 48  # characters per title line at the figures' sizes and fonts


def _save(fig, path: Path) -> None:
    """Saves a figure, every title wrapped so that none runs off the figure's edge."""
    import textwrap

    for ax in fig.axes:
        title = ax.get_title()
        width = int(TITLE_WIDTH * ax.get_position().width / 0.8)
        if title and "\n" not in title and len(title) > width:
            ax.set_title(textwrap.fill(title, max(width, 20)), fontsize=ax.title.get_fontsize())
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _impact(ax, impact) -> None:
    """The ball's impact as a dotted line named in the legend (nothing without one)."""
    if impact is not None:
        ax.axvline(impact, color="k", ls=":", lw=0.8, label="ball impact")


def force_length(curves, path: Path) -> None:
    """Fig. 2.1: normalised CC force-length curve with its reconstruction points."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(curves.fl_x, curves.fl, label="model (reconstructed)")
    pts = np.array([(1.0, 1.0), *curves.fl_points])
    ax.plot(pts[:, 0], pts[:, 1], "o", label="stated: 1.0 at Lo, 0.65 / 0.64 at 60° / 0°")
    if curves.fl_axis == "kinematic":
        ax.axvline(curves.fl_rest, color="k", ls=":", lw=0.8, label="rest 1.01 Lo (0.52 rad)")
        xlabel = "Muscle length from joint angle, L/Lo (kinematic axis)"
    else:
        xlabel = "CC length (L_cc/Lo)"
    ax.set(xlabel=xlabel, ylabel="Force (P/Po)", title="Fig. 2.1 CC force-length")
    ax.legend(fontsize=7)
    _save(fig, path)


def _fv_axes(ax, title: str) -> None:
    ax.axvline(0, color="k", lw=0.5)
    ax.axhline(0, color="k", lw=0.5)
    ax.set(
        xlabel="CC shortening velocity (m/s; lengthening < 0)",
        ylabel="CC force (N)",
        title=title,
    )
    ax.legend(fontsize=7)


def force_velocity(curves, path: Path) -> None:
    """Fig. 2.3: FPL F-V at activations 0.18, 0.54, 0.90, concentric and eccentric, with
    each curve's unloaded shortening velocity b Po_eff / a marked."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for i, (act, (v, f)) in enumerate(curves.fv_force.items()):
        ax.plot(v, f, color=f"C{i}", label=f"activation {act:.2f}")
        ax.plot(v[-1], 0.0, "|", color=f"C{i}", ms=10)
    ax.plot([], [], "k|", ms=10, label="unloaded speed b·act·Po/a")
    _fv_axes(ax, "Fig. 2.3 FPL force-velocity")
    _save(fig, path)


def fv_ecrb_fpl(curves, path: Path) -> None:
    """Fig. 3.5: F-V of ECRB scaled from FPL at full activation, Vmax marked."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for i, (name, (v, f)) in enumerate((("FPL", curves.fv_fpl), ("ECRB (scaled)", curves.fv_ecrb))):
        ax.plot(v, f, color=f"C{i}", label=f"{name}, Vmax {v[-1]:.3f} m/s")
        ax.plot(v[-1], 0.0, "|", color=f"C{i}", ms=10)
    _fv_axes(ax, "Fig. 3.5 ECRB vs FPL force-velocity (activation 1)")
    _save(fig, path)


def tendon_stress_strain(curves, path: Path) -> None:
    """Fig. 2.5: integrated tendon curve and the straight-line fit (thesis strain axis)."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(
        curves.tendon_strain_percent,
        curves.tendon_stress_mpa,
        label="integrated Rack & Ross (linear toe below 2 N)",
    )
    ax.plot(*curves.tendon_line, "--", label="line fit (model default)")
    ax.axvline(0, color="k", lw=0.5)
    ax.set(
        xlabel="Strain (%) from where the Rack & Ross law is integrated (2 N, the thesis's axis)",
        ylabel="Stress (N/mm²)",
        title="Fig. 2.5 FPL tendon stress-strain",
    )
    ax.xaxis.label.set_fontsize(8)
    ax.legend(fontsize=7)
    _save(fig, path)


def secf_stiffness(curves, path: Path) -> None:
    """Fig. 2.9: SECf stiffness against activation."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(curves.secf_activation, curves.secf_stiffness / 1e3)
    ax.set(
        xlabel="Activation",
        ylabel="SECf stiffness (N/mm)",
        title="Fig. 2.9 SECf stiffness-activation (FPL)",
    )
    _save(fig, path)


def torque_angle(result, path: Path) -> None:
    """The model's MVC torque-angle curve of the thumb."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(np.degrees(result.angle), result.torque, label="model, activation 1")
    ax.axvline(np.degrees(0.52), ls=":", color="k", label="rest angle 29.8° (0.52 rad)")
    ax.set(xlabel="IP flexion (deg)", ylabel="MVC torque (N m)", title="FPL MVC torque-angle")
    ax.legend(fontsize=7)
    _save(fig, path)


def contraction(columns, muscle: str, title: str, path: Path) -> None:
    """Figs. 3.6/3.7 from a MuJoCo run: force with stimulation and activation.

    Args:
        title: What was run, e.g. ``isometric_slow`` (an experiment's name: shown as
            "FPL isometric contraction, slow stimulation") or a title of its own.
    """
    if title.startswith("isometric"):
        what = title.removeprefix("isometric").strip("_")
        title = f"{muscle.upper()} isometric contraction" + (
            f", {what.upper()} stimulation (fig. 3.{6 if what == 'slow' else 7})"
            if what in ("slow", "fast")
            else ", stimulation from a file"
        )
    t = columns["time_s"]
    fig, ax = plt.subplots(figsize=(5, 3.6))
    (force,) = ax.plot(t, columns[f"{muscle}_force_N"], label="force")
    ax2 = ax.twinx()
    (stim,) = ax2.plot(t, columns[f"{muscle}_stimulation"], "k:", label="stimulation (delayed)")
    (act,) = ax2.plot(t, columns[f"{muscle}_activation"], "g--", label="activation")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("Stimulation, activation (0-1)")
    ax.set(xlabel="Time (s)", ylabel="Force (N)", title=title)
    ax.set_ylim(0, None)
    ax.legend(
        handles=[force, stim, act],
        fontsize=7,
        ncol=3,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.18),
    )
    _save(fig, path)


def inertia_kinematics(results, path: Path) -> None:
    """Figs. 3.12-3.14: IP angle, velocity and acceleration for Ismall, Imed, Ilarge.

    The joint's 100 deg range limit is a hard stop: hitting it decelerates the phalanx at
    tens of thousands of rad/s^2 for a step or two. The acceleration axis is scaled to the
    flexion before the first impact (the spikes run off it, as marked), so that the
    contraction itself stays readable.
    """
    fig, axes = plt.subplots(3, 1, figsize=(5.2, 7.4), sharex=True)
    free_acc = []
    first_stop = np.inf
    for i, r in enumerate(results):
        c = r.columns
        colour = f"C{i}"
        label = f"{r.summary['load']} ({r.summary['inertia_kgm2']:.2e} kg m², load and phalanx)"
        axes[0].plot(c["time_s"], np.degrees(c["ip_angle_rad"]), color=colour, label=label)
        shown = c["time_s"] <= r.summary["impulse_momentum_compared_until_s"]
        axes[0].plot(
            c["time_s"][shown],
            np.degrees(c["impulse_momentum_angle_rad"][shown]),
            "k:",
            lw=0.8,
            label="impulse-momentum (thesis's integration)" if i == 0 else None,
        )
        axes[1].plot(c["time_s"], c["ip_velocity_rad_s"], color=colour)
        axes[2].plot(c["time_s"], c["ip_acceleration_rad_s2"], color=colour)
        at_stop = np.flatnonzero(c["ip_angle_rad"] >= r.summary["range_limit_rad"] - 0.02)
        stop = int(at_stop[0]) if at_stop.size else len(c["time_s"])
        first_stop = min(first_stop, float(c["time_s"][min(stop, len(c["time_s"]) - 1)]))
        free_acc.append(c["ip_acceleration_rad_s2"][: max(stop - 2, 1)])
    lo = min(float(a.min()) for a in free_acc)
    hi = max(float(a.max()) for a in free_acc)
    pad = 0.1 * (hi - lo or 1.0)
    axes[2].set_ylim(lo - pad, hi + pad)
    axes[0].axhline(np.degrees(results[0].summary["range_limit_rad"]), color="k", lw=0.5)
    axes[0].set(ylabel="IP angle (deg)", title="Figs. 3.12-3.14 maximal flexion, inertial loads")
    axes[0].title.set_fontsize(9)
    axes[1].set(ylabel="Velocity (rad/s)")
    # The flat negative stretch after the stop: the phalanx rebounds while the CC has
    # shortened past the slack tendon, so no torque acts and it coasts (checked: tendon
    # strain < 0, force ~0 there).
    axes[1].text(
        0.99,
        0.72,
        "after the stop: a rebound\nwith the tendon slack (no\ntorque): the velocity is flat",
        transform=axes[1].transAxes,
        ha="right",
        va="top",
        fontsize=6.5,
    )
    axes[2].set(ylabel="Accel. (rad/s²)", xlabel="Time (s)")
    if np.isfinite(first_stop):
        axes[2].annotate(
            "joint stop at 100°:\nimpact spikes off scale",
            xy=(first_stop, lo - pad),
            xytext=(0.02, 0.1),
            textcoords="axes fraction",
            fontsize=7,
            arrowprops={"arrowstyle": "->", "lw": 0.6},
        )
    handles, labels = axes[0].get_legend_handles_labels()
    order = [i for i, lab in enumerate(labels) if "impulse" not in lab]
    order += [i for i, lab in enumerate(labels) if "impulse" in lab]
    axes[2].legend(  # below the axes: the curves fill the panels
        [handles[i] for i in order],
        [labels[i] for i in order],
        fontsize=6.5,
        ncol=2,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.3),
    )
    _save(fig, path)


def quick_stretch(results, path: Path) -> None:
    """Fig. 3.16: torque and angle during torque-motor stretches."""
    from forearm_sim import registry

    fig, axes = plt.subplots(2, 1, figsize=(5, 5), sharex=True)
    holds = sorted({r.summary["torque_Nm"] for r in results})
    for r in results:
        c, s = r.columns, r.summary
        joint = registry.muscle(s["muscle"]).joint
        label = f"{s['muscle'].upper()} {s['amplitude_deg']:g}° in {s['duration_ms']:g} ms"
        label += f", {s['direction']}" if s["direction"] != "stretch" else ""
        if len(holds) > 1:
            label += f", from {s['torque_Nm']:.2g} N m"
        axes[0].plot(c["time_s"], c[f"{joint}_motor_torque_Nm"], label=label)
        axes[1].plot(c["time_s"], np.degrees(c[f"{joint}_angle_rad"]))
    # Thesis figure 3.16 shows ECRB: its number only on a figure of ECRB stretches.
    ecrb_only = all(r.summary["muscle"] == "ecrb" for r in results)
    title = "Fig. 3.16 ECRB quick stretches" if ecrb_only else "Torque-motor stretches"
    if len(holds) == 1:
        title += f" from a {holds[0]:.2g} N m hold"
    axes[0].set(ylabel="Motor torque (N m)", title=title)
    axes[1].set(ylabel="Angle (deg)", xlabel="Time (s)")
    axes[0].legend(fontsize=7)
    _save(fig, path)


def stiffness_force(rows, path: Path) -> None:
    """Fig. 2.6: recovered SECf stiffness against initial force per rotation (stretches),
    beside the thesis's fig. 2.6 lines and the model's SECf law at each hold."""
    from forearm_sim import thesis

    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    window = (rows[0]["static_window_start_ms"], rows[0]["static_window_end_ms"])
    forces = np.linspace(0.0, max(r["initial_force_N"] for r in rows) * 1.05, 50)
    for i, amp in enumerate(sorted({r["amplitude_deg"] for r in rows})):
        colour = f"C{i}"
        sel = [r for r in rows if r["amplitude_deg"] == amp and r["direction"] == "stretch"]
        ax.plot(
            [r["initial_force_N"] for r in sel],
            [r["recovered_secf_stiffness_N_per_mm"] for r in sel],
            "o-",
            color=colour,
            label=f"model {amp:g}°",
        )
        slope, intercept = thesis.FIG2_6_SECF_LINES[amp]
        line = slope * forces + intercept
        ax.plot(forces, line, "--", color=colour, label=f"thesis fig. 2.6, {amp:g}°")
    stretches = [r for r in rows if r["direction"] == "stretch"]
    sel = sorted({(r["initial_force_N"], r["secf_stiffness_N_per_mm"]) for r in stretches})
    ax.plot(*zip(*sel), "k^", label="model SECf law at the hold")
    ax.set(
        xlabel="Initial force (N)",
        ylabel="SECf stiffness (N/mm)",
        title=f"Fig. 2.6 SECf stiffness vs force (read {window[0]:g}-{window[1]:g} ms after ramp)",
        xlim=(0, forces[-1]),
        ylim=(0, None),
    )
    ax.title.set_fontsize(8)
    ax.legend(fontsize=6, ncol=2, loc="upper left")
    _save(fig, path)


def recovered_secf(rows, secf_law, path: Path) -> None:
    """Fig. 2.10: fibre stiffness recovered by kf = kt kT/(kt - kT) beside the SECf law."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    acts = np.linspace(0, 1, 101)
    ax.plot(acts, [secf_law(a) / 1e3 for a in acts], "k-", label="model SECf law")
    for amp in sorted({r["amplitude_deg"] for r in rows}):
        sel = [r for r in rows if r["amplitude_deg"] == amp and r["direction"] == "stretch"]
        ax.plot(
            [r["activation"] for r in sel],
            [r["recovered_secf_stiffness_N_per_mm"] for r in sel],
            "o",
            label=f"{amp:g}°",
        )
    ax.set(
        xlabel="Activation",
        ylabel="SECf stiffness (N/mm)",
        title="Fig. 2.10 recovered fibre stiffness",
    )
    ax.legend(fontsize=7)
    _save(fig, path)


def stimulation_torques(result, path: Path) -> None:
    """Fig. 3.15: ECRB extension and radial-deviation torques during the train."""
    c = result.columns
    fig, ax = plt.subplots(figsize=(5, 3.9))
    ax.plot(c["time_s"], c["flexion_constraint_torque_Nm"], label="extension torque")
    ax.plot(c["time_s"], c["deviation_constraint_torque_Nm"], label="radial-deviation torque")
    ax2 = ax.twinx()
    (train,) = ax2.plot(c["time_s"], c["ecrb_stimulation"], "k:", label="processed train")
    ax2.set_ylim(0, 1.05)
    ax2.set_ylabel("Stimulation (0-1)")
    ax.set(xlabel="Time (s)", ylabel="Torque (N m)", title="Fig. 3.15 ECRB stimulation")
    handles = ax.get_legend_handles_labels()[0] + [train]
    # Below the axes: inside, every corner has data (torques and train).
    ax.legend(handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.17),
              ncol=3, frameon=False)  # fmt: skip
    _save(fig, path)


def backhand_inputs(strokes: dict, path: Path, *, title: str = "Fig. 4.1 backhand inputs") -> None:
    """Fig. 4.1: stimulation, flexion-extension and radial-ulnar deviation per stroke."""
    fig, axes = plt.subplots(3, 1, figsize=(5, 6.5), sharex=True)
    for name, r in strokes.items():
        axes[0].plot(r.time, r.stimulation, label=name)
        axes[1].plot(r.time, np.degrees(r.flexion))
        axes[2].plot(r.time, np.degrees(r.deviation))
    for ax in axes:
        if r.impact is not None:
            ax.axvline(r.impact, color="k", ls=":", lw=0.8)
    axes[0].set(ylabel="Stimulation (0-1)", title=title)
    axes[1].set(ylabel="Flexion (+) (deg)")
    axes[2].set(ylabel="Ulnar dev. (+) (deg)", xlabel="Time (s)")
    axes[0].legend(fontsize=7)
    _save(fig, path)


def backhand_force(replays: dict, path: Path, *, title: str = "Fig. 4.2 ECRB force") -> None:
    """Fig. 4.2: predicted ECRB force per stroke (dynamic)."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for name, r in replays.items():
        ax.plot(r.time, r.force, label=name)
        if r.impact is not None:
            ax.axvline(r.impact, color="k", ls=":", lw=0.8)
    ax.set(xlabel="Time (s)", ylabel="ECRB force (N)", title=title)
    ax.legend(fontsize=7)
    _save(fig, path)


def backhand_length_change(
    replays: dict, path: Path, *, title: str = "Fig. 4.3 ECRB length change"
) -> None:
    """Fig. 4.3: musculotendon length change from rest, impact marked."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for name, r in replays.items():
        ax.plot(r.time, r.length_change_from_rest * 1e3, label=name)
        _impact(ax, r.impact if name == next(iter(replays)) else None)
    ax.axhline(0, color="k", lw=0.5)
    ax.set(
        xlabel="Time (s)",
        ylabel="Length change from rest (mm)",
        title=title,
    )
    if len(replays) > 2:  # many curves: the legend below the axes, never over them
        ax.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    else:
        ax.legend(fontsize=7)
    _save(fig, path)


def backhand_variants(replays: dict, title: str, path: Path) -> None:
    """Figs. 4.4/4.5: force under the dynamic, isometric and single-axis variants."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for variant, r in replays.items():
        ax.plot(r.time, r.force, label=getattr(variant, "value", variant))
    _impact(ax, next(iter(replays.values())).impact)
    ax.set(xlabel="Time (s)", ylabel="ECRB force (N)", title=title)
    ax.legend(fontsize=7)
    _save(fig, path)


def backhand_elements(r, title: str, path: Path) -> None:
    """Figs. 4.6/4.7: lengths of musculotendon (a), tendon (b), fibre (c), CC (d) and SECf
    (e), each on an axis of its own range, as in the thesis (a few-mm change is
    invisible on the musculotendon's scale)."""
    panels = (
        ("(a) musculotendon", r.mtu_length),
        ("(b) tendon", r.tendon_length),
        ("(c) fibre = CC + SECf", r.fiber_length),
        ("(d) CC", r.cc_length),
        ("(e) SECf stretch", r.secf_stretch),
    )
    fig, axes = plt.subplots(len(panels), 1, figsize=(5, 9.0), sharex=True)
    for i, (ax, (name, length)) in enumerate(zip(axes, panels)):
        ax.plot(r.time, length * 1e3, f"C{i}")
        _impact(ax, r.impact)
        ax.set_ylabel("mm")
        ax.set_title(name, fontsize=8, loc="left")
    if r.impact is not None:
        axes[0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=10)
    axes[-1].set_xlabel("Time (s)")
    _save(fig, path)


# --- Sensitivity (appendix A) and sweeps ---------------------------------------------------


def sensitivity_force_time(rows, path: Path) -> None:
    """Figs. A1-A8 (force-time): the base contraction and the ±largest change per parameter."""
    params = list(dict.fromkeys(r.parameter for r in rows[1:]))
    base = rows[0]
    fig, axes = plt.subplots(len(params), 1, figsize=(5, 1.6 * len(params) + 0.6), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, name in zip(axes, params):
        sel = [r for r in rows if r.parameter == name]
        lo, hi = min(sel, key=lambda r: r.change_pct), max(sel, key=lambda r: r.change_pct)
        ax.plot(base.time, base.force, "k-", lw=1, label="base")
        ax.plot(lo.time, lo.force, "C0--", label=f"{lo.change_pct:+g} %")
        ax.plot(hi.time, hi.force, "C3:", label=f"{hi.change_pct:+g} %")
        ax.set_ylabel("Force (N)")
        ax.set_title(name, fontsize=8, loc="left")
        ax.legend(fontsize=6, loc="upper right")
    axes[-1].set_xlabel("Time (s)")
    fig.suptitle("Appendix A: FPL isometric force, one parameter changed", fontsize=9)
    _save(fig, path)


def sensitivity_peak_change(rows, path: Path) -> None:
    """Figs. A (peak change): % change in peak force against % change in each parameter."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for name in dict.fromkeys(r.parameter for r in rows[1:]):
        sel = sorted((r for r in rows if r.parameter == name), key=lambda r: r.change_pct)
        xs = [r.change_pct for r in sel]
        ys = [r.peak_change_pct for r in sel]
        i = xs.index(min(xs, key=abs))
        xs.insert(i + (xs[i] < 0), 0.0)  # through the base run
        ys.insert(i + (xs[i] < 0), 0.0)
        ax.plot(xs, ys, "o-", ms=3, label=name)
    ax.axhline(0, color="k", lw=0.5)
    ax.axvline(0, color="k", lw=0.5)
    ax.set(
        xlabel="Change in parameter (%)",
        ylabel="Change in peak force (%)",
        title="Appendix A: sensitivity of the peak isometric force",
    )
    ax.legend(fontsize=7)
    _save(fig, path)


def tornado(bars: dict[str, tuple[float, float]], *, xlabel: str, title: str, path: Path) -> None:
    """Horizontal bars of an outcome's change for a parameter's low and high setting.

    Args:
        bars: Parameter -> (change at the low setting, change at the high setting).
    """
    names = sorted(bars, key=lambda n: max(abs(v) for v in bars[n]))
    fig, ax = plt.subplots(figsize=(5, 0.45 * len(names) + 1.7))
    y = np.arange(len(names))
    ax.barh(y, [bars[n][0] for n in names], color="C0", label="parameter at its low setting")
    ax.barh(y, [bars[n][1] for n in names], color="C3", label="parameter at its high setting")
    ax.set_yticks(y, names, fontsize=7)
    ax.axvline(0, color="k", lw=0.5)
    ax.set(xlabel=xlabel, title=title)
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2)
    _save(fig, path)


def sobol_indices(rows: list[dict], outcome: str, path: Path, *, title: str, labels: dict) -> None:
    """First-order and total Sobol indices of one outcome, with their 95 % intervals.

    ``labels``: parameter -> its tick label (name and range)."""
    sel = [r for r in rows if r["outcome"] == outcome]
    sel.sort(key=lambda r: r["ST"])
    y = np.arange(len(sel))
    fig, ax = plt.subplots(figsize=(7.5, 0.3 * len(sel) + 1.8))
    ax.barh(
        y - 0.18,
        [r["S1"] for r in sel],
        0.36,
        xerr=[r["S1_conf"] for r in sel],
        color="C0",
        label="first order S1",
        error_kw={"lw": 0.8},
    )
    ax.barh(
        y + 0.18,
        [r["ST"] for r in sel],
        0.36,
        xerr=[r["ST_conf"] for r in sel],
        color="C1",
        label="total ST",
        error_kw={"lw": 0.8},
    )
    ax.set_yticks(y, [labels[r["parameter"]] for r in sel], fontsize=7)
    ax.axvline(0, color="k", lw=0.5)
    ax.set(xlabel="Sobol index (bars: 95 % interval)")
    fig.suptitle(title, fontsize=9)
    # The least influential parameters are at the bottom, near zero: the lower right is free.
    ax.legend(fontsize=7, loc="lower right")
    _save(fig, path)


def morris_screening(rows: list[dict], outcome: str, path: Path, *, title: str, unit: str) -> None:
    """Morris mu* (with its 95 % interval) against sigma for one outcome, in its ``unit``."""
    sel = [r for r in rows if r["outcome"] == outcome]
    fig, ax = plt.subplots(figsize=(5, 3.8))
    ax.errorbar(
        [r["mu_star"] for r in sel],
        [r["sigma"] for r in sel],
        xerr=[r["mu_star_conf"] for r in sel],
        fmt="o",
        ms=4,
        lw=0.8,
    )
    for r in sel:
        ax.annotate(
            r["parameter"],
            (r["mu_star"], r["sigma"]),
            fontsize=6,
            xytext=(3, 3),
            textcoords="offset points",
        )
    ax.set(xlabel=f"μ*, mean |elementary effect| ({unit})", ylabel=f"σ ({unit})", title=title)
    ax.title.set_fontsize(9)
    _save(fig, path)


def wrist_moment_arms(ours: dict, source: dict, path: Path) -> None:
    """Each prime mover's dL/dq about both wrist axes: ours (constant capstans) beside the
    OpenSim wrist model's over its range. ``ours[m] = (dL/dflexion, dL/ddeviation)``;
    ``source[axis] = (angle_rad, {m: dL/dq})``."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), sharey=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (ax, axis) in enumerate(zip(axes, ("flexion", "deviation"))):
        angle, arms = source[axis]
        deg = np.degrees(angle)
        for c, m in zip(colors, ours):
            ax.plot(deg, np.asarray(arms[m]) * 1e3, color=c, lw=1.2, ls="--")
            ax.plot(deg, np.full_like(deg, ours[m][k] * 1e3), color=c, lw=1.8, label=m.upper())
        ax.axhline(0, color="k", lw=0.5)
        which = "flexion (+) / extension (−)" if k == 0 else "ulnar (+) / radial (−) deviation"
        ax.set(xlabel=f"Wrist {which}, deg", title=f"About {axis}")
    axes[0].set_ylabel("dL/dq, mm/rad")
    axes[1].plot([], [], "k-", lw=1.8, label="model (constant)")
    axes[1].plot([], [], "k--", lw=1.2, label="OpenSim wrist model")
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    fig.suptitle(
        "Prime mover moment arms dL/dq (+: the angle lengthens the muscle): ours beside "
        "Gonzalez et al. (1997)",
        fontsize=10,
    )
    _save(fig, path)


SIGNS = {"flexion": "extension", "ulnar deviation": "radial deviation"}


def strength_map(smap, measured: dict, path: Path) -> None:
    """Group MVC torques over flexion (deviation 0) and deviation (flexion 0) beside the
    published peaks, and the flexor/extensor group torque over the posture grid."""
    fig, axes = plt.subplots(2, 2, figsize=(9, 9.5), height_ratios=(1, 1))
    i_dev = int(np.argmin(np.abs(smap.deviation)))  # deviation 0
    j_fe = int(np.argmin(np.abs(smap.flexion)))  # flexion 0
    for ax, groups, xs, sl, xlabel, title in (
        (
            axes[0, 0],
            ("flexors", "extensors"),
            smap.flexion,
            np.s_[:, i_dev],
            "flexion",
            f"Over flexion, at {np.degrees(smap.deviation[i_dev]):.0f}° ulnar deviation",
        ),
        (
            axes[0, 1],
            ("radial_deviators", "ulnar_deviators"),
            smap.deviation,
            np.s_[j_fe, :],
            "ulnar deviation",
            f"Over deviation, at {np.degrees(smap.flexion[j_fe]):.0f}° flexion",
        ),
    ):
        for g in groups:
            line = ax.plot(
                np.degrees(xs),
                np.abs(smap.group_torque[g][sl]),
                label=f"{g.replace('_', ' ')} (model)",
            )[0]
            mt = measured[g]
            ax.axhspan(mt.mean - mt.sd, mt.mean + mt.sd, color=line.get_color(), alpha=0.12)
            ax.axhline(
                mt.mean,
                color=line.get_color(),
                ls="--",
                lw=1,
                label=f"{g.replace('_', ' ')}: Delp et al. 1996,\npeak mean (band ± SD)",
            )
        ax.set(
            xlabel=f"Wrist {xlabel}, deg ({SIGNS[xlabel]} < 0)",
            ylabel="Maximal isometric torque, N m",
            ylim=(0, None),
            title=title,
        )
        ax.title.set_fontsize(9)
        ax.legend(fontsize=8, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.17))
    for ax, g in ((axes[1, 0], "flexors"), (axes[1, 1], "extensors")):
        im = ax.pcolormesh(
            np.degrees(smap.flexion),
            np.degrees(smap.deviation),
            np.abs(smap.group_torque[g]).T,
            shading="nearest",
        )
        fig.colorbar(im, ax=ax, label=f"{g} torque, N m")
        ax.set(
            xlabel="Wrist flexion, deg (extension < 0)",
            ylabel="Ulnar deviation, deg (radial < 0)",
            title=f"{g.capitalize()}: " + ", ".join(m.upper() for m in smap.members[g]),
        )
    fig.suptitle("Wrist strength map: five prime movers at MVC (capstan paths)", fontsize=10)
    _save(fig, path)


# --- Estimation (a subject's muscle from the chapter-2 protocols) ---------------------------


def estimated_force_length(points, fitted, base, path: Path) -> None:
    """Fig. 2.1 of a subject: MVC points (force over the estimated Po) against the
    kinematic muscle length, the thesis's 4th-order polynomial through them, the fitted
    project curve and the base muscle's.

    Args:
        points: ``{"x": L/Lo, "f": F/Po}`` of the MVCs.
        fitted, base: ``(x, FL)`` curves of the estimate and the base muscle.
    """
    x, f = np.asarray(points["x"]), np.asarray(points["f"])
    fig, ax = plt.subplots(figsize=(5.4, 3.8))
    ax.plot(x, f, "ko", ms=4, label=f"MVC points (n = {x.size})")
    poly = np.polyfit(x, f, 4)
    xs = np.linspace(x.min(), x.max(), 200)
    ax.plot(xs, np.polyval(poly, xs), "C1--", label="4th-order polynomial (thesis's fit)")
    ax.plot(*fitted, "C0", label="estimate: asymmetric Gaussian (the model's)")
    ax.plot(*base, "C7:", label="base muscle (thesis FPL)")
    ax.set(
        xlabel="Muscle length from joint angle, L/Lo (kinematic axis)",
        ylabel="Force (F/Po, estimated Po)",
        title="Fig. 2.1 force-length from MVCs",
        ylim=(0, 1.1),
    )
    ax.legend(fontsize=7, loc="lower center")
    _save(fig, path)


def estimated_force_velocity(points, *, po, a, b, saturation, path: Path) -> None:
    """Fig. 2.3 of a subject: quick-release points by activation level (force normalised
    to Lo, as the thesis's, by Hill's scaling: (F + a)(act Po + a) / (act FL Po + a) - a)
    with the fitted curves at Lo; and every point collapsed
    onto one Hill curve, (F + a) / (Po_eff + a) = b / (V + b) (concentric) and the
    eccentric branch, which is what the fit of one a and one b means."""
    from forearm_sim.muscle import curves

    f, v = np.asarray(points["force"]), np.asarray(points["velocity"])
    act, fl = np.asarray(points["activation"]), np.asarray(points["fl"])
    from forearm_sim.experiments.estimation import activation_levels

    level_of = activation_levels(act)
    levels = np.unique(level_of)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    vmin, vmax = min(v.min(), 0.0) * 1.1, v.max() * 1.15
    for i, level in enumerate(levels):
        sel = level_of == level
        # The force at Lo: at a given velocity Hill's (F + a) scales with (Po_eff + a).
        at_lo = (f[sel] + a) * (act[sel] * po + a) / (act[sel] * fl[sel] * po + a) - a
        ax.plot(
            v[sel],
            at_lo,
            "o",
            color=f"C{i}",
            ms=4,
            label=f"activation {level:.2f} (n = {sel.sum()})",
        )
        vs = np.linspace(vmin, min(vmax, b * level * po / a), 200)
        ax.plot(
            vs,
            [curves.force_velocity(-x, level * po, a, b, saturation)[0] for x in vs],
            color=f"C{i}",
        )
        po_eff = act[sel] * fl[sel] * po
        bx.plot(v[sel], (f[sel] + a) / (po_eff + a), "o", color=f"C{i}", ms=4)
    vs = np.linspace(vmin, vmax, 300)
    collapsed = [(curves.force_velocity(-x, po, a, b, saturation)[0] + a) / (po + a) for x in vs]
    bx.plot(vs, collapsed, "k", lw=1, label=f"fit at activation 1: a = {a:.1f} N, b = {b:.3f} m/s")
    for axis in (ax, bx):
        axis.axvline(0, color="k", lw=0.5)
        axis.axhline(0, color="k", lw=0.5)
        axis.set_xlim(vmin, vmax)
        axis.xaxis.set_major_locator(MaxNLocator(5))  # labels like -0.075 ran together
    ax.set(
        xlabel="CC shortening velocity V (m/s; lengthening < 0)",
        ylabel="Force at Lo (N)",
        title="Fig. 2.3 force-velocity by activation",
    )
    bx.set(
        xlabel="CC shortening velocity V (m/s; lengthening < 0)",
        ylabel="(F + a) / (act FL Po + a)",
        title="All activations on one Hill curve",
    )
    ax.set_ylim(bottom=0)
    bx.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    bx.legend(fontsize=7)
    _save(fig, path)


def estimated_stiffness_force(points, thesis_lines: dict, secf, path: Path) -> None:
    """Fig. 2.6 of a subject: each stretch's fibre stiffness (tendon removed) against its
    initial force, by rotation, with the thesis's lines and each hold's corrected mean."""
    force, kf, amp = (np.asarray(points[k]) for k in ("force", "kf", "amp"))
    active = ~np.asarray(points["relaxed"])
    fig, ax = plt.subplots(figsize=(5.4, 3.8))
    fs = np.linspace(0.0, max(force.max() * 1.1, 1.0), 50)
    for i, a in enumerate(sorted(set(amp[active]))):
        sel = active & (amp == a)
        ax.plot(
            force[sel],
            kf[sel] / 1e3,
            "o",
            color=f"C{i}",
            ms=3,
            alpha=0.7,
            label=f"{a:g}°: measured (raw)",
        )
        if a in thesis_lines:
            slope, intercept = thesis_lines[a]
            ax.plot(
                fs,
                slope * fs + intercept,
                "--",
                color=f"C{i}",
                lw=1,
                label=f"{a:g}°: thesis fig. 2.6 line",
            )
    if secf is not None:
        hold_force = [
            float(np.mean(force[active][np.isclose(np.asarray(points["hold"])[active], h)]))
            for h in secf["holds_Nm"]
        ]
        ax.plot(
            hold_force,
            np.asarray(secf["corrected_N_per_m"]) / 1e3,
            "k*",
            ms=9,
            label="hold mean, corrected by simulation",
        )
    ax.set(
        xlabel="Initial force (N)",
        ylabel="SECf stiffness (N/mm)",
        title="Fig. 2.6 fibre stiffness against force",
        xlim=(0, fs[-1]),
        ylim=(0, None),
    )
    ax.legend(fontsize=6, ncol=2, loc="upper left")
    _save(fig, path)


def estimated_secf(secf, *, law, thesis_law, path: Path) -> None:
    """Fig. 2.9 of a subject: SECf stiffness against activation: each hold's raw and
    corrected mean, the fitted law and the thesis's (17.32 + 157.82 act^0.399) Po.

    Args:
        law, thesis_law: Callables act -> stiffness, N/m.
    """
    act = np.asarray(secf["activation"])
    acts = np.linspace(0.0, 1.0, 101)
    fig, ax = plt.subplots(figsize=(5.4, 3.8))
    ax.plot(
        act,
        np.asarray(secf["raw_N_per_m"]) / 1e3,
        "s",
        mfc="none",
        color="C3",
        label="hold means, raw (static window)",
    )
    ax.plot(
        act,
        np.asarray(secf["corrected_N_per_m"]) / 1e3,
        "ko",
        label="hold means, corrected by simulation",
    )
    ax.plot(acts, [law(x) / 1e3 for x in acts], "C0", label="estimate: kp + kg act^e")
    ax.plot(
        acts,
        [thesis_law(x) / 1e3 for x in acts],
        "C7--",
        label="thesis: (17.32 + 157.82 act^0.399) Po",
    )
    ax.set(
        xlabel="Activation",
        ylabel="SECf stiffness (N/mm)",
        title="Fig. 2.9 SECf stiffness against activation",
        xlim=(0, 1),
        ylim=(0, None),
    )
    ax.legend(fontsize=7, loc="lower right")
    _save(fig, path)


def quick_release_record(trial, point: dict, path: Path) -> None:
    """Fig. 2.2 of a subject: one quick release's torque, angular velocity and angle, with
    the time of its F-V point (the force's trough, the CC's peak velocity) marked.

    Args:
        trial: A :class:`forearm_sim.io.session.Trial`.
        point: Its F-V point: ``time`` (s), ``force`` (N), ``velocity`` (m/s).
    """
    t = (trial.time - trial.release_time) * 1e3
    omega = trial.velocity if trial.velocity is not None else np.gradient(trial.angle, trial.time)
    fig, axes = plt.subplots(3, 1, figsize=(5.4, 5.6), sharex=True)
    series = (
        (trial.torque, "Torque (N m)"),
        (np.degrees(omega), "Angular velocity (deg/s)"),
        (np.degrees(trial.angle), "IP flexion (deg)"),
    )
    t_point = (point["time"] - trial.release_time) * 1e3
    for ax, (y, label) in zip(axes, series):
        ax.plot(t, y, "k", lw=0.8)
        ax.axvline(t_point, color="C3", lw=1)
        ax.set_ylabel(label, fontsize=8)
    axes[0].set_title(
        f"Fig. 2.2 quick release {trial.name}\nF-V point (red): {t_point:.1f} ms after the "
        f"step, {point['force']:.1f} N, CC {point['velocity']:.3f} m/s",
        fontsize=8,
    )
    axes[-1].set(xlabel="Time from the torque step (ms)", xlim=(-20, min(t[-1], 150)))
    _save(fig, path)
