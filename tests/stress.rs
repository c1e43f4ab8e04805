//! Numerical stability under stress (the fast cases; the long ones are in
//! `benches/stress_long.py`): time steps at and beyond the stability limit, stiffness
//! ratios and stiffnesses over decades, polydispersity `R_max/R_min = 10`, heavy
//! loads, fast disks across the periodic seam, and degenerate scenes (all fixed,
//! one disk, none). Every failure must be an error naming the step and the cause,
//! never a NaN state. Measured figures are printed (`cargo test --release --test
//! stress -- --nocapture`).

use glam::DVec2;
use granrs::neighbor::Finder;
use granrs::relax::{self, Method, RelaxOptions};
use granrs::space::PeriodicBox;
use granrs::{ContactParams, Error, Options, Scene, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn params(kn: f64, kt_ratio: f64, zeta: f64) -> ContactParams {
    let mu = if kt_ratio > 0.0 { 0.5 } else { 0.0 };
    ContactParams { kn, kt: kt_ratio * kn, mu, damping_ratio: zeta, ..ContactParams::default() }
}

fn forced(dt: f64) -> Options {
    Options { dt: Some(dt), force_dt: true, ..Default::default() }
}

// ----- the stability limit of one contact -------------------------------------------

/// Radius of the fixed disk that serves as a (nearly flat) wall.
const WALL_R: f64 = 100.0;
/// Static overlap of the disk on the wall (gravity is scaled with `k_n` to give it).
/// It is kept small so that rolling off the wall (rate `sqrt(g/WALL_R)`) grows by
/// less than a factor 1.6 over 4000 steps of up to `2/ω_n`.
const OVERLAP: f64 = 3e-7;
/// The perturbation: a displacement of `1e−3 OVERLAP` (and a spin giving the same
/// tangential amplitude). The overlap, computed from a distance of about `WALL_R`,
/// has a round-off of about `WALL_R · 1e−16`, 2e4 times smaller; the contact opens
/// (normal) or slides (tangential) only at 500 times the perturbation or more.
const EPS: f64 = 1e-3 * OVERLAP;
/// Mass of the free disk (radius 0.5, density 1).
const M: f64 = std::f64::consts::PI * 0.25;

/// A free disk of radius 0.5 resting under gravity on a fixed disk of radius
/// `WALL_R`, perturbed from its static overlap `OVERLAP`: the two-body contact the
/// stated limit is about (`m_eff = m`). Its normal mode (`ω_n² = k_n/m`) and
/// tangential mode (`ω_t² = 3 k_t/m`: translation plus rotation of the contact
/// point) are decoupled; the wall's curvature changes neither within the runs below.
fn disk_on_wall(p: ContactParams, dt: f64, perturb: bool) -> Simulation {
    let g = OVERLAP * p.kn / M;
    let wt = (3.0 * p.kt / M).sqrt();
    let mut s = Scene::new(4.0 * WALL_R + 10.0, g, 1.0, p).unwrap();
    let z = 0.5 - OVERLAP + if perturb { EPS } else { 0.0 };
    s.add_disks(&[5.0, 5.0], &[-WALL_R, z], &[WALL_R, 0.5], None, &[true, false]).unwrap();
    let mut sim = Simulation::new(&s, forced(dt)).unwrap();
    if sim.frictional() && perturb {
        sim.set_omega(&[0.0, EPS * wt / 0.5]).unwrap();
    }
    sim
}

/// Runs `steps` steps and returns the largest amplitude of the normal and tangential
/// modes, `|z − z_eq|` and `|ξ|` in units of the perturbation `EPS`, over the second
/// and over the last quarter of the run. `None`: the run stopped with an
/// instability error.
fn amplitudes(sim: &mut Simulation, steps: u64) -> Option<(f64, f64)> {
    let z_eq = 0.5 - OVERLAP;
    let (mut early, mut late): (f64, f64) = (0.0, 0.0);
    for k in 0..steps {
        match sim.run(1) {
            Ok(()) => {}
            Err(Error::Instability { .. }) => return None,
            Err(e) => panic!("unexpected error {e}"),
        }
        let xi = sim.pairs_history().first().map_or(0.0, |h| h.2);
        let a = (sim.positions()[1].y - z_eq).abs().max(xi.abs()) / EPS;
        assert!(a.is_finite(), "non-finite state without an error at step {}", sim.step_count());
        if 4 * k >= 3 * steps {
            late = late.max(a);
        } else if (steps / 4..steps / 2).contains(&k) {
            early = early.max(a);
        }
    }
    Some((early, late))
}

/// Unstable: the envelope of the perturbation doubles between the second and the
/// last quarter of 4000 steps (a bounded oscillation keeps its envelope, a damped
/// one shrinks), or exceeds 200 (a stable oscillation stays within a few; a fast
/// blow-up saturates early, when the contact opens or slides), or the run stops
/// with an error.
fn unstable(p: &ContactParams, dt: f64) -> bool {
    let mut sim = disk_on_wall(p.clone(), dt, true);
    amplitudes(&mut sim, 4000).is_none_or(|(early, late)| late > 2.0 * early || early.max(late) > 200.0)
}

/// The cases: (ζ, k_t/k_n, k_n). The first five are bound by the normal mode, the
/// last three by the tangential one (undamped and stiffer).
const CASES: [(f64, f64, f64); 8] = [
    (0.0, 0.0, 1.5e4),
    (0.1, 0.0, 1e2),
    (0.5, 0.5, 1e6),
    (1.0, 1.0, 1.5e4),
    (2.0, 0.25, 1e4),
    (0.0, 0.5, 1.5e4),
    (0.0, 1.0, 1e3),
    (0.25, 1.0, 1e5),
];

#[test]
fn empirical_limit_of_one_contact_matches_the_stated_one_across_zeta_and_kt() {
    // Bisection of the step at which a small perturbation grows (see [`unstable`]).
    // Just above the limit the growth per step is 1 + O(sqrt(excess)) undamped and
    // 1 + O(excess) damped; doubling over 2000 steps resolves an excess of about
    // 1e−3 or less. The README states agreement to 0.11% in all eight cases (the
    // largest measured: 1.00109, ζ = 2, where the damped growth is slowest); the
    // bound is that claim plus the bisection's resolution (0.4 × 2^−14 = 2.4e−5).
    for (zeta, ktr, kn) in CASES {
        let p = params(kn, ktr, zeta);
        let stated = disk_on_wall(p.clone(), 1e-9, false).dt_limit();
        let wn = (kn / M).sqrt();
        let normal = 2.0 * ((1.0 + 4.0 * zeta * zeta).sqrt() - 2.0 * zeta) / wn;
        let binding = if stated < normal { "tangential" } else { "normal" };
        let (mut lo, mut hi) = (0.8 * stated, 1.2 * stated);
        assert!(!unstable(&p, lo) && unstable(&p, hi), "ζ {zeta}, kt/kn {ktr}: no threshold in [0.8, 1.2] × stated");
        for _ in 0..14 {
            let mid = 0.5 * (lo + hi);
            if unstable(&p, mid) { hi = mid } else { lo = mid }
        }
        let ratio = 0.5 * (lo + hi) / stated;
        eprintln!(
            "contact limit: ζ {zeta:4}, kt/kn {ktr:4}, kn {kn:8.1e} ({binding:10}): empirical / stated = {ratio:.5}"
        );
        assert!(
            (ratio - 1.0).abs() < 1.1e-3 + 2.5e-5,
            "ζ {zeta}, kt/kn {ktr}, kn {kn}: empirical / stated limit = {ratio}"
        );
    }
}

/// A free disk of radius 0.5 in the pocket between two fixed disks of radius 0.5
/// (centres 1.2 apart), under gravity at its static overlap, moving at `v` into the
/// pocket. The pocket holds the disk whatever it does (it cannot roll away), and its
/// vertical mode is stiffer than a single contact (`1.28 k_n` over `m`), so that
/// above the stated two-body limit it is always unstable.
fn disk_in_pocket(p: ContactParams, opts: Options, v: f64) -> Result<Simulation, Error> {
    let mut s = Scene::new(20.0, 1.0, 1.0, p)?;
    let cos = 0.8;
    let overlap = M / (2.0 * s.contact.kn * cos);
    let z = ((1.0 - overlap).powi(2) - 0.36).sqrt();
    s.add_disks(&[4.4, 5.6, 5.0], &[0.0, 0.0, z], &[0.5; 3], None, &[true, true, false])?;
    let mut sim = Simulation::new(&s, opts)?;
    sim.set_velocities(&[DVec2::ZERO, DVec2::ZERO, DVec2::new(0.0, -v)])?;
    Ok(sim)
}

#[test]
fn beyond_the_limit_a_step_is_refused_or_the_run_stops_with_an_error_naming_step_and_particle() {
    // Without `force_dt` any step above the stated limit is refused at construction
    // and by `set_dt`. Forced, the perturbation grows until the overlap passes the
    // bound or the disk moves too far in one step: an instability error naming the
    // step and the free disk, with the state rolled back to the start of the run —
    // or, where the growing oscillation opens the contacts first (damped cases), a
    // bouncing disk whose state stays finite, which the energy balance of the run
    // (one chunk here) catches: it gained energy from nowhere. Never a non-finite
    // array.
    let (mut errors, mut by_energy) = (0, 0);
    for (zeta, ktr, kn) in CASES {
        let p = params(kn, ktr, zeta);
        let stated = disk_in_pocket(p.clone(), Options::default(), 0.0).unwrap().dt_limit();
        for factor in [1.001, 1.5, 4.0] {
            let dt = factor * stated;
            let err = disk_in_pocket(p.clone(), Options { dt: Some(dt), ..Default::default() }, 0.0).err().unwrap();
            assert!(matches!(err, Error::InvalidInput(_)) && err.to_string().contains("stability limit"), "{err}");
            let mut ok = disk_in_pocket(p.clone(), Options::default(), 0.0).unwrap();
            assert!(ok.set_dt(dt, false).is_err(), "set_dt accepted {factor} × the limit");

            let mut sim = disk_in_pocket(p.clone(), forced(dt), 1e-3).unwrap();
            let before = sim.positions().to_vec();
            match sim.run(20_000) {
                Err(Error::Instability { step, particle, cause }) => {
                    eprintln!("beyond: ζ {zeta}, kt/kn {ktr}, {factor} × limit: step {step}: {cause}");
                    assert!((1..=20_000).contains(&step), "step {step}");
                    assert_eq!(particle, 2, "the free disk is named: {cause}");
                    assert!(
                        cause.contains("overlap")
                            || cause.contains("non-finite")
                            || cause.contains("in one step")
                            || cause.contains("energy created"),
                        "{cause}"
                    );
                    assert_eq!(sim.positions(), &before[..], "state rolled back");
                    assert_eq!(sim.step_count(), 0);
                    errors += 1;
                    by_energy += cause.contains("energy created") as usize;
                }
                Err(e) => panic!("unexpected error {e}"),
                Ok(()) => {
                    eprintln!(
                        "beyond: ζ {zeta}, kt/kn {ktr}, {factor} × limit: no error, z = {}",
                        sim.positions()[2].y
                    );
                    assert!(
                        sim.positions().iter().all(|q| q.is_finite()) && sim.velocities().iter().all(|v| v.is_finite())
                    );
                }
            }
        }
    }
    eprintln!("beyond: {errors} of {} forced runs stopped with an instability error", 3 * CASES.len());
    // The counts are exact (deterministic runs): 15 of 24 stop at an overlap or speed
    // bound; 8 of the other 9 (damped, or just above the limit), which rattle or
    // throw the disk up with a finite state, stop at the energy balance; one (ζ = 0,
    // k_t = k_n, 1.001 × the limit) rattles at the Coulomb bound, whose sliding
    // dissipates what the unstable tangential mode creates, and ends with no error.
    // A change in either count is a change of the integrator or of the checks.
    assert_eq!((errors - by_energy, by_energy, 3 * CASES.len()), (15, 8, 24), "forced runs ending in an error");
}

// ----- stiffness ratios, stiffness over decades, polydispersity ---------------------

/// A small pile: a floor of `n_floor` fixed disks (radii uniform in
/// `(1.2 r_min, r_max)`, gaps of `0.05 r_min`) and `n_free` free disks (radii uniform in
/// `(r_min, r_max)`) on a loose lattice just above it.
fn pile(p: ContactParams, n_floor: usize, n_free: usize, r_min: f64, r_max: f64, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xs, mut rs, mut x) = (vec![], vec![], 0.0);
    for _ in 0..n_floor {
        let r = rng.random_range(1.2 * r_min..r_max);
        xs.push(x + r);
        rs.push(r);
        x += 2.0 * r + 0.05 * r_min;
    }
    let mut s = Scene::new(x, 1.0, 1.0, p).unwrap();
    s.add_disks(&xs, &vec![0.0; n_floor], &rs, None, &vec![true; n_floor]).unwrap();
    let pitch = 2.0 * r_max + 0.05;
    let per_row = (x / pitch).floor() as usize;
    let (mut fx, mut fz, mut fr) = (vec![], vec![], vec![]);
    for k in 0..n_free {
        fx.push((k % per_row) as f64 * pitch + 0.5 * pitch + rng.random_range(-0.02..0.02));
        fz.push(2.0 * r_max + 0.05 + (k / per_row) as f64 * pitch);
        fr.push(rng.random_range(r_min..r_max));
    }
    s.add_disks(&fx, &fz, &fr, None, &vec![false; n_free]).unwrap();
    s
}

