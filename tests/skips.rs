//! Each skip a scene chooses (frictionless kernel, no weight pass, fixed disks not
//! integrated, no neighbour rebuild at rest) gives the same results, bit for bit,
//! as the general path it replaces. The general path is run by turning the skip
//! off in `Options::skips`; everything else is the same. `==` on `f64` takes
//! −0.0 for 0.0, the one difference the paths may have (a zero tangential force
//! of the frictional kernel at `mu = 0` has a sign).

mod common;

use glam::DVec2;
use granrs::relax::{self, RelaxOptions};
use granrs::{ContactParams, Options, Scene, Simulation, Skips};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A floor of `n_floor` fixed disks under `n_free` disks on a loose lattice (they
/// fall, collide and settle when `gravity` is on); random initial velocities so
/// that the disks collide even without gravity.
fn pile_scene(n_floor: usize, n_free: usize, seed: u64, mu: f64, gravity: f64) -> (Scene, Vec<DVec2>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (rmin, rmax) = (0.5, 1.0);
    let (xs, rs, x) = common::floor_row(&mut rng, n_floor);
    let params = ContactParams { mu, damping_ratio: 0.7, ..ContactParams::default() };
    let mut s = Scene::new(x, gravity, 1.0, params).unwrap();
    s.add_disks(&xs, &vec![0.0; n_floor], &rs, None, &vec![true; n_floor]).unwrap();
    let per_row = (x / 2.1).floor() as usize;
    let (mut fx, mut fz, mut fr) = (vec![], vec![], vec![]);
    for k in 0..n_free {
        fx.push((k % per_row) as f64 * 2.1 + 1.05);
        fz.push(2.2 + (k / per_row) as f64 * 2.1);
        fr.push(rng.random_range(rmin..rmax));
    }
    s.add_disks(&fx, &fz, &fr, None, &vec![false; n_free]).unwrap();
    let mut v = vec![DVec2::ZERO; n_floor];
    v.extend((0..n_free).map(|_| DVec2::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5))));
    (s, v)
}

fn start(scene: &Scene, v: &[DVec2], skips: Skips) -> Simulation {
    let mut sim = Simulation::new(scene, Options { skips, ..Options::default() }).unwrap();
    sim.set_velocities(v).unwrap();
    sim
}

type State = (Vec<DVec2>, Vec<DVec2>, Vec<f64>, Vec<DVec2>);

fn state(sim: &mut Simulation) -> State {
    let f = sim.net_forces().unwrap().to_vec();
    (sim.positions().to_vec(), sim.velocities().to_vec(), sim.omega().to_vec(), f)
}

const CHUNK: u64 = 2000;

/// Runs the same scene with `skips` and with `general`, comparing the full state
/// every `CHUNK` steps; returns both simulations and the most contacts seen at a check.
fn compare(scene: &Scene, v: &[DVec2], skips: Skips, general: Skips, chunks: u64) -> (Simulation, Simulation, usize) {
    let (mut a, mut b) = (start(scene, v, skips), start(scene, v, general));
    let mut most = 0;
    for c in 0..chunks {
        a.run(CHUNK).unwrap();
        b.run(CHUNK).unwrap();
        assert!(state(&mut a) == state(&mut b), "skip and general path differ after {} steps", (c + 1) * CHUNK);
        most = most.max(a.contacts().len());
    }
    (a, b, most)
}

#[test]
fn frictionless_kernel_equals_the_frictional_kernel_at_mu_zero() {
    let (scene, v) = pile_scene(20, 150, 1, 0.0, 1.0);
    let general = Skips { friction: false, ..Skips::ALL };
    let (mut a, mut b, most) = compare(&scene, &v, Skips::ALL, general, 8);
    assert!(!a.frictional() && b.frictional(), "the general path must run the frictional kernel");
    assert!(b.omega().iter().all(|w| *w == 0.0), "no torque without friction");
    assert!(most > 100, "the pile should have landed ({most} contacts)");
    // Relaxation (FIRE mixes the spins in when the kernel is frictional) also agrees.
    let opts = RelaxOptions { tol_force: 1e-6, tol_velocity: 1e-7, ..Default::default() };
    let (ra, rb) = (relax::relax(&mut a, opts.clone()).unwrap(), relax::relax(&mut b, opts).unwrap());
    assert!(ra.converged && rb.converged);
    assert_eq!(ra.steps, rb.steps);
    assert!(state(&mut a) == state(&mut b));
}

#[test]
fn no_weight_pass_without_gravity_equals_the_general_path() {
    let (scene, v) = pile_scene(20, 150, 2, 0.5, 0.0);
    let general = Skips { gravity: false, ..Skips::ALL };
    let (_, _, most) = compare(&scene, &v, Skips::ALL, general, 4);
    assert!(most >= 2, "the gas should collide ({most} contacts)");
}

