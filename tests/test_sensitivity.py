"""Appendix A (one at a time) and changing parameters by name."""

import json

import numpy as np
import pytest
from conftest import run_cli
from numpy.testing import assert_allclose

from forearm_sim.experiments import sensitivity as sa
from forearm_sim.muscle import reconstruction, variation
from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import fpl
from forearm_sim.muscle.scaling import ecrb


@pytest.fixture(scope="module")
def rows():
    return sa.one_at_a_time()


def test_base_peak_is_the_thesis_initial_value(rows):
    # The twitch amplitude is calibrated to it (reconstruction 11); a changed model must
    # fail here and the amplitude be recalibrated.
    assert rows[0].parameter == "base" and rows[0].change_pct == 0.0
    assert abs(rows[0].peak_force_rel - 0.557) <= 0.005 * 0.557


def test_every_parameter_and_change_has_a_row(rows):
    expected = {(p, s * c) for p in sa.PARAMETERS for c in sa.CHANGES_PCT for s in (-1, 1)}
    got = {(r.parameter, r.change_pct) for r in rows[1:]}
    assert got == expected and len(rows) == 1 + len(expected)


def test_each_run_changed_exactly_one_parameter_by_its_stated_amount(rows):
    base = rows[0].used
    for r in rows[1:]:
        differ = [name for name in sa.PARAMETERS if r.used[name] != base[name]]
        assert differ == [r.parameter]
        assert_allclose(r.used[r.parameter], base[r.parameter] * (1 + r.change_pct / 100))


def test_peak_change_is_relative_to_the_base_run(rows):
    base = rows[0].peak_force_rel
    for r in rows:
        assert_allclose(r.peak_change_pct, 100 * (r.peak_force_rel / base - 1), rtol=1e-12)


def test_physics_of_the_directions(rows):
    # Faster activation and a stiffer SECf raise a twitch's peak; a lower Hill b (slower
    # CC) lowers it; a larger a (flatter F-V) lowers it.
    def at(p, c):
        return next(r.peak_change_pct for r in rows if r.parameter == p and r.change_pct == c)

    assert at("tau_rise", -50) > 0 > at("tau_rise", 50)
    assert at("k_secf", 50) > 0 > at("k_secf", -50)
    assert at("hill_b", 50) > 0 > at("hill_b", -50)
    assert at("hill_a", -50) > 0 > at("hill_a", 50)


def test_cli_writes_the_csv_with_exactly_its_columns(tmp_path):
    out = tmp_path / "sa"
    proc = run_cli("sensitivity", "--out", str(out), "--changes", "10,50")
    assert proc.returncode == 0, proc.stderr
    lines = (out / "sensitivity.csv").read_text().splitlines()
    assert lines[0] == "parameter,change_pct,peak_force_rel,peak_change_pct"
    assert len(lines) == 1 + 1 + 5 * 4
    assert lines[1].startswith("base,0,")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["changes_pct"] == [10.0, 50.0]
    assert summary["base_peak_force_rel"] == pytest.approx(0.557, rel=0.005)
    for fig in ("figA_force_time.png", "figA_peak_change.png", "tornado.png"):
        assert (out / fig).stat().st_size > 5000


@pytest.mark.parametrize(
    ("changes", "message"),
    [("5,abc", "argument --changes: each change must be a number of % in (0, 100), got 'abc'"),
     ("0,10", "in (0, 100)"), ("150", "in (0, 100)")],
)  # fmt: skip
def test_cli_bad_changes_exit_2(tmp_path, changes, message):
    proc = run_cli("sensitivity", "--out", str(tmp_path / "x"), "--changes", changes)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert not (tmp_path / "x" / "summary.json").exists()


# --- with_changes -----------------------------------------------------------------------


def test_with_changes_absolute_and_relative():
    m = Musculotendon(fpl(), "methods")
    a = variation.with_changes(m, {"hill_b": 0.5, "tau_rise": 0.03})
    assert a.params.hill_b == 0.5 and a.activation.tau_rise == 0.03
    assert a.params.hill_a == m.params.hill_a and a.activation.tau_fall == m.activation.tau_fall
    r = variation.with_changes(m, {"hill_b": -0.1}, relative=True)
    assert_allclose(r.params.hill_b, 0.27)
    assert m.params.hill_b == 0.30  # the original is unchanged