/// Weight of the free disks, vertical contact force on the floor (minus the net
/// force on the fixed disks, which feel no gravity) and the largest overlap as a
/// fraction of the smaller radius of its pair.
fn floor_balance(sim: &mut Simulation) -> (f64, f64, f64) {
    let (fixed, mass) = (sim.fixed(), sim.mass());
    let weight: f64 = (0..sim.len()).filter(|&k| !fixed[k]).map(|k| mass[k] * sim.gravity()).sum();
    let on_floor: f64 =
        -sim.net_forces().unwrap().iter().zip(&fixed).filter(|(_, f)| **f).map(|(f, _)| f.y).sum::<f64>();
    let r = sim.radius();
    let worst = sim.contacts().iter().map(|c| c.overlap / r[c.i as usize].min(r[c.j as usize])).fold(0.0, f64::max);
    (weight, on_floor, worst)
}

/// The vertical net forces left on the free disks: their sum, and the sum of their
/// magnitudes.
fn free_residual_z(sim: &mut Simulation) -> (f64, f64) {
    let fixed = sim.fixed();
    let f = sim.net_forces().unwrap();
    let fz = f.iter().zip(&fixed).filter(|(_, x)| !**x).map(|(f, _)| f.y);
    (fz.clone().sum(), fz.map(f64::abs).sum())
}