#[test]
fn fixed_disks_left_out_of_the_integrator_equal_the_general_path() {
    let (scene, v) = pile_scene(20, 150, 3, 0.5, 1.0);
    let general = Skips { fixed: false, ..Skips::ALL };
    let (a, b, most) = compare(&scene, &v, Skips::ALL, general, 8);
    assert!(most > 100, "the pile should have landed ({most} contacts)");
    // The floor is where it started, in both runs.
    let start = Simulation::new(&scene, Options::default()).unwrap();
    for k in 0..20 {
        assert_eq!(b.positions()[k], start.positions()[k]);
        assert_eq!(a.positions()[k], start.positions()[k]);
    }
}

#[test]
fn skin_rebuilds_equal_a_rebuild_every_step() {
    // A falling, settling pile: the skin-triggered rebuilds never miss a contact
    // (a list rebuilt every step is exact by construction).
    let (scene, v) = pile_scene(20, 150, 4, 0.5, 1.0);
    let general = Skips { rebuild: false, ..Skips::ALL };
    let (mut a, mut b, most) = compare(&scene, &v, Skips::ALL, general, 8);
    assert!(most > 100, "the pile should have landed ({most} contacts)");
    let steps = 8 * CHUNK;
    assert!(a.rebuild_count() > 5 && a.rebuild_count() < steps / 5, "rebuilds {}", a.rebuild_count());
    assert!(b.rebuild_count() >= steps);
    // At rest nothing rebuilds, and the static state is the same.
    let opts = RelaxOptions { tol_force: 1e-7, tol_velocity: 1e-8, ..Default::default() };
    relax::relax(&mut a, opts.clone()).unwrap();
    relax::relax(&mut b, opts).unwrap();
    let r0 = a.rebuild_count();
    a.run(2000).unwrap();
    b.run(2000).unwrap();
    assert_eq!(a.rebuild_count(), r0, "a packing at rest rebuilt its neighbour list");
    assert!(state(&mut a) == state(&mut b));
}

#[test]
fn every_skip_off_at_once_equals_every_skip_on() {
    // A frictionless, weightless gas over a fixed floor, pushed by ramped loads:
    // all four skips apply at once.
    let (scene, v) = pile_scene(20, 150, 5, 0.0, 0.0);
    let (mut a, mut b) = (start(&scene, &v, Skips::ALL), start(&scene, &v, Skips::NONE));
    let ids: Vec<usize> = (20..40).collect();
    let f = vec![DVec2::new(0.3, -1.0); ids.len()];
    a.apply_force(&ids, &f, 0.5).unwrap();
    b.apply_force(&ids, &f, 0.5).unwrap();
    for _ in 0..4 {
        a.run(CHUNK).unwrap();
        b.run(CHUNK).unwrap();
        assert!(state(&mut a) == state(&mut b));
    }
    assert_eq!(b.skips(), Skips::NONE);
}

#[test]
fn binned_coarse_graining_equals_visiting_every_contact() {
    use granrs::cg::{Kernel, Segment, stress_at, stress_at_with};
    // Random bonds in a periodic strip, a kernel narrower than the strip and one
    // wider than half of it: the binned field (each point visits the bonds within the
    // support) equals the sum over every bond and periodic image, up to the order of
    // the sums (terms are O(1), so 1e−12 absolute is round-off).
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let width = 30.0;
    let segs: Vec<Segment> = (0..400)
        .map(|_| {
            let a = DVec2::new(rng.random_range(0.0..width), rng.random_range(0.0..12.0));
            let ang: f64 = rng.random_range(0.0..6.3);
            let len = rng.random_range(0.5..2.0);
            let force = DVec2::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            Segment { a, b: a + len * DVec2::new(ang.cos(), ang.sin()), force }
        })
        .collect();
    let pts: Vec<DVec2> =
        (0..300).map(|_| DVec2::new(rng.random_range(-5.0..35.0), rng.random_range(-2.0..14.0))).collect();
    for (name, w) in [("gaussian", 0.7), ("gaussian", 4.0), ("heaviside", 1.5)] {
        let k = Kernel::new(name, w, None).unwrap();
        let binned = stress_at(&segs, width, &pts, &k).unwrap();
        let all = stress_at_with(&segs, width, &pts, &k, false).unwrap();
        let mut nonzero = 0;
        for (b, a) in binned.iter().zip(&all) {
            for c in 0..4 {
                assert!((b[c] - a[c]).abs() < 1e-12, "{name} w={w}: {b:?} vs {a:?}");
            }
            nonzero += (a[3] != 0.0) as usize;
        }
        assert!(nonzero > 100, "{name} w={w}: the points should see bonds");
    }
}
