//! Sleeping disks: the path without sleeping is untouched (bit for bit), the
//! sleeping path with every disk awake is the plain one (bit for bit), and with
//! disks asleep the results are the same for any thread count and numbering,
//! waking follows its rules and a relaxation meets the static criterion on every
//! disk.

mod common;

use glam::DVec2;
use granrs::relax::{self, RelaxOptions, RelaxSleep};
use granrs::{Options, Scene, Simulation, Skips, SleepParams};

fn pile_scene(n_floor: usize, n_free: usize, seed: u64) -> Scene {
    common::lattice_pile_scene(n_floor, n_free, seed, 0.5)
}

fn sim_of(scene: &Scene, opts: Options) -> Simulation {
    Simulation::new(scene, opts).unwrap()
}

/// Every bit of the state: positions, velocities, spins, net forces and torques,
/// the contact history.
fn bits(sim: &mut Simulation) -> Vec<u64> {
    let (f, t) = (sim.net_forces().unwrap(), sim.net_torques().unwrap());
    let mut b: Vec<u64> = vec![];
    for a in [sim.positions(), sim.velocities(), f] {
        b.extend(a.iter().flat_map(|d| [d.x.to_bits(), d.y.to_bits()]));
    }
    for a in [sim.omega(), t] {
        b.extend(a.iter().map(|x| x.to_bits()));
    }
    b.extend(sim.pairs_history().iter().flat_map(|&(i, j, xi)| [u64::from(i), u64::from(j), xi.to_bits()]));
    b
}

/// Thresholds that no disk ever meets (nothing is below 0): sleeping on, every disk awake.
const NEVER: SleepParams = SleepParams { force: 0.0, velocity: 0.0, window: 1, wake: 0.0, wake_sliding: false };

/// The usual thresholds of a relaxation to 1e-4 / 1e-5.
fn usual() -> SleepParams {
    SleepParams::for_tolerances(1e-4, 1e-5)
}

/// A falling pile: 3,000 steps of `run` (landing, rebuilds), then FIRE to 1e-6 / 1e-7.
fn fall_and_relax(sim: &mut Simulation) -> u64 {
    sim.run(3000).unwrap();
    let opts = RelaxOptions { tol_force: 1e-6, tol_velocity: 1e-7, ..Default::default() };
    let rep = relax::relax(sim, opts).unwrap();
    assert!(rep.converged, "{rep:?}");
    rep.steps
}

#[test]
fn the_sleeping_step_with_every_disk_awake_gives_the_plain_bits() {
    let scene = pile_scene(24, 220, 3);
    let plain = Options { threads: Some(1), ..Default::default() };
    let never = Options { sleep: Some(NEVER), ..plain.clone() };
    let (mut a, mut b) = (sim_of(&scene, plain), sim_of(&scene, never));
    let (sa, sb) = (fall_and_relax(&mut a), fall_and_relax(&mut b));
    assert!(a.rebuild_count() > 3, "the pile should rebuild its list");
    assert_eq!(sa, sb);
    assert!(bits(&mut a) == bits(&mut b), "the sleeping step with every disk awake differs from the plain one");
    assert_eq!(b.asleep_count(), 0);
    // Both count every free disk awake in every step.
    let (ca, cb) = (a.sleep_counters(), b.sleep_counters());
    assert_eq!(ca.awake_disk_steps, ca.steps * a.n_free() as u64);
    assert_eq!((ca.steps, ca.awake_disk_steps), (cb.steps, cb.awake_disk_steps));
}

#[test]
fn the_sleep_skip_off_ignores_the_thresholds() {
    let scene = pile_scene(24, 220, 4);
    let plain = Options { threads: Some(1), ..Default::default() };
    let off = Options { sleep: Some(usual()), skips: Skips::disabling(&["sleep"]).unwrap(), ..plain.clone() };
    let (mut a, mut b) = (sim_of(&scene, plain), sim_of(&scene, off));
    assert_eq!(b.sleep_params(), None);
    fall_and_relax(&mut a);
    fall_and_relax(&mut b);
    assert!(bits(&mut a) == bits(&mut b));
}

/// A pile relaxed without sleeping, to 1e-6 / 1e-7.
fn rested(seed: u64, opts: Options) -> Simulation {
    let mut sim = sim_of(&pile_scene(24, 220, seed), opts);
    fall_and_relax(&mut sim);
    sim
}