/// The touching pairs `(i, j)`, `i < j`, by brute force over all pairs (pairs of two
/// fixed disks excluded, as in the engine).
fn touching_brute_force(sim: &Simulation) -> Vec<(u32, u32)> {
    let bx = PeriodicBox::new(sim.width());
    let (pos, r, fixed) = (sim.positions(), sim.radius(), sim.fixed());
    let mut out = vec![];
    for i in 0..sim.len() {
        for j in i + 1..sim.len() {
            if !(fixed[i] && fixed[j]) && bx.delta(pos[i], pos[j]).length() < r[i] + r[j] {
                out.push((i as u32, j as u32));
            }
        }
    }
    out
}

fn touching(sim: &Simulation) -> Vec<(u32, u32)> {
    sim.contacts().iter().map(|c| (c.i, c.j)).collect()
}

#[test]
fn piles_settle_for_every_stiffness_ratio_and_four_decades_of_stiffness() {
    // k_t/k_n ∈ {0, 0.25, 0.5, 1} × k_n ∈ {1e2 … 1e6} <m>g/R_max (the stiffness that
    // matters is k_n R/(m g): 1e2 gives overlaps of a few percent, 1e6 steps 100 times
    // shorter than at 1e2). Each relaxes to the static state with the defaults, and the
    // floor carries the weight. The pair forces cancel in pairs, so the force on the
    // floor is the weight plus the vertical residuals of the free disks (to rounding:
    // 1e−12 of the weight is a thousand times the rounding of these sums), and the
    // balance is off by at most the sum of their magnitudes, below 1e−4 of the weight
    // as every residual is below 1e−4 <m>g. (Measured: 6.8e−6 at worst, k_n = 1e3,
    // k_t/k_n = 0.5, as the docs state.) No overlap reaches the error bound.
    for kn in [1e2, 1e3, 1e4, 1e5, 1e6] {
        // (k_n = 1e6 needs 300,000 steps: two ratios only, to keep the test short.)
        let ratios: &[f64] = if kn < 1e6 { &[0.0, 0.25, 0.5, 1.0] } else { &[0.0, 1.0] };
        for &ktr in ratios {
            let mu = if ktr > 0.0 { 0.5 } else { 0.0 };
            let p = ContactParams { kn, kt: ktr * kn, mu, damping_ratio: 1.0, ..ContactParams::default() };
            let mut sim = Simulation::new(&pile(p, 8, 16, 0.5, 1.0, 11), Options::default()).unwrap();
            let rep =
                relax::relax(&mut sim, RelaxOptions::default()).unwrap_or_else(|e| panic!("kn {kn}, kt/kn {ktr}: {e}"));
            assert!(rep.converged, "kn {kn}, kt/kn {ktr}: {rep:?}");
            let (weight, floor, worst) = floor_balance(&mut sim);
            eprintln!(
                "settle: kn {kn:7.0e}, kt/kn {ktr:4}: {:7} steps, floor/weight − 1 = {:+.1e}, max overlap/R = {worst:.2e}",
                rep.steps,
                floor / weight - 1.0
            );
            let (res, res_abs) = free_residual_z(&mut sim);
            assert!(
                (floor - weight - res).abs() < 1e-12 * weight,
                "kn {kn}, kt/kn {ktr}: floor {floor} vs weight {weight}"
            );
            assert!((floor - weight).abs() <= res_abs + 1e-12 * weight && res_abs < 1e-4 * weight);
            assert!(worst < 0.25 && sim.positions().iter().all(|q| q.is_finite()));
            assert_eq!(touching(&sim), touching_brute_force(&sim));
        }
    }
}

