"""Rerun recordings: files verify with the rerun CLI and hold the documented entities."""

import subprocess

import pytest
from conftest import rerun_cli

from forearm_sim.experiments import mujoco_runs as X
from forearm_sim.muscle import signals


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    t, u = signals.isometric_stimulation("fast")
    X.isometric(t[t < 0.6], u[t < 0.6], rrd=path)
    return path


def test_rrd_verifies(recording):
    proc = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(recording)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    assert not recording.with_name("run.rrd.partial").exists()


def test_rrd_holds_documented_entity_paths(recording):
    proc = subprocess.run(
        [rerun_cli(), "rrd", "print", "-vv", str(recording)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    for entity in (
        "world/bodies/distal_phalanx",
        "world/bodies/forearm/forearm",
        "world/tendons/fpl",
        "joints/ip/angle_rad",
        "muscles/fpl/force_N",
        "muscles/fpl/activation",
        "muscles/fpl/tendon_strain",
        "sim_time",
    ):
        assert entity in text, entity
