//! Physics tests of the DEM engine against analytic solutions and exact invariants.

mod common;

use glam::DVec2;
use granrs::neighbor::Finder;
use granrs::relax::{self, Method, RelaxOptions};
use granrs::{ContactParams, Options, Scene, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn params(mu: f64, zeta: f64) -> ContactParams {
    ContactParams { mu, damping_ratio: zeta, ..ContactParams::default() }
}

/// Two free disks of radius 0.5 approaching head-on with relative speed `2 v`.
fn pair_scene(zeta: f64, v: f64) -> Simulation {
    let mut s = Scene::new(20.0, 0.0, 1.0, params(0.0, zeta)).unwrap();
    s.add_disks(&[5.0, 6.2], &[1.0, 1.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    sim.set_velocities(&[DVec2::new(v, 0.0), DVec2::new(-v, 0.0)]).unwrap();
    sim
}

#[test]
fn restitution_matches_damped_oscillator() {
    // e = exp(−π ζ / sqrt(1 − ζ²)) for a linear spring-dashpot whose contact ends at
    // δ = 0 (the normal force is not clamped). Discretisation error: the force jumps
    // by −γ v_n when the contact ends (and the contact starts) somewhere inside a
    // step, which makes the outgoing speed first-order accurate with a relative error
    // below π ζ Δt/t_c (a standalone integration of the same scheme shows the same
    // erratic, phase-dependent error); the undamped part is O((Δt/t_c)²) < 1e−4.
    for &zeta in &[0.0, 0.05, 0.2, 0.5, 0.8] {
        for factor in [50.0, 200.0] {
            let v = 0.1;
            let mut sim = pair_scene(zeta, v);
            sim.set_dt(sim.contact_time() / factor, false).unwrap();
            let steps = ((20.0 * sim.contact_time() + 0.2 / v) / sim.dt()) as u64;
            sim.run(steps).unwrap();
            let vout = sim.velocities()[1].x - sim.velocities()[0].x;
            let e = vout / (2.0 * v);
            let expected = (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
            let bound = std::f64::consts::PI * zeta / factor + 1e-4;
            assert!(
                (e - expected).abs() <= bound * expected,
                "zeta {zeta}, dt = t_c/{factor}: restitution {e}, expected {expected} (bound {bound})"
            );
            // Momentum is conserved exactly by pairwise forces.
            let p = sim.velocities()[0] * sim.mass()[0] + sim.velocities()[1] * sim.mass()[1];
            assert!(p.length() < 1e-15, "momentum {p}");
        }
    }
}

#[test]
fn undamped_collision_conserves_energy() {
    let v = 0.2;
    let mut sim = pair_scene(0.0, v);
    let e0 = sim.kinetic_energy();
    sim.run(20_000).unwrap();
    let e1 = sim.kinetic_energy() + sim.elastic_energy();
    // After the contact has ended, velocity Verlet leaves an O(Δt²) error in the
    // outgoing speed: (π/50)²/8 ≈ 5e−4 of the energy at worst.
    assert!((e1 - e0).abs() / e0 < 5e-4, "energy {e0} -> {e1}");
}

/// A free disk of radius `r` on a fixed disk of radius `big` (nearly flat),
/// placed at polar angle `theta` from the top, at the static overlap.
fn disk_on_big_disk(mu: f64, theta: f64) -> Simulation {
    let (big, r) = (2000.0, 0.5);
    let mut s = Scene::new(1e5, 1.0, 1.0, params(mu, 1.0)).unwrap();
    let m = std::f64::consts::PI * r * r;
    let overlap = m * theta.cos() / s.contact.kn;
    let d = big + r - overlap;
    s.add_disks(&[5e4, 5e4 + d * theta.sin()], &[-big, -big + d * theta.cos()], &[big, r], None, &[true, false])
        .unwrap();
    Simulation::new(&s, Options::default()).unwrap()
}

#[test]
fn sliding_disk_decelerates_at_mu_g_then_rolls_at_two_thirds_speed() {
    let (mu, v0) = (0.5, 1.0);
    let mut sim = disk_on_big_disk(mu, 0.0);
    let mut v = sim.velocities().to_vec();
    v[1] = DVec2::new(v0, 0.0);
    sim.set_velocities(&v).unwrap();
    // Sliding phase: translational deceleration μg, so after t the speed is v0 − μ g t
    // until t* = v0 / (3 μ g), when v = ω R (rolling without slipping) at v0·2/3.
    let t_probe = 0.5 * v0 / (3.0 * mu);
    let probe = (t_probe / sim.dt()) as u64;
    sim.run(probe).unwrap();
    let vx = sim.velocities()[1].x;
    let expected = v0 - mu * sim.time();
    // The spring needs a few contact times to load: 1e−3 of v0 covers it.
    assert!((vx - expected).abs() < 1e-3 * v0, "sliding: v {vx}, expected {expected}");
    sim.run(probe * 3).unwrap();
    let (vx, w) = (sim.velocities()[1].x, sim.omega()[1]);
    // The model has no tangential dashpot: when sliding stops, the tangential spring
    // (loaded to μ m g) keeps ringing at ω_t = sqrt(3 k_t / m) (the contact point of a
    // solid disk has inverse mass 1/m + R²/I = 3/m), so the speed oscillates about
    // 2/3 v0 with amplitude about μ g / ω_t, and the contact point about 0.
    let m = std::f64::consts::PI * 0.25;
    let ring = mu * 1.0 / (3.0 * ContactParams::default().kt / m).sqrt();
    assert!((vx - 2.0 / 3.0 * v0).abs() < 1.5 * ring, "rolling speed {vx}, expected {}", 2.0 / 3.0 * v0);
    // Rolling without slipping: the contact point is at rest, v = −ω R (ω < 0 is clockwise).
    assert!((vx + w * 0.5).abs() < 3.0 * ring, "contact point slips: v {vx}, ω R {}", w * 0.5);
}

#[test]
fn incline_rolls_without_slipping_below_the_friction_limit_and_slides_above() {
    // A solid disk on a slope θ rolls without slipping when tan θ ≤ 3 μ, with
    // acceleration (2/3) g sin θ; beyond, it slides with g (sin θ − μ cos θ).
    let mu: f64 = 0.2;
    for (theta, rolls) in [((1.5 * mu).atan(), true), ((6.0 * mu).atan(), false)] {
        let mut sim = disk_on_big_disk(mu, theta);
        let t = 0.5;
        sim.run((t / sim.dt()) as u64).unwrap();
        let v = sim.velocities()[1];
        let along = v.dot(DVec2::new(theta.cos(), -theta.sin()));
        let t = sim.time();
        let expected = if rolls { 2.0 / 3.0 * theta.sin() * t } else { (theta.sin() - mu * theta.cos()) * t };
        // The slope turns by the travelled distance / 2000 (< 1e−4 rad) and the
        // contact spring loads within a few t_c: 1% covers both.
        assert!((along - expected).abs() < 1e-2 * expected, "θ {theta}: v {along}, expected {expected}");
        let slip = along - (-sim.omega()[1] * 0.5);
        if rolls {
            // Rolling: the contact point rests but for the ringing of the undamped
            // tangential spring, amplitude ~ F_t/(m ω_t) with F_t = m g sin θ / 3.
            let m = std::f64::consts::PI * 0.25;
            let ring = theta.sin() / 3.0 / (3.0 * ContactParams::default().kt / m).sqrt();
            assert!(slip.abs() < 3.0 * ring, "θ {theta}: slips by {slip} (ringing bound {ring})");
        } else {
            assert!(slip > 0.2 * along, "θ {theta}: should slide, slip {slip}");
        }
    }
}

/// `n` random non-overlapping disks in a periodic box without gravity, random
/// velocities and spins.
fn gas(n: usize, mu: f64, zeta: f64, seed: u64) -> Simulation {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = (n as f64).sqrt().ceil() as usize;
    let width = side as f64 * 1.25;
    let mut s = Scene::new(width, 0.0, 1.0, params(mu, zeta)).unwrap();
    let (mut x, mut z, mut r) = (vec![], vec![], vec![]);
    for k in 0..n {
        x.push((k % side) as f64 * 1.25 + 0.6);
        z.push((k / side) as f64 * 1.25 + 0.6);
        r.push(rng.random_range(0.3..0.55));
    }
    s.add_disks(&x, &z, &r, None, &vec![false; n]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let v: Vec<DVec2> = (0..n).map(|_| DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))).collect();
    sim.set_velocities(&v).unwrap();
    let w: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
    sim.set_omega(&w).unwrap();
    sim
}

fn momentum(sim: &Simulation) -> DVec2 {
    sim.velocities().iter().zip(sim.mass()).map(|(v, m)| *v * m).sum()
}

#[test]
fn momentum_conserved_in_closed_periodic_system() {
    let mut sim = gas(400, 0.5, 0.3, 1);
    let p0 = momentum(&sim);
    sim.run(5_000).unwrap();
    let p1 = momentum(&sim);
    let scale: f64 = sim.velocities().iter().zip(sim.mass()).map(|(v, m)| v.length() * m).sum();
    // Pair forces cancel exactly in exact arithmetic; round-off of the sums only.
    assert!((p1 - p0).length() < 1e-12 * scale, "momentum {p0} -> {p1}");
}

#[test]
fn angular_momentum_conserved_for_a_cluster_away_from_the_seam() {
    // A cluster in a wide box never crosses the seam, so L about the origin is
    // defined. Frictionless: central forces conserve L to round-off.
    let mut sim = gas(100, 0.0, 0.2, 2);
    let mut s = Scene::new(1000.0, 0.0, 1.0, params(0.0, 0.2)).unwrap();
    let pos = sim.positions().to_vec();
    let x: Vec<f64> = pos.iter().map(|p| p.x + 400.0).collect();
    let z: Vec<f64> = pos.iter().map(|p| p.y).collect();
    s.add_disks(&x, &z, &sim.radius(), Some(&sim.mass()), &[false; 100]).unwrap();
    let v = sim.velocities().to_vec();
    sim = Simulation::new(&s, Options::default()).unwrap();
    sim.set_velocities(&v).unwrap();
    let l0 = common::angular_momentum(&sim);
    sim.run(3_000).unwrap();
    let l1 = common::angular_momentum(&sim);
    let scale: f64 =
        (0..sim.len()).map(|k| sim.mass()[k] * sim.positions()[k].length() * sim.velocities()[k].length()).sum();
    assert!((l1 - l0).abs() < 1e-12 * scale, "L {l0} -> {l1}");
}

#[test]
fn energy_drift_of_undamped_frictionless_run_is_bounded() {
    // 10⁵ steps of an elastic, frictionless gas: velocity Verlet is symplectic, so
    // the energy error oscillates at O((Δt/t_c)²) without secular drift. Measured:
    // max relative deviation about 1e−4; bound 1e−3.
    let mut sim = gas(200, 0.0, 0.0, 3);
    let e = |s: &Simulation| s.kinetic_energy() + s.elastic_energy();
    let e0 = e(&sim);
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        sim.run(1_000).unwrap();
        worst = worst.max((e(&sim) - e0).abs() / e0);
    }
    assert!(worst < 1e-3, "relative energy error {worst}");
}

/// A small pile: a floor of fixed disks at z = 0 and free disks on a loose lattice above.
fn pile(n_floor: usize, n_free: usize, seed: u64, mu: f64) -> Simulation {
    Simulation::new(&common::lattice_pile_scene(n_floor, n_free, seed, mu), Options::default()).unwrap()
}

#[test]
fn relaxed_pile_floor_carries_the_weight() {
    let mut sim = pile(30, 240, 4, 0.5);
    let rep =
        relax::relax(&mut sim, RelaxOptions { tol_force: 1e-9, tol_velocity: 1e-9, ..Default::default() }).unwrap();
    assert!(rep.converged, "{rep:?}");
    let weight: f64 = (0..sim.len()).filter(|&k| !sim.fixed()[k]).map(|k| sim.mass()[k] * sim.gravity()).sum();
    // Vertical contact force on the floor: minus the net force on the fixed disks
    // (they feel no gravity, so their net force is their contact force).
    let fixed: Vec<bool> = sim.fixed().to_vec();
    let on_floor: f64 = sim.net_forces().unwrap().iter().zip(&fixed).filter(|(_, f)| **f).map(|(f, _)| f.y).sum();
    // With every free disk's residual below 1e−9 <m>g, the balance is off by at most
    // N · 1e−9 of <m> g, i.e. 1e−9 of the weight: well inside 1e−6.
    assert!((-on_floor - weight).abs() < 1e-6 * weight, "floor {} vs weight {weight}", -on_floor);
}

#[test]
fn contact_across_the_seam_equals_contact_in_the_middle() {
    let sim_at = |x0: f64| {
        let mut s = Scene::new(10.0, 0.0, 1.0, params(0.5, 0.5)).unwrap();
        // Overlapping from the start (d ≈ 0.90 < 0.95) and pressed together.
        s.add_disks(&[x0, x0 + 0.85], &[1.0, 1.3], &[0.5, 0.45], None, &[false, false]).unwrap();
        let mut sim = Simulation::new(&s, Options::default()).unwrap();
        sim.set_velocities(&[DVec2::new(0.3, -0.1), DVec2::new(-0.2, 0.05)]).unwrap();
        sim.set_omega(&[0.7, -0.4]).unwrap();
        sim
    };
    let (mut a, mut b) = (sim_at(4.5), sim_at(9.6)); // b straddles x = 10 ≡ 0
    // The separation differs only by the rounding of positions near 4.5 and near 10
    // (one ulp, ~2e−15): relative force differences of order 1e−13 at most.
    let (ca, cb) = (a.contacts(), b.contacts());
    assert_eq!((ca.len(), cb.len()), (1, 1));
    assert!((ca[0].f - cb[0].f).length() < 1e-12 * ca[0].f.length(), "{:?} vs {:?}", ca[0].f, cb[0].f);
    // After 20 steps with friction and damping, still the same up to amplified rounding.
    a.run(20).unwrap();
    b.run(20).unwrap();
    let (ca, cb) = (a.contacts(), b.contacts());
    assert!((ca[0].f - cb[0].f).length() < 1e-9 * ca[0].f.length(), "{:?} vs {:?}", ca[0].f, cb[0].f);
    assert!((ca[0].ft - cb[0].ft).abs() < 1e-9 * ca[0].f.length());
    for k in 0..2 {
        assert!((a.velocities()[k] - b.velocities()[k]).length() < 1e-10);
        assert!((a.omega()[k] - b.omega()[k]).abs() < 1e-10);
    }
}

#[test]
fn bit_identical_for_one_and_two_threads() {
    let run = |threads| {
        let mut sim = pile(60, 2000, 5, 0.5);
        let mut sim2 = Simulation::new(
            &{
                let mut s = Scene::new(sim.width(), 1.0, 1.0, params(0.5, 1.0)).unwrap();
                let x: Vec<f64> = sim.positions().iter().map(|p| p.x).collect();
                let z: Vec<f64> = sim.positions().iter().map(|p| p.y).collect();
                s.add_disks(&x, &z, &sim.radius(), Some(&sim.mass()), &sim.fixed()).unwrap();
                s
            },
            // Thresholds 0: the parallel force and integration paths run from the first step.
            Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() },
        )
        .unwrap();
        std::mem::swap(&mut sim, &mut sim2);
        assert_eq!(sim.threads(), threads);
        sim.run(10_000).unwrap();
        (sim.positions().to_vec(), sim.velocities().to_vec(), sim.omega().to_vec(), sim.rebuild_count())
    };
    let one = run(1);
    let two = run(2);
    assert!(one.3 > 1, "the run should rebuild its neighbour list");
    assert_eq!(one, two, "1 and 2 threads differ");
}

#[test]
fn scalar_kernel_agrees_with_the_simd_kernel() {
    // A pile that falls and settles: touching, sliding and opening contacts with
    // history. The SIMD force pass (where the CPU has it) and the scalar fallback
    // do the same operations in the same order, so they agree exactly (`==` also
    // takes −0.0 for 0.0, the one difference the passes may have).
    let mut simd = pile(40, 600, 9, 0.5);
    let mut scalar = simd.clone();
    scalar.set_scalar_kernel(true);
    for _ in 0..3 {
        simd.run(2000).unwrap();
        scalar.run(2000).unwrap();
        assert_eq!(simd.positions(), scalar.positions());
        assert_eq!(simd.velocities(), scalar.velocities());
        assert_eq!(simd.omega(), scalar.omega());
        assert_eq!(simd.net_forces().unwrap(), scalar.net_forces().unwrap());
        assert_eq!(simd.net_torques().unwrap(), scalar.net_torques().unwrap());
        assert_eq!(simd.contacts(), scalar.contacts());
    }
    assert!(simd.contacts().iter().any(|c| c.sliding), "the pile should have sliding contacts");
}

#[test]
fn history_survives_rebuilds_and_is_cleared_when_contact_opens() {
    // Disk 1 rolls on disk 0 (fixed) with a loaded tangential spring; disk 2 is far
    // away. Run twice: once with disk 2 at rest (no rebuild), once with disk 2 flying
    // fast (a rebuild every step or two). The pair 0–1 must evolve bit-identically.
    let make = || {
        let mut s = Scene::new(50.0, 1.0, 1.0, params(0.5, 1.0)).unwrap();
        s.add_disks(&[10.0, 10.3, 30.0], &[0.0, 0.95, 5.0], &[0.5, 0.5, 0.5], None, &[true, false, false]).unwrap();
        let mut sim = Simulation::new(&s, Options::default()).unwrap();
        sim.run(500).unwrap();
        sim
    };
    let (mut calm, mut busy) = (make(), make());
    let mut v = busy.velocities().to_vec();
    v[2] = DVec2::new(300.0, 0.0);
    busy.set_velocities(&v).unwrap();
    let mut v = calm.velocities().to_vec();
    v[2] = DVec2::ZERO;
    calm.set_velocities(&v).unwrap();
    let r0 = (calm.rebuild_count(), busy.rebuild_count());
    calm.run(50).unwrap();
    busy.run(50).unwrap();
    assert!(busy.rebuild_count() >= r0.1 + 20, "disk 2 should force rebuilds");
    assert!(calm.rebuild_count() <= r0.0 + 1);
    let xi = |s: &Simulation| s.contacts().iter().find(|c| c.i == 0 && c.j == 1).map(|c| c.xi).expect("contact 0-1");
    assert!(xi(&calm) != 0.0);
    assert_eq!(xi(&calm).to_bits(), xi(&busy).to_bits(), "history changed across rebuilds");
    assert_eq!(calm.positions()[1], busy.positions()[1]);
    // Lift disk 1 off: the contact opens and its spring is forgotten.
    let mut v = busy.velocities().to_vec();
    v[1] = DVec2::new(0.0, 2.0);
    busy.set_velocities(&v).unwrap();
    busy.run(200).unwrap();
    assert!(busy.contacts().iter().all(|c| !(c.i == 0 && c.j == 1)));
    assert!(busy.pairs_history().iter().all(|&(i, j, xi)| !(i == 0 && j == 1) || xi == 0.0));
}

#[test]
fn grid_and_bvh_find_identical_pairs() {
    use granrs::space::PeriodicBox;
    for seed in 0..6u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 3000;
        let width = [12.0, 40.0, 150.0][seed as usize % 3];
        let rmax = if seed % 2 == 0 { 1.0 } else { 5.0 };
        let bx = PeriodicBox::new(width);
        let pos: Vec<DVec2> =
            (0..n).map(|_| DVec2::new(rng.random_range(0.0..width), rng.random_range(-30.0..80.0))).collect();
        let radius: Vec<f64> = (0..n).map(|_| rng.random_range(0.1 * rmax..rmax)).collect();
        let fixed: Vec<bool> = (0..n).map(|_| rng.random_bool(0.1)).collect();
        let skin = 0.15;
        let a = Finder::Grid.find(&bx, &pos, &radius, &fixed, skin);
        let b = Finder::Bvh.find(&bx, &pos, &radius, &fixed, skin);
        assert!(!a.is_empty());
        assert!(a.windows(2).all(|w| w[0] < w[1]), "grid pairs not sorted/unique");
        assert_eq!(a, b, "seed {seed}: grid and bvh differ");
        // and a brute-force check of a sample
        for &(i, j) in a.iter().take(200) {
            let d = bx.delta(pos[i as usize], pos[j as usize]).length();
            assert!(d < radius[i as usize] + radius[j as usize] + skin);
        }
    }
}