#[test]
fn relaxation_converges_with_a_step_near_the_limit() {
    // A dense pile is stiffer than one contact: measured, it is stable at 0.5 of the
    // two-body limit and unstable at 0.7 (viscous relaxation then never converges).
    // Every method relaxes from a step of 0.45 of the limit; FIRE, which grows its
    // step, stops growing it at half the limit (at 2 × 0.45 it failed to converge).
    let p = ContactParams::default();
    let probe = Simulation::new(&pile(p.clone(), 10, 30, 0.5, 1.0, 3), Options::default()).unwrap();
    let dt = 0.45 * probe.dt_limit();
    for method in [Method::Fire, Method::Viscous, Method::LocalDamping(0.3)] {
        let mut sim = Simulation::new(&pile(p.clone(), 10, 30, 0.5, 1.0, 3), forced(dt)).unwrap();
        let rep = relax::relax(&mut sim, RelaxOptions { method, max_steps: 200_000, ..Default::default() }).unwrap();
        eprintln!("relax at 0.45 × limit: {method:?}: {} steps", rep.steps);
        assert!(rep.converged, "{method:?}: {rep:?}");
        assert_eq!(sim.dt(), dt, "relax restores the step");
    }
}

#[test]
fn size_ratio_ten_gives_exact_pair_sets_and_a_stable_settle() {
    // R_max/R_min = 10: the grid's cells (2 R_max + skin) then hold about a hundred
    // small disks each. Its candidate pairs equal the BVH's and brute force's, exactly.
    for seed in 0..3u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 1500;
        let width = [25.0, 60.0, 4.4][seed as usize];
        let bx = PeriodicBox::new(width);
        let pos: Vec<DVec2> =
            (0..n).map(|_| DVec2::new(rng.random_range(0.0..width), rng.random_range(-10.0..30.0))).collect();
        let radius: Vec<f64> =
            (0..n).map(|_| if rng.random_bool(0.1) { 1.0 } else { rng.random_range(0.1..1.0) }).collect();
        let fixed: Vec<bool> = (0..n).map(|_| rng.random_bool(0.1)).collect();
        let skin = 0.05;
        let grid = Finder::Grid.find(&bx, &pos, &radius, &fixed, skin);
        let bvh = Finder::Bvh.find(&bx, &pos, &radius, &fixed, skin);
        let mut brute = vec![];
        for i in 0..n {
            for j in i + 1..n {
                let cut = radius[i] + radius[j] + skin;
                if !(fixed[i] && fixed[j]) && bx.delta(pos[i], pos[j]).length_squared() < cut * cut {
                    brute.push((i as u32, j as u32));
                }
            }
        }
        assert!(brute.len() > n, "seed {seed}: too few pairs to mean anything ({})", brute.len());
        assert_eq!(grid, brute, "seed {seed}: grid differs from brute force");
        assert_eq!(bvh, brute, "seed {seed}: bvh differs from brute force");
    }
    // A pile of radii in (0.1, 1): the lightest pair sets the step (t_c/50 of two
    // disks of radius about 0.1). It settles; the floor carries the weight (bound as
    // for the stiffness matrix above) and the contacts are brute force's at the end.
    let p = ContactParams { kn: 1e3, kt: 5e2, ..ContactParams::default() };
    let mut sim = Simulation::new(&pile(p, 8, 40, 0.1, 1.0, 5), Options::default()).unwrap();
    let rep = relax::relax(&mut sim, RelaxOptions::default()).unwrap();
    let (weight, floor, worst) = floor_balance(&mut sim);
    eprintln!(
        "size ratio 10: {} steps, floor/weight − 1 = {:+.1e}, max overlap/R = {worst:.2e}",
        rep.steps,
        floor / weight - 1.0
    );
    assert!(rep.converged, "{rep:?}");
    assert!((floor / weight - 1.0).abs() < 5e-6, "floor {floor} vs weight {weight}");
    assert_eq!(touching(&sim), touching_brute_force(&sim));
}

