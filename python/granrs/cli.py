"""Command line: ``python -m granrs reproduce [--quick] [--out DIR]`` and ``python -m granrs bench engine``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _reproduce(args: argparse.Namespace) -> int:
    from .demo import demo_run

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    summary = demo_run(quick=args.quick, out=out)
    summary["wall_time_s"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.what == "engine":
        from .bench import bench_engine

        bench_engine(sizes=args.sizes, steps=args.steps, threads=args.threads)
        return 0
    raise SystemExit(f"unknown benchmark {args.what!r}; expected 'engine'")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m granrs", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="run the paper's job (SPEC sections 4-7)")
    r.add_argument("--quick", action="store_true", help="small scene, minutes")
    r.add_argument("--out", default="out", help="output directory (default: out)")
    r.set_defaults(func=_reproduce)
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=["engine"])
    b.add_argument("--sizes", type=int, nargs="+", default=[3600, 25600, 102400])
    b.add_argument("--steps", type=int, default=None, help="steps per timing (default: scaled to size)")
    b.add_argument("--threads", type=int, nargs="+", default=None, help="thread counts (default: 1 and all)")
    b.set_defaults(func=_bench)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