#[test]
fn a_pile_at_rest_sleeps_and_then_costs_only_the_wake_checks() {
    let mut sim = rested(5, Options { threads: Some(1), ..Default::default() });
    let before = sim.positions();
    sim.set_sleep(Some(usual())).unwrap();
    sim.run(100).unwrap();
    assert_eq!(sim.asleep_count(), sim.n_free(), "every disk of a pile at rest to 1e-6 sleeps after 20 steps");
    let c0 = sim.sleep_counters();
    sim.run(1000).unwrap();
    let c = sim.sleep_counters();
    assert_eq!(c.steps - c0.steps, 1000);
    assert_eq!(c.awake_disk_steps - c0.awake_disk_steps, 0, "no disk integrated");
    assert_eq!(c.pair_evals - c0.pair_evals, 0, "no pair evaluated");
    // Asleep, the disks have not moved at all since they slept; before, by less
    // than the 1e-7 sqrt(g<d>) speeds allow in 20 steps (far below 1e-6 <d>).
    for (p, q) in sim.positions().iter().zip(&before) {
        assert!((*p - *q).length() < 1e-6, "{p} vs {q}");
    }
    let after = sim.positions();
    sim.run(500).unwrap();
    assert!(sim.positions() == after);
    // The net forces are the kept ones: the same as evaluated afresh (sleeping off:
    // every pair evaluated at rest), to the rounding of a reordered sum.
    let kept = sim.net_forces().unwrap();
    sim.set_sleep(None).unwrap();
    sim.set_velocities(&vec![DVec2::ZERO; sim.len()]).unwrap();
    let fresh = sim.net_forces().unwrap();
    for (a, b) in kept.iter().zip(&fresh) {
        // Forces of order 10 <m>g summed from a few terms: 1e-12 is round-off.
        assert!((*a - *b).length() < 1e-12, "{a} vs {b}");
    }
}

#[test]
fn a_load_wakes_its_disk_and_the_disks_its_force_reaches() {
    let mut sim = rested(6, Options { threads: Some(1), ..Default::default() });
    sim.set_sleep(Some(usual())).unwrap();
    sim.run(100).unwrap();
    assert_eq!(sim.asleep_count(), sim.n_free());
    // The highest free disk, pushed down by 2 <m>g.
    let z: Vec<f64> = sim.positions().iter().map(|p| p.y).collect();
    let top = (0..sim.len()).filter(|&k| !sim.fixed()[k]).max_by(|&a, &b| z[a].total_cmp(&z[b])).unwrap();
    sim.apply_force(&[top], &[DVec2::new(0.0, -2.0)], 0.0).unwrap();
    assert!(!sim.asleep()[top], "a load wakes its disk");
    let wakes0 = sim.sleep_counters().wakes;
    // Step by step: after every step no sleeping disk is above the wake threshold.
    let wake = usual().wake * sim.mean_free_mass() * sim.gravity();
    for _ in 0..400 {
        sim.run(1).unwrap();
        let f = sim.net_forces().unwrap();
        let asleep = sim.asleep();
        for k in 0..sim.len() {
            if asleep[k] {
                assert!(f[k].length() <= wake, "disk {k} asleep with |F| = {}", f[k].length());
            }
        }
    }
    assert!(sim.sleep_counters().wakes > wakes0 + 3, "the load's force should wake its neighbours");
}

#[test]
fn sleeping_gives_the_same_bits_on_one_and_two_threads_and_in_any_numbering() {
    let scene = pile_scene(30, 300, 7);
    let run = |scene: &Scene, threads: usize| {
        let o = Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
        let mut sim = sim_of(scene, Options { sleep: Some(usual()), ..o });
        sim.run(3000).unwrap();
        let sleep = RelaxSleep { stages: vec![1e-2, 1e-3], ..Default::default() };
        let opts = RelaxOptions { tol_force: 1e-4, tol_velocity: 1e-5, sleep: Some(sleep), ..Default::default() };
        let rep = relax::relax(&mut sim, opts).unwrap();
        assert!(rep.converged && rep.counters.sleeps > 100, "{rep:?}");
        sim.run(500).unwrap();
        (bits(&mut sim), rep.steps, sim.sleep_counters(), sim.asleep())
    };
    let one = run(&scene, 1);
    assert!(one.3.iter().filter(|a| **a).count() > 100, "most disks should sleep after the relaxation");
    let two = run(&scene, 2);
    assert!(one == two, "1 and 2 threads differ with sleeping");
    // The same scene numbered backwards: the same bits, disk for disk.
    let n = scene.len();
    let mut rev = Scene::new(scene.width, scene.gravity, scene.density, scene.contact.clone()).unwrap();
    let idx: Vec<usize> = (0..n).rev().collect();
    let pick = |v: &[f64]| idx.iter().map(|&k| v[k]).collect::<Vec<f64>>();
    let fixed: Vec<bool> = idx.iter().map(|&k| scene.fixed[k]).collect();
    rev.add_disks(&pick(&scene.x), &pick(&scene.z), &pick(&scene.radius), Some(&pick(&scene.mass)), &fixed).unwrap();
    let back = run(&rev, 1);
    let unrev = |b: &[u64], per: usize, from: usize, count: usize| -> Vec<u64> {
        (0..count).flat_map(|u| b[from + per * (n - 1 - u)..from + per * (n - u)].to_vec()).collect()
    };
    // Positions, velocities, forces (2 words per disk each), spins and torques (1).
    let mut at = 0;
    for per in [2, 2, 2, 1, 1] {
        assert!(unrev(&back.0, per, at, n) == one.0[at..at + per * n], "numbering changes the bits");
        at += per * n;
    }
    assert_eq!(back.1, one.1);
    let asleep_rev: Vec<bool> = (0..n).map(|u| back.3[n - 1 - u]).collect();
    assert!(asleep_rev == one.3);
}

