"""Issue 29's hostile inputs: a command never deletes what it read, every input file is a
regular file read within a stated limit, and a muscle file holds a plausible muscle that
contracts."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from forearm_sim.errors import InputFileError, OutputFolderError
from forearm_sim.experiments import subject
from forearm_sim.io import files
from forearm_sim.io.muscle_file import read_muscle_file, write_muscle_file
from forearm_sim.io.output import check_folder, run_output
from forearm_sim.muscle import plausibility
from forearm_sim.muscle.parameters import fpl
from conftest import cli_in_process


def digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` (links as links) -> its SHA-256."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "link -> " + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A virtual subject's session written as `forearm-sim subject --out S` writes it (a
    complete manifest: the folder is the tool's, so nothing but the input check keeps an
    output run from replacing it)."""
    folder = tmp_path_factory.mktemp("hostile") / "S"
    with run_output(folder) as d:
        subject.write_session(d, seed=3)
    return folder


# --- A command never deletes what it read ---------------------------------------------


@pytest.mark.parametrize("out", ["S", "S/est", "."])
def test_estimate_into_its_own_session_is_refused_and_the_session_kept(
    session, tmp_path, capsys, monkeypatch, out
):
    s = tmp_path / "S"
    shutil.copytree(session, s)
    before = digest(s)
    if out == ".":
        monkeypatch.chdir(s)
        args = ("estimate", ".", "--bootstrap", "0", "--out", ".")
    else:
        monkeypatch.chdir(tmp_path)
        args = ("estimate", "S", "--bootstrap", "0", "--out", out)
    t = time.monotonic()
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2
    assert "which this run reads" in err and "apart from the inputs" in err
    assert time.monotonic() - t < 5, "refused before any work (the estimate takes longer)"
    assert digest(s) == before


def test_a_muscle_file_inside_the_output_folder_is_kept(tmp_path, capsys):
    """`isometric --muscle-file R/muscle.toml --out R`, with R an earlier result listing the
    muscle file: R would be swapped out and deleted, the muscle file with it."""
    out = tmp_path / "R"
    with run_output(out) as d:
        write_muscle_file(d / "muscle.toml", fpl())
    before = digest(out)
    rc, err = cli_in_process(
        capsys, "isometric", "--preset", "fast", "--muscle-file", out / "muscle.toml",
        "--out", out,
    )  # fmt: skip
    assert rc == 2 and "muscle.toml, which this run reads" in err
    assert digest(out) == before


def test_a_link_to_an_input_inside_the_output_folder_is_kept(tmp_path):
    elsewhere = tmp_path / "stim.csv"
    elsewhere.write_text("time_s,stimulation\n0,0\n1,0.5\n")
    out = tmp_path / "R"
    out.mkdir()
    (out / "stim.csv").symlink_to(elsewhere)
    with pytest.raises(OutputFolderError, match=r"holds .*R/stim.csv, which this run reads"):
        check_folder(out, [out / "stim.csv"])
    # --out a link to the folder holding the input: its target would be swapped
    (tmp_path / "link").symlink_to(tmp_path, target_is_directory=True)
    with pytest.raises(OutputFolderError, match=r"link: holds .*stim.csv, which this run reads"):
        check_folder(tmp_path / "link", [elsewhere])


def test_the_package_itself_is_never_an_output_folder():
    import forearm_sim

    package = Path(forearm_sim.__file__).resolve().parent
    for out in (package, package / "data", package.parent):
        with pytest.raises(OutputFolderError, match="which this run reads"):
            check_folder(out)


