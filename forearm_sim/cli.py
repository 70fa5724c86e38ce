"""The ``forearm-sim`` command: parse, call the library, print.

Exit codes: 0 success, 1 the simulation failed (MuscleStateError), 2 bad input or usage.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

from forearm_sim.errors import (
    MujocoWarningError,
    MuscleStateError,
    OutputFolderError,
    ParameterError,
)


def _cmd_info(args) -> int:
    from forearm_sim import registry
    from forearm_sim.io.muscle_file import read_muscle_file

    if args.muscle_file is not None:
        _file_muscle(args)  # --muscle, if given, must be the file's
        own = read_muscle_file(args.muscle_file)
        params, rules = {own.name: own}, {own.name: f"muscle file {args.muscle_file}"}
    else:
        names = [args.muscle] if args.muscle else registry.names()
        params = {n: registry.parameters(n) for n in names}
        rules = {n: registry.muscle(n).rule for n in names}
    entries = {n: registry.muscle(n) for n in params}
    data = {
        "muscles": {n: p.info() for n, p in params.items()},
        "registry": {
            n: {
                "full_name": e.full_name,
                "model": e.model.value,
                "joint": e.joint,
                "rule": rules[n],
            }
            for n, e in entries.items()
        },
    }
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    for name, table in data["muscles"].items():
        e = entries[name]
        print(f"{name.upper()} — {e.full_name} ({e.model.value} model; {rules[name]})")
        for key, q in table.items():
            value = q["value"]
            text = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:28s} {text:>14s} {q['unit']:6s} {q['provenance']:13s} {q['source']}")
    return 0


def _steps(total: int):
    """Progress of ``total`` named steps (``reproduce``), on stderr: on a terminal a tqdm
    bar over the steps, described by the current one; otherwise (a log, CI, a pipe) one
    plain ``[  20.5 s] step`` line per step, so captured output stays readable.

    Returns:
        ``step(name)``, called as each step starts; ``step(report.DONE)`` at the end.
    """
    from forearm_sim.reporting.report import DONE

    start = time.perf_counter()
    if not sys.stderr.isatty():

        def line(name: str) -> None:
            print(f"[{time.perf_counter() - start:7.1f} s] {name}", file=sys.stderr, flush=True)

        return line
    from tqdm import tqdm

    bar = tqdm(total=total, unit="step", file=sys.stderr, dynamic_ncols=True)
    begun = [False]

    def advance(name: str) -> None:
        if begun[0]:
            bar.update(1)  # the previous step is done
        begun[0] = True
        if name == DONE:
            bar.close()
        else:
            bar.set_description_str(name)

    return advance


def _counter(label: str, unit: str):
    """Progress of counted work, ``update(done, total)``, on stderr: on a terminal a tqdm
    bar (nested under a running one, and then removed when done); otherwise a plain line
    at every tenth, with the rate."""
    from tqdm import tqdm

    state = {"bar": None, "last": -1, "start": time.perf_counter(), "first": None}

    def update(done: int, total: int) -> None:
        if sys.stderr.isatty():
            if state["bar"] is None:
                state["bar"] = tqdm(
                    total=total, initial=done, unit=unit, desc=label, file=sys.stderr, leave=None
                )
            else:
                state["bar"].update(done - state["bar"].n)
            if done == total:
                state["bar"].close()
            return
        if state["first"] is None:
            state["first"] = done  # work done before this run (a resumed sweep's store)
        decile = 10 * done // total
        if decile != state["last"]:
            state["last"] = decile
            rate = (done - state["first"]) / max(time.perf_counter() - state["start"], 1e-9)
            print(
                f"{label}: {done}/{total} {unit}s ({rate:.3g} {unit}s/s)",
                file=sys.stderr,
                flush=True,
            )

    return update


def _folder(args, *inputs) -> dict:
    """The output-folder options of a command: its command line (for the manifest), the
    input files it read (their hashes too) and --force."""
    return dict(
        command=["forearm-sim", *args.argv],
        inputs=[p for p in inputs if p is not None],
        force=args.force,
    )


def _output(args, *inputs):
    """The run's output folder (whole or untouched, see :mod:`forearm_sim.io.output`)."""
    from forearm_sim.io.output import run_output

    return run_output(Path(args.out), **_folder(args, *inputs))


