"""Issue 12, output folders: whole or untouched, one writer at a time, manifest last,
leftovers of killed runs cleaned, never a file the tool did not write removed."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest
from conftest import cli_in_process as cli

from forearm_sim.errors import OutputFolderError
from forearm_sim.io import output


def snapshot(folder):
    """Every file under ``folder``: relative path -> bytes."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def stim(tmp_path, body="time_s,stimulation\n0,0\n0.1,0.5\n0.2,0\n", name="stim.csv"):
    path = tmp_path / name
    path.write_text(body)
    return path


BAD = "time_s,stimulation\n0,0\n0.1,7\n"


def test_manifest_is_complete_and_matches_the_files(tmp_path, capsys):
    s = stim(tmp_path)
    out = tmp_path / "o"
    assert cli(capsys, "isometric", "--stim", s, "--out", out)[0] == 0
    m = json.loads((out / "manifest.json").read_text())
    assert m["complete"] is True and m["tool"] == "forearm-sim"
    assert m["command"] == ["forearm-sim", "isometric", "--stim", str(s), "--out", str(out)]
    assert m["inputs"] == [{"path": str(s), "sha256": hashlib.sha256(s.read_bytes()).hexdigest()}]
    files = {p: b for p, b in snapshot(out).items() if p != "manifest.json"}
    assert (
        set(m["files"])
        == set(files)
        == {"summary.json", "timeseries.csv", "run.rrd", "contraction.png"}
    )
    for name, data in files.items():
        assert m["files"][name] == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "stim.csv"]


def test_failed_run_keeps_the_previous_results_whole(tmp_path, capsys):
    out = tmp_path / "k"
    assert (
        cli(capsys, "backhand", "--group", "novice", "--variant", "dynamic", "--out", out)[0] == 0
    )
    before = snapshot(out)
    assert any(name.startswith("fig4_") for name in before)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,emg,flexion_deg,deviation_deg\n0,0.1,0,0\n0.1,0.1,99,0\n")
    rc, err = cli(capsys, "backhand", "--input", bad, "--out", out)
    assert rc == 2 and "bad.csv, line 3, column 'flexion_deg'" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "k"]


def test_failed_run_leaves_no_empty_folders(tmp_path, capsys):
    rc, _ = cli(capsys, "isometric", "--stim", stim(tmp_path, BAD), "--out", tmp_path / "a/b/c")
    assert rc == 2
    assert not (tmp_path / "a").exists()


def test_a_new_run_replaces_its_own_folder_as_a_whole(tmp_path, capsys):
    out = tmp_path / "o"
    assert cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)[0] == 0
    assert cli(capsys, "inertia", "--load", "small", "--out", out)[0] == 0
    assert "contraction.png" not in snapshot(out) and "kinematics.png" in snapshot(out)
    assert json.loads((out / "summary.json").read_text())["experiment"] == "inertia_small"


@pytest.mark.parametrize("name", [".partial/notes.txt", "report.md", "summary.json", "run.rrd"])
def test_a_folder_with_foreign_files_is_refused_and_kept(tmp_path, capsys, name):
    out = tmp_path / "home"
    (out / name).parent.mkdir(parents=True, exist_ok=True)
    (out / name).write_text("mine")
    before = snapshot(out)
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)
    assert rc == 2
    assert f"{out}: folder holds files forearm-sim did not write" in err
    assert snapshot(out) == before


def test_force_adds_results_and_keeps_foreign_files_even_when_the_run_fails(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep")
    (out / "summary.json").write_text("user's")
    rc, _ = cli(capsys, "isometric", "--stim", stim(tmp_path, BAD), "--out", out, "--force")
    assert rc == 2
    assert snapshot(out) == {"notes.txt": b"keep", "summary.json": b"user's"}
    assert cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out, "--force")[0] == 0
    files = snapshot(out)
    assert files["notes.txt"] == b"keep"
    assert json.loads(files["summary.json"])["experiment"] == "isometric"
    assert "notes.txt" not in json.loads(files["manifest.json"])["files"]


