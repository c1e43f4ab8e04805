//! The relaxation to the static state: FIRE 2.0, the FIRE options and the trace.

mod common;

use glam::DVec2;
use granrs::relax::{self, FireParams, Method, RelaxOptions, Relaxer};
use granrs::{ContactParams, Options, Scene, Simulation};

/// A small pile: a floor of fixed disks at z = 0 and free disks on a loose lattice
/// above, released from rest (they fall, land and settle).
fn pile(n_floor: usize, n_free: usize, seed: u64, opts: Options) -> Simulation {
    Simulation::new(&common::lattice_pile_scene(n_floor, n_free, seed, 0.5), opts).unwrap()
}

fn weight_and_floor(sim: &mut Simulation) -> (f64, f64) {
    let weight: f64 = (0..sim.len()).filter(|&k| !sim.fixed()[k]).map(|k| sim.mass()[k] * sim.gravity()).sum();
    let fixed = sim.fixed().to_vec();
    let on_floor: f64 = sim.net_forces().unwrap().iter().zip(&fixed).filter(|(_, f)| **f).map(|(f, _)| f.y).sum();
    (weight, -on_floor)
}

#[test]
fn fire2_reaches_the_static_state_and_the_floor_carries_the_weight() {
    let mut sim = pile(30, 240, 4, Options::default());
    let opts = RelaxOptions { method: Method::Fire2, tol_force: 1e-9, tol_velocity: 1e-9, ..Default::default() };
    let rep = relax::relax(&mut sim, opts).unwrap();
    assert!(rep.converged, "{rep:?}");
    assert!(rep.restarts > 0, "a falling pile turns back at least once: {rep:?}");
    assert!((sim.dt() - sim.contact_time() / 50.0).abs() < 1e-15, "relax must restore dt");
    // Every free disk's residual is below 1e-9 <m>g: the balance is off by at most
    // N 1e-9 <m>g, i.e. 1e-9 of the weight; 1e-6 leaves room for the rounding of the sums.
    let (weight, floor) = weight_and_floor(&mut sim);
    assert!((floor - weight).abs() < 1e-6 * weight, "floor {floor} vs weight {weight}");
}

#[test]
fn fire_options_are_bit_identical_for_one_and_two_threads() {
    let variants = [
        (Method::Fire2, FireParams::guenole()),
        (Method::Fire, FireParams { per_disk_mixing: true, stop_uphill: true, ..FireParams::bitzek() }),
    ];
    for (method, fire) in variants {
        let run = |threads| {
            // Thresholds 0: the parallel force and integration paths run from the first step.
            let o =
                Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
            let mut sim = pile(40, 600, 5, o);
            let opts = RelaxOptions { method, fire: Some(fire), max_steps: 20_000, trace: true, ..Default::default() };
            let mut r = Relaxer::new(&sim, opts).unwrap();
            while !r.advance(&mut sim, 700).unwrap() {}
            let rep = r.report(&sim);
            (
                sim.positions().to_vec(),
                sim.velocities().to_vec(),
                sim.omega().to_vec(),
                rep.steps,
                rep.restarts,
                r.trace().to_vec(),
            )
        };
        let (one, two) = (run(1), run(2));
        assert!(one.4 > 0, "{method:?}: the falling pile should restart FIRE at least once");
        assert!(one == two, "{method:?}: 1 and 2 threads differ");
    }
}

#[test]
fn fire2_moves_back_half_a_step_and_stops_when_going_uphill() {
    // One free disk thrown upward, nothing to touch: P = F·v = -m g v0 < 0 on the first
    // step, which (in the initial delay, so the step is not cut) takes the disk back
    // by dt v0 / 2, stops it, and then takes one velocity-Verlet step from rest.
    let mut s = Scene::new(10.0, 1.0, 1.0, ContactParams::default()).unwrap();
    s.add_disks(&[5.0], &[5.0], &[0.5], None, &[false]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let v0 = 0.3;
    sim.set_velocities(&[DVec2::new(0.0, v0)]).unwrap();
    let dt = sim.dt();
    let opts = RelaxOptions { method: Method::Fire2, max_steps: 1, ..Default::default() };
    let mut r = Relaxer::new(&sim, opts).unwrap();
    while !r.advance(&mut sim, 1).unwrap() {}
    assert_eq!(r.report(&sim).restarts, 1);
    let g = sim.gravity();
    let z = 5.0 - 0.5 * dt * v0 - 0.5 * g * dt * dt;
    // A few roundings of numbers of order 5: 1e-14 absolute.
    assert!((sim.positions()[0].y - z).abs() < 1e-14, "z = {} vs {z}", sim.positions()[0].y);
    assert!((sim.velocities()[0].y + g * dt).abs() < 1e-14, "v = {:?}", sim.velocities()[0]);
}

#[test]
fn the_trace_ends_with_hold_passing_checks() {
    let mut sim = pile(20, 100, 6, Options::default());
    let opts = RelaxOptions { method: Method::Fire2, trace: true, ..Default::default() };
    let mut r = Relaxer::new(&sim, opts.clone()).unwrap();
    while !r.advance(&mut sim, 1000).unwrap() {}
    let rep = r.report(&sim);
    assert!(rep.converged);
    let tr = r.trace();
    assert_eq!(tr.len() as u64, rep.steps / opts.check_every);
    let pass = |row: &relax::TraceRow| {
        let q = row.residuals;
        q.max_force < opts.tol_force
            && q.max_torque < opts.tol_force
            && q.max_velocity < opts.tol_velocity
            && q.max_omega < opts.tol_velocity
    };
    let n = tr.len();
    let hold = opts.hold as usize;
    assert!(tr[n - hold..].iter().all(pass), "the last {hold} checks pass");
    assert!(n == hold || !pass(&tr[n - hold - 1]), "the run stops at the first time {hold} checks pass in a row");
    assert!(tr.iter().all(|row| row.dt_factor > 0.0 && row.dt_factor <= 2.0 + 1e-12), "the step stays within 2 dt");
}

#[test]
fn bad_fire_parameters_are_refused_by_name() {
    let sim = pile(10, 10, 1, Options::default());
    for fire in [
        FireParams { f_dec: 0.0, ..FireParams::guenole() },
        FireParams { dt_max_factor: 0.5, ..FireParams::guenole() },
        FireParams { alpha_start: 1.0, ..FireParams::bitzek() },
    ] {
        let opts = RelaxOptions { method: Method::Fire2, fire: Some(fire), ..Default::default() };
        let err = Relaxer::new(&sim, opts).err().expect("must be refused").to_string();
        assert!(err.contains("FIRE parameters out of range"), "{err}");
    }
}