def test_a_bind_mount_is_refused_before_any_work(tmp_path):
    """os.path.ismount misses a bind mount (same device as its parent): `subject --out`
    into one ran fully (10 s), then failed with EBUSY at the swap."""
    src, point = tmp_path / "src", tmp_path / "point"
    src.mkdir()
    point.mkdir()
    script = (
        f"mount --bind {src} {point} && "
        f"{sys.executable} -m forearm_sim.cli subject --out {point}; echo rc $?"
    )
    t = time.monotonic()
    run = subprocess.run(
        ["unshare", "--mount", "--map-root-user", "sh", "-c", script],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert "rc 2" in run.stdout, run.stdout + run.stderr
    assert "is a mount point" in run.stderr
    assert time.monotonic() - t < 8, "refused before the subject's trials ran"


def test_a_second_path_to_the_session_is_the_session(session, tmp_path):
    """A bind mount gives a folder a second path that no link or spelling reveals:
    `estimate /mnt --out S`, /mnt being S, deleted the session (rc 0)."""
    s, point = tmp_path / "S", tmp_path / "mnt"
    shutil.copytree(session, s)
    point.mkdir()
    before = digest(s)
    script = (
        f"mount --bind {s} {point} && {sys.executable} -m forearm_sim.cli estimate {point} "
        f"--bootstrap 0 --out {s}; echo rc $?"
    )
    run = subprocess.run(
        ["unshare", "--mount", "--map-root-user", "sh", "-c", script],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert "rc 2" in run.stdout, run.stdout + run.stderr
    assert "which this run reads" in run.stderr
    assert digest(s) == before


def test_a_lock_file_that_is_not_ours_is_refused_and_kept(tmp_path, capsys):
    """`.OUT.lock` beside OUT was opened through links, truncated, written and removed:
    a link to an input had the journal written into the input, a user's file of that
    name was deleted, a link to /dev/zero hung the run."""
    stim = tmp_path / "stim.csv"
    stim.write_text("time_s,stimulation\n0,0\n0.2,0.5\n")
    original = stim.read_bytes()
    (tmp_path / ".O.lock").symlink_to(stim)
    args = ("isometric", "--stim", stim, "--max-duration", "1", "--out", tmp_path / "O")
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2 and "its lock file" in err and "stim.csv, which this run reads" in err
    assert stim.read_bytes() == original
    (tmp_path / ".O.lock").unlink()
    notes = tmp_path / "notes.txt"
    notes.write_text("mine\n")
    (tmp_path / ".O.lock").symlink_to(notes)
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2 and ".O.lock is not forearm-sim's lock file (a symbolic link)" in err
    assert notes.read_text() == "mine\n" and (tmp_path / ".O.lock").is_symlink()
    (tmp_path / ".O.lock").unlink()
    (tmp_path / ".O.lock").write_text("my notes\n")
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2 and "(it holds other text); it is kept" in err
    assert (tmp_path / ".O.lock").read_text() == "my notes\n"
    (tmp_path / ".O.lock").unlink()
    os.link(stim, tmp_path / ".O.lock")  # a hard link: the input by another name
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2 and "which this run reads" in err
    assert stim.read_bytes() == original
    (tmp_path / ".O.lock").unlink()
    (tmp_path / ".O.lock").symlink_to("/dev/zero")
    t = time.monotonic()
    rc, err = cli_in_process(capsys, *args)
    assert rc == 2 and time.monotonic() - t < 10
    assert not (tmp_path / "O").exists()


@pytest.mark.parametrize("kind", ["fifo", "zero"])
def test_a_manifest_that_is_no_file_is_no_manifest(tmp_path, kind):
    """OUT's manifest.json was read whole: a FIFO there hung the run, /dev/zero filled
    memory. Neither is a manifest, so OUT is not the tool's and is refused."""
    out = tmp_path / "O"
    out.mkdir()
    if kind == "fifo":
        os.mkfifo(out / "manifest.json")
    else:
        (out / "manifest.json").symlink_to("/dev/zero")
    run = subprocess.run(
        [sys.executable, "-m", "forearm_sim.cli", "stimulate", "--muscle", "ecrb", "--out", out],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert run.returncode == 2, run.stderr
    assert "folder holds files forearm-sim did not write" in run.stderr


# --- Input files: regular files within a limit ----------------------------------------


def test_a_fifo_or_a_device_as_an_input_is_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    (tmp_path / "folder").mkdir()
    cases = [
        (["isometric", "--stim", fifo], f"{fifo}: is a named pipe (FIFO), not a file"),
        (["isometric", "--preset", "fast", "--muscle-file", fifo], "is a named pipe (FIFO)"),
        (["isometric", "--preset", "fast", "--muscle-file", "/dev/zero"], "is a device"),
        (["isometric", "--stim", tmp_path / "folder"], "is a folder, not a file"),
        (["sweep", fifo], "is a named pipe (FIFO)"),
        (["sweep", "/dev/zero"], "/dev/zero: is a device"),
    ]
    for args, message in cases:
        run = subprocess.run(
            [sys.executable, "-m", "forearm_sim.cli", *map(str, args), "--out", tmp_path / "o"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        assert run.returncode == 2, (args, run.stderr)
        assert message in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "o").exists()


def test_a_file_over_its_limit_is_refused_naming_the_limit(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * files.MAX_SMALL_BYTES + "\n")
    with pytest.raises(InputFileError, match=r"big.toml: is larger than 1 MiB, the limit for a "):
        read_muscle_file(big)
    small = tmp_path / "small.csv"
    small.write_bytes(b"0123456789" * 200)
    with pytest.raises(InputFileError, match=r"larger than 1 KiB, the limit for a test file"):
        files.read_text(small, limit=1024, what="a test file")
    # a file that grows past the limit while it is read (its size was fine when opened)
    with files.open_binary(small, limit=2000, what="a test file") as f:
        with open(small, "ab") as grow:
            grow.write(b"more")
        with pytest.raises(InputFileError, match="larger than"):
            f.read()


def test_a_muscle_file_with_a_byte_order_mark_reads(tmp_path):
    plain = tmp_path / "m.toml"
    write_muscle_file(plain, fpl())
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    assert read_muscle_file(bom) == read_muscle_file(plain)


def test_a_trial_file_that_is_a_folder_says_so(session, tmp_path):
    from forearm_sim.io.session import read_session

    s = tmp_path / "S"
    shutil.copytree(session, s)
    first = sorted(s.glob("mvc_*.csv"))[0]
    first.unlink()
    first.mkdir()
    with pytest.raises(InputFileError, match=rf"trial file '{first.name}' is a folder, not a"):
        read_session(s)


# --- Muscle files: plausible, and a muscle that contracts -------------------------------


def _file(tmp_path, **changes) -> Path:
    path = tmp_path / "muscle.toml"
    write_muscle_file(path, dataclasses.replace(fpl(), **changes))
    return path


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(max_isometric_force=0.19), r"max_isometric_force = 0.19 N is outside the "
         r"plausible range 10-3000 N"),
        (dict(max_isometric_force=1e-300), r"max_isometric_force = 1e-300 N is outside"),
        (dict(hill_a=1e308), r"hill_a = 1e\+308 N \(6.2e\+305 Po\) is outside the plausible "
         r"range 0.05-5 Po"),
        (dict(max_isometric_force=1613.0), r"max_isometric_force / tendon_csa = 191.6 MPa at "
         r"Po is above 100 MPa"),
        (dict(secf_stiffness_passive=2.79), r"secf_stiffness_passive = 2.79 N/m \(0.0004672 "
         r"Po/Lo\) is outside"),
        (dict(tendon_csa=8.42), r"tendon_csa = 8.42 m\^2 is outside the plausible range"),
    ],
)  # fmt: skip
def test_an_implausible_muscle_file_is_refused_naming_value_and_range(
    tmp_path, capsys, changes, message
):
    path = _file(tmp_path, **changes)
    with pytest.raises(InputFileError, match=message):
        read_muscle_file(path)
    rc, err = cli_in_process(
        capsys, "isometric", "--preset", "fast", "--muscle-file", path, "--out", tmp_path / "o"
    )
    assert rc == 2 and "--allow-implausible" in err
    assert not (tmp_path / "o").exists()


def test_allow_implausible_reads_a_deliberate_muscle(tmp_path, capsys):
    path = _file(tmp_path, max_isometric_force=5.0)  # weak, deliberately
    rc, _ = cli_in_process(
        capsys, "isometric", "--preset", "fast", "--muscle-file", path, "--allow-implausible",
        "--out", tmp_path / "o",
    )  # fmt: skip
    assert rc == 0
    import json

    peak = json.loads((tmp_path / "o" / "summary.json").read_text())["peak_force_N"]
    assert 0 < peak < 5.0


def test_a_muscle_that_cannot_contract_is_refused_even_when_allowed(tmp_path):
    """A tendon of 0.2 m is plausible, but FPL's body is 0.167 m long at its reference
    posture: no fibre length fits. Refused when read, naming the fields to check, whatever
    --allow-implausible says (Po x10 failed this way 0.4 s into a run)."""
    long_tendon = dict(tendon_slack_length=0.2)
    assert plausibility.problems(dataclasses.replace(fpl(), **long_tendon)) == []
    path = _file(tmp_path, **long_tendon)
    for allow in (False, True):
        with pytest.raises(
            InputFileError,
            match=r"the muscle cannot contract: in 0.5 s of full stimulation at its body's "
            r"reference length, the .*too short for its tendon.*: its tendon and series "
            r"elasticity need more length than its body gives or its fibres can shorten by "
            r"\(check max_isometric_force, tendon_slack_length",
        ):
            read_muscle_file(path, allow_implausible=allow)


def test_a_muscle_too_slow_to_contract_is_implausible(tmp_path):
    """b = 0.6 Lo/s with the thesis's a/Po (Vmax 0.7 Lo/s) reached 48 N of 161 N in 0.5 s:
    the range of Vmax = b Po / a says so; allowed, it reads (and runs slowly)."""
    path = _file(tmp_path, hill_b=0.6 * fpl().optimal_fiber_length)
    with pytest.raises(InputFileError, match=r"max_shortening_velocity = 0.01867 m/s \(0.6913 "
                       r"Lo/s\) is outside the plausible range 1-40 Lo/s"):  # fmt: skip
        read_muscle_file(path)
    assert read_muscle_file(path, allow_implausible=True).hill_b == pytest.approx(0.0162, 1e-2)


def test_a_muscle_whose_values_are_in_range_contracts(tmp_path):
    """Every range's ends, one at a time, on FPL: a muscle the ranges call plausible is
    never refused as one that cannot contract, unless its tendon is too weak for its
    force (then the message names the tendon's fields)."""
    import math

    from forearm_sim.io.muscle_file import contraction_problem

    base = fpl()
    for name, r in plausibility.RANGES.items():
        if name in ("max_shortening_velocity", "mtu_reference_length", "specific_tension"):
            continue  # derived, or not used by the simulation
        for end in (r.low, r.high):
            value = end * plausibility._per(base, r.per)
            if name == "hill_a":  # keep Vmax in its range: b moves with a
                changed = dict(hill_a=value, hill_b=base.hill_b * value / base.hill_a)
            else:
                changed = {name: value}
            try:
                p = dataclasses.replace(base, **changed)
            except ValueError:
                continue  # impossible (e.g. pennation 0.7 rad is allowed, > 1 Ps/Po needed)
            if plausibility.problems(p):
                continue  # another range's (a ratio) is crossed by this end
            problem = contraction_problem(p)
            if problem is not None:  # the body's length, not a range, decides that
                assert name == "tendon_slack_length", (name, end, problem)
                assert "check max_isometric_force, tendon_slack_length" in problem
            assert math.isfinite(end)


@pytest.mark.parametrize("name", ["fpl", "ecrb", "ecrl", "ecu", "fcr", "fcu"])
def test_every_registered_muscle_is_plausible_with_room_to_spare(name):
    """A muscle twice or half as strong, or with fibres 1.5x longer, is still plausible:
    a subject is not refused for being unlike the thesis's."""
    from forearm_sim import registry

    p = registry.parameters(name)
    assert plausibility.problems(p) == []
    for factor in (0.5, 2.0):
        scaled = dataclasses.replace(
            p,
            max_isometric_force=p.max_isometric_force * factor,
            pcsa=p.pcsa * factor,
            hill_a=p.hill_a * factor,
        )
        assert plausibility.problems(scaled) == [], factor


def test_a_mujoco_warning_ends_a_command_cleanly_without_a_log_file(tmp_path):
    """hill_a 1e308, read as a deliberate choice, makes MuJoCo warn in the first step of
    `isometric` (bad qpos): before, a MujocoWarningError traceback and a MUJOCO_LOG.TXT
    in the working folder; now 'simulation failed' (rc 1) with MuJoCo's words on stderr."""
    path = _file(tmp_path, hill_a=1e308)
    run = subprocess.run(
        [sys.executable, "-m", "forearm_sim.cli", "isometric", "--preset", "fast",
         "--muscle-file", str(path), "--allow-implausible", "--out", str(tmp_path / "o")],
        capture_output=True, text=True, cwd=tmp_path, timeout=300,
    )  # fmt: skip
    assert run.returncode == 1, run.stderr
    assert "forearm-sim: MuJoCo warning: Nan, Inf or huge value in QPOS" in run.stderr
    assert "forearm-sim: simulation failed: MuJoCo warning mjWARN_BADQPOS" in run.stderr
    assert "Traceback" not in run.stderr
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert not (tmp_path / "o").exists()


def test_a_read_error_or_a_dangling_link_names_the_file(tmp_path):
    with pytest.raises(InputFileError, match=r"/proc/self/mem: cannot read: Input/output"):
        read_muscle_file("/proc/self/mem")
    (tmp_path / "m.toml").symlink_to(tmp_path / "gone.toml")
    with pytest.raises(InputFileError, match=r"m.toml: is a symbolic link to .*gone.toml, "
                       r"which does not exist"):  # fmt: skip
        read_muscle_file(tmp_path / "m.toml")


def test_an_implausible_estimate_says_so_in_its_notes(session, monkeypatch):
    """The estimate's muscle file is read by every command, which refuses an implausible
    muscle: the estimate itself says so, where the values were made."""
    from forearm_sim.experiments import estimation
    from forearm_sim.io.session import read_session

    seen = []

    def problems(params):
        seen.append(params.name)
        return ["hill_a = 1 N (0.0062 Po) is outside the plausible range 0.05-5 Po"]

    monkeypatch.setattr(estimation.plausibility, "problems", problems)
    result = estimation.estimate(read_session(session), moment_arm=8.6e-3, bootstrap=0)
    assert seen == ["fpl"]
    assert any(
        n.startswith("the estimated muscle is implausible for a human forearm muscle (hill_a")
        and "--allow-implausible" in n
        for n in result.notes
    )