def test_a_second_writer_is_refused_while_the_first_runs(tmp_path, capsys):
    out = tmp_path / "o"
    with output.run_output(out) as d:
        (d / "x.txt").write_text("first")
        rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)
        assert rc == 2 and "another forearm-sim run is writing to this folder" in err
        with pytest.raises(OutputFolderError, match="another forearm-sim run"):
            with output.run_output(out):
                pass
    assert snapshot(out).keys() == {"x.txt", "manifest.json"}


def test_concurrent_runs_never_mix_their_files(tmp_path):
    """Two processes on one --out: each either completes or is refused; the folder left is
    one run's, every file matching its manifest."""
    out = tmp_path / "o"
    cmds = [
        ["isometric", "--preset", "fast", "--out", str(out)],
        ["inertia", "--load", "small", "--out", str(out)],
    ]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "forearm_sim.cli", *c],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=tempfile.gettempdir(),
        )
        for c in cmds
    ]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    for rc, err in results:
        assert rc == 0 or (rc == 2 and "another forearm-sim run" in err), err
    m = json.loads((out / "manifest.json").read_text())
    files = snapshot(out)
    assert set(files) == set(m["files"]) | {"manifest.json"}
    for name, meta in m["files"].items():
        assert hashlib.sha256(files[name]).hexdigest() == meta["sha256"]
    summary = json.loads(files["summary.json"])
    assert m["command"][1:] == cmds[0 if summary["experiment"] == "isometric_fast" else 1]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def _start(out):
    """A reproduce run in a subprocess, returned once its scratch folder exists."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "forearm_sim.cli", "reproduce", "--quick", "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tempfile.gettempdir(),
    )
    deadline = time.monotonic() + 120
    while not list(out.parent.glob(f".{out.name}.tmp-*/isometric_slow")):
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.05)
    return proc


def test_sigterm_leaves_no_scratch_and_sigkill_leftovers_are_cleaned(tmp_path, capsys):
    out = tmp_path / "results"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"complete": True, "files": {"a.txt": {}}}))
    (out / "a.txt").write_text("old run")
    before = snapshot(out)

    proc = _start(out)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]

    proc = _start(out)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert snapshot(out) == before  # old results whole; the killed run's scratch remains
    assert list(tmp_path.glob(".results.tmp-*"))

    with output.run_output(out) as d:
        (d / "b.txt").write_text("new run")
    assert snapshot(out).keys() == {"b.txt", "manifest.json"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def killed_run_journal(out, *entries):
    """The lock file a run killed mid-way leaves beside ``out``: its journal."""
    lock = out.parent / f".{out.name}.lock"
    lock.write_text("".join(json.dumps({k: n}) + "\n" for k, n in entries))


def test_an_interrupted_swap_is_put_back(tmp_path):
    out = tmp_path / "o"
    with output.run_output(out) as d:
        (d / "a.txt").write_text("complete")
    before = snapshot(out)
    old = ".o.old-20260101T000000-deadbeef"
    os.rename(out, tmp_path / old)  # killed between the two renames of the swap
    killed_run_journal(out, ("scratch", ".o.tmp-20260101T000000-deadbeef"), ("old", old))
    with pytest.raises(RuntimeError):
        with output.run_output(out):
            raise RuntimeError("fails")
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o"]


def test_the_tidy_up_never_touches_a_folder_it_did_not_make(tmp_path):
    """Folders named like a scratch or an old result, but not in a killed run's journal,
    are the user's: kept, whether OUT exists or not, and whatever the run does."""
    out = tmp_path / "out"
    mine = {".out.tmp-mybackup": "important", ".out.old-mine": "mine too"}
    for name, text in mine.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "important.txt").write_text(text)
    killed_run_journal(out, ("scratch", "../elsewhere"), ("old", ".other.old-x"))  # not ours
    with output.run_output(out) as d:
        (d / "a.txt").write_text("new")
    with output.run_output(out) as d:
        (d / "a.txt").write_text("newer")
    assert (out / "a.txt").read_text() == "newer"
    for name, text in mine.items():
        assert (tmp_path / name / "important.txt").read_text() == text


