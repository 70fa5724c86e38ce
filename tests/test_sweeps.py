"""Global sensitivity and sweeps: SALib through our machinery, on real Dask clusters."""

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import cli_in_process, run_cli

from forearm_sim.cli import main
from forearm_sim.experiments import sweeps

# Ishigami & Homma (1990), a = 7, b = 0.1: analytical first-order and total indices.
ISHIGAMI_S1 = (0.3139, 0.4424, 0.0)
ISHIGAMI_ST = (0.5576, 0.4424, 0.2437)


def ishigami_spec(n=1024, batch=512):
    text = json.dumps(
        {
            "name": "ishigami",
            "experiment": "ishigami",
            "method": "sobol",
            "n": n,
            "seed": 7,
            "batch": batch,
            "outcomes": ["y"],
            "parameters": {x: {"bounds": [-np.pi, np.pi]} for x in ("x1", "x2", "x3")},
        }
    )
    return sweeps.parse_spec(text, source="ishigami.json", fmt="json")


def test_sobol_recovers_ishigami_indices_on_a_local_cluster(tmp_path):
    result = sweeps.run(ishigami_spec(), tmp_path, workers=2)
    assert result.evaluated == len(result.x) == 1024 * 5
    for row, s1, st in zip(result.indices, ISHIGAMI_S1, ISHIGAMI_ST):
        assert abs(row["S1"] - s1) <= row["S1_conf"], row
        assert abs(row["ST"] - st) <= row["ST_conf"], row
    # Y is the test function at the samples, in sample order.
    np.testing.assert_array_equal(result.y[:, 0], sweeps.ishigami(result.x))


def test_a_second_run_evaluates_nothing_and_gives_the_same_indices(tmp_path):
    spec = ishigami_spec(n=256, batch=128)
    first = sweeps.run(spec, tmp_path, workers=1)
    again = sweeps.run(spec, tmp_path, workers=1)
    assert again.evaluated == 0
    assert again.indices == first.indices


def test_a_changed_spec_refuses_the_old_store(tmp_path):
    sweeps.run(ishigami_spec(n=256, batch=640), tmp_path, workers=1)
    with pytest.raises(sweeps.SpecError, match=r"different sweep spec \(fields that differ: n\)"):
        sweeps.run(ishigami_spec(n=512, batch=640), tmp_path, workers=1)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask_cli():
    exe = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))
    assert Path(exe).exists(), "the dask CLI ships with dask[distributed]"
    return exe


