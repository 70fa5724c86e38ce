"""Writes the shipped example backhand strokes (reconstructions, not digitised data).

    python scripts/make_backhand_strokes.py

The thesis replayed Ingelman's (1991) group-average EMG and wrist angles, digitised at
about 143 Hz with ball impact at 1.0 s; those traces are not published. These files
rebuild them from the thesis's words (chapter 4 §3.1), as shape-preserving cubic (PCHIP)
curves through the key points below, sampled at 143 Hz over 0..1.6 s:

* novice: extended at the start, flexion to ~10 deg about 200 ms before impact, rapid
  extension just before impact, a ~50 ms flexion transient right after it, extension in
  the follow-through; ulnar deviated at the start, rapid ulnar deviation just before
  impact, a sudden slowing at impact, a peak of ~24 deg about 100 ms after it, then back
  towards neutral;
* advanced: always extended, flexion from ~400 ms before impact, rapid extension just
  before impact, a small post-impact transient; radially deviated at the start, rapid
  ulnar deviation from ~100 ms before impact, a brief reversal at impact, a maximum of
  ~15 deg about 150 ms after it.

EMG (assumed, the thesis shows it only as a figure): the same shape for both groups, a
baseline of 0.1 rising through the forward swing to a peak at impact (Gaussian flanks of
200 ms before, 120 ms after). Calibration — the only use of a thesis output: each group's
EMG amplitude is scaled so that the *dynamic* replay's peak ECRB force equals the thesis's
prediction (advanced 89.9 N, novice 65.33 N). Nothing else is tuned.
"""

from __future__ import annotations

from importlib import resources

import numpy as np
from scipy import interpolate, optimize

from forearm_sim.experiments import backhand

FS = 143.0
IMPACT = 1.0
TARGET_PEAK_N = {"advanced": 89.9, "novice": 65.33}  # thesis ch.4 §3.2

KEYS = {
    "novice": {
        "flexion": [
            (0, -25),
            (0.3, -20),
            (0.6, 0),
            (0.8, 10),
            (0.9, 8),
            (0.97, -2),
            (1.0, -8),
            (1.025, 2),
            (1.05, -10),
            (1.2, -22),
            (1.6, -35),
        ],
        "deviation": [
            (0, 5),
            (0.85, 6),
            (0.98, 15),
            (1.0, 16),
            (1.02, 16.5),
            (1.1, 24),
            (1.3, 15),
            (1.6, 5),
        ],
    },
    "advanced": {
        "flexion": [
            (0, -30),
            (0.6, -29),
            (0.85, -12),
            (0.93, -13),
            (1.0, -22),
            (1.02, -19),
            (1.05, -23),
            (1.25, -30),
            (1.6, -38),
        ],
        "deviation": [
            (0, -10),
            (0.9, -9),
            (0.99, 2),
            (1.0, 3),
            (1.015, 1.5),
            (1.04, 4),
            (1.15, 15),
            (1.35, 9),
            (1.6, 3),
        ],
    },
}


def emg_shape(t):
    left, right = 0.20, 0.12
    width = np.where(t < IMPACT, left, right)
    return 0.1 + 0.9 * np.exp(-(((t - IMPACT) / width) ** 2))


def curve(keys, t):
    k = np.array(keys, dtype=float)
    return interpolate.PchipInterpolator(k[:, 0], k[:, 1])(t)


def stroke(group, amplitude, t):
    fe, dev = curve(KEYS[group]["flexion"], t), curve(KEYS[group]["deviation"], t)
    return backhand.Stroke(
        kin_time=t,
        flexion=np.radians(fe),
        deviation=np.radians(dev),
        emg_time=t,
        emg=amplitude * emg_shape(t),
        impact=IMPACT,
        source=group,
    )


def main():
    t = np.arange(0.0, 1.6 + 0.5 / FS, 1.0 / FS)
    for group, target in TARGET_PEAK_N.items():

        def excess(a, group=group, target=target):
            r = backhand.replay(stroke(group, a, t), [backhand.Variant.DYNAMIC])
            return r[backhand.Variant.DYNAMIC].force.max() - target

        amplitude = optimize.brentq(excess, 0.01, 1.0, xtol=1e-10)
        s = stroke(group, amplitude, t)
        out = resources.files("forearm_sim.data") / f"backhand_{group}.csv"
        header = [
            f"# stroke: {group} group-average backhand (reconstructed, see "
            "scripts/make_backhand_strokes.py)",
            f"# impact_s: {IMPACT}",
            "# sample_rate_hz: 143",
            "# source: rebuilt from the description in Riek (1996) ch.4 §3.1 of Ingelman "
            "(1991); not digitised data",
            f"# calibration: EMG amplitude x{amplitude:.6f} so that the dynamic replay's peak "
            f"ECRB force is {target} N (the thesis's prediction); the only value tuned to a "
            "thesis output",
            "# columns: time s; emg processed 0-1; flexion_deg flexion +; deviation_deg ulnar +",
            "time_s,emg,flexion_deg,deviation_deg",
        ]
        rows = [
            f"{a:.6f},{b:.6f},{c:.4f},{d:.4f}"
            for a, b, c, d in zip(
                t, s.emg[backhand.recorded_muscle()], np.degrees(s.flexion), np.degrees(s.deviation)
            )
        ]
        out.write_text("\n".join(header + rows) + "\n")
        print(f"wrote {out} (EMG amplitude {amplitude:.4f})")


if __name__ == "__main__":
    main()