def test_an_edited_result_is_refused_naming_the_file_and_kept(tmp_path, capsys):
    out = tmp_path / "results"
    assert cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)[0] == 0
    (out / "summary.json").write_text('{"my": "notes"}')
    before = snapshot(out)
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)
    assert rc == 2 and "summary.json was changed since forearm-sim wrote it" in err
    assert snapshot(out) == before
    # With --force the results go in, the edited file replaced by the run's own.
    assert cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out, "--force")[0] == 0
    assert json.loads((out / "summary.json").read_text())["experiment"] == "isometric"
    (out / "timeseries.csv").unlink()
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out)
    assert rc == 2 and "timeseries.csv, listed in its manifest.json, is missing" in err


def test_force_over_a_folder_named_like_an_output_moves_nothing(tmp_path, capsys):
    out = tmp_path / "results"
    (out / "summary.json").mkdir(parents=True)
    (out / "summary.json" / "mine.txt").write_text("mine")
    before = snapshot(out)
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", out, "--force")
    assert rc == 2
    assert f"{out / 'summary.json'} would have to be replaced by an entry of another kind" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results", "stim.csv"]


def test_reproduce_over_an_older_one_replaces_it_whole_or_not_at_all(tmp_path, capsys, monkeypatch):
    from forearm_sim.reporting import report

    out = tmp_path / "results"
    assert cli(capsys, "reproduce", "--quick", "--out", out)[0] == 0
    before = snapshot(out)
    assert "report.md" in before and "stimulate_ecrb/summary.json" in before

    def fails(*args, **kwargs):
        raise ValueError("backhand failed")

    monkeypatch.setattr(report, "backhand", fails)  # after 10 of the 12 experiments
    rc, err = cli(capsys, "reproduce", "--quick", "--out", out)
    assert rc == 2 and "backhand failed" in err
    assert snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results"]


def test_out_cannot_be_a_file_or_the_root(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", f)
    assert rc == 2 and f"{f}: exists and is not a folder" in err
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", f / "sub" / "out")
    assert rc == 2 and f"cannot be made, {f} is a file, not a folder" in err
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", "")
    assert rc == 2 and "argument --out: must name a folder, got ''" in err
    with pytest.raises(OutputFolderError, match="empty text"):
        with output.run_output(""):
            raise AssertionError("the run must not start")
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    rc, err = cli(capsys, "isometric", "--stim", stim(tmp_path), "--out", loop)
    assert rc == 2 and f"{loop}: is a loop of symbolic links" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "loop", "stim.csv"]
    with pytest.raises(OutputFolderError, match="filesystem root"):
        with output.run_output("/"):
            pass


def test_a_symlinked_out_is_written_through_and_kept(tmp_path):
    target = tmp_path / "target"
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    for text in ("first", "second"):
        with output.run_output(link) as d:
            (d / "a.txt").write_text(text)
    assert link.is_symlink() and (target / "a.txt").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "target"]


def test_a_mount_point_is_refused_before_any_work():
    mount = next((m for m in ("/proc", "/sys", "/dev") if os.path.ismount(m)), None)
    assert mount is not None, "no mount point to try on this machine"
    with pytest.raises(OutputFolderError, match="is a mount point"):
        with output.run_output(mount):
            raise AssertionError("the run must not start")


@pytest.mark.parametrize("existed", [True, False])
def test_a_folder_that_changes_while_the_run_runs_is_not_replaced(tmp_path, existed):
    """A file of the user's added to OUT during a (long) run is kept, whether OUT held an
    earlier result or was absent when the run began."""
    out = tmp_path / "res"
    if existed:
        with output.run_output(out) as d:
            (d / "a.txt").write_text("first")
    with pytest.raises(OutputFolderError, match=r"res: changed while the run ran \("):
        with output.run_output(out) as d:
            (d / "a.txt").write_text("second")
            out.mkdir(exist_ok=True)
            (out / "notes.md").write_text("mine")  # the user, meanwhile
    assert (out / "notes.md").read_text() == "mine"
    assert (out / "a.txt").read_text() == "first" if existed else not (out / "a.txt").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["res"]