def _scheduler_and_worker(tmp_path):
    """A ``dask scheduler`` on a free local port and one ``dask worker`` on it:
    (address, scheduler process, worker process)."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = _dask_cli()
    scheduler = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
    )  # fmt: skip
    worker = subprocess.Popen(
        [dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
        start_new_session=True,
    )  # fmt: skip
    return address, scheduler, worker


def _stop(*procs):
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:  # a worker still retrying the gone scheduler
            p.kill()
            p.wait(timeout=30)


def test_sweep_through_a_running_scheduler_and_worker(tmp_path):
    address, scheduler, worker = _scheduler_and_worker(tmp_path)
    try:
        spec = tmp_path / "small.toml"
        spec.write_text(
            'experiment = "isometric"\nmethod = "morris"\nn = 4\nseed = 3\nbatch = 8\n'
            'outcomes = ["peak_force_N"]\n[parameters]\nhill_b = { pct = 20 }\n'
            "tau_rise = { pct = 20 }\n"
        )
        out = tmp_path / "sw"
        proc = run_cli("sweep", str(spec), "--out", str(out), "--scheduler", address)
        assert proc.returncode == 0, proc.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["method"] == "morris" and summary["samples"] == 4 * 3
        lines = (out / "indices.csv").read_text().splitlines()
        assert lines[0] == "outcome,parameter,mu_star,mu_star_conf,sigma"
        assert len(lines) == 3
        assert "sweep: 12/12 samples" in proc.stderr  # plain progress lines off a terminal
    finally:
        _stop(worker, scheduler)


def _spec_file(tmp_path, **fields):
    base = {
        "experiment": "isometric", "method": "sobol", "n": 64, "seed": 11, "batch": 8,
        "outcomes": ["peak_force_N", "time_to_peak_s"],
        "parameters": {"hill_a": {"pct": 20}, "hill_b": {"pct": 20}, "tau_rise": {"pct": 20}},
    }  # fmt: skip
    base.update(fields)
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(base))
    return path


def test_a_killed_sweep_resumes_to_the_same_indices(tmp_path):
    spec = _spec_file(tmp_path)
    whole = tmp_path / "whole"
    assert run_cli("sweep", str(spec), "--out", str(whole), "--workers", "1").returncode == 0
    part = tmp_path / "part"
    cmd = [sys.executable, "-m", "forearm_sim.cli", "sweep", str(spec), "--out", str(part),
           "--workers", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True, cwd=tmp_path)  # fmt: skip
    batches = 64 * 5 // 8
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        n = len(list((part / "store").glob("b*.parquet"))) if (part / "store").exists() else 0
        if n >= 3:
            break
        time.sleep(0.005)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI, its cluster and its workers
    proc.wait()
    done = len(list((part / "store").glob("b*.parquet")))
    assert 3 <= done < batches, f"{done} batches when killed: not an interrupted run"
    assert not (part / "summary.json").exists()
    res = run_cli("sweep", str(spec), "--out", str(part), "--workers", "1")
    assert res.returncode == 0, res.stderr
    assert f"{(batches - done) * 8} evaluated now" in res.stdout
    assert (part / "indices.csv").read_bytes() == (whole / "indices.csv").read_bytes()
    assert (part / "samples.csv").read_bytes() == (whole / "samples.csv").read_bytes()


def test_the_local_clusters_processes_end_quietly_after_a_sigkill_of_the_sweep(tmp_path):
    """SIGKILL of the sweep alone (its workers and multiprocessing's resource tracker
    orphaned, writing to the sweep's stderr): they end within a few seconds, printing
    nothing (the tracker warned of 12 leaked semaphores)."""
    import psutil

    bounds = {"bounds": [-np.pi, np.pi]}
    spec = _spec_file(tmp_path, experiment="ishigami", outcomes=["y"], n=4096,
                      parameters={"x1": bounds, "x2": bounds, "x3": bounds})  # fmt: skip
    part, err = tmp_path / "part", tmp_path / "stderr.txt"
    cmd = [sys.executable, "-m", "forearm_sim.cli", "sweep", str(spec), "--out", str(part),
           "--workers", "1"]  # fmt: skip
    with open(err, "w") as stderr:  # a file: the orphans can still write to it
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=stderr, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((part / "store").glob("b*.parquet"))) >= 1:  # the workers compute
            break
        time.sleep(0.005)
    children = psutil.Process(proc.pid).children(recursive=True)
    assert len(children) >= 1, children  # the worker, at least
    proc.kill()
    proc.wait()
    _, alive = psutil.wait_procs(children, timeout=15)
    for p in alive:
        p.kill()
    assert not alive, f"left running: {alive}"
    lines = err.read_text().splitlines()
    assert [line for line in lines if not line.startswith("sweep: ")] == [], lines


def test_a_sweep_is_quiet_where_another_cluster_holds_port_8787(tmp_path):
    # The local scheduler's HTTP server took 8787 with dashboard_address=None too, and
    # warned "Port 8787 is already in use" where another cluster held it.
    with socket.socket() as held:
        with contextlib.suppress(OSError):  # held already, by another cluster
            held.bind(("0.0.0.0", 8787))
            held.listen()
        proc = run_cli("sweep", str(ishigami_file(tmp_path)), "--out", str(tmp_path / "o"),
                       "--workers", "1")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "already in use" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("after", [0, 2, 6])
def test_a_sweep_stopped_by_sigterm_exits_143_quietly(tmp_path, after):
    """SIGTERM of the CLI (as `kill` sends it) while its local cluster works, at several
    moments: exit 143, no traceback (a CommClosedError was printed in 1 of 2 runs), and a
    store a rerun resumes."""
    spec = _spec_file(tmp_path)
    part = tmp_path / "part"
    cmd = [sys.executable, "-m", "forearm_sim.cli", "sweep", str(spec), "--out", str(part),
           "--workers", "2"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)  # fmt: skip
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        store = part / "store"
        if store.exists() and len(list(store.glob("b*.parquet"))) >= after:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err and "CommClosedError" not in err, err
    assert not (part / "summary.json").exists()
    if after == 2:
        res = run_cli("sweep", str(spec), "--out", str(part), "--workers", "1")
        assert res.returncode == 0, res.stderr


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"parameters": {"hill_c": {"pct": 10}}}, "'parameters.hill_c': unknown parameter"),
        ({"parameters": {"hill_b": {"bounds": [0.3, 0.3]}}}, "'parameters.hill_b': empty range"),
        ({"parameters": {"hill_b": {"bounds": [-0.1, 0.3]}}}, "range end -0.1 is impossible"),
        ({"n": 100}, "field 'n': Sobol sampling needs a power of two, got 100 (try 128)"),
        ({"outcomes": ["peak_torque"]}, "field 'outcomes': unknown outcome 'peak_torque'"),
        ({"method": "fast"}, "field 'method': must be one of sobol, morris"),
        ({"batch": 0}, "field 'batch': must be a whole number"),
        ({"parameters": {}}, "field 'parameters': must be a non-empty table"),
        ({"colour": "red"}, "field 'colour': unknown field"),
        ({"parameters": {"hill_b": {"pct": True}}}, "pct must be in (0, 100), got True"),
        ({"seed": 2**40}, "field 'seed': must be a whole number in 0..2**32-1"),
        ({"n": 2**20}, "field 'n': must be a whole number in 2..65536"),
    ],
)  # fmt: skip
def test_bad_specs_exit_2_naming_the_field(tmp_path, capsys, fields, message):
    spec = _spec_file(tmp_path, **fields)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert str(spec) in err
    assert not (tmp_path / "out").exists()  # refused before any output


def test_unreadable_spec_and_unknown_builtin_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("n = = 3\n")
    proc = run_cli("sweep", str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "not valid TOML" in proc.stderr
    assert main(["sweep", "isometric-xyz", "--out", str(tmp_path / "o")]) == 2


@pytest.mark.parametrize("name", sweeps.BUILTIN)
def test_builtin_specs_load_with_every_parameter(name):
    spec = sweeps.load_spec(name)
    assert spec.method == "sobol"
    # Every parameter but k_secf (its two terms are swept) and the stated 1.01 Lo.
    assert set(spec.parameters) == set(sweeps.variation.PARAMETERS) - {
        "k_secf",
        "fl_reference_length",
    }
    base = sweeps._base_muscle(spec.experiment, "fpl" if name == "isometric-fpl" else "ecrb")
    for p, (lo, hi) in zip(spec.parameters, spec.bounds):
        v = sweeps.variation.base_value(base, p)
        np.testing.assert_allclose([lo, hi], [0.8 * v, 1.2 * v])


def test_backhand_outcomes_of_the_base_muscle_match_the_replay():
    # The sweep's backhand evaluation is the replay: at the base parameters it gives the
    # calibrated 89.9 N of the advanced stroke.
    spec = sweeps.load_spec("backhand-ecrb")
    base = sweeps._base_muscle("backhand", "ecrb")
    x = np.array([[sweeps.variation.base_value(base, p) for p in spec.parameters]])
    _, y = sweeps.evaluate_batch(json.dumps(spec.canonical()), 0, x)
    assert y[0, spec.outcomes.index("peak_force_N")] == pytest.approx(89.9, rel=1e-3)


def test_a_second_runner_on_the_same_store_is_refused(tmp_path):
    spec = ishigami_spec(n=256, batch=640)
    first = sweeps.Store(tmp_path, spec)
    try:
        with pytest.raises(sweeps.SpecError, match="in use by another sweep"):
            sweeps.Store(tmp_path, spec)
    finally:
        first.close()
    sweeps.Store(tmp_path, spec).close()  # free again once the first is closed


def test_the_store_is_keyed_on_the_model_too(tmp_path, monkeypatch):
    # An upgrade that changes the model (here: FPL's packed parameters) must not resume
    # an old store, even with the same spec.
    spec = sweeps.parse_spec(_spec_file(tmp_path).read_text(), source="s.json", fmt="json")
    before = spec.fingerprint()
    base = sweeps._base_muscle("isometric", "fpl")
    changed = sweeps.variation.with_changes(base, {"hill_a": 150.0})
    monkeypatch.setattr(sweeps, "_base_muscle", lambda e, m: changed)
    assert spec.fingerprint() != before


def test_a_dead_workers_batch_is_rescheduled(tmp_path):
    """Two workers on a running scheduler; one is killed mid-sweep; the sweep completes on
    the other with the same indices as a local run."""
    spec = _spec_file(tmp_path, batch=4)
    whole = tmp_path / "whole"
    assert run_cli("sweep", str(spec), "--out", str(whole), "--workers", "1").returncode == 0
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = _dask_cli()
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
        )
    ]  # fmt: skip
    for _ in range(2):
        procs.append(
            subprocess.Popen(
                [dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                 "--no-dashboard", "--no-nanny"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path,
                start_new_session=True,
            )
        )  # fmt: skip
    out = tmp_path / "part"
    try:
        cmd = [sys.executable, "-m", "forearm_sim.cli", "sweep", str(spec), "--out", str(out),
               "--scheduler", address]  # fmt: skip
        sweep = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
        )
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            store = out / "store"
            if store.exists() and len(list(store.glob("b*.parquet"))) >= 3:
                break
            time.sleep(0.005)
        os.killpg(procs[1].pid, signal.SIGKILL)  # one worker dies, its batch with it
        stdout, stderr = sweep.communicate(timeout=300)
        assert sweep.returncode == 0, stderr
        assert (out / "indices.csv").read_bytes() == (whole / "indices.csv").read_bytes()
    finally:
        _stop(*procs[2:], *procs[:2])  # the killed worker (procs[1]) is only reaped


@pytest.mark.parametrize("after", [1, 3, 8])
def test_a_scheduler_that_stops_answering_mid_sweep_is_refused(
    tmp_path, capsys, monkeypatch, after
):
    """A stopped (SIGSTOP) scheduler keeps its connections open and Dask's client waits on
    them for ever, also while a finished batch's result is being fetched: the sweep hung.
    With no batch for STALL_PROBE_S the scheduler is probed, and the sweep is refused
    naming it, its finished batches kept. Stopped at several moments."""
    monkeypatch.setattr(sweeps, "STALL_PROBE_S", 1.0)
    monkeypatch.setattr(sweeps, "SCHEDULER_TIMEOUT_S", 1.0)
    spec = _spec_file(tmp_path, n=256, batch=4)
    address, scheduler, worker = _scheduler_and_worker(tmp_path)
    out = tmp_path / "part"
    stopped = []

    def stop_when_started():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not stopped:
            if len(list((out / "store").glob("b*.parquet"))) >= after:
                scheduler.send_signal(signal.SIGSTOP)
                stopped.append(time.monotonic())
            time.sleep(0.005)

    import threading

    watcher = threading.Thread(target=stop_when_started, daemon=True)
    try:
        deadline = time.monotonic() + 60
        while True:  # the scheduler up before the sweep's first probe
            try:
                sweeps.check_scheduler(address)
                break
            except ValueError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.1)
        watcher.start()
        rc, err = cli_in_process(capsys, "sweep", spec, "--out", out, "--scheduler", address)
        assert stopped, "the sweep finished before the scheduler could be stopped"
        waited = time.monotonic() - stopped[0]
    finally:
        scheduler.send_signal(signal.SIGCONT)
        _stop(worker, scheduler)
    assert rc == 2 and f"--scheduler {address}: the Dask scheduler stopped answering" in err
    assert "no Dask scheduler answered within 1 s" in err
    assert waited < 40  # s: the probe (1 + 1 s) and the client's close, not for ever
    assert len(list((out / "store").glob("b*.parquet"))) >= after  # kept for a rerun
    assert not (out / "summary.json").exists()


def test_a_store_batch_that_is_not_one_of_the_sweeps_is_refused(tmp_path):
    """A batch of other boundaries (a hand-made file) was concatenated out of line."""
    import pyarrow.parquet as pq

    spec = ishigami_spec(n=256, batch=640)
    sweeps.run(spec, tmp_path, workers=1)
    store = tmp_path / "store"
    first = sorted(store.glob("b*.parquet"))[0]
    table = pq.read_table(first).slice(0, 10)
    first.unlink()
    pq.write_table(table, store / "b000000000-000000010.parquet")
    with pytest.raises(sweeps.SpecError, match=r"samples 0..9 are not a batch of this sweep"):
        sweeps.run(spec, tmp_path, workers=1)


def test_a_backhand_sweep_runs_on_dask_workers(tmp_path):
    # Dask runs tasks in worker threads, so forearm-sim is first imported off the main
    # thread there: the native coupling's struct probing once read past mjData's end and
    # crashed every worker (the built-in backhand-ecrb spec could not run).
    spec = _spec_file(
        tmp_path, experiment="backhand", method="morris", n=2, batch=6,
        outcomes=["peak_force_N"], parameters={"tau_rise": {"pct": 20}, "hill_b": {"pct": 20}},
    )  # fmt: skip
    result = sweeps.run(sweeps.load_spec(spec), tmp_path / "out", workers=1)
    assert result.evaluated == 6 and np.all(result.y > 50.0)


def test_the_coupling_imports_off_the_main_thread():
    code = (
        "import threading\n"
        "def f():\n"
        "    import forearm_sim.coupling.callbacks\n"
        "t = threading.Thread(target=f); t.start(); t.join(); print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tempfile.gettempdir())  # fmt: skip
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_the_report_names_ranges_and_warns_when_intervals_are_too_wide(tmp_path):
    """N = 16 cannot rank the Ishigami indices (intervals > ±0.1): the report says so and
    which N would; N = 4096 can, and no warning is given. The figure's title says N."""
    for n, wide in ((16, True), (4096, False)):
        out = tmp_path / str(n)
        result = sweeps.run(ishigami_spec(n=n, batch=4096), out, workers=1)
        sweeps.write(result, out)
        text = (out / "report.md").read_text()
        widest = max(max(r["S1_conf"], r["ST_conf"]) for r in result.indices)
        assert (widest > sweeps.WIDE_INTERVAL) is wide, widest
        assert ("**Wide intervals.**" in text) is wide
        if wide:
            assert f"With N = {n} the widest 95 % interval is ±{widest:.3g}" in text
        assert "| x1 | -3.142 | 3.142 | 1 |" in text
        assert "**y**: Ishigami function (1)" in text
        assert (out / "sobol_y.png").stat().st_size > 10_000


def test_every_outcome_has_a_label():
    assert {o for outs in sweeps.OUTCOMES.values() for o in outs} <= set(sweeps.OUTCOME_LABELS)


# --- Hostile inputs (issue 22): refused naming the file or option, nothing of the user's lost


def ishigami_file(tmp_path, n=16, bounds=(-np.pi, np.pi), names=("x1", "x2", "x3")):
    path = tmp_path / "ish.json"
    path.write_text(json.dumps({
        "name": "ish", "experiment": "ishigami", "method": "sobol", "n": n, "seed": 7,
        "batch": 1000, "outcomes": ["y"],
        "parameters": {x: {"bounds": list(bounds)} for x in names},
    }))  # fmt: skip
    return path


def snapshot(folder):
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock"}  # fmt: skip


@pytest.fixture
def finished(tmp_path, capsys):
    """A finished Ishigami sweep's folder and spec."""
    spec, out = ishigami_file(tmp_path), tmp_path / "out"
    assert cli_in_process(capsys, "sweep", spec, "--out", out, "--workers", "1")[0] == 0
    assert (out / "summary.json").exists()
    return spec, out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--n", "32"], "holds results of a different sweep spec (fields that differ: n)"),
        (["--scheduler", "tcp://127.0.0.1"], "give the scheduler's address as tcp://HOST:PORT"),
        (["--scheduler", "tcp://127.0.0.1:x"], "--scheduler tcp://127.0.0.1:x"),
        (["--workers", "0"], "argument --workers: must be a whole number >= 1, got '0'"),
    ],
)
def test_a_refused_rerun_keeps_the_finished_result(finished, capsys, extra, message):
    spec, out = finished
    before = snapshot(out)
    rc, err = cli_in_process(capsys, "sweep", spec, "--out", out, *extra)
    assert rc == 2 and message in err
    assert snapshot(out) == before


