//! Tests of the run loop across the rooms: thread counts and the deferred half-kick give the same bits.

use super::*;

/// A 100 × 100 square lattice of unit disks, 0.05 apart, periodic in x, no
/// gravity, random velocities (so that contacts open, close and slide); the
/// disks in a random order when `shuffle`.
fn lattice(shuffle: bool, threads: usize) -> Simulation {
    let (nx, nz) = (100usize, 100usize);
    let mut idx: Vec<usize> = (0..nx * nz).collect();
    let mut state = 12345u64;
    let mut next = || {
        // xorshift: deterministic and good enough for a permutation and speeds.
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    if shuffle {
        for k in (1..idx.len()).rev() {
            idx.swap(k, (next() * (k + 1) as f64) as usize);
        }
    }
    let x: Vec<f64> = idx.iter().map(|&k| 1.025 + 2.05 * (k % nx) as f64).collect();
    let z: Vec<f64> = idx.iter().map(|&k| 1.025 + 2.05 * (k / nx) as f64).collect();
    let params = ContactParams { mu: 0.5, damping_ratio: 0.3, ..ContactParams::default() };
    let mut s = Scene::new(2.05 * nx as f64, 0.0, 1.0, params).unwrap();
    s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &vec![false; nx * nz]).unwrap();
    let opts = Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
    let mut sim = Simulation::new(&s, opts).unwrap();
    let v: Vec<DVec2> = (0..nx * nz).map(|_| DVec2::new(next() - 0.5, next() - 0.5) * 2.0).collect();
    sim.set_velocities(&v).unwrap();
    sim
}

/// Positions, velocities, spins, net forces and the contact history.
type State = (Vec<DVec2>, Vec<DVec2>, Vec<f64>, Vec<DVec2>, Vec<(u32, u32, f64)>);

fn state(sim: &mut Simulation) -> State {
    let f = sim.net_forces().unwrap().to_vec();
    (sim.positions().to_vec(), sim.velocities().to_vec(), sim.omega().to_vec(), f, sim.pairs_history())
}

/// Both parallel force loops (row blocks for a spatially ordered scene, the
/// per-pair buffer for a shuffled one) give the serial loop's bits.
#[test]
fn parallel_force_loops_match_the_serial_one() {
    for shuffle in [false, true] {
        let (mut one, mut two) = (lattice(shuffle, 1), lattice(shuffle, 2));
        assert!(one.blocks.len() > 3, "several row blocks expected");
        assert_eq!(two.blocks.worthwhile(two.pairs.len()), !shuffle, "which parallel loop runs");
        one.run(400).unwrap();
        two.run(400).unwrap();
        assert!(one.contacts().iter().any(|c| c.sliding), "the run should have sliding contacts");
        assert!(one.rebuild_count() > 1, "the run should rebuild its neighbour list");
        assert_eq!(two.blocks.worthwhile(two.pairs.len()), !shuffle);
        assert!(state(&mut one) == state(&mut two), "1 and 2 threads differ (shuffled: {shuffle})");
    }
}

/// The integrator's parallel pass over several runs of free disks (between rows
/// of fixed disks, each run longer than a chunk) gives the serial pass's bits,
/// under gravity.
#[test]
fn parallel_integrator_over_runs_matches_the_serial_one() {
    let run = |threads: usize| {
        let (nx, nz) = (100usize, 100usize);
        let fixed: Vec<bool> = (0..nx * nz).map(|k| (k / nx) % 25 == 0).collect();
        let x: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k % nx) as f64).collect();
        let z: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k / nx) as f64).collect();
        let params = ContactParams { mu: 0.5, damping_ratio: 0.3, ..ContactParams::default() };
        let mut s = Scene::new(2.05 * nx as f64, 1.0, 1.0, params).unwrap();
        s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &fixed).unwrap();
        let opts =
            Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, ..Default::default() };
        let mut sim = Simulation::new(&s, opts).unwrap();
        let v: Vec<DVec2> = (0..nx * nz)
            .map(|k| if fixed[k] { DVec2::ZERO } else { DVec2::new((k % 7) as f64 - 3.0, (k % 5) as f64 - 2.0) * 0.3 })
            .collect();
        sim.set_velocities(&v).unwrap();
        assert!(sim.free_runs().len() == 4 && sim.free_runs().iter().all(|r| r.1 - r.0 > CHUNK));
        sim.run(300).unwrap();
        sim
    };
    let (mut one, mut two) = (run(1), run(2));
    assert!(one.rebuild_count() > 1, "the run should rebuild its neighbour list");
    assert!(state(&mut one) == state(&mut two), "1 and 2 threads differ");
}
/// `run` leaves each step's second half-kick to the next step's pass: one run
/// of many steps, runs of one step and whole steps one by one give the same bits.
#[test]
fn deferred_half_kick_gives_the_same_steps() {
    let (mut long, mut short, mut whole) = (lattice(false, 1), lattice(false, 1), lattice(false, 1));
    long.run(300).unwrap();
    for _ in 0..300 {
        short.run(1).unwrap();
        whole.step_once(0.0).unwrap();
    }
    assert!(long.rebuild_count() > 1, "the run should rebuild its neighbour list");
    let s = state(&mut long);
    assert!(s == state(&mut short), "run(300) and 300 × run(1) differ");
    assert!(s == state(&mut whole), "run(300) and 300 whole steps differ");
}