def _file_muscle(args, default: str | None = None) -> str | None:
    """The command's muscle: ``--muscle``, else the ``--muscle-file``'s muscle, else
    ``default``. Raises ValueError if both are given and differ."""
    if args.muscle_file is None:
        return args.muscle or default
    from forearm_sim.io.muscle_file import read_muscle_file

    name = read_muscle_file(args.muscle_file).name
    if args.muscle is not None and args.muscle != name:
        raise ValueError(
            f"--muscle {args.muscle} and --muscle-file {args.muscle_file} (which holds {name}) "
            "differ; give one of them, or a muscle file of the --muscle"
        )
    return name


def _cmd_reproduce(args) -> int:
    from forearm_sim.reporting import report

    with _output(args) as d:
        report.reproduce(
            d,
            progress=_steps(len(report.REPRODUCE_STEPS)),
            quick=args.quick,
            trials=_counter("stiffness protocol", "trial"),
        )
    _wrote(args.out)
    return 0


def _print_summary(summary, out):
    for key, value in summary.items():
        if isinstance(value, (dict, list)):
            continue  # nested tables: in summary.json
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"  {key}: {text}")
    _wrote(out)


def _wrote(out) -> None:
    """Prints every file a command wrote into ``out`` (its folder's listing)."""
    folder = Path(out)
    names = sorted(
        str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file() and p.parent == folder
    )
    subfolders = sorted(p.name + "/" for p in folder.iterdir() if p.is_dir())
    print(f"wrote {out}/: {', '.join(names + subfolders)}")


def _run(args, run, figures=(), inputs=()):
    """One experiment into --out (:func:`forearm_sim.io.output.write_run`), then its
    summary printed."""
    from forearm_sim.io.output import write_run

    result = write_run(
        Path(args.out), run, figures=figures, formats=args.format, **_folder(args, *inputs)
    )
    _print_summary(result.summary, args.out)
    return result


def _cmd_isometric(args) -> int:
    from forearm_sim.experiments import mujoco_runs
    from forearm_sim.io import tables
    from forearm_sim.muscle import signals
    from forearm_sim.reporting import figures

    muscle = _file_muscle(args, "fpl")
    name = "isometric" if args.stim else f"isometric_{args.preset}"
    if args.stim:
        t, u = tables.read_stimulation(
            args.stim, emg_max=_emg_max(args), max_duration=args.max_duration
        )
    else:
        _refuse_emg_options(args, "--preset")
        t, u = signals.isometric_stimulation(args.preset)

    def run(rrd):
        return mujoco_runs.isometric(
            t,
            u,
            muscle=muscle,
            name=name,
            rrd=rrd,
            relaxed_start=args.relaxed_start,
            muscle_file=args.muscle_file,
        )

    _run(
        args,
        run,
        [lambda d, r: figures.contraction(r.columns, muscle, name, d / "contraction.png")],
        inputs=(args.stim, args.mvc_emg, args.muscle_file),
    )
    return 0


def _cmd_inertia(args) -> int:
    from forearm_sim.experiments import mujoco_runs
    from forearm_sim.reporting import figures

    _run(
        args,
        lambda rrd: mujoco_runs.inertia(
            args.load, rrd=rrd, relaxed_start=args.relaxed_start, muscle_file=args.muscle_file
        ),
        [lambda d, r: figures.inertia_kinematics([r], d / "kinematics.png")],
        inputs=(args.muscle_file,),
    )
    return 0


def _cmd_stretch(args) -> int:
    from forearm_sim.experiments import mujoco_runs
    from forearm_sim.reporting import figures

    muscle = _file_muscle(args)
    if muscle is None:
        raise ValueError("give --muscle or --muscle-file (the muscle to stretch)")
    _run(
        args,
        lambda rrd: mujoco_runs.stretch(
            muscle=muscle,
            amplitude_deg=args.amplitude_deg,
            duration_ms=args.duration_ms,
            torque_nm=args.torque_Nm,
            activation=args.activation,
            direction=args.direction,
            rrd=rrd,
            muscle_file=args.muscle_file,
        ),
        [lambda d, r: figures.quick_stretch([r], d / "stretch.png")],
        inputs=(args.muscle_file,),
    )
    return 0


def _cmd_stimulate(args) -> int:
    from forearm_sim import registry
    from forearm_sim.experiments import mujoco_runs
    from forearm_sim.reporting import figures

    muscle = _file_muscle(args, registry.names(registry.Model.WRIST)[0])
    _run(
        args,
        lambda rrd: mujoco_runs.stimulate(
            muscle=muscle, rrd=rrd, relaxed_start=args.relaxed_start, muscle_file=args.muscle_file
        ),
        [lambda d, r: figures.stimulation_torques(r, d / "torques.png")],
        inputs=(args.muscle_file,),
    )
    return 0


