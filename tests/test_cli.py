"""The command line: info JSON schema, reproduce outputs, exit codes."""

import json
import subprocess
import sys

import pytest

from forearm_sim.cli import main

REQUIRED = [
    "max_isometric_force",
    "optimal_fiber_length",
    "hill_a",
    "hill_b",
    "max_shortening_velocity",
    "eccentric_saturation",
    "secf_stiffness_passive",
    "secf_stiffness_max",
    "tendon_slack_length",
    "tendon_csa",
    "pcsa",
]
UNITS = {
    "max_isometric_force": "N",
    "optimal_fiber_length": "m",
    "hill_a": "N",
    "hill_b": "m/s",
    "secf_stiffness_max": "N/m",
    "tendon_csa": "m^2",
    "pcsa": "m^2",
}


def test_info_json_schema(capsys):
    assert main(["info", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["muscles"]) == {"fpl", "ecrb"}
    for muscle in data["muscles"].values():
        for name in REQUIRED:
            q = muscle[name]
            assert isinstance(q["value"], float)
            assert q["provenance"] in ("stated", "derived", "reconstructed")
            assert isinstance(q["source"], str) and isinstance(q["unit"], str)
        for name, unit in UNITS.items():
            assert muscle[name]["unit"] == unit
    assert data["muscles"]["ecrb"]["max_isometric_force"]["value"] == pytest.approx(199.4)
    assert data["muscles"]["fpl"]["secf_stiffness_passive"]["value"] == pytest.approx(
        2793.7, rel=1e-4
    )


def test_info_one_muscle_text(capsys):
    assert main(["info", "--muscle", "ecrb"]) == 0
    out = capsys.readouterr().out
    assert "ECRB" in out and "FPL\n" not in out and "hill_b" in out


def test_bad_option_exits_2():
    proc = subprocess.run(
        [sys.executable, "-m", "forearm_sim.cli", "info", "--muscle", "xyz"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "invalid choice: 'xyz'" in proc.stderr


def test_reproduce_writes_complete_experiments(tmp_path):
    out = tmp_path / "results"
    assert main(["reproduce", "--out", str(out)]) == 0
    for name in ("isometric_slow", "isometric_fast"):
        summary = json.loads((out / name / "summary.json").read_text())
        for key in ("peak_force_N", "peak_force_rel", "time_to_peak_s", "peak_torque_Nm"):
            assert isinstance(summary[key], float)
        header = (out / name / "timeseries.csv").read_text().splitlines()[0].split(",")
        assert "time_s" in header and "fpl_force_N" in header
        assert "fpl_tendon_stress_Pa" in header and "ip_constraint_torque_Nm" in header
        assert (out / name / "run.rrd").stat().st_size > 1000
        assert (out / name / f"{name}.png").stat().st_size > 1000
    for fig in (
        "fig2_1_force_length",
        "fig2_3_force_velocity",
        "fig2_5_tendon_stress_strain",
        "fig2_9_secf_stiffness",
        "fig3_5_fv_ecrb_vs_fpl",
    ):
        assert (out / "element_curves" / f"{fig}.png").stat().st_size > 1000
    assert "MVC torque at 0° / 60°" in (out / "report.md").read_text()
    assert not list(out.glob("*.partial"))


def test_failed_experiment_leaves_no_complete_looking_output(tmp_path):
    from forearm_sim.output import write_experiment

    def broken(_directory):
        raise RuntimeError("figure failed")

    out = tmp_path / "exp"
    write_experiment(out, {"x": 1.0}, {"t": [0.0, 1.0]})  # an earlier, complete run
    assert (out / "summary.json").exists()
    with pytest.raises(RuntimeError):
        write_experiment(out, {"x": 1.0}, {"t": [0.0, 1.0]}, figures=[broken])
    assert not (out / "summary.json").exists() and not (out / "timeseries.csv").exists()
    assert not (out / ".partial").exists()
    with pytest.raises(ValueError, match="non-finite"):
        write_experiment(out, {"x": float("nan")})
    assert not (out / "summary.json").exists()