// ----- fast disks across the periodic seam ------------------------------------------

/// A gas of `n` disks (radii in (0.3, 0.5)) in a periodic box 6 wide, without
/// gravity, elastic and frictional: all moving at `boost` along x plus random
/// relative velocities up to 5, and random spins. The boost crosses the seam
/// every `6 / (boost dt)` steps while the collisions stay gentle. With `sort`, the
/// engine keeps its own order (which resorts, and rebuilds, every
/// [`granrs::simulation::SORT_INTERVAL`] steps in a gas).
fn boosted_gas(n: usize, boost: f64, skin: Option<f64>, seed: u64, sort: bool) -> Simulation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = Scene::new(6.0, 0.0, 1.0, params(1.5e4, 0.5, 0.0)).unwrap();
    let (mut x, mut z, mut r) = (vec![], vec![], vec![]);
    for k in 0..n {
        x.push((k % 5) as f64 * 1.2 + 0.6);
        z.push((k / 5) as f64 * 1.2);
        r.push(rng.random_range(0.3..0.5));
    }
    s.add_disks(&x, &z, &r, None, &vec![false; n]).unwrap();
    let mut sim = Simulation::new(&s, Options { skin, sort, ..Default::default() }).unwrap();
    let v: Vec<DVec2> =
        (0..n).map(|_| DVec2::new(boost + rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0))).collect();
    sim.set_velocities(&v).unwrap();
    sim.set_omega(&(0..n).map(|_| rng.random_range(-1.0..1.0)).collect::<Vec<_>>()).unwrap();
    sim
}