def _cmd_strength(args) -> int:
    from forearm_sim.reporting import report

    smap = report.strength(Path(args.out), step_deg=args.step_deg, **_folder(args))
    for group, s in smap.to_json()["groups"].items():
        print(
            f"  {group}: {s['peak_torque_Nm']:.2f} N m peak at {s['peak_flexion_deg']:+.0f} deg "
            f"flexion, {s['peak_deviation_deg']:+.0f} deg ulnar ({', '.join(s['members'])})"
        )
    _wrote(args.out)
    return 0


def _cmd_stiffness(args) -> int:
    from forearm_sim.reporting import report

    with _output(args) as d:
        report.stiffness_protocol(d, progress=_counter("stiffness protocol", "trial"))
    _wrote(args.out)
    return 0


def _cmd_backhand(args) -> int:

    if args.group is not None:
        _refuse_emg_options(args, "--group")
        for option, value in (("--emg", args.emg), ("--emg-column", args.emg_column)):
            if value is not None:
                raise ValueError(f"{option} applies to --input; a built-in --group has its own EMG")
    motion_file = args.input is not None and Path(args.input).suffix.lower() in (".mot", ".sto")
    for option, value in (
        ("--flexion-column", args.flexion_column),
        ("--deviation-column", args.deviation_column),
    ):
        if value is not None and not motion_file:
            raise ValueError(
                f"{option} names a column of a motion file (--input .mot/.sto); "
                + ("a built-in --group has" if args.group is not None else "a CSV stroke has")
                + " the columns flexion_deg and deviation_deg"
            )
    variants = None if args.all_variants or args.variant is None else [args.variant]
    with _output(args, args.input, args.emg, args.mvc_emg) as d:
        _backhand(args, d, variants)
    _print_summary(json.loads((Path(args.out) / "summary.json").read_text()), args.out)
    return 0


def _backhand(args, out, variants):
    from forearm_sim.reporting import report

    report.backhand(
        out,
        group=args.group,
        input=args.input,
        emg=args.emg,
        emg_column=args.emg_column,
        variants=variants,
        flexion_column=args.flexion_column or "flexion",
        deviation_column=args.deviation_column or "deviation",
        emg_max=lambda: _emg_max(args),
        relaxed_start=args.relaxed_start,
        max_duration=args.max_duration,
        formats=args.format,
    )


def _cmd_sensitivity(args) -> int:
    from forearm_sim.reporting import report

    changes = args.changes
    if args.stim is None:
        _refuse_emg_options(args, "the built-in contraction")
    _file_muscle(args)  # --muscle, if given, must be the file's
    with _output(args, args.stim, args.mvc_emg, args.muscle_file) as d:
        report.sensitivity(
            d,
            stim=args.stim,
            changes_pct=changes,
            emg_max=lambda: _emg_max(args),
            max_duration=args.max_duration,
            muscle_file=args.muscle_file,
        )
    _wrote(args.out)
    return 0


def _cmd_sweep(args) -> int:
    from forearm_sim.experiments import sweeps

    spec = sweeps.load_spec(args.spec)
    if args.n is not None:
        spec = sweeps.parse_spec(
            sweeps.override_n(spec, args.n), source=f"{spec.source} with --n {args.n}", fmt="json"
        )
    if args.workers is not None and args.scheduler is not None:
        raise ValueError("give --workers or --scheduler, not both")
    out = Path(args.out)
    # A sweep folder persists between runs (its store resumes a killed sweep), so it is
    # not swapped whole like other outputs; it must be new, empty, or a sweep's own.
    if out.exists() and any(out.iterdir()) and not (out / "store" / "spec.json").exists():
        if not args.force:
            raise OutputFolderError(
                f"{out}: folder holds files that are not a sweep's (no store/spec.json); "
                "choose a new or empty folder, or add --force"
            )
    # A run that ends before its first batch takes back what it made (sweeps.run).
    result = sweeps.run(
        spec,
        out,
        workers=2 if args.workers is None else args.workers,
        scheduler=args.scheduler,
        progress=_counter("sweep", "sample"),
    )
    # The old summary goes only now, once every sample is in: a run refused or stopped
    # before keeps the old, complete result; from here the summary is written last.
    (out / "summary.json").unlink(missing_ok=True)
    sweeps.write(result, out)
    print(
        f"wrote {out}/indices.csv, summary.json, samples.csv, report.md and figures "
        f"({len(result.x)} samples, {result.evaluated} evaluated now, {result.wall_time_s:.1f} s)"
    )
    return 0