#[test]
fn a_relaxation_with_sleeping_meets_the_static_criterion_on_every_disk() {
    let scene = pile_scene(30, 300, 8);
    for (stages, wake_sliding) in [(vec![], false), (vec![1e-2, 1e-3], false), (vec![1e-1, 1e-2, 1e-3], true)] {
        let mut sim = sim_of(&scene, Options { threads: Some(1), ..Default::default() });
        sim.run(3000).unwrap();
        let reference = {
            let mut s = sim.clone();
            relax::relax(&mut s, RelaxOptions::default()).unwrap()
        };
        let sleep = RelaxSleep { stages: stages.clone(), wake_sliding, ..Default::default() };
        let rep = relax::relax(&mut sim, RelaxOptions { sleep: Some(sleep), ..Default::default() }).unwrap();
        assert!(rep.converged, "{rep:?}");
        assert_eq!(sim.sleep_params(), None, "the relaxation gives the simulation its own thresholds back");
        // Every free disk, from the forces evaluated afresh at rest (every disk awake now).
        let (f, t) = (sim.net_forces().unwrap(), sim.net_torques().unwrap());
        let (v, w, r) = (sim.velocities(), sim.omega(), sim.radius());
        let (fs, vs) = (sim.mean_free_mass() * sim.gravity(), (sim.gravity() * sim.mean_diameter()).sqrt());
        for k in (0..sim.len()).filter(|&k| !sim.fixed()[k]) {
            assert!(f[k].length() < 1e-4 * fs && (t[k] / r[k]).abs() < 1e-4 * fs, "disk {k}: {} {}", f[k], t[k]);
            assert!(v[k].length() < 1e-5 * vs && (w[k] * r[k]).abs() < 1e-5 * vs, "disk {k}: {} {}", v[k], w[k]);
        }
        let c = rep.counters;
        assert_eq!(c.steps, rep.steps);
        assert!(c.awake_disk_steps < c.steps * sim.n_free() as u64 && c.sleeps > 0, "{c:?}");
        // What it saved is measured in `benches/sleep_relax.py`, not asserted here.
        println!(
            "stages {stages:?}: {} steps, {} awake disk-steps ({:.2} of the plain relaxation's {} x {}), {} sleeps, {} wakes",
            rep.steps,
            c.awake_disk_steps,
            c.awake_disk_steps as f64 / reference.counters.awake_disk_steps as f64,
            reference.steps,
            sim.n_free(),
            c.sleeps,
            c.wakes
        );
    }
}

#[test]
fn disks_added_and_velocities_set_wake_what_they_touch() {
    let mut sim = rested(9, Options { threads: Some(1), ..Default::default() });
    sim.set_sleep(Some(usual())).unwrap();
    sim.run(100).unwrap();
    let n0 = sim.len();
    assert_eq!(sim.asleep_count(), sim.n_free());
    // A disk just above the highest one, within the skin of it but not touching it:
    // the disk below sleeps on until the new one lands on it, and wakes in that step.
    let (pos, rad) = (sim.positions(), sim.radius());
    let top = (0..n0).filter(|&k| !sim.fixed()[k]).max_by(|&a, &b| pos[a].y.total_cmp(&pos[b].y)).unwrap();
    let r = 0.6;
    sim.add_disks(&[pos[top].x], &[pos[top].y + rad[top] + r + 0.01], &[r], None, &[false]).unwrap();
    let asleep = sim.asleep();
    assert!(!asleep[n0], "a new disk is awake");
    assert!(asleep[top], "a disk within the skin of an awake one but not touched sleeps on");
    let touching = |sim: &Simulation| {
        let p = sim.positions();
        (p[n0] - p[top]).length() < r + rad[top]
    };
    let mut steps = 0;
    while !touching(&sim) {
        assert!(sim.asleep()[top], "step {steps}: woken before the new disk touched it");
        sim.run(1).unwrap();
        steps += 1;
        assert!(steps < 3000, "the new disk never landed");
    }
    assert!(!sim.asleep()[top], "the disk the new one lands on wakes in the step the contact forms");
    sim.run(3000).unwrap();
    assert!(sim.sleep_counters().wakes > 1);
    sim.set_velocities(&vec![DVec2::ZERO; sim.len()]).unwrap();
    assert_eq!(sim.asleep_count(), 0, "setting the velocities wakes every disk");
}
