"""The ``forearm-sim`` command: parse, call the library, print.

Exit codes: 0 success, 1 the simulation failed (MuscleStateError), 2 bad input or usage.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from forearm_sim.errors import MuscleStateError


def _cmd_info(args) -> int:
    from forearm_sim.scaling import MUSCLES, muscle

    names = [args.muscle] if args.muscle else list(MUSCLES)
    data = {"muscles": {n: muscle(n).info() for n in names}}
    if args.json:
        print(json.dumps(data, indent=2))
        return 0
    for name, params in data["muscles"].items():
        print(f"{name.upper()}")
        for key, q in params.items():
            value = q["value"]
            text = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"  {key:28s} {text:>14s} {q['unit']:6s} {q['provenance']:13s} {q['source']}")
    return 0


def _progress(name: str, start: float) -> None:
    print(f"[{time.perf_counter() - start:7.1f} s] {name}", file=sys.stderr, flush=True)


def _cmd_reproduce(args) -> int:
    from forearm_sim import report

    report.reproduce(Path(args.out), progress=_progress)
    print(f"wrote {args.out}/report.md")
    return 0


def _cmd_bench(args) -> int:
    from forearm_sim import bench

    result = bench.run()
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key, value in result.items():
            print(f"{key}: {value}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="forearm-sim",
        description="Hill-type forearm muscle simulator after Riek (1996).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="print every muscle parameter with unit and provenance")
    p.add_argument("--muscle", choices=["fpl", "ecrb"], help="one muscle (default: all)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_info)
    p = sub.add_parser("reproduce", help="run the thesis experiments on built-in data")
    p.add_argument("--out", required=True, help="output directory")
    p.set_defaults(func=_cmd_reproduce)
    p = sub.add_parser("bench", help="measure speed (median µs per muscle step, ...)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except MuscleStateError as exc:
        print(f"forearm-sim: simulation failed: {exc}", file=sys.stderr)
        return 1
    except (ValueError, OSError) as exc:
        print(f"forearm-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("forearm-sim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