def _changes(text: str) -> dict[str, float]:
    """``NAME=VALUE,...`` (relative changes: 0.2 = +20 %) as a dict; names are checked by
    the library (:func:`forearm_sim.muscle.variation.with_changes`)."""
    out = {}
    for item in (i.strip() for i in text.split(",")):
        if not item:
            continue
        name, eq, value = item.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not eq or not name.strip() or not math.isfinite(number):
            raise argparse.ArgumentTypeError(
                f"changes are NAME=VALUE with VALUE a finite number (0.2 = +20 %), got {item!r}"
            )
        out[name.strip()] = number
    return out


def _cmd_subject(args) -> int:
    from forearm_sim import registry
    from forearm_sim.experiments import subject
    from forearm_sim.muscle.variation import with_changes

    if args.changes:  # refused before any trial runs: a name or value the muscle cannot take
        with_changes(registry.muscle("fpl").musculotendon(), args.changes, relative=True)
    with _output(args) as d:
        s = subject.write_session(
            d,
            changes=args.changes,
            noise_torque_nm=args.noise_torque_Nm,
            seed=args.seed,
            progress=_counter("subject", "condition"),
        )
    print(f"wrote {args.out}/: trials.csv, {s['trials']} trial files, subject.json (the truth)")
    return 0


def _cmd_estimate(args) -> int:
    from forearm_sim.experiments import estimation
    from forearm_sim.io.session import read_session
    from forearm_sim.reporting import estimation_report

    muscle = _file_muscle(args, "fpl")
    session = read_session(args.session, max_duration=args.max_duration)
    result = estimation.estimate(
        session,
        moment_arm=args.moment_arm_mm * 1e-3,
        muscle=muscle,
        bootstrap=args.bootstrap,
        seed=args.seed,
        muscle_file=args.muscle_file,
    )
    command = " ".join(["forearm-sim", *args.argv])
    with _output(args, *session.files, args.muscle_file) as d:
        estimation_report.write(d, result, session, command=command)
    for e in result.entries:
        ci = "no interval" if e.ci_low is None else f"95 % CI {e.ci_low:.4g}-{e.ci_high:.4g}"
        print(f"  {e.name}: {e.value:.5g} {e.unit} ({ci})")
    for note in result.notes:
        print(f"  note: {note}")
    _wrote(args.out)
    return 0


def _cmd_bench(args) -> int:
    from forearm_sim import bench

    result = bench.run()
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    machine = result.pop("machine", {})
    width = max(len(k) for k in result)
    print(f"{'figure':{width}s}  value")
    for key, value in result.items():
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        print(f"{key:{width}s}  {text}")
    print("machine: " + ", ".join(f"{k} {v}" for k, v in machine.items() if v))
    return 0


def _positive(text: str) -> float:
    """An option value that must be a finite number > 0 (argparse names the option)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _emg_volts(text: str) -> float:
    """An EMG envelope in volts: > 0 and within an amplifier's output range."""
    from forearm_sim.muscle.signals import RAW_EMG_LIMIT_V  # raw EMG is processed next anyway

    value = _positive(text)
    if value > RAW_EMG_LIMIT_V:
        raise argparse.ArgumentTypeError(
            f"must be at most {RAW_EMG_LIMIT_V:g} V (an amplifier's output range; is it in mV "
            f"or µV?), got {text!r}"
        )
    return value


def _percentages(text: str) -> tuple[float, ...]:
    """Comma-separated changes in %, each a finite number in (0, 100)."""
    values = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and 0 < value < 100):
            raise argparse.ArgumentTypeError(
                f"each change must be a number of % in (0, 100), got {item.strip()!r}"
            )
        values.append(value)
    return tuple(values)


def _whole_positive(text: str) -> int:
    """An option value that must be a whole number >= 1 (argparse names the option)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text!r}")
    return value


def _folder_name(text: str) -> str:
    """An output folder's name: not empty (``Path("")`` would be the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"must name a folder, got {text!r}")
    return text


def _refuse_emg_options(args, source: str) -> None:
    for option, value in (("--emg-max", args.emg_max), ("--mvc-emg", args.mvc_emg)):
        if value is not None:
            raise ValueError(
                f"{option} normalises raw EMG from a file; it has no use with {source}"
            )


def _limit_options(parser) -> None:
    from forearm_sim.io.tables import MAX_DURATION_S

    parser.add_argument(
        "--max-duration",
        type=_positive,
        default=MAX_DURATION_S,
        help=f"longest input time span accepted, s, > 0 (default {MAX_DURATION_S:g})",
    )
    parser.add_argument(
        "--max-memory-gb",
        type=_positive,
        help="memory a run's time series may take, GiB, > 0 (default 4): a longer run is "
        "refused before it starts",
    )