#[test]
fn fast_disks_across_the_seam_never_miss_a_contact() {
    // The neighbour list is exact whatever the speed: candidates are decided, and
    // displacements measured, with the minimum image on wrapped positions, which is a
    // distance on the periodic strip, so a disk within skin/2 of where it was at the
    // last build keeps every partner within reach. Three runs must therefore give the
    // same bits: the default skin; a skin of twice the width (the list is then rebuilt
    // only for vertical motion, and the disks cross the seam dozens of times between
    // rebuilds); and no skin at all (a rebuild every step, the list then being the
    // touching pairs themselves). Non-touching candidates add exact zeros, and all
    // runs sum in the same pair order. Brute force agrees on the contacts throughout.
    // These three keep the given order, so that every rebuild is the list's own; two
    // more in the engine's order (default skin and none), which also rebuilds at its
    // resorts, must agree with each other.
    let (n, boost, steps) = (40, 300.0, 6000);
    let mut runs: Vec<Simulation> =
        [(None, false), (Some(12.0), false), (Some(0.0), false), (None, true), (Some(0.0), true)]
            .iter()
            .map(|&(s, sort)| boosted_gas(n, boost, s, 9, sort))
            .collect();
    let mut contacts_seen = 0;
    for _ in 0..steps / 10 {
        for sim in runs.iter_mut() {
            sim.run(10).unwrap();
        }
        let t = touching_brute_force(&runs[0]);
        contacts_seen += t.len();
        for sim in &runs {
            assert_eq!(touching(sim), t, "contacts differ from brute force at step {}", sim.step_count());
        }
        assert_eq!(runs[0].positions(), runs[1].positions());
        assert_eq!(runs[0].positions(), runs[2].positions());
        assert_eq!(runs[0].omega(), runs[2].omega());
        assert_eq!(runs[3].positions(), runs[4].positions());
        assert_eq!(runs[3].omega(), runs[4].omega());
    }
    assert!(runs[3].sort_count() > 0, "the sorted runs should have resorted");
    let crossings = boost * runs[0].time() / runs[0].width();
    eprintln!(
        "seam: {crossings:.0} crossings per disk; rebuilds: default skin {}, skin 2 × width {}, no skin {}; {contacts_seen} contacts checked",
        runs[0].rebuild_count(),
        runs[1].rebuild_count(),
        runs[2].rebuild_count()
    );
    assert!(contacts_seen > 200, "too few contacts to test anything ({contacts_seen})");
    assert!(crossings > 20.0 * runs[1].rebuild_count() as f64, "the wide skin should rebuild rarely");
    // A disk launched too fast for the step to resolve a collision: an error naming it.
    let mut sim = boosted_gas(n, 0.0, None, 9, true);
    let mut v = sim.velocities().to_vec();
    let r_min = sim.radius().iter().copied().fold(f64::INFINITY, f64::min);
    v[7] = DVec2::new(1.01 * 0.25 * r_min / sim.dt(), 0.0);
    sim.set_velocities(&v).unwrap();
    match sim.run(10) {
        Err(Error::Instability { step: 1, particle: 7, cause }) => assert!(cause.contains("in one step"), "{cause}"),
        r => panic!("expected an instability at step 1 naming disk 7, got {r:?}"),
    }
}

