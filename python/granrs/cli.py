"""Command line: ``python -m granrs reproduce [--quick] [--samples N] [--loads K] [--f0 F] [--seed S]
[--response dem|linear|quasistatic] [--out DIR]``, ``python -m granrs bench engine``, ``python -m granrs bench
accuracy [--quick] [--out DIR]``, ``python -m granrs bench calibration [--quick] [--ensembles K]``, ``python -m
granrs bench front --knob ramp|fire_dt_max|tol|response|loads --values V1,V2,... [--reference V] [--scene S]``, ``python -m
granrs show SAMPLE.npz --out FILE.png`` and ``python -m granrs study
protocol [--quick] [--samples N] [--loads K] [--seed S] [--out DIR]``.

A bad argument is one line on stderr (``python -m granrs COMMAND: error: ...``, naming
the value and what is accepted), nothing on stdout and exit status 2; every argument
is checked before any computation starts. Ctrl-C stops a
command with one line on stderr and exit status 130; ``reproduce`` and ``study``
keep every finished sample and load in their cache (and leave no partial file
there), so the same command run again resumes where it stopped."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: The exit status of a command stopped by Ctrl-C (128 + SIGINT, the shells' convention).
INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (no usage block) and exit
    status 2; its subcommands' parsers are of this class too."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _max_workers() -> int:
    """The most worker processes or threads a command starts: 4 per core (at least 8)."""
    import os

    return max(8, 4 * (os.cpu_count() or 1))


def _worker_count(text: str) -> int:
    """argparse type: a number of processes or threads, 1 to `_max_workers`."""
    value = _positive_int(text)
    top = _max_workers()
    if value > top:
        raise argparse.ArgumentTypeError(f"{value}: must be an integer from 1 to {top} (4 per core on this "
                                         f"machine, at least 8)")
    return value


def _int_at_least(minimum: int, why: str = ""):
    """An argparse type: an integer >= ``minimum`` (``why``, if given, says why in the
    error, after the bound)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value}: must be an integer >= {minimum}" + (f" ({why})" if why else ""))
        return value

    return parse


#: argparse types: an integer >= 1, >= 0; a pile size of ``bench engine`` (whole copies
#: of its base pile); the calibration's ensembles.
_positive_int = _int_at_least(1)
_nonnegative_int = _int_at_least(0)
_bench_size = _int_at_least(3600, "the piles are copies of the 3,600-disk base pile")
_calibration_count = _int_at_least(3)
_front_samples = _int_at_least(2, "the errors resample whole samples")


def _positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text}: must be a finite number > 0")
    return value


