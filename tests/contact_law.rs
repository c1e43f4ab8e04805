//! The contact law is stated once ([`contact::pair_law`]); the AVX force pass is its
//! four-lane copy. These tests check the copy against the scalar function bit for
//! bit, pair by pair, on inputs chosen to reach every branch (apart, touching,
//! coincident centres, the periodic seam, sticking and sliding springs, the normal
//! clamp), check that the AVX pass really ran where the CPU has AVX, and check that
//! the contact report is the law the engine integrates.

use glam::DVec2;
use granrs::contact::{self, Law, Pair, PairForce, PairInput, Particles, Sink};
use granrs::space::PeriodicBox;
use granrs::{ContactParams, Options, Scene, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Collect(Vec<(Pair, PairForce)>);

impl Sink for Collect {
    fn put(&mut self, k: usize, pair: &mut Pair, pf: PairForce) {
        assert_eq!(k, self.0.len(), "pairs must come in pair order");
        self.0.push((*pair, pf));
    }
}

fn largest_excess(v: &[(Pair, PairForce)]) -> f64 {
    v.iter().map(|(_, pf)| pf.excess).fold(f64::NEG_INFINITY, f64::max)
}

/// Equal bits, except that +0.0 and −0.0 count as equal (the passes may differ in
/// the sign of a zero contribution, which no sum sees: sums start at +0.0).
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a == 0.0 && b == 0.0)
}

struct Random {
    pos: Vec<DVec2>,
    vel: Vec<DVec2>,
    vel_n: Vec<DVec2>,
    omega: Vec<f64>,
    radius: Vec<f64>,
    pairs: Vec<Pair>,
}

