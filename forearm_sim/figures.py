"""Figures in the style of the thesis's, one function each (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def force_length(curves, path: Path) -> None:
    """Fig. 2.1: normalised CC force-length curve with its reconstruction points."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(curves.fl_x, curves.fl, label="model (reconstructed)")
    pts = np.array([(1.0, 1.0), *curves.fl_points])
    ax.plot(pts[:, 0], pts[:, 1], "o", label="stated: 1.0 at Lo, 0.65 / 0.64 at 60° / 0°")
    ax.set(xlabel="CC length (L/Lo)", ylabel="Force (P/Po)", title="Fig. 2.1 CC force-length")
    ax.legend(fontsize=7)
    _save(fig, path)


def force_velocity(curves, path: Path) -> None:
    """Fig. 2.3: F-V at activations 0.18, 0.54, 0.90 (shortening velocity positive)."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    for act, (v, f) in curves.fv_force.items():
        ax.plot(v, f, label=f"activation {act:.2f}")
    ax.axvline(0, color="k", lw=0.5)
    ax.set(xlabel="Shortening velocity (m/s)", ylabel="Force (N)",
           title="Fig. 2.3 FPL force-velocity")
    ax.legend(fontsize=7)
    _save(fig, path)


def tendon_stress_strain(curves, path: Path) -> None:
    """Fig. 2.5: integrated tendon curve and the straight-line fit (thesis strain axis)."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(curves.tendon_strain_percent, curves.tendon_stress_mpa, label="integrated Rack & Ross")
    ax.plot(*curves.tendon_line, "--", label="line fit (model default)")
    ax.set(xlabel="Strain (%)", ylabel="Stress (N/mm²)", title="Fig. 2.5 FPL tendon")
    ax.legend(fontsize=7)
    _save(fig, path)


def secf_stiffness(curves, path: Path) -> None:
    """Fig. 2.9: SECf stiffness against activation."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(curves.secf_activation, curves.secf_stiffness / 1e3)
    ax.set(xlabel="Activation", ylabel="SECf stiffness (N/mm)",
           title="Fig. 2.9 SECf stiffness-activation (FPL)")
    _save(fig, path)


def fv_ecrb_fpl(curves, path: Path) -> None:
    """Fig. 3.5: F-V of ECRB scaled from FPL, full activation."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(*curves.fv_fpl, label="FPL")
    ax.plot(*curves.fv_ecrb, label="ECRB (scaled)")
    ax.axvline(0, color="k", lw=0.5)
    ax.set(xlabel="Shortening velocity (m/s)", ylabel="Force (N)",
           title="Fig. 3.5 ECRB vs FPL force-velocity")
    ax.legend(fontsize=7)
    _save(fig, path)


def torque_angle(result, path: Path) -> None:
    """The model's MVC torque-angle curve of the thumb."""
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(np.degrees(result.angle), result.torque)
    ax.axvline(np.degrees(0.52), ls=":", color="k", label="0.52 rad")
    ax.set(xlabel="IP flexion (deg)", ylabel="MVC torque (N m)", title="FPL MVC torque-angle")
    ax.legend(fontsize=7)
    _save(fig, path)


def isometric(result, path: Path) -> None:
    """Figs. 3.6/3.7: stimulation, activation and force of one isometric contraction."""
    tr = result.trajectory
    fig, ax = plt.subplots(figsize=(5, 3.6))
    ax.plot(tr.time, tr.force, label="force (N)")
    ax2 = ax.twinx()
    ax2.plot(tr.time, tr.stimulation, "k:", label="stimulation")
    ax2.plot(tr.time, tr.activation, "g--", label="activation")
    ax2.set_ylim(0, 1.05)
    ax.set(xlabel="Time (s)", ylabel="Force (N)", title=result.name.replace("_", " "))
    ax2.legend(fontsize=7, loc="upper right")
    _save(fig, path)