def _serve(handler):
    """A TCP server on localhost that runs ``handler(conn)`` for each connection."""
    import threading

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()

    def loop():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            threading.Thread(target=handler, args=(conn,), daemon=True).start()

    threading.Thread(target=loop, daemon=True).start()
    return server, f"tcp://127.0.0.1:{server.getsockname()[1]}"


@pytest.mark.parametrize(
    ("handler", "message"),
    [
        (lambda c: time.sleep(30), "no Dask scheduler answered within 0.5 s"),  # silent
        (lambda c: (c.recv(1024), c.sendall(b"HTTP/1.0 200 OK\r\n\r\n")), "answered within"),
        (lambda c: c.sendall(b"SSH-2.0-OpenSSH_9.6\r\n"), "does not speak Dask's protocol"),
        (lambda c: c.close(), "closed the connection; not a Dask scheduler"),
    ],
)
def test_a_peer_that_is_no_dask_scheduler_is_refused_quickly(
    tmp_path, capsys, monkeypatch, handler, message
):
    monkeypatch.setattr(sweeps, "SCHEDULER_TIMEOUT_S", 0.5)
    server, address = _serve(handler)
    try:
        t0 = time.monotonic()
        spec = ishigami_file(tmp_path)
        rc, err = cli_in_process(
            capsys, "sweep", spec, "--out", tmp_path / "o", "--scheduler", address
        )
        assert time.monotonic() - t0 < 5
    finally:
        server.close()
    assert rc == 2 and f"--scheduler {address}" in err and message in err
    assert not (tmp_path / "o").exists()  # a refused sweep leaves no folder