/// `n` pairs of disks `(2k, 2k+1)` in a box of width 10: separations from
/// coincident to apart, some across the seam, histories from small to far beyond
/// the Coulomb bound.
fn random_pairs(n: usize, seed: u64) -> Random {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let width = 10.0;
    let (mut pos, mut vel, mut vel_n, mut omega, mut radius, mut pairs) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for k in 0..n {
        let (ri, rj) = (rng.random_range(0.5..1.0), rng.random_range(0.5..1.0));
        let xi: f64 = rng.random_range(0.0..width);
        let zi: f64 = rng.random_range(0.0..5.0);
        let case = k % 8;
        let d = match case {
            0 => 0.0,                                         // coincident centres
            1 => (ri + rj) * rng.random_range(1.0..1.3),      // apart
            _ => (ri + rj) * rng.random_range(0.97..0.99999), // touching
        };
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        // Some pairs straddle the seam at x = 0.
        let xi = if case == 3 { 0.2 } else { xi };
        let xj = (xi - d * a.cos()).rem_euclid(width);
        let zj = zi - d * a.sin();
        pos.extend([DVec2::new(xi, zi), DVec2::new(xj, zj)]);
        for _ in 0..2 {
            vel.push(DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
            vel_n.push(DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
            omega.push(rng.random_range(-2.0..2.0));
        }
        radius.extend([ri, rj]);
        // Springs from well inside to far beyond the bound (1.5e4 * 0.03 * 0.5 = 225 N).
        let xi_hist = rng.random_range(-0.05..0.05);
        pairs.push(Pair {
            i: 2 * k as u32,
            j: 2 * k as u32 + 1,
            gamma: rng.random_range(0.0..200.0),
            xi: xi_hist,
            mu: if case == 4 { 0.0 } else { 0.5 },
        });
    }
    Random { pos, vel, vel_n, omega, radius, pairs }
}

fn law_of(clamp: bool) -> Law {
    Law::new(&ContactParams { clamp_normal: clamp, ..ContactParams::default() })
}

/// The scalar function on pair `k`, as the force passes gather it.
fn scalar<const F: bool>(r: &Random, bx: &PeriodicBox, law: &Law, pair: &Pair, dt: f64) -> contact::PairLaw {
    let (i, j) = (pair.i as usize, pair.j as usize);
    let p = PairInput {
        dx: bx.min_image_x(r.pos[i].x - r.pos[j].x),
        dz: r.pos[i].y - r.pos[j].y,
        rs: r.radius[i] + r.radius[j],
        dvn: r.vel_n[i] - r.vel_n[j],
        dv: r.vel[i] - r.vel[j],
        w: r.radius[i] * r.omega[i] + r.radius[j] * r.omega[j],
        gamma: pair.gamma,
        xi: pair.xi,
        mu: pair.mu,
    };
    let g = contact::pair_geometry(p.dx, p.dz, p.rs);
    contact::pair_law::<F>(&p, &g, law, dt)
}

fn check_kernel<const F: bool>(clamp: bool, dt: f64, force_scalar: bool) -> (usize, usize) {
    let r = random_pairs(1003, 7 + clamp as u64);
    let bx = PeriodicBox::new(10.0);
    let law = Law { force_scalar, ..law_of(clamp) };
    let parts = Particles::all(&r.pos, &r.vel, &r.vel_n, &r.omega, &r.radius);
    let mut pairs = r.pairs.clone();
    let mut sink = Collect(vec![]);
    let excess = contact::block_forces::<F, false>(&mut pairs, &parts, &bx, &law, dt, 0.25, &mut sink);
    assert_eq!(sink.0.len(), r.pairs.len());
    // The kernel's excess is the largest of the pairs', each the law's (below).
    assert_eq!(excess.to_bits(), largest_excess(&sink.0).to_bits());
    let (mut touching, mut sliding) = (0, 0);
    for (k, (after, pf)) in sink.0.iter().enumerate() {
        let want = scalar::<F>(&r, &bx, &law, &r.pairs[k], dt);
        let ok = same(pf.f.x, want.f.x) && same(pf.f.y, want.f.y) && same(pf.ft, want.ft) && same(after.xi, want.xi);
        assert!(ok, "pair {k}: kernel {pf:?} xi {}, scalar function {want:?}", after.xi);
        // The torques −R F_t, as the scatter subtracted R F_t before (bit for bit).
        let (ri, rj) = (r.radius[after.i as usize], r.radius[after.j as usize]);
        let torques = if F { (-(ri * want.ft), -(rj * want.ft)) } else { (0.0, 0.0) };
        assert!(same(pf.ti, torques.0) && same(pf.tj, torques.1), "pair {k}: torque terms {pf:?}, want {torques:?}");
        assert!(pf.f.is_finite(), "pair {k}: non-finite force {pf:?}");
        let bound = want.overlap - 0.25 * ri.min(rj);
        assert!(same(pf.excess, bound), "pair {k}: excess {}, the law's {bound}", pf.excess);
        assert_eq!(pairs[k].xi.to_bits(), after.xi.to_bits());
        touching += (want.fnorm != 0.0) as usize;
        sliding += want.sliding as usize;
    }
    (touching, sliding)
}

/// The excess the kernel returns is the largest of its pairs' on any run of them:
/// whole AVX groups, the scalar tail alone, both; through either force pass.
#[test]
fn the_kernel_returns_the_largest_excess_of_any_run() {
    let r = random_pairs(400, 11);
    let bx = PeriodicBox::new(10.0);
    let parts = Particles::all(&r.pos, &r.vel, &r.vel_n, &r.omega, &r.radius);
    for force_scalar in [false, true] {
        let law = Law { force_scalar, ..law_of(false) };
        // Runs that start past the coincident pairs (every 8th, from pair 0) too, so
        // that the largest is not always one of theirs.
        for (start, len) in [(1, 1), (1, 3), (1, 7), (9, 4), (9, 33), (17, 64), (1, 300), (0, 400)] {
            let mut run = Collect(vec![]);
            let mut pairs = r.pairs[start..start + len].to_vec();
            let got = contact::block_forces::<true, false>(&mut pairs, &parts, &bx, &law, 1e-3, 0.25, &mut run);
            let want = largest_excess(&run.0);
            assert!(want.is_finite(), "a run of pairs has an excess");
            assert_eq!(got.to_bits(), want.to_bits(), "pairs {start}..{} (scalar {force_scalar})", start + len);
        }
    }
}

#[test]
fn avx_pass_is_the_scalar_law_bit_for_bit() {
    let avx = cfg!(target_arch = "x86_64") && std::arch::is_x86_feature_detected!("avx");
    for clamp in [false, true] {
        for dt in [0.0, 1e-3] {
            for force_scalar in [false, true] {
                let before = contact::avx_pairs_on_this_thread();
                let (touching, sliding) = check_kernel::<true>(clamp, dt, force_scalar);
                let ran = contact::avx_pairs_on_this_thread() - before;
                // 1003 pairs: the AVX pass takes the first 1000, the scalar pass the last 3.
                let expected = if avx && !force_scalar { 1000 } else { 0 };
                assert_eq!(ran, expected, "AVX pairs evaluated (clamp {clamp}, dt {dt}, scalar {force_scalar})");
                // The inputs reach the branches the comparison is about.
                assert!(touching > 600 && sliding > 100, "touching {touching}, sliding {sliding}");
                check_kernel::<false>(clamp, dt, force_scalar);
            }
        }
    }
}

#[test]
fn report_has_no_nan_for_coincident_centres() {
    let mut s = Scene::new(10.0, 0.0, 1.0, ContactParams::default()).unwrap();
    s.add_disks(&[3.0, 3.0], &[2.0, 2.0], &[0.5, 0.6], None, &[false, false]).unwrap();
    let sim = Simulation::new(&s, Options { max_overlap: 10.0, ..Default::default() }).unwrap();
    let c = sim.contacts();
    assert_eq!(c.len(), 1);
    // n = 0: no direction, so no force, as in the kernel.
    assert!(c[0].f == DVec2::ZERO && c[0].n == DVec2::ZERO, "{:?}", c[0]);
}

/// A falling pile on a fixed floor, stopped mid-fall (contacts touching, sliding,
/// opening), velocities kept.
fn stirred_pile(threads: usize, scalar: bool) -> Simulation {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let width = 24.0;
    let mut s = Scene::new(width, 1.0, 1.0, ContactParams::default()).unwrap();
    let nf = 20;
    let xs: Vec<f64> = (0..nf).map(|k| (k as f64 + 0.5) * width / nf as f64).collect();
    s.add_disks(&xs, &vec![0.0; nf], &vec![0.58; nf], None, &vec![true; nf]).unwrap();
    let (mut x, mut z, mut r) = (vec![], vec![], vec![]);
    for k in 0..200 {
        x.push((k % 11) as f64 * 2.15 + 1.1 + rng.random_range(-0.05..0.05));
        z.push(1.6 + (k / 11) as f64 * 2.05);
        r.push(rng.random_range(0.5..1.0));
    }
    s.add_disks(&x, &z, &r, None, &vec![false; x.len()]).unwrap();
    let opts = Options { threads: Some(threads), scalar_kernel: scalar, ..Default::default() };
    let mut sim = Simulation::new(&s, opts).unwrap();
    sim.run(30_000).unwrap();
    sim
}

#[test]
fn simulation_runs_the_avx_pass_where_the_cpu_has_it() {
    // A serial run (one thread) evaluates its pairs on the one thread of its pool.
    let avx = cfg!(target_arch = "x86_64") && std::arch::is_x86_feature_detected!("avx");
    for scalar in [false, true] {
        // A run steps on a thread of the simulation's pool (of one thread here): the
        // count is read there.
        let mut sim = stirred_pile(1, scalar);
        let before = sim.install(contact::avx_pairs_on_this_thread);
        sim.run(10).unwrap();
        let ran = sim.install(contact::avx_pairs_on_this_thread) - before;
        if avx && !scalar {
            // At least every candidate pair, rounded down to whole quads, of the last step.
            assert!(ran >= (sim.pair_count() / 4 * 4) as u64, "AVX pass ran on {ran} pairs");
        } else {
            assert_eq!(ran, 0, "the scalar kernel ran the AVX pass");
        }
        assert!(sim.net_forces().unwrap().iter().all(|f| f.is_finite()));
    }
}

#[test]
fn contact_report_is_the_law_the_engine_sums() {
    // Before any evaluation of the edited state, the report sees the stored history;
    // the engine's net forces then evaluate the same state (history not advanced)
    // with the same function: weight plus the report's forces, summed in the
    // engine's pair order (its internal order of the disks; a pair it holds the
    // other way round is reported turned, with f negated), are the net forces bit
    // for bit, and the torques likewise.
    for scalar in [false, true] {
        let mut sim = stirred_pile(1, scalar);
        let v = sim.velocities();
        sim.set_velocities(&v).unwrap(); // marks the forces stale
        let report = sim.contacts();
        let n_sliding = report.iter().filter(|c| c.sliding).count();
        assert!(n_sliding > 0 && report.len() > 200, "{} contacts, {n_sliding} sliding", report.len());
        let n = sim.len();
        let (fixed, mass, radius) = (sim.fixed(), sim.mass(), sim.radius());
        // The engine's order: internal disk k is user disk order[k].
        let order: Vec<usize> = sim.internal_order().iter().map(|&u| u as usize).collect();
        let mut slot = vec![0; n];
        for (k, &u) in order.iter().enumerate() {
            slot[u] = k;
        }
        let mut pairs: Vec<(usize, usize, DVec2, f64)> = report
            .iter()
            .map(|c| {
                let (a, b) = (slot[c.i as usize], slot[c.j as usize]);
                if a < b { (a, b, c.f, c.ft) } else { (b, a, -c.f, c.ft) }
            })
            .collect();
        pairs.sort_by_key(|p| (p.0, p.1));
        let mut f: Vec<DVec2> =
            order.iter().map(|&u| if fixed[u] { DVec2::ZERO } else { DVec2::new(0.0, -mass[u]) }).collect();
        let mut t = vec![0.0; n];
        for &(a, b, fc, ft) in &pairs {
            f[a] += fc;
            f[b] -= fc;
            t[a] -= radius[order[a]] * ft;
            t[b] -= radius[order[b]] * ft;
        }
        let (net_f, net_t) = (sim.net_forces().unwrap(), sim.net_torques().unwrap());
        let internal_f: Vec<DVec2> = order.iter().map(|&u| net_f[u]).collect();
        let internal_t: Vec<f64> = order.iter().map(|&u| net_t[u]).collect();
        assert_eq!(internal_f, f);
        assert_eq!(internal_t, t);
        // The order is the engine's own, not the given one.
        assert!(order.iter().enumerate().any(|(k, &u)| k != u), "the pile should be sorted in space");
    }
}

/// The checked kernel refuses a pair that names a disk beyond the particle arrays
/// (the unchecked one, which the engine calls on its own pair list, would read
/// outside them), in both force passes and as a span.
#[test]
fn block_forces_refuses_pairs_outside_the_arrays() {
    let r = random_pairs(64, 3);
    let bx = PeriodicBox::new(10.0);
    let n = r.radius.len() as u32;
    for force_scalar in [false, true] {
        let law = Law { force_scalar, ..law_of(false) };
        for (i, j) in [(0, n), (n, n + 1), (n - 1, u32::MAX)] {
            let parts = Particles::all(&r.pos, &r.vel, &r.vel_n, &r.omega, &r.radius);
            let mut pairs = r.pairs.clone();
            pairs[5].i = i;
            pairs[5].j = j;
            let got = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                contact::block_forces::<true, false>(&mut pairs, &parts, &bx, &law, 1e-3, 0.25, &mut Collect(vec![]))
            }));
            let msg = *got.expect_err("an out-of-range pair must panic").downcast::<String>().unwrap();
            assert!(msg.contains(&format!("pair ({i}, {j})")), "{msg}");
        }
    }
    // As a span of disks 8..40: a pair before it, or with j in the span's tail
    // beyond its arrays, is refused; a j at or beyond `end` stands for a cross pair.
    let (a, b) = (8usize, 40usize);
    let span = Particles {
        first: a,
        end: b,
        ..Particles::all(&r.pos[a..b], &r.vel[a..b], &r.vel_n[a..b], &r.omega[a..b], &r.radius)
    };
    let pair = |i: u32, j: u32| Pair { i, j, ..r.pairs[0] };
    assert!(span.holds::<true>(&pair(8, 39)));
    assert!(span.holds::<true>(&pair(39, 50)), "a cross pair reads disk i only");
    assert!(!span.holds::<true>(&pair(7, 9)), "i before the span");
    assert!(!span.holds::<true>(&pair(8, n)), "j beyond the radii");
    let short = Particles { end: usize::MAX, ..span };
    assert!(!short.holds::<true>(&pair(8, 45)), "j beyond the span's arrays");
}
