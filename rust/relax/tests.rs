//! The relaxation's tests: the residuals are the largest norms, and the fused passes give the separate passes' bits.

use super::*;
use crate::scene::{ContactParams, Scene};
use crate::simulation::{Options, Skips};

/// A small frictional pile under gravity: a floor of fixed disks and free disks
/// of random radii on a loose lattice above, released from rest (they fall, land,
/// bounce and settle, so FIRE restarts and the neighbour list is rebuilt).
fn pile(opts: Options) -> Simulation {
    pile_of(11, 12, opts)
}

/// [`pile`] with `per_row × rows` free disks.
pub(super) fn pile_of(per_row: usize, rows: usize, opts: Options) -> Simulation {
    let mut next = crate::xorshift(2024);
    let n_floor = 2 * per_row + 2;
    let width = 2.1 * per_row as f64;
    let params = ContactParams { mu: 0.5, damping_ratio: 1.0, ..ContactParams::default() };
    let mut s = Scene::new(width, 1.0, 1.0, params).unwrap();
    let xf: Vec<f64> = (0..n_floor).map(|k| (k as f64 + 0.5) * width / n_floor as f64).collect();
    s.add_disks(&xf, &vec![0.0; n_floor], &vec![0.45; n_floor], None, &vec![true; n_floor]).unwrap();
    let n = per_row * rows;
    let x: Vec<f64> = (0..n).map(|k| (k % per_row) as f64 * 2.1 + 1.05 + 0.04 * (next() - 0.5)).collect();
    let z: Vec<f64> = (0..n).map(|k| 1.6 + (k / per_row) as f64 * 2.1).collect();
    let r: Vec<f64> = (0..n).map(|_| 0.5 + 0.5 * next()).collect();
    s.add_disks(&x, &z, &r, None, &vec![false; n]).unwrap();
    Simulation::new(&s, opts).unwrap()
}

type Bits = (Vec<u64>, u64, u64, u64, Vec<TraceRow>);

/// Every bit of the state after a relaxation in chunks of `chunk` steps: positions,
/// velocities, spins, net forces and torques, contact history; steps, restarts,
/// rebuilds and the trace.
fn relaxed(opts: Options, method: Method, fire: Option<FireParams>, fused: bool, chunk: u64) -> Bits {
    let mut sim = pile(opts);
    let ro = RelaxOptions { method, fire, max_steps: 6_000, trace: true, ..Default::default() };
    let mut r = Relaxer::new(&sim, ro).unwrap();
    r.fused = fused;
    while !r.advance(&mut sim, chunk).unwrap() {}
    let rep = r.report(&sim);
    let (f, t) = (sim.net_forces().unwrap(), sim.net_torques().unwrap());
    let mut bits: Vec<u64> = vec![];
    for a in [sim.positions(), sim.velocities(), f] {
        bits.extend(a.iter().flat_map(|d| [d.x.to_bits(), d.y.to_bits()]));
    }
    for a in [sim.omega(), t] {
        bits.extend(a.iter().map(|x| x.to_bits()));
    }
    bits.extend(sim.pairs_history().iter().flat_map(|&(i, j, xi)| [u64::from(i), u64::from(j), xi.to_bits()]));
    (bits, rep.steps, rep.restarts, rep.rebuilds, r.trace().to_vec())
}

/// The residuals are the largest norms over the free disks, bit for bit.
#[test]
fn residuals_are_the_largest_norms() {
    let mut sim = pile(Options::default());
    sim.run(3000).unwrap();
    let got = residuals(&mut sim).unwrap();
    let (f, t) = (sim.net_forces().unwrap(), sim.net_torques().unwrap());
    let (v, w, rad) = (sim.velocities(), sim.omega(), sim.radius());
    let mut m = Residuals::default();
    for k in (0..sim.len()).filter(|&k| !sim.fixed()[k]) {
        m.max_force = m.max_force.max(f[k].length());
        m.max_torque = m.max_torque.max(t[k].abs() / rad[k]);
        m.max_velocity = m.max_velocity.max(v[k].length());
        m.max_omega = m.max_omega.max(w[k].abs() * rad[k]);
    }
    let g = sim.gravity();
    let (fs, vs) = (sim.mean_free_mass() * g, (g * sim.mean_diameter()).sqrt());
    let want = Residuals {
        max_force: m.max_force / fs,
        max_torque: m.max_torque / fs,
        max_velocity: m.max_velocity / vs,
        max_omega: m.max_omega / vs,
    };
    assert!(got.max_force > 0.0 && got.max_torque > 0.0 && got.max_velocity > 0.0 && got.max_omega > 0.0, "{got:?}");
    assert!(got == want, "{got:?} != {want:?}");
}

/// The fused passes (FIRE's power with the second half-kick; the deferred half-kick
/// of local damping and the dashpots) give the separate passes' bits, for every
/// method, in chunks that end between checks, on one thread and on two (the
/// parallel integrator), with the fixed-disk skip on and off.
#[test]
fn fused_passes_give_the_separate_passes_bits() {
    let one = Options { threads: Some(1), ..Default::default() };
    let two = Options { threads: Some(2), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
    let walk_fixed = Options { threads: Some(1), skips: Skips::disabling(&["fixed"]).unwrap(), ..Default::default() };
    let methods = [
        (Method::Fire, None),
        (Method::Fire, Some(FireParams { dt_max_factor: 1.0, ..FireParams::bitzek() })),
        (Method::Fire, Some(FireParams { per_disk_mixing: true, stop_uphill: true, ..FireParams::bitzek() })),
        (Method::Fire2, None),
        (Method::LocalDamping(0.3), None),
        (Method::Viscous, None),
    ];
    for (method, fire) in methods {
        let reference = relaxed(one.clone(), method, fire, false, 1000);
        assert!(reference.3 > 1, "{method:?}: the pile should rebuild its neighbour list");
        if matches!(method, Method::Fire | Method::Fire2) {
            assert!(reference.2 > 0, "{method:?}: the falling pile should restart FIRE");
        }
        for (opts, chunk) in [(one.clone(), 1000), (one.clone(), 7), (two.clone(), 333), (walk_fixed.clone(), 55)] {
            let fused = relaxed(opts.clone(), method, fire, true, chunk);
            assert!(fused == reference, "{method:?} {fire:?}: fused passes differ ({opts:?}, chunks of {chunk})");
        }
    }
}
