//! Helpers shared by the Rust integration tests (each test file includes this module
//! with `mod common;` and uses what it needs).
#![allow(dead_code)]

use granrs::{ContactParams, Scene, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Orbital plus spin angular momentum about the origin, `Σ m r × v + I ω`, `I = m R²/2`.
pub fn angular_momentum(sim: &Simulation) -> f64 {
    (0..sim.len())
        .map(|k| {
            let (p, v, m, r) = (sim.positions()[k], sim.velocities()[k], sim.mass()[k], sim.radius()[k]);
            m * p.perp_dot(v) + 0.5 * m * r * r * sim.omega()[k]
        })
        .sum()
}

/// A floor of `n` non-touching disks at `z = 0`, radii uniform in `(1.2 R_min, R_max)`
/// with `R_min = 0.5`, `R_max = 1`, gaps of 0.05: their centres, radii and the width
/// they span (the periodic box's width).
pub fn floor_row(rng: &mut ChaCha8Rng, n: usize) -> (Vec<f64>, Vec<f64>, f64) {
    let (rmin, rmax) = (0.5, 1.0);
    let (mut xs, mut rs, mut x) = (vec![], vec![], 0.0);
    for _ in 0..n {
        let r = rng.random_range(1.2 * rmin..rmax);
        xs.push(x + r);
        rs.push(r);
        x += 2.0 * r + 0.05;
    }
    (xs, rs, x)
}

/// A small pile under gravity: `n_floor` fixed disks ([`floor_row`]) under `n_free`
/// disks on a loose, slightly jittered lattice above them (released from rest, they
/// fall, land and settle), friction `mu`, critical damping.
pub fn lattice_pile_scene(n_floor: usize, n_free: usize, seed: u64, mu: f64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (rmin, rmax) = (0.5, 1.0);
    let (xs, rs, width) = floor_row(&mut rng, n_floor);
    let params = ContactParams { mu, damping_ratio: 1.0, ..ContactParams::default() };
    let mut s = Scene::new(width, 1.0, 1.0, params).unwrap();
    s.add_disks(&xs, &vec![0.0; n_floor], &rs, None, &vec![true; n_floor]).unwrap();
    let per_row = (width / 2.1).floor() as usize;
    let (mut fx, mut fz, mut fr) = (vec![], vec![], vec![]);
    for k in 0..n_free {
        fx.push((k % per_row) as f64 * 2.1 + 1.05 + rng.random_range(-0.02..0.02));
        fz.push(2.5 + (k / per_row) as f64 * 2.1);
        fr.push(rng.random_range(rmin..rmax));
    }
    s.add_disks(&fx, &fz, &fr, None, &vec![false; n_free]).unwrap();
    s
}