def _check_writable_dir(parser: argparse.ArgumentParser, option: str, path: str) -> None:
    """``parser.error`` (one line, exit status 2) unless ``path`` is, or can be made, a
    folder this process can write into."""
    import tempfile

    if not str(path):
        parser.error(f"argument {option}: '': an empty path; give a folder")
    p = Path(path)
    if p.exists() and not p.is_dir():
        parser.error(f"{option} {path}: is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=p).close()
    except OSError as e:
        parser.error(f"{option} {path}: cannot write there ({e.strerror or e})")


def _check_output_file(parser: argparse.ArgumentParser, option: str, path: str) -> None:
    """``parser.error`` unless ``path`` names a file this process can write (a figure:
    its suffix one matplotlib writes) in a folder that exists."""
    import os
    import tempfile

    if not str(path):
        parser.error(f"argument {option}: '': an empty path; give a file name")
    p = Path(path)
    if p.is_dir():
        parser.error(f"{option} {path}: is a folder; give a file name (e.g. {Path(path) / 'sample.png'})")
    parent = p.parent
    if not parent.exists():
        parser.error(f"{option} {path}: the folder {parent} does not exist")
    if not parent.is_dir():
        parser.error(f"{option} {path}: {parent} is a file, not a folder")
    suffix = p.suffix.lower().lstrip(".")
    if suffix:
        from matplotlib.figure import Figure

        kinds = sorted(Figure().canvas.get_supported_filetypes())
        if suffix not in kinds:
            parser.error(f"{option} {path}: cannot write a .{suffix} figure; the suffix must be one of "
                         f"{', '.join('.' + k for k in kinds)}")
    try:
        tempfile.TemporaryFile(dir=parent).close()
        if p.exists() and not os.access(p, os.W_OK):
            raise PermissionError(13, "the file is read-only")
    except OSError as e:
        parser.error(f"{option} {path}: cannot write there ({e.strerror or e})")


def _check_choices(parser: argparse.ArgumentParser, option: str, values, accepted) -> None:
    """``parser.error`` naming the first of ``values`` that is not in ``accepted``."""
    for v in values or ():
        if v not in accepted:
            parser.error(f"argument {option}: invalid choice: {v!r} (choose from "
                         f"{', '.join(map(repr, accepted))})")


def _reproduce(args: argparse.Namespace) -> int:
    from . import reproduce as job

    overrides = {}
    if args.samples is not None:
        least = getattr(job, "MIN_SAMPLES", 1)   # what the job's analysis needs, if it says
        if args.samples < least:
            args.parser.error(f"argument --samples: {args.samples}: must be an integer >= {least} (the job's "
                              f"errors resample whole samples)")
        # the uniform loads stay on the scene's first samples, as many as there are
        default = (job.QUICK if args.quick else job.PAPER)["uniform_samples"]
        overrides.update(n_samples=args.samples, uniform_samples=min(default, args.samples))
    if args.loads is not None:
        overrides["n_loads"] = args.loads
    if args.f0 is not None:
        overrides["F0"] = args.f0
    if args.seed is not None:
        overrides["seed0"] = args.seed
    _check_writable_dir(args.parser, "--out", args.out)
    if args.cache is not None:
        _check_writable_dir(args.parser, "--cache", args.cache)
    summary = job.reproduce(args.out, quick=args.quick, max_workers=args.workers, cache_dir=args.cache,
                            response=args.response, **overrides)
    print(json.dumps(summary, indent=2))
    print(f"wrote fig1.png ... fig4.png, profiles.parquet, summary.json into {Path(args.out).resolve()}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from .study import SCALES, study_protocols

    scale = args.scale or ("quick" if args.quick else "mid")
    overrides = {}
    if args.samples is not None:
        sc = SCALES[scale]
        need = max(sc["n_reference"], sc["n_nu"])
        if args.samples < need:
            args.parser.error(f"argument --samples: {args.samples}: the {scale} scene applies its reference load "
                              f"to {sc['n_reference']} samples and measures the Poisson ratio on {sc['n_nu']}: "
                              f"must be an integer >= {need}")
        overrides["n_samples"] = args.samples
    if args.loads is not None:
        overrides["n_loads"] = args.loads
    from .study import PROTOCOLS

    _check_choices(args.parser, "--protocols", args.protocols, list(PROTOCOLS))
    _check_writable_dir(args.parser, "--out", args.out)
    if args.cache is not None:
        _check_writable_dir(args.parser, "--cache", args.cache)
    table = study_protocols(args.out, quick=args.quick, protocols=args.protocols, scale=args.scale,
                            cache_dir=args.cache, max_workers=args.workers,
                            seed0=0 if args.seed is None else args.seed, **overrides)
    cols = ["protocol", "F0", "packing_fraction", "coordination", "nu", "W_d", "exponent_0.1_1",
            "exponent_1_10", "tail_min", "tail_min_x_d", "linearity"]
    print(table.select(cols))
    print(f"wrote protocols.parquet, protocols.png into {Path(args.out).resolve()}")
    return 0


#: The options of each benchmark (``bench WHAT``), with their defaults; any other is refused.
_BENCH_OPTIONS = {
    "engine": dict(sizes=[3600, 25600, 102400], steps=None, threads=None, force_parallel=False, repeats=5,
                   large=False, lammps=False),
    "accuracy": dict(quick=False, out="out_accuracy", seed=0, knobs=None),
    "calibration": dict(quick=False, out="out_calibration", seed=0, ensembles=8, cache=None, workers=None),
    "front": dict(knob=None, values=None, reference=None, scene="paper", samples=None, loads=None, out="out_front",
                  seed=0, cache=None, workers=None, continuous=False),
}


def _english_list(words: list[str]) -> str:
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def _bench(args: argparse.Namespace) -> int:
    mine = _BENCH_OPTIONS[args.what]
    for name in sorted({k for d in _BENCH_OPTIONS.values() for k in d} - set(mine)):
        if getattr(args, name) not in (None, False):
            users = [w for w, d in _BENCH_OPTIONS.items() if name in d]
            args.parser.error(f"argument --{name.replace('_', '-')}: an option of bench {_english_list(users)}, "
                              f"not of bench {args.what}")
    for name, default in mine.items():
        if getattr(args, name) is None:
            setattr(args, name, default)
    if args.what == "engine":
        from .bench.engine import bench_engine

        bench_engine(sizes=args.sizes, steps=args.steps, threads=args.threads, force_parallel=args.force_parallel,
                     large=args.large, lammps=args.lammps, repeats=args.repeats)
        return 0
    if args.what == "accuracy":
        from .bench.accuracy import SWEEPS

        _check_choices(args.parser, "--knobs", args.knobs, list(SWEEPS))
        _check_writable_dir(args.parser, "--out", args.out)
        from .bench.accuracy import bench_accuracy

        bench_accuracy(args.out, "quick" if args.quick else "full", seed=args.seed, knobs=args.knobs)
        return 0
    if args.what == "front":
        from .bench.front import KNOBS, SCENES, bench_front, parse_value, parse_values

        if args.knob is None or args.values is None:
            args.parser.error(f"bench front needs --knob (one of {', '.join(KNOBS)}) and --values (a comma list)")
        _check_choices(args.parser, "--knob", [args.knob], list(KNOBS))
        _check_choices(args.parser, "--scene", [args.scene], list(SCENES))
        try:
            values = parse_values(args.knob, args.values)
        except ValueError as e:
            args.parser.error(f"argument --values: {e}")
        try:
            reference = None if args.reference is None else parse_value(args.knob, args.reference)
        except ValueError as e:
            args.parser.error(f"argument --reference: {e}")
        if reference is not None and reference not in values:
            args.parser.error(f"argument --reference: {args.reference!r}: must be one of --values ({args.values})")
        _check_writable_dir(args.parser, "--out", args.out)
        if args.cache is not None:
            _check_writable_dir(args.parser, "--cache", args.cache)
        bench_front(args.knob, values, reference, out=args.out, scene=args.scene, n_samples=args.samples,
                    n_loads=args.loads, seed=args.seed, cache_dir=args.cache, max_workers=args.workers,
                    continuous=args.continuous)
        return 0
    assert args.what == "calibration"
    _check_writable_dir(args.parser, "--out", args.out)
    if args.cache is not None:
        _check_writable_dir(args.parser, "--cache", args.cache)
    from .bench.calibration import bench_calibration

    bench_calibration(args.out, quick=args.quick, n_ensembles=args.ensembles, seed=args.seed, cache_dir=args.cache,
                      max_workers=args.workers)
    return 0


def _load_saved(parser: argparse.ArgumentParser, option: str, path: str):
    """The `Simulation` saved in ``path``, or ``parser.error`` saying why not."""
    from .simulation import Simulation

    p = Path(path)
    if not p.exists():
        parser.error(f"argument {option}: {path}: no such file (expected a .npz file written by Simulation.save)")
    if p.is_dir():
        parser.error(f"argument {option}: {path}: is a folder (expected a .npz file written by Simulation.save)")
    try:
        return Simulation.load(p)
    except (OSError, ValueError) as e:
        msg = " ".join(str(e).split())   # one line
        parser.error(f"argument {option}: {msg}")


def _show(args: argparse.Namespace) -> int:
    from .plot import show

    _check_output_file(args.parser, "--out", args.out)
    sim = _load_saved(args.parser, "sample", args.sample)
    ref = None if args.reference is None else _load_saved(args.parser, "--reference", args.reference)
    w = None if args.w is None else args.w * sim.mean_diameter
    try:
        show(sim, args.out, w=w, component=None if args.field == "none" else args.field, reference=ref)
    except ValueError as e:
        args.parser.error(" ".join(str(e).split()))
    print(f"wrote {Path(args.out).resolve()}")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="python -m granrs", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    what = ("run the paper's job: the ensemble of loaded samples, the coarse-grained floor responses, the "
            "analysis, the four figures and summary.json")
    r = sub.add_parser("reproduce", help=what, description=what[0].upper() + what[1:] + ".")
    r.add_argument("--quick", action="store_true",
                   help="a small ensemble: 6 samples x 4 point loads of 900 grains on 40 floor disks (about 40 s on "
                        "two idle cores; default: 10 x 11 loads of 3,600 grains on 160, about 10 min)")
    r.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                   help="samples in the ensemble: the seeds S, S+1, ..., S+N-1 (default: 6 with --quick, else 10); "
                        "the uniform loads go on the first 2 of them with --quick, else 3 (all N if fewer). A larger "
                        "N, or another K or F, on the same cache reuses the samples and loads already computed")
    r.add_argument("--loads", type=_positive_int, default=None, metavar="K",
                   help="point loads per sample, evenly spaced over the periodic width, l/K apart (default: 4 "
                        "with --quick, else 11); the first of them is also loaded with F0/2 (linearity check)")
    r.add_argument("--f0", type=_positive_float, default=None, metavar="F",
                   help="the point load, in <m> g (mean grain weights; default: the protocol's 7)")
    r.add_argument("--seed", type=_nonnegative_int, default=None, metavar="S",
                   help="seed of the first sample, an integer >= 0 (default: 0): sample i is seed S+i")
    r.add_argument("--out", default="out", help="output directory (default: out)")
    r.add_argument("--workers", type=_worker_count, default=None, help="worker processes, 1 to 4 per core (default: all cores)")
    r.add_argument("--cache", default=None, help="cache of samples and responses (default: OUT/cache)")
    r.add_argument("--response", choices=["dem", "linear", "quasistatic"], default="dem",
                   help="dem: relaxed load ramps (default); linear: the linear response of each sample at rest; "
                        "quasistatic: the event-driven quasi-static path (the limit of a slow ramp)")
    r.set_defaults(func=_reproduce, parser=r)
    st = sub.add_parser("study", help="studies: what the deposition protocol does to the findings")
    st.add_argument("what", choices=["protocol"])
    st.add_argument("--quick", action="store_true", help="small scene, minutes")
    st.add_argument("--out", default="out_study", help="output directory (default: out_study)")
    st.add_argument("--scale", choices=["quick", "mid", "paper"], default=None,
                    help="scene (default: mid, 1,200 bulk disks on 80; quick with --quick)")
    st.add_argument("--protocols", nargs="+", default=None, help="a subset of gentle, pile, paper, mu0")
    st.add_argument("--workers", type=_worker_count, default=None, help="worker processes, 1 to 4 per core (default: all cores)")
    st.add_argument("--cache", default=None, help="cache of samples and responses (default: OUT/cache)")
    st.add_argument("--samples", type=_positive_int, default=None, metavar="N",
                    help="samples per protocol and load: the seeds S, ..., S+N-1 (default: the scene's, 2 quick, "
                         "10 mid and paper); at least the scene's reference-load and Poisson-ratio samples "
                         "(2 quick, 3 mid and paper)")
    st.add_argument("--loads", type=_positive_int, default=None, metavar="K",
                    help="point loads per sample, evenly spaced (default: the scene's, 3 quick, 11 mid and paper); "
                         "the load sizes are the study's own (granrs.study.LOADS)")
    st.add_argument("--seed", type=_nonnegative_int, default=None, metavar="S",
                    help="seed of the first sample, an integer >= 0 (default: 0): sample i is seed S+i")
    st.set_defaults(func=_study, parser=st)
    b = sub.add_parser("bench", help="benchmarks")
    b.add_argument("what", choices=["engine", "accuracy", "calibration", "front"])
    b.add_argument("--sizes", type=_bench_size, nargs="+", default=None,
                   help="engine: pile sizes, integers >= 3600 (default: 3600 25600 102400)")
    b.add_argument("--steps", type=_positive_int, default=None,
                   help="engine: steps per timing, an integer >= 1 (default: scaled to size)")
    b.add_argument("--threads", type=_worker_count, nargs="+", default=None,
                   help="engine: thread counts, integers from 1 to 4 per core (default: 1 and all)")
    b.add_argument("--quick", action="store_true", default=None,
                   help="accuracy: 900 bulk disks on 40 (default: the paper's 3,600 on 160); calibration: ensembles "
                        "of 4 x 3 loads of 150 disks on 16 (default: reproduce --quick's 6 x 4 of 900 on 40)")
    b.add_argument("--out", default=None,
                   help="accuracy, calibration, front: output directory (default: out_accuracy, out_calibration, "
                        "out_front)")
    b.add_argument("--seed", type=_nonnegative_int, default=None,
                   help="accuracy: sample seed; calibration: seed of the first ensemble's first sample; front: of the "
                        "first sample (default: 0)")
    b.add_argument("--ensembles", type=_calibration_count, default=None, metavar="K",
                   help="calibration: independent ensembles, an integer >= 3 (default: 8)")
    b.add_argument("--cache", default=None, help="calibration, front: cache of samples and responses (default: OUT/cache)")
    b.add_argument("--workers", type=_worker_count, default=None,
                   help="calibration, front: worker processes, 1 to 4 per core (default: all cores)")
    b.add_argument("--knob", default=None, help="front: the setting judged (ramp, fire_dt_max, tol, response, or loads: several, as "
                        "ramp=2+fire_dt_max=2)")
    b.add_argument("--values", default=None, metavar="V1,V2,...",
                   help="front: its values, comma-separated ('default': the protocol's own)")
    b.add_argument("--reference", default=None,
                   help="front: the reference value, one of --values (default: the most expensive)")
    b.add_argument("--continuous", action="store_true", default=None,
                   help="front: judge the plateau widths and the tail minimum's position as continuous functions of "
                        "the data (interpolated plateau ends, the parabola's vertex) instead of on their grids")
    b.add_argument("--scene", default=None, help="front: paper (default), quick or tiny")
    b.add_argument("--samples", type=_front_samples, default=None, metavar="S",
                   help="front: samples, an integer >= 2 (default: the scene's; paper: 10)")
    b.add_argument("--loads", type=_positive_int, default=None, metavar="L",
                   help="front: point loads per sample (default: the scene's; paper: 11)")
    b.add_argument("--knobs", nargs="+", default=None,
                   help="accuracy: a subset of dt, tolerance, dissipation, skin, ramp, sleep, cutoff_floor, cutoff_field")
    b.add_argument("--force-parallel", action="store_true", default=None,
                   help="engine: run the parallel loops at every size (default: small scenes stay on one thread)")
    b.add_argument("--repeats", type=_positive_int, default=None,
                   help="engine: timings per configuration, interleaved (default: 5; the median is printed)")
    b.add_argument("--large", action="store_true", default=None, help="engine: add a pile of 10^6 disks (about 1 GiB)")
    b.add_argument("--lammps", action="store_true", default=None,
                   help="engine: time LAMMPS' gran/hooke/history on the smallest pile in the same run")
    b.set_defaults(func=_bench, parser=b)
    what = "draw a saved simulation: force chains, a coarse-grained stress map, the floor stress"
    s = sub.add_parser("show", help=what, description=what[0].upper() + what[1:] + ".")
    s.add_argument("sample", help="a .npz file written by Simulation.save (e.g. a cached sample)")
    s.add_argument("--out", required=True, help="the PNG to write")
    s.add_argument("--w", type=_positive_float, default=None,
                   help="coarse-graining width in <d>, a finite number > 0 (default: 1)")
    s.add_argument("--field", default="zz", choices=["zz", "xx", "xz", "pressure", "shear", "none"],
                   help="stress field drawn under the force chains (default: zz; none: force chains only)")
    s.add_argument("--reference", default=None,
                   help="the unloaded sample of a loaded state (a .npz): draw the response, loaded minus unloaded")
    s.set_defaults(func=_show, parser=s)
    args = p.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        # The ensembles have stopped their workers and removed their claims and
        # temporary files on the way (granrs.ensemble): one line, no traceback.
        where = ""
        if args.command in ("reproduce", "study"):
            cache = Path(args.cache if args.cache is not None else Path(args.out) / "cache")
            where = f"; finished samples and loads stay in {cache}: run the same command again to resume"
        print(f"python -m granrs {args.command}: interrupted{where}", file=sys.stderr)
        return INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