@pytest.mark.parametrize(
    ("address", "hint"),
    [
        ("http://127.0.0.1:8786", " (a dashboard's; a scheduler listens on tcp://, port 8786)"),
        ("https://example.org", " (a dashboard's; a scheduler listens on tcp://, port 8786)"),
        ("ftp://127.0.0.1:8786", ""),
    ],
)
def test_a_scheduler_address_of_another_scheme_is_refused(tmp_path, capsys, address, hint):
    # Dask answered "unknown address scheme 'http' (known schemes: [...])".
    rc, err = cli_in_process(
        capsys, "sweep", ishigami_file(tmp_path), "--out", tmp_path / "o", "--scheduler", address
    )
    scheme = address.split(":", 1)[0]
    assert (rc, err) == (
        2,
        f"forearm-sim: error: --scheduler {address}: {scheme}:// is no Dask scheduler's "
        f"scheme{hint}; give HOST:PORT, tcp://HOST:PORT or tls://HOST:PORT (or ucx://, "
        "ws://, wss://)\n",
    )
    assert not (tmp_path / "o").exists()


def test_a_damaged_store_is_refused_naming_its_file(finished, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    spec, out = finished
    (batch,) = (out / "store").glob("b*.parquet")
    good = pq.read_table(batch)
    damaged = {
        "columns ['index', 'z'], expected ['index', 'y']": good.rename_columns(["index", "z"]),
        "rows are not samples 0..79": good.slice(0, 40),
        "holds outcomes that are not finite numbers": pa.table(
            {"index": good.column("index"), "y": np.full(good.num_rows, np.nan)}
        ),
    }
    for message, table in damaged.items():
        pq.write_table(table, batch)
        rc, err = cli_in_process(capsys, "sweep", spec, "--out", out)
        assert rc == 2 and f"{batch}: {message}" in err, err
        assert (out / "summary.json").exists()
    (out / "store" / "spec.json").write_text("{not json")
    rc, err = cli_in_process(capsys, "sweep", spec, "--out", out)
    assert rc == 2 and f"{out / 'store' / 'spec.json'}: unreadable" in err


def test_one_parameter_is_refused_and_a_failing_sample_is_named(tmp_path, capsys):
    rc, err = cli_in_process(
        capsys, "sweep", ishigami_file(tmp_path, names=("x1",)), "--out", tmp_path / "o"
    )
    assert rc == 2 and "'parameters': a sensitivity analysis needs at least 2 parameters" in err
    huge = ishigami_file(tmp_path, bounds=(-1e300, 1e300))
    rc, err = cli_in_process(capsys, "sweep", huge, "--out", tmp_path / "o", "--workers", "1")
    assert rc == 2 and "sweep ish: sample " in err and "are not finite: narrow the" in err
    assert not (tmp_path / "o").exists()


def test_a_sweep_refused_by_a_running_one_takes_nothing_away(tmp_path, capsys):
    """A second sweep on the folder of one that runs is refused (the store's lock) and
    removes nothing of it; a refused first sweep removes only what it made."""
    spec = ishigami_spec(n=16, batch=1000)
    out = tmp_path / "new" / "s"
    first = sweeps.Store(out, spec)  # a sweep holding the store, its folders just made
    try:
        with pytest.raises(sweeps.SpecError, match="in use by another sweep"):
            sweeps.run(spec, out, workers=1)
        rc, err = cli_in_process(capsys, "sweep", ishigami_file(tmp_path), "--out", out)
        assert rc == 2 and ("in use by another sweep" in err or "different sweep spec" in err)
        assert (out / "store" / "spec.json").exists() and (out / "store" / ".lock").exists()
    finally:
        first.close()
    (tmp_path / "new" / "other.txt").write_text("another run's")
    bad = ishigami_file(tmp_path, bounds=(-1e300, 1e300))
    rc, err = cli_in_process(capsys, "sweep", bad, "--out", tmp_path / "new" / "t")
    assert rc == 2 and "are not finite" in err
    assert not (tmp_path / "new" / "t").exists()
    assert (tmp_path / "new" / "other.txt").read_text() == "another run's"


def test_a_sweep_leaves_its_process_environment_as_it_was(tmp_path):
    """Dask's nanny set MALLOC_TRIM_THRESHOLD_, the BLAS thread counts, PYTHONHASHSEED and
    __DASK_PARENT_PID in the environment of the process that ran the sweep, and left them
    to every later subprocess of a notebook or test session."""
    code = (
        "import os\n"
        "from forearm_sim.cli import main\n"
        "if __name__ == '__main__':\n"
        "    before = dict(os.environ)\n"
        f"    assert main(['sweep', {str(_spec_file(tmp_path))!r}, '--out', "
        f"{str(tmp_path / 'out')!r}, '--workers', '1']) == 0\n"
        "    changed = sorted(k for k in set(before) | set(os.environ)\n"
        "                     if before.get(k) != os.environ.get(k))\n"
        "    print('changed', changed)\n"
    )
    script = tmp_path / "run.py"
    script.write_text(code)
    env = {k: v for k, v in os.environ.items() if k not in ("MALLOC_TRIM_THRESHOLD_",
           "PYTHONHASHSEED", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}  # fmt: skip
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         cwd=tmp_path, env=env, timeout=300)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "changed []" in run.stdout, run.stdout
