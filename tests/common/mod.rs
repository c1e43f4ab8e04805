//! Helpers shared by the Rust integration tests (each test file includes this module
//! with `mod common;` and uses what it needs).
#![allow(dead_code)]

use granrs::Simulation;
use rand::Rng;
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