#[test]
fn step_above_stability_limit_is_refused_unless_forced() {
    let mut s = Scene::new(20.0, 0.0, 1.0, params(0.5, 1.0)).unwrap();
    s.add_disks(&[5.0, 6.0], &[1.0, 1.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let probe = Simulation::new(&s, Options::default()).unwrap();
    let limit = probe.dt_limit();
    assert!((probe.dt() - probe.contact_time() / 50.0).abs() < 1e-15);
    let err = Simulation::new(&s, Options { dt: Some(1.01 * limit), ..Default::default() }).err().unwrap();
    assert!(err.to_string().contains("stability limit"), "{err}");
    assert!(Simulation::new(&s, Options { dt: Some(1.01 * limit), force_dt: true, ..Default::default() }).is_ok());
}

#[test]
fn blow_up_is_an_error_naming_step_and_disk_not_nan() {
    let mut sim = {
        let mut s = Scene::new(20.0, 0.0, 1.0, params(0.5, 0.0)).unwrap();
        s.add_disks(&[5.0, 5.9], &[1.0, 1.0], &[0.5, 0.5], None, &[false, false]).unwrap();
        Simulation::new(&s, Options { dt: Some(0.05), force_dt: true, ..Default::default() }).unwrap()
    };
    let before = sim.positions().to_vec();
    let err = sim.run(1000).unwrap_err();
    match &err {
        granrs::Error::Instability { step, particle, .. } => {
            assert!(*step >= 1 && *particle < 2, "{err}");
        }
        e => panic!("expected an instability, got {e}"),
    }
    assert_eq!(sim.positions(), &before[..], "state must roll back to before the failed run");
    assert!(sim.positions().iter().all(|p| p.is_finite()));
}

#[test]
fn relaxation_methods_all_reach_the_static_state() {
    for method in [Method::Fire, Method::LocalDamping(0.3), Method::Viscous] {
        let mut sim = pile(20, 100, 6, 0.5);
        let rep = relax::relax(&mut sim, RelaxOptions { method, max_steps: 2_000_000, ..Default::default() }).unwrap();
        assert!(rep.converged, "{method:?}: {rep:?}");
        assert!(rep.residuals.max_force < 1e-4 && rep.residuals.max_velocity < 1e-5);
        assert!((sim.dt() - sim.contact_time() / 50.0).abs() < 1e-15, "relax must restore dt");
    }
}

#[test]
fn frictionless_scene_keeps_no_history() {
    let mut sim = pile(20, 100, 7, 0.0);
    assert!(!sim.frictional());
    sim.run(5_000).unwrap();
    assert!(sim.omega().iter().all(|w| *w == 0.0));
    assert!(sim.pairs_history().iter().all(|h| h.2 == 0.0));
}

/// Two free disks pressed together by opposite loads, at their static overlap, with
/// a small perturbation (and a spin, to excite the tangential mode).
fn pressed_pair(zeta: f64, mu: f64, dt: f64) -> Simulation {
    let mut s = Scene::new(20.0, 0.0, 1.0, params(mu, zeta)).unwrap();
    let f = 2.0;
    let d = 1.0 - f / s.contact.kn;
    s.add_disks(&[5.0, 5.0 + d], &[1.0, 1.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options { dt: Some(dt), force_dt: true, ..Default::default() }).unwrap();
    sim.apply_force(&[0, 1], &[DVec2::new(f, 0.0), DVec2::new(-f, 0.0)], 0.0).unwrap();
    sim.set_velocities(&[DVec2::new(1e-3, 0.0), DVec2::new(-1e-3, 0.0)]).unwrap();
    if mu > 0.0 {
        sim.set_omega(&[1e-3, 0.0]).unwrap();
    }
    sim
}

#[test]
fn empirical_stability_limit_matches_the_stated_one() {
    // 5% below the stated limit a small perturbation of the pressed pair stays
    // bounded (undamped) or dies out (damped) over 20,000 steps; 5% above it, it
    // grows: the run stops with an instability error, or (damped: the growing
    // oscillation opens the contact and settles into chatter) the relative speed
    // stays at or above its initial value instead of decaying. Frictionless
    // ζ = 0, 0.5, 1 probe the normal-mode formula. (The tangential one is not probed
    // here: with friction the pressed pair buckles — a compressed dumbbell is
    // unstable to rotation — which is physics, not the integrator.)
    let v0 = 2e-3;
    let speed = |s: &Simulation| (s.velocities()[0] - s.velocities()[1]).length() + (s.omega()[0] * 0.5).abs();
    for (zeta, mu) in [(0.0, 0.0), (0.5, 0.0), (1.0, 0.0)] {
        let limit = pressed_pair(zeta, mu, 1e-6).dt_limit();
        let mut below = pressed_pair(zeta, mu, 0.95 * limit);
        below.run(20_000).unwrap_or_else(|e| panic!("ζ {zeta}, μ {mu}: unstable below the limit: {e}"));
        let vb = speed(&below);
        if zeta > 0.0 {
            assert!(vb < 1e-9 * v0, "ζ {zeta}, μ {mu}: perturbation did not decay below the limit ({vb})");
        } else {
            assert!(vb < 3.0 * v0, "ζ {zeta}, μ {mu}: perturbation grew below the limit ({vb})");
        }
        let mut above = pressed_pair(zeta, mu, 1.05 * limit);
        match above.run(20_000) {
            Err(granrs::Error::Instability { .. }) => {}
            Err(e) => panic!("ζ {zeta}, μ {mu}: unexpected error {e}"),
            Ok(()) => {
                let va = speed(&above);
                assert!(va > 0.5 * v0, "ζ {zeta}, μ {mu}: stable 5% above the stated limit ({va})");
            }
        }
    }
}

#[test]
fn friction_with_fixed_disks_can_differ_from_friction_between_grains() {
    // `mu_fixed` sets the friction of contacts with fixed disks only. A disk that
    // would roll on the fixed disk (tan θ < 3 μ) slides without friction when
    // mu_fixed = 0: acceleration g sin θ, no spin. Two free disks in the same scene
    // keep their friction: rolling contact, spin picked up.
    let (mu, theta) = (0.5f64, 0.3f64);
    let (big, r) = (2000.0, 0.5);
    let p = ContactParams { mu, mu_fixed: Some(0.0), ..ContactParams::default() };
    let mut s = Scene::new(1e5, 1.0, 1.0, p).unwrap();
    let m = std::f64::consts::PI * r * r;
    let d = big + r - m * theta.cos() / s.contact.kn;
    s.add_disks(&[5e4, 5e4 + d * theta.sin()], &[-big, -big + d * theta.cos()], &[big, r], None, &[true, false])
        .unwrap();
    // A free pair far away: disk 3 pressed sideways onto disk 2 while spinning.
    s.add_disks(&[1e3, 1e3 + 0.999], &[500.0, 500.0], &[0.5, 0.5], None, &[false, false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    assert!(sim.frictional());
    let mut w = vec![0.0; 4];
    w[3] = 5.0;
    sim.set_omega(&w).unwrap();
    sim.run((0.5 / sim.dt()) as u64).unwrap();
    let along = sim.velocities()[1].dot(DVec2::new(theta.cos(), -theta.sin()));
    let expected = theta.sin() * sim.time();
    assert!((along - expected).abs() < 1e-3 * expected, "frictionless floor: v {along}, expected {expected}");
    assert_eq!(sim.omega()[1], 0.0, "no torque from a frictionless contact");
    // Free fall of the pair (no floor under it) with friction between them: the
    // spinning disk drags its neighbour's spin the other way.
    assert!(sim.omega()[2] != 0.0, "grain-grain friction must act");
    // Validation names the value.
    s.contact.mu_fixed = Some(-1.0);
    let err = Simulation::new(&s, Options::default()).err().expect("a negative mu_fixed must be refused");
    assert!(err.to_string().contains("mu_fixed = -1"), "{err}");
}
