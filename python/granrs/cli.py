"""Command line: ``python -m granrs reproduce [--quick] [--out DIR]``, ``python -m granrs bench engine``
and ``python -m granrs bench accuracy [--quick] [--out DIR]``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def _reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    summary = reproduce(args.out, quick=args.quick, max_workers=args.workers, cache_dir=args.cache)
    print(json.dumps(summary, indent=2))
    print(f"wrote fig1.png ... fig4.png, profiles.parquet, summary.json into {Path(args.out).resolve()}")
    return 0


def _bench(args: argparse.Namespace) -> int:
    if args.what == "engine":
        from .bench.engine import bench_engine

        bench_engine(sizes=args.sizes, steps=args.steps, threads=args.threads, force_parallel=args.force_parallel)
        return 0
    if args.what == "accuracy":
        from .bench.accuracy import bench_accuracy

        bench_accuracy(args.out, "quick" if args.quick else "full", seed=args.seed, knobs=args.knobs)
        return 0
    raise SystemExit(f"unknown benchmark {args.what!r}; expected 'engine' or 'accuracy'")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m granrs", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("reproduce", help="run the paper's job (SPEC sections 4-7)")
    r.add_argument("--quick", action="store_true", help="small scene, minutes")
    r.add_argument("--out", default="out", help="output directory (default: out)")
    r.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    r.add_argument("--cache", default=None, help="cache of samples and responses (default: OUT/cache)")
    r.set_defaults(func=_reproduce)
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=["engine", "accuracy"])
    b.add_argument("--sizes", type=int, nargs="+", default=[3600, 25600, 102400], help="engine: pile sizes")
    b.add_argument("--steps", type=int, default=None, help="engine: steps per timing (default: scaled to size)")
    b.add_argument("--threads", type=int, nargs="+", default=None, help="engine: thread counts (default: 1 and all)")
    b.add_argument("--quick", action="store_true", help="accuracy: 900 bulk disks on 40 (default: the paper's 3,600 on 160)")
    b.add_argument("--out", default="out_accuracy", help="accuracy: output directory (default: out_accuracy)")
    b.add_argument("--seed", type=int, default=0, help="accuracy: sample seed (default: 0)")
    b.add_argument("--knobs", nargs="+", default=None,
                   help="accuracy: a subset of dt, tolerance, dissipation, skin, cutoff_floor, cutoff_field")
    b.add_argument("--force-parallel", action="store_true",
                   help="engine: run the parallel loops at every size (default: small scenes stay on one thread)")
    b.set_defaults(func=_bench)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