def _formats(text: str) -> tuple[str, ...]:
    formats = tuple(dict.fromkeys(f.strip() for f in text.split(",") if f.strip()))
    bad = [f for f in formats if f not in ("csv", "sto")]
    if bad or not formats:
        raise argparse.ArgumentTypeError(f"formats are csv and sto, got {text!r}")
    return formats


def _format_option(parser) -> None:
    parser.add_argument(
        "--format",
        type=_formats,
        default=("csv",),
        help="time-series files to write: csv, sto (OpenSim storage) or csv,sto (default csv)",
    )


def _out_options(parser) -> None:
    parser.add_argument(
        "--out",
        required=True,
        type=_folder_name,
        help="output folder (new, empty, or from an earlier run)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a folder holding other files (files of other names are kept)",
    )


def _mvc_options(parser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument(
        "--emg-max",
        type=_emg_volts,
        help="EMG envelope of a maximal contraction, V, in (0, 10] (an amplifier's range; "
        "normalises emg_raw_V; default: the trace's own peak)",
    )
    g.add_argument(
        "--mvc-emg",
        help="CSV (time_s, emg_raw_V) of a maximal contraction whose "
        "envelope peak normalises emg_raw_V",
    )


def _start_option(parser) -> None:
    parser.add_argument(
        "--relaxed-start",
        action="store_true",
        help="start at activation 0 (default: the steady state of the first delayed "
        "stimulation sample at the initial posture, so there is no start-up transient)",
    )


def _muscle_file_option(parser, which: str = "") -> None:
    parser.add_argument(
        "--muscle-file",
        metavar="FILE",
        help="muscle file (TOML, e.g. a subject's estimated muscle): its muscle"
        f"{which} replaces the registered one of its name, in that muscle's body (path and "
        "reference length kept); default: the built-in parameters",
    )
    _implausible_option(parser)


def _implausible_option(parser) -> None:
    parser.add_argument(
        "--allow-implausible",
        action="store_true",
        help="read a muscle file (and, for estimate, a session) whose values lie outside "
        "the plausible ranges of a human forearm muscle (docs/muscle-files.md, "
        "docs/estimation.md; default: refused, naming each value)",
    )


def _emg_max(args):
    from forearm_sim.io import tables

    return tables.mvc_from_file(args.mvc_emg) if args.mvc_emg else args.emg_max


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("forearm-sim")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    from forearm_sim import registry, thesis
    from forearm_sim.experiments import options
    from forearm_sim.experiments.options import LOAD_NAMES, Direction, Variant

    parser = argparse.ArgumentParser(
        prog="forearm-sim",
        description="Hill-type forearm muscle simulator after Riek (1996).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    muscles = registry.names()
    wrist_muscles = registry.names(registry.Model.WRIST)
    p = sub.add_parser("info", help="print every muscle parameter with unit and provenance")
    p.add_argument(
        "--muscle", choices=muscles, help="one muscle (default: all, or the --muscle-file's)"
    )
    p.add_argument(
        "--muscle-file",
        metavar="FILE",
        help="muscle file (TOML): print its muscle instead (default: the built-in muscles)",
    )
    _implausible_option(p)
    p.add_argument("--json", action="store_true", help="machine-readable output (default text)")
    p.set_defaults(func=_cmd_info)
    p = sub.add_parser("reproduce", help="run the thesis experiments on built-in data")
    _out_options(p)
    p.add_argument(
        "--quick", action="store_true", help="fewer stiffness trials, no recordings (default off)"
    )
    p.set_defaults(func=_cmd_reproduce)
    p = sub.add_parser("isometric", help="isometric contraction, joint locked (figs. 3.6-3.7)")
    p.add_argument(
        "--muscle",
        choices=muscles,
        help="muscle, held at its reference posture (default fpl, or the --muscle-file's)",
    )
    _muscle_file_option(p)
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--preset", choices=["slow", "fast"], help="built-in stimulation shape (figs. 3.6, 3.7)"
    )
    g.add_argument(
        "--stim",
        help="stimulation file: CSV (time_s and stimulation 0-1, or emg_raw_V in V) or "
        "OpenSim .sto/.mot (time and the same columns)",
    )
    _mvc_options(p)
    _limit_options(p)
    _start_option(p)
    _format_option(p)
    _out_options(p)
    p.set_defaults(func=_cmd_isometric)
    p = sub.add_parser("inertia", help="maximal FPL flexion against a load (figs. 3.12-3.14)")
    p.add_argument(
        "--load",
        choices=LOAD_NAMES,
        required=True,
        help=f"load-bar mass at {thesis.LOAD_BAR_RADIUS * 100:g} cm from the IP axis: "
        + ", ".join(f"{k} {v * 1e3:g} g" for k, v in thesis.LOAD_MASSES.items()),
    )
    _muscle_file_option(p, " (fpl)")
    _start_option(p)
    _format_option(p)
    _out_options(p)
    p.set_defaults(func=_cmd_inertia)
    p = sub.add_parser("stretch", help="torque-motor stretch or release from a hold")
    p.add_argument(
        "--muscle",
        choices=muscles,
        help="muscle, held at its reference posture (required unless --muscle-file gives "
        "it; default the --muscle-file's)",
    )
    _muscle_file_option(p)
    p.add_argument(
        "--amplitude-deg",
        type=float,
        required=True,
        help="rotation of the joint, deg, in [{:g}, {:g}]".format(*options.AMPLITUDE_RANGE_DEG),
    )
    p.add_argument(
        "--duration-ms",
        type=float,
        required=True,
        help="ramp duration, ms, in ({:g}, {:g}]".format(*options.DURATION_RANGE_MS),
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--torque-Nm",
        type=float,
        help="isometric hold torque, N m, > 0 and within what the muscle holds there",
    )
    g.add_argument("--activation", type=float, help="hold activation, in (0, 1]")
    p.add_argument(
        "--direction",
        choices=[d.value for d in Direction],
        default="stretch",
        help="stretch lengthens the muscle, release shortens it (default stretch)",
    )
    _format_option(p)
    _out_options(p)
    p.set_defaults(func=_cmd_stretch)
    p = sub.add_parser(
        "stiffness-protocol", help="the 3x3x2 series-stiffness protocol (figs. 2.6, 2.10)"
    )
    _out_options(p)
    p.set_defaults(func=_cmd_stiffness)
    p = sub.add_parser(
        "stimulate", help="800 ms stimulation train of a wrist muscle, wrist locked (fig. 3.15)"
    )
    p.add_argument(
        "--muscle",
        choices=wrist_muscles,
        help=f"wrist muscle (default {wrist_muscles[0]}, or the --muscle-file's)",
    )
    _muscle_file_option(p)
    _start_option(p)
    _format_option(p)
    _out_options(p)
    p.set_defaults(func=_cmd_stimulate)
    p = sub.add_parser(
        "strength",
        help="wrist strength map: MVC torque of each wrist muscle and group over postures",
    )
    p.add_argument(
        "--step-deg",
        type=float,
        default=5.0,
        help="grid step of flexion (-70..70 deg) and deviation (-25..35 deg), deg "
        "(default 5, range 0.5-35)",
    )
    _out_options(p)
    p.set_defaults(func=_cmd_strength)
    p = sub.add_parser(
        "backhand", help="replay a backhand stroke: ECRB force and lengths (figs. 4.1-4.7)"
    )
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument(
        "--group",
        choices=["novice", "advanced"],
        help="built-in reconstructed group-average stroke",
    )
    g.add_argument(
        "--input",
        help="stroke CSV (time_s, emg|emg_raw_V, flexion_deg, "
        "deviation_deg) or OpenSim .mot/.sto (with --emg)",
    )
    p.add_argument(
        "--emg",
        help="EMG file for --input: CSV (time_s, emg|emg_raw_V) or OpenSim .sto/.mot "
        "(time, emg|emg_raw_V or the --emg-column)",
    )
    p.add_argument(
        "--emg-column",
        help="the EMG column of the --emg file (without --emg: of the --input file); a "
        "name ending in _raw_V is raw EMG in V, any other a processed envelope 0-1 "
        "(default: emg or emg_raw_V)",
    )
    p.add_argument(
        "--flexion-column",
        help="motion-file column of wrist flexion (+), deg (default flexion)",
    )
    p.add_argument(
        "--deviation-column",
        help="motion-file column of ulnar deviation (+), deg (default deviation)",
    )
    _mvc_options(p)
    _limit_options(p)
    v = p.add_mutually_exclusive_group()
    v.add_argument(
        "--variant",
        choices=[v.value for v in Variant],
        help="replay one variant only: both joints moving, both held, deviation held, "
        "flexion held (default: all four)",
    )
    v.add_argument(
        "--all-variants",
        action="store_true",
        help="replay all four variants (what happens without --variant)",
    )
    _start_option(p)
    _format_option(p)
    _out_options(p)
    p.set_defaults(func=_cmd_backhand)
    p = sub.add_parser(
        "sensitivity", help="appendix A: peak isometric force as each parameter changes"
    )
    p.add_argument("--muscle", choices=["fpl"], help="muscle (default fpl; only fpl)")
    _muscle_file_option(p, " (fpl)")
    p.add_argument(
        "--stim",
        help="stimulation CSV or .sto/.mot (time_s/time and stimulation 0-1 or emg_raw_V "
        "in V); default: the "
        "reconstructed twitch-like contraction (base peak 0.557 Po)",
    )
    _mvc_options(p)
    p.add_argument(
        "--changes",
        type=_percentages,
        default=(5.0, 10.0, 25.0, 50.0),
        help="changes in %% of each parameter's value, each applied up and down "
        "(default 5,10,25,50; each in (0, 100))",
    )
    _limit_options(p)
    _out_options(p)
    p.set_defaults(func=_cmd_sensitivity)
    p = sub.add_parser("sweep", help="Sobol or Morris sensitivity over a parameter sweep, on Dask")
    p.add_argument("spec", help="spec file (.toml/.json) or built-in: isometric-fpl, backhand-ecrb")
    p.add_argument(
        "--out", required=True, type=_folder_name, help="sweep directory (resumable: keeps store/)"
    )
    p.add_argument("--force", action="store_true", help="write into a folder holding other files")
    p.add_argument(
        "--n",
        type=int,
        help="override the spec's N, >= 1 (Sobol: a power of two, and the sweep evaluates "
        "N (D + 2) samples for D parameters: --n 64 with isometric-fpl's 16 is 1152; "
        "Morris: N (D + 1); default the spec's)",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--workers", type=_whole_positive, help="local worker processes, >= 1 (default 2)"
    )
    g.add_argument("--scheduler", help="address of a running Dask scheduler, tcp://HOST:PORT")
    p.set_defaults(func=_cmd_sweep)
    p = sub.add_parser(
        "subject",
        help="virtual subject: the chapter-2 protocols on a changed FPL, written as a session",
    )
    p.add_argument(
        "--changes",
        type=_changes,
        default={},
        help="relative parameter changes NAME=VALUE,... (e.g. max_isometric_force=0.2,"
        "hill_a=-0.3; names of forearm_sim.muscle.variation; default none: the thesis's FPL)",
    )
    p.add_argument(
        "--noise-torque-Nm",
        type=float,
        default=0.002,
        help="standard deviation of the torque noise, N m, >= 0 (default 0.002)",
    )
    p.add_argument("--seed", type=int, default=0, help="noise seed, >= 0 (default 0)")
    _out_options(p)
    p.set_defaults(func=_cmd_subject)
    p = sub.add_parser(
        "estimate", help="a subject's FPL from a session of MVCs, quick releases and stretches"
    )
    p.add_argument("session", help="session folder: trials.csv and one file per trial")
    p.add_argument(
        "--moment-arm-mm",
        type=_positive,
        default=thesis.FPL_IP_MOMENT_ARM * 1e3,
        help=f"the muscle's constant moment arm about the IP joint, mm, > 0 "
        f"(default {thesis.FPL_IP_MOMENT_ARM * 1e3:g}, the thesis's MRI value)",
    )
    p.add_argument(
        "--muscle",
        choices=registry.names(registry.Model.THUMB),
        help="base muscle: what the protocols cannot identify is kept from it (default fpl)",
    )
    p.add_argument(
        "--muscle-file",
        help="a muscle file of the base muscle to start from instead (default: the "
        "registered muscle)",
    )
    _implausible_option(p)
    p.add_argument(
        "--bootstrap",
        type=int,
        default=200,
        help="bootstrap resamples for the 95 %% intervals, 0-10000 (default 200; 0: none)",
    )
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed, >= 0 (default 0)")
    p.add_argument(
        "--max-duration",
        type=_positive,
        default=60.0,
        help="longest trial accepted, s, > 0 (default 60)",
    )
    _out_options(p)
    p.set_defaults(func=_cmd_estimate)
    p = sub.add_parser("bench", help="measure speed (median µs per muscle step, ...)")
    p.add_argument("--json", action="store_true", help="machine-readable output (default a table)")
    p.set_defaults(func=_cmd_bench)
    helps = {a.dest: a.help for a in sub._choices_actions}  # argparse keeps them only here
    for name, p in sub.choices.items():
        p.set_defaults(flags=_flags(p))
        p.description = p.description or (helps[name][0].upper() + helps[name][1:] + ".")
        p.epilog = "example:\n  " + EXAMPLES[name]
        p.formatter_class = argparse.RawDescriptionHelpFormatter
    return parser


# One example per command (``forearm-sim CMD --help`` shows it); each runs as written.
EXAMPLES = {
    "info": "forearm-sim info --muscle ecrb",
    "reproduce": "forearm-sim reproduce --out results",
    "isometric": "forearm-sim isometric --muscle fpl --preset slow --out iso",
    "inertia": "forearm-sim inertia --load medium --out imed",
    "stretch": "forearm-sim stretch --muscle fpl --amplitude-deg 3 --duration-ms 9 "
    "--torque-Nm 0.75 --out st",
    "stiffness-protocol": "forearm-sim stiffness-protocol --out stiffness",
    "stimulate": "forearm-sim stimulate --muscle ecrb --out stim",
    "strength": "forearm-sim strength --step-deg 10 --out strength",
    "backhand": "forearm-sim backhand --group novice --out novice",
    "sensitivity": "forearm-sim sensitivity --changes 10,50 --out sens",
    "sweep": "forearm-sim sweep isometric-fpl --n 8 --out sweep",
    "subject": "forearm-sim subject --changes max_isometric_force=0.2 --out session",
    "estimate": "forearm-sim estimate session --out estimate",
    "bench": "forearm-sim bench --json",
}


def _flags(parser: argparse.ArgumentParser) -> dict[str, str]:
    """Library parameter name -> this command's flag (``torque_nm`` -> ``--torque-Nm``),
    to say a library error in the command's terms."""
    return {
        a.dest.lower(): a.option_strings[-1]
        for a in parser._actions  # argparse has no public list of a parser's options
        if a.option_strings and a.dest != "help"
    }


# The arguments that name files or folders a command reads, with their flags: --out may
# neither hold one nor lie inside one (checked before any work, in main).
_INPUTS = {
    "session": "SESSION",
    "spec": "SPEC",
    "input": "--input",
    "emg": "--emg",
    "stim": "--stim",
    "mvc_emg": "--mvc-emg",
    "muscle_file": "--muscle-file",
}


def _check_out(args) -> None:
    """Refuses, before any work, an --out that cannot take the results: one that holds a
    file the command reads or lies inside a folder it reads (the results would replace
    them), a mount point, a path under a file (:func:`forearm_sim.io.output.check_folder`)."""
    if getattr(args, "out", None) is None:
        return
    from forearm_sim.io.output import check_folder

    inputs = [
        getattr(args, a)
        for a in _INPUTS
        # a sweep's SPEC may be a built-in's name, not a path
        if getattr(args, a, None) is not None and os.path.lexists(getattr(args, a))
    ]
    check_folder(args.out, inputs)


def _allowing_implausible(args):
    """The command's context: with --allow-implausible, every reader of its muscle file
    takes values outside the plausible ranges (:mod:`forearm_sim.muscle.plausibility`)."""
    if not getattr(args, "allow_implausible", False):
        return contextlib.nullcontext()
    from forearm_sim.io.muscle_file import implausible_allowed

    return implausible_allowed()


@contextlib.contextmanager
def _mujoco_warnings_to_stderr():
    """MuJoCo's warnings on stderr, with the command's other messages, instead of stdout
    and a MUJOCO_LOG.TXT left in the user's working folder, unless the host process routes
    them already (a warning during a run still ends it: MujocoWarningError)."""
    import mujoco

    if mujoco.get_mju_user_warning() is not None:
        yield
        return

    def warn(message: str) -> None:
        print(f"forearm-sim: MuJoCo warning: {message}", file=sys.stderr, flush=True)

    mujoco.set_mju_user_warning(warn)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(None)


def _terminate(signum, frame):
    # SIGTERM unwinds like an exception, so the output scratch is removed on the way out.
    raise SystemExit(128 + signum)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from forearm_sim import budget

    memory = budget.limit()  # restored at the end: main() may run in a longer process
    if getattr(args, "max_memory_gb", None) is not None:
        budget.set_limit(args.max_memory_gb * 2**30)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        _check_out(args)
        with _allowing_implausible(args), _mujoco_warnings_to_stderr():
            return args.func(args)
    except (MuscleStateError, MujocoWarningError) as exc:
        print(f"forearm-sim: simulation failed: {exc}", file=sys.stderr)
        return 1
    except ParameterError as exc:
        print(f"forearm-sim: error: {exc.renamed(args.flags)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of our output left (`forearm-sim info | head -1`): what it took is
        # all it wanted. Exit as a program killed by SIGPIPE, without a message, and keep
        # Python from reporting the pipe again when it flushes stdout at exit.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    except (ValueError, OSError) as exc:
        print(f"forearm-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("forearm-sim: interrupted", file=sys.stderr)
        return 130
    finally:
        budget.set_limit(memory)
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
