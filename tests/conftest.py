import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from forearm_sim.muscle.musculotendon import Musculotendon
from forearm_sim.muscle.parameters import ForceLengthAxis, TendonModel, fpl
from forearm_sim.muscle.scaling import ecrb


@pytest.fixture(scope="session", autouse=True)
def mujoco_warnings_to_logging():
    """MuJoCo's warnings (its own and the muscles' mju_warning) go to the ``mujoco``
    logger during the tests, where caplog sees them, instead of stdout and a
    MUJOCO_LOG.TXT in the working directory."""
    import logging

    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(logging.getLogger("mujoco").warning)
    yield
    mujoco.set_mju_user_warning(previous)


@pytest.fixture(scope="session")
def gl_backend():
    """The first of MUJOCO_GL=egl and osmesa that makes a GL context here (the test is
    skipped, saying why, where neither does): a render that fails with a working
    context is then a failure of ours, never a skip."""
    import os

    failures = []
    for gl in ("egl", "osmesa"):
        out = subprocess.run(
            [sys.executable, "-c", "import mujoco; mujoco.GLContext(8, 8).make_current()"],
            env={**os.environ, "MUJOCO_GL": gl}, capture_output=True, text=True,
        )  # fmt: skip
        if out.returncode == 0:
            return gl
        failures.append(f"{gl}: {(out.stderr.strip().splitlines() or ['?'])[-1]}")
    pytest.skip("no EGL or OSMesa GL context on this machine (" + "; ".join(failures) + ")")


@pytest.fixture(scope="session")
def fpl_params():
    return fpl()


@pytest.fixture(scope="session")
def ecrb_params():
    return ecrb()


@pytest.fixture(params=["fpl", "ecrb", "fpl_curve", "fpl_cc"], scope="session")
def any_muscle(request):
    """Every built-in muscle, FPL with the integrated Rack & Ross tendon, and FPL with
    F-L read at the CC length (the ``cc`` axis)."""
    if request.param == "fpl":
        return Musculotendon(fpl())
    if request.param == "ecrb":
        return Musculotendon(ecrb())
    if request.param == "fpl_cc":
        return Musculotendon(fpl(force_length_axis=ForceLengthAxis.CC))
    return Musculotendon(fpl(tendon_model=TendonModel.CURVE))


def residuals(tr):
    """Force-balance residuals (CC, SECf, tendon vs the series force) at every sample."""
    from forearm_sim.muscle import curves

    p = tr.params
    muscle = Musculotendon(p)  # F-L on the muscle's own axis (activation plays no part)
    f_cc, f_f, f_t = [], [], []
    for i in range(1, len(tr.time)):
        a = tr.activation[i]
        fl = muscle.force_length_factor(tr.cc_length[i], tr.mtu_length[i])
        f_cc.append(
            curves.force_velocity(
                tr.cc_velocity[i],
                a * fl * p.max_isometric_force,
                p.hill_a,
                p.hill_b,
                p.eccentric_saturation,
            )[0]
        )
        k = curves.secf_stiffness(
            a, p.secf_stiffness_passive, p.secf_stiffness_gain, p.secf_activation_exponent
        )
        f_f.append(k * tr.secf_stretch[i])
        strain = tr.tendon_length[i] / p.tendon_slack_length - 1
        f_t.append(
            p.tendon_csa
            * curves.tendon_stress(strain, int(p.tendon_model), p.tendon_line_modulus)[0]
        )
    f = tr.force[1:]
    return np.abs(np.array(f_cc) - f), np.abs(np.array(f_f) - f), np.abs(np.array(f_t) - f)


def run_cli(*args):
    """Runs ``python -m forearm_sim.cli`` outside the repository, so that the installed
    package (not the source tree, which lacks forearm_sim.models) is imported."""
    return subprocess.run(
        [sys.executable, "-m", "forearm_sim.cli", *args],
        capture_output=True,
        text=True,
        cwd=tempfile.gettempdir(),
    )


def rerun_cli() -> str:
    """The rerun CLI that ships with rerun-sdk."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    assert Path(exe).exists(), "the rerun CLI ships with rerun-sdk and must be on PATH"
    return exe


def cli_in_process(capsys, *args):
    """(rc, stderr) of the CLI run in-process; argparse's own exits count too. A traceback
    in stderr fails the test: every input a user can write must get a message."""
    from forearm_sim.cli import main

    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err