// ----- degenerate scenes -------------------------------------------------------------

#[test]
fn all_fixed_scene_runs_relaxes_at_once_and_has_no_contacts() {
    // Overlapping fixed disks: nothing is integrated, pairs of fixed disks are not
    // contacts, every energy is zero, and relaxation converges without a step.
    let mut s = Scene::new(20.0, 1.0, 1.0, ContactParams::default()).unwrap();
    s.add_disks(&[1.0, 1.8, 3.0], &[0.0, 0.0, 0.5], &[0.5, 0.5, 0.9], None, &[true; 3]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let before = sim.positions().to_vec();
    assert!(sim.dt().is_finite() && sim.dt() > 0.0 && sim.dt_limit() == f64::INFINITY);
    sim.run(1000).unwrap();
    assert_eq!(sim.positions(), &before[..]);
    assert!(sim.velocities().iter().all(|v| *v == DVec2::ZERO));
    assert!(sim.contacts().is_empty());
    assert_eq!(sim.kinetic_energy() + sim.elastic_energy() + sim.potential_energy(), 0.0);
    let rep = relax::relax(&mut sim, RelaxOptions::default()).unwrap();
    assert!(rep.converged && rep.steps == 0, "{rep:?}");
    assert_eq!(sim.positions(), &before[..]);
}

#[test]
fn single_disk_falls_as_z0_minus_half_g_t_squared_and_wraps_across_the_seam() {
    // Velocity Verlet is exact for a constant force: z_n = z0 − g (n Δt)²/2 and
    // x_n = x0 + v n Δt (wrapped), up to round-off. Each of the n steps rounds z and
    // v once or twice (relative 1.1e−16), and the errors add: the bound is
    // 4 n ε max|z| (and 4 n ε × the width for the wrapped x).
    let mut s = Scene::new(7.0, 1.0, 1.0, ContactParams::default()).unwrap();
    s.add_disks(&[1.0], &[10.0], &[0.5], None, &[false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let vx = 3.7;
    sim.set_velocities(&[DVec2::new(vx, 0.0)]).unwrap();
    let n = 20_000u64;
    sim.run(n).unwrap();
    let t = n as f64 * sim.dt();
    let z = 10.0 - 0.5 * t * t;
    let x = (1.0 + vx * t).rem_euclid(7.0);
    let eps = f64::EPSILON;
    let (ez, ex) = ((sim.positions()[0].y - z).abs(), (sim.positions()[0].x - x).abs());
    eprintln!(
        "free fall over {n} steps (t = {t:.2}, {:.0} seam crossings): |Δz| = {ez:.1e}, |Δx| = {ex:.1e}",
        vx * t / 7.0
    );
    assert!(ez < 4.0 * n as f64 * eps * z.abs(), "z {} vs {z}", sim.positions()[0].y);
    assert!(ex < 4.0 * n as f64 * eps * 7.0, "x {} vs {x}", sim.positions()[0].x);
    assert!((sim.velocities()[0].y + t).abs() < 4.0 * n as f64 * eps * t);
}

#[test]
fn empty_scene_runs_and_relaxes() {
    let s = Scene::new(10.0, 1.0, 1.0, ContactParams::default()).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    sim.run(100).unwrap();
    assert_eq!(sim.step_count(), 100);
    assert!(sim.contacts().is_empty() && sim.kinetic_energy() == 0.0);
    assert!(relax::relax(&mut sim, RelaxOptions::default()).unwrap().converged);
    // Disks may be added to it later.
    sim.add_disks(&[2.0], &[3.0], &[0.5], None, &[false]).unwrap();
    sim.run(10).unwrap();
    assert!(sim.positions()[0].y < 3.0);
}

#[test]
fn narrow_box_where_a_pair_could_touch_twice_is_refused() {
    // Width 3 with two disks of radius 1: they touch through both images at once
    // (the minimum image would see only one). Refused, naming the disks and the
    // smallest width accepted; width 4 is accepted, as is a narrow box of fixed disks.
    let mut s = Scene::new(3.0, 0.0, 1.0, params(1.5e4, 0.0, 0.0)).unwrap();
    s.add_disks(&[0.5, 2.0], &[0.0, 0.0], &[1.0, 1.0], None, &[false, false]).unwrap();
    let err = Simulation::new(&s, Options::default()).err().unwrap();
    assert!(err.to_string().contains("two periodic images") && err.to_string().contains("= 4"), "{err}");
    let mut s4 = Scene::new(4.0, 0.0, 1.0, params(1.5e4, 0.0, 0.0)).unwrap();
    s4.add_disks(&[0.5, 2.5], &[0.0, 0.0], &[1.0, 1.0], None, &[false, false]).unwrap();
    assert!(Simulation::new(&s4, Options::default()).is_ok());
    let mut fixed = Scene::new(3.0, 0.0, 1.0, params(1.5e4, 0.0, 0.0)).unwrap();
    fixed.add_disks(&[0.5, 2.0], &[0.0, 0.0], &[1.0, 1.0], None, &[true, true]).unwrap();
    let mut sim = Simulation::new(&fixed, Options::default()).unwrap();
    assert!(sim.clone().add_disks(&[1.2], &[3.0], &[0.4], None, &[false]).is_ok(), "2 (0.4 + 1) < 3");
    let err = sim.add_disks(&[1.2], &[3.0], &[0.6], None, &[false]).unwrap_err();
    assert!(err.to_string().contains("two periodic images"), "{err}");
    assert_eq!(sim.len(), 2, "nothing added");
}