def test_k_secf_scales_both_secf_terms_and_nothing_else():
    m = Musculotendon(fpl())
    k = variation.with_changes(m, {"k_secf": 0.25}, relative=True)
    assert_allclose(k.params.secf_stiffness_passive, 1.25 * m.params.secf_stiffness_passive)
    assert_allclose(k.params.secf_stiffness_gain, 1.25 * m.params.secf_stiffness_gain)
    same = [f for f in variation.MUSCLE_FIELDS if not f.startswith("secf_stiffness_")]
    assert all(getattr(k.params, f) == getattr(m.params, f) for f in same)


def test_changing_po_keeps_hill_a_and_the_geometry():
    m = Musculotendon(fpl())
    c = variation.with_changes(m, {"max_isometric_force": 200.0})
    assert c.params.hill_a == m.params.hill_a
    assert c.params.max_shortening_velocity != m.params.max_shortening_velocity
    # The body does not change: same musculotendon length at the reference posture, where
    # the kinematic F-L axis still reads 1.01 Lo.
    assert c.reference_mtu_length() == m.reference_mtu_length()
    fl = m.force_length_factor(0.0, m.reference_mtu_length())
    assert_allclose(c.steady_force(c.reference_mtu_length(), 1.0), 200.0 * fl, rtol=1e-9)


def test_a_longer_tendon_moves_the_cc_within_the_same_path():
    m = Musculotendon(ecrb(), "methods")
    longer = variation.with_changes(m, {"tendon_slack_length": 0.1}, relative=True)
    assert longer.reference_mtu_length() == m.reference_mtu_length() == pytest.approx(0.296)
    L = m.reference_mtu_length()
    cc, cc_long = m.equilibrium(L, 0.5).cc_length, longer.equilibrium(L, 0.5).cc_length
    # 10 % more tendon (19.8 mm) comes out of the CC (less the tendon's extra stretch).
    assert_allclose(cc - cc_long, 0.1 * m.params.tendon_slack_length, rtol=0.05)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"hill_bb": 1.0}, "unknown parameter 'hill_bb'"),
        ({"hill_b": -0.3}, "parameter hill_b must be > 0"),
        ({"secf_stiffness_passive": 0.0}, "parameter secf_stiffness_passive must be > 0"),
        ({"tau_fall": -1.0}, "parameter tau_fall must be > 0"),
        ({"delay": -0.01}, "parameter delay must be a finite number >= 0"),
        ({"eccentric_saturation": 0.9}, "eccentric_saturation (Ps/Po) must be > 1"),
        ({"k_secf": 0.0}, "parameter k_secf must be > 0"),
        ({"hill_a": float("nan")}, "parameter hill_a: the change must be a finite number"),
    ],
)
def test_impossible_changes_name_the_parameter(changes, message):
    with pytest.raises(ValueError, match=__import__("re").escape(message)):
        variation.with_changes(Musculotendon(fpl()), changes)


def test_appendix_a_stimulation_is_a_single_smooth_bump():
    t, u = sa.base_stimulation()
    assert_allclose(u.max(), reconstruction.APPENDIX_A_TWITCH_AMPLITUDE)
    rising = np.diff(u[: int(np.argmax(u))])
    assert np.all(rising >= -1e-12)  # one peak
    assert u[0] < 1e-3 and u[-1] < 1e-3


def test_changed_parameters_reach_the_mujoco_experiments():
    from forearm_sim.experiments import mujoco_runs as X

    t = np.arange(0.0, 0.3, 1e-3)
    u = np.full_like(t, 0.4)
    base = X.isometric(t, u).summary["peak_force_N"]
    more = X.isometric(t, u, changes={"max_isometric_force": 2 * 161.3}).summary["peak_force_N"]
    assert_allclose(more, 2 * base, rtol=2e-4)  # steady start: u FL Po (lock slightly soft)
    # The hold activation for a torque halves when Po doubles.
    s = X.stretch(muscle="fpl", amplitude_deg=3, duration_ms=9, torque_nm=0.75,
                  changes={"max_isometric_force": 2 * 161.3}).summary  # fmt: skip
    assert_allclose(s["activation"], 0.5414 / 2, rtol=2e-3)
    with pytest.raises(ValueError, match="unknown parameter 'po'"):
        X.inertia("small", changes={"po": 1.0})
