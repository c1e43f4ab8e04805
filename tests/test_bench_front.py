"""``bench front``: a setting of the loads judged on the ensemble, paired.

On the shared tiny run's samples (its cache): FIRE's largest step at the protocol's
default, at the same value given explicitly (another cache entry, the same physics:
every move must be exactly zero), and at twice it (moves recomputed here from the
cached files)."""

import json

import numpy as np
import pytest
from scipy.optimize import curve_fit

import granrs
from granrs.bench.front import bench_front, parse_value, parse_values
from granrs.ensemble import load_positions
from granrs.protocol import LOAD_FIRE_DT_MAX


def test_values_are_checked():
    assert parse_values("ramp", "default, 0,2.5") == ["default", 0.0, 2.5]
    for bad, msg in [("1", "at least two"), ("1,1", "each setting once"), ("1,x", "'x'"), ("1,-1", "'-1'"),
                     ("1,inf", "'inf'")]:
        with pytest.raises(ValueError, match=msg):
            parse_values("ramp", bad)
    with pytest.raises(ValueError, match="'0'"):
        parse_value("fire_dt_max", "0")   # a zero step: only the ramp may be 0 (a step load)
    with pytest.raises(ValueError, match="knob = 'speed'"):
        parse_values("speed", "1,2")
    # several knobs at once: each known, each once, each value checked by its knob
    from granrs.bench.front import KNOBS

    assert parse_values("loads", "default,ramp=0+fire_dt_max=2") == ["default", "ramp=0+fire_dt_max=2"]
    assert KNOBS["loads"][1]("ramp=0+fire_dt_max=2", 1.5, 1.0) == {"ramp_time": 0.0, "fire_dt_max": 2.0}
    for bad in ("ramp=1+ramp=2", "speed=1", "ramp", "loads=1"):
        with pytest.raises(ValueError, match="expected settings of the other knobs"):
            parse_values("loads", f"default,{bad}")
    assert KNOBS["loads"][1]("response=quasistatic+tol=1e-05", 1.5, 1.0) == {
        "response": "quasistatic", "tol_force": 1e-5, "tol_velocity": 1e-5 / 10}
    with pytest.raises(ValueError, match="response value 'exact'"):
        parse_values("loads", "default,response=exact")
    with pytest.raises(ValueError, match="fire_dt_max value '0'"):
        parse_values("loads", "default,fire_dt_max=0")


def gaussian_width(x, s):
    (a, w), _ = curve_fit(lambda xx, a, ww: a * np.exp(-(xx / ww) ** 2), x, s, p0=[s.max(), 10.0],
                          ftol=1e-15, xtol=1e-15, gtol=1e-15)
    return abs(w)


def test_a_paired_front_of_fire_steps(tiny_run, tmp_path):
    out, _ = tiny_run
    info = bench_front("fire_dt_max", ["default", LOAD_FIRE_DT_MAX, 2 * LOAD_FIRE_DT_MAX], reference="default",
                       out=tmp_path, scene="tiny", n_samples=2, n_loads=2, n_boot=30, cache_dir=out / "cache",
                       max_workers=2, progress=False)
    assert json.loads((tmp_path / "front.json").read_text())["reference"] == "fire_dt_max=default"
    assert (tmp_path / "front.png").stat().st_size > 0
    import polars as pl

    t = pl.read_parquet(tmp_path / "front.parquet")
    by = {s["setting"]: s for s in info["settings"]}
    same, double = by[f"fire_dt_max={LOAD_FIRE_DT_MAX:g}"], by[f"fire_dt_max={2 * LOAD_FIRE_DT_MAX:g}"]
    # The default given explicitly: the same loads bit for bit, so nothing moves.
    rows = t.filter(pl.col("setting") == same["setting"])
    assert rows.height == t.filter(pl.col("setting") == "fire_dt_max=default").height > 5
    assert (rows["move"].drop_nans() == 0).all() and same["max_load_distance"] == 0 and same["passes"]
    assert same["point_steps_total"] == by["fire_dt_max=default"]["point_steps_total"]
    # Twice the step: a different path, so the loads move; the largest step also
    # changes their cost.
    assert double["max_load_distance"] > 0
    assert double["point_steps_total"] != same["point_steps_total"]

    # Recomputed from the samples: W (the Gaussian width at w = 1 <d> of the mean
    # response), to the precision of the run's own fit (curve_fit's default ftol:
    # ~1e-4 relative), and the first load's distance at w = 1 <d>.
    samples = [granrs.Simulation.load(p) for p in sorted((out / "cache").glob("samples-*/sample_*.npz"))[:2]]
    d = 1.5
    x_d = np.arange(-np.floor(min(s.width for s in samples) / d / 2 - 0.5),
                    np.floor(min(s.width for s in samples) / d / 2 - 0.5) + 1e-9)
    profiles = {}
    for kw, name in [({}, "default"), ({"fire_dt_max": 2 * LOAD_FIRE_DT_MAX}, "double")]:
        per = []
        for s in samples:
            for x0 in load_positions(s.width, 2):
                r = granrs.point_load(s, x0, F0=7.0, progress=False, **kw)
                xs = (x0 + x_d * d) % s.width
                per.append(granrs.floor_stress_from_forces(r.x_floor, r.dfz, s.width, xs, d) * s.width / 7.0)
        profiles[name] = np.array(per)
    W = {k: gaussian_width(x_d, v.mean(axis=0)) for k, v in profiles.items()}
    w_rows = t.filter((pl.col("setting") == double["setting"]) & (pl.col("quantity") == "W_d"))
    assert w_rows["reference"][0] == pytest.approx(W["default"], rel=2e-4)
    assert w_rows["move"][0] == pytest.approx(W["double"] - W["default"], abs=4e-4 * W["default"])
    a, b = profiles["double"], profiles["default"]
    dist = np.abs(a - b).max(axis=1) / np.abs(b).max(axis=1)
    assert double["max_load_distance"] == pytest.approx(dist.max(), rel=1e-9)
