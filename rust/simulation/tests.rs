//! Tests of the run loop across the rooms: thread counts, the deferred half-kick,
//! the numbering of the scene and the internal order's resorts give the same bits.

use super::*;

/// A 100 × 100 square lattice of unit disks, 0.05 apart, periodic in x, no
/// gravity, random velocities (so that contacts open, close and slide); the
/// disks in a random order when `shuffle`.
fn lattice(shuffle: bool, threads: usize) -> Simulation {
    lattice_numbered(shuffle, threads, true).0
}

/// [`lattice_numbered`] with its sites `spacing` apart (2.05: 0.05 gaps).
fn lattice_numbered(shuffle: bool, threads: usize, sort: bool) -> (Simulation, Vec<usize>) {
    lattice_spaced(shuffle, threads, sort, 2.05)
}

/// [`lattice`], with the engine's sort on or off and the sites `spacing` apart; also
/// returns the lattice site of each disk (`idx[u]`: the site of user disk `u`; the
/// velocities follow the sites).
fn lattice_spaced(shuffle: bool, threads: usize, sort: bool, spacing: f64) -> (Simulation, Vec<usize>) {
    let (nx, nz) = (100usize, 100usize);
    let mut idx: Vec<usize> = (0..nx * nz).collect();
    let mut next = crate::xorshift(12345);
    // The velocities of the sites first, so that they do not depend on the shuffle.
    let v_site: Vec<DVec2> = (0..nx * nz).map(|_| DVec2::new(next() - 0.5, next() - 0.5) * 2.0).collect();
    if shuffle {
        for k in (1..idx.len()).rev() {
            idx.swap(k, (next() * (k + 1) as f64) as usize);
        }
    }
    let x: Vec<f64> = idx.iter().map(|&k| 0.5 * spacing + spacing * (k % nx) as f64).collect();
    let z: Vec<f64> = idx.iter().map(|&k| 0.5 * spacing + spacing * (k / nx) as f64).collect();
    let params = ContactParams { mu: 0.5, damping_ratio: 0.3, ..ContactParams::default() };
    let mut s = Scene::new(spacing * nx as f64, 0.0, 1.0, params).unwrap();
    s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &vec![false; nx * nz]).unwrap();
    let opts =
        Options { threads: Some(threads), parallel_min_pairs: 0, parallel_min_disks: 0, sort, ..Default::default() };
    let mut sim = Simulation::new(&s, opts).unwrap();
    let v: Vec<DVec2> = idx.iter().map(|&k| v_site[k]).collect();
    sim.set_velocities(&v).unwrap();
    (sim, idx)
}

/// Positions, velocities, spins, net forces and the contact history.
type State = (Vec<DVec2>, Vec<DVec2>, Vec<f64>, Vec<DVec2>, Vec<(u32, u32, f64)>);

fn state(sim: &mut Simulation) -> State {
    let f = sim.net_forces().unwrap().to_vec();
    (sim.positions().to_vec(), sim.velocities().to_vec(), sim.omega().to_vec(), f, sim.pairs_history())
}

/// Both parallel force loops (row blocks for a spatially ordered scene, the
/// per-pair buffer for a shuffled one kept in its order) give the serial loop's
/// bits; a shuffled scene in the engine's own order runs the row blocks.
#[test]
fn parallel_force_loops_match_the_serial_one() {
    for (shuffle, sort) in [(false, false), (true, false), (true, true)] {
        let (mut one, mut two) = (lattice_numbered(shuffle, 1, sort).0, lattice_numbered(shuffle, 2, sort).0);
        let blocks = !shuffle || sort;
        assert!(one.blocks.len() > 3, "several row blocks expected");
        assert_eq!(two.blocks.worthwhile(two.pairs.len()), blocks, "which parallel loop runs");
        one.run(400).unwrap();
        two.run(400).unwrap();
        assert!(one.contacts().iter().any(|c| c.sliding), "the run should have sliding contacts");
        assert!(one.rebuild_count() > 1, "the run should rebuild its neighbour list");
        assert_eq!(two.blocks.worthwhile(two.pairs.len()), blocks);
        assert!(state(&mut one) == state(&mut two), "1 and 2 threads differ (shuffled: {shuffle}, sorted: {sort})");
    }
}

/// The same scene numbered two ways gives the same bits, disk for disk, in the
/// engine's own order, through resorts: positions, velocities, spins, net forces
/// and the contact history (on the lattice sites). Kept in the given order, the
/// two numberings sum in other orders and part in the last bits.
#[test]
fn any_numbering_of_a_scene_gives_the_same_bits() {
    let steps = 2 * SORT_INTERVAL + 500;
    let by_site = |shuffle: bool, sort: bool| {
        let (mut sim, site) = lattice_numbered(shuffle, 2, sort);
        sim.run(steps).unwrap();
        let sorts = sim.sort_count();
        let (p, v, w, f, h) = state(&mut sim);
        let n = site.len();
        let mut out = (vec![DVec2::ZERO; n], vec![DVec2::ZERO; n], vec![0.0; n], vec![DVec2::ZERO; n]);
        for (u, &k) in site.iter().enumerate() {
            (out.0[k], out.1[k], out.2[k], out.3[k]) = (p[u], v[u], w[u], f[u]);
        }
        let mut hist: Vec<(u32, u32, u64)> = h
            .iter()
            .map(|&(i, j, xi)| {
                let (a, b) = (site[i as usize] as u32, site[j as usize] as u32);
                (a.min(b), a.max(b), xi.to_bits())
            })
            .collect();
        hist.sort_unstable();
        (out, hist, sorts)
    };
    let (given, shuffled) = (by_site(false, true), by_site(true, true));
    assert!(given.2 >= 2, "the run should resort (it did {} times)", given.2);
    assert_eq!(given.2, shuffled.2, "the resorts follow the geometry");
    assert!(given.0 == shuffled.0, "two numberings of one scene differ in the engine's order");
    assert!(given.1 == shuffled.1, "two numberings of one scene have different contact histories");
    let (plain, plain_shuffled) = (by_site(false, false), by_site(true, false));
    assert_eq!(plain.2, 0, "the given order is never resorted");
    assert!(plain.0 != plain_shuffled.0, "in the given order the summation order should show");
}

/// A state exported mid-run (after resorts) and imported into a new engine
/// continues bit-identically: the internal order travels with it. Without the
/// order, the new engine sorts afresh and the runs part in the last bits (the
/// lattice is compressed, so that disks have three and four contacts, whose sum
/// depends on the order).
#[test]
fn an_exported_state_continues_in_its_order() {
    let mut sim = lattice_spaced(true, 1, true, 1.99).0;
    sim.run(SORT_INTERVAL + 700).unwrap();
    assert!(sim.sort_count() >= 1, "the run should resort before the export");
    let mut again = sim.with_options(sim.options()).unwrap();
    let mut fresh = Simulation::new(&sim.scene(), sim.options()).unwrap();
    fresh.import_state(StateArrays { order: None, ..sim.export_state() }).unwrap();
    assert_eq!(again.internal_order(), sim.internal_order());
    assert_ne!(fresh.internal_order(), sim.internal_order(), "disks have changed cell since the last sort");
    for s in [&mut sim, &mut again, &mut fresh] {
        s.run(SORT_INTERVAL + 300).unwrap();
    }
    assert!(state(&mut sim) == state(&mut again), "the imported state parts from the original");
    assert!(state(&mut sim).0 != state(&mut fresh).0, "a fresh order should sum differently");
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
        // In the given order: the free disks in runs between rows of fixed ones.
        let opts = Options {
            threads: Some(threads),
            parallel_min_pairs: 0,
            parallel_min_disks: 0,
            sort: false,
            ..Default::default()
        };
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

/// A failed chunk rolls back to the state before it, bit for bit, through the kept
/// rollback copy (whose buffers earlier chunks reused): the rolled-back engine
/// continues as a clone taken before the failed chunk does.
#[test]
fn a_failed_chunk_rolls_back_through_the_kept_copy() {
    let mut sim = lattice(true, 1);
    sim.run(SORT_INTERVAL + 200).unwrap(); // a resort, and the copy kept
    sim.run(100).unwrap(); // the kept copy's buffers reused
    let mut v = sim.velocities();
    v[17] = DVec2::new(1e6, 0.0); // far too fast for the step
    sim.set_velocities(&v).unwrap();
    let before = sim.export_state();
    let mut twin = sim.clone();
    assert!(sim.run(100).is_err(), "the launched disk should stop the run");
    assert!(sim.export_state() == before, "the failed chunk left its mark");
    assert_eq!(sim.step_count(), twin.step_count());
    v[17] = DVec2::ZERO;
    for s in [&mut sim, &mut twin] {
        s.set_velocities(&v).unwrap();
        s.run(300).unwrap();
    }
    assert!(state(&mut sim) == state(&mut twin), "the rolled-back engine runs differently");
}

/// The free disks of [`parallel_integrator_over_runs_matches_the_serial_one`]'s
/// scene kept in the given order: rows of fixed disks between runs of free ones,
/// under gravity, with random velocities; frictional or not.
fn rows_between_floors(threads: usize, mu: f64) -> Simulation {
    let (nx, nz) = (100usize, 100usize);
    let fixed: Vec<bool> = (0..nx * nz).map(|k| (k / nx) % 20 == 0).collect();
    let x: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k % nx) as f64).collect();
    let z: Vec<f64> = (0..nx * nz).map(|k| 1.025 + 2.05 * (k / nx) as f64).collect();
    let params = ContactParams { mu, damping_ratio: 0.3, ..ContactParams::default() };
    let mut s = Scene::new(2.05 * nx as f64, 1.0, 1.0, params).unwrap();
    s.add_disks(&x, &z, &vec![1.0; nx * nz], None, &fixed).unwrap();
    let opts = Options { threads: Some(threads), parallel_min_pairs: 0, sort: false, ..Default::default() };
    let mut sim = Simulation::new(&s, opts).unwrap();
    let mut next = crate::xorshift(2024);
    let v: Vec<DVec2> =
        (0..nx * nz).map(|k| if fixed[k] { DVec2::ZERO } else { DVec2::new(next() - 0.5, next() - 0.5) }).collect();
    sim.set_velocities(&v).unwrap();
    sim
}

/// The serial step in one pass (pair forces, then each disk's half-kicks and drift
/// as its net force completes) gives the bits of the passes apart: frictional and
/// frictionless, free disks in runs between fixed rows, a ramped load, rebuilds,
/// and a scene in the engine's order through a resort.
#[test]
fn the_fused_step_gives_the_bits_of_the_passes_apart() {
    let loaded = |threads: usize| {
        let mut sim = rows_between_floors(threads, 0.5);
        let disks: Vec<usize> = (0..sim.len()).filter(|&k| !sim.fixed[k]).step_by(97).collect();
        let f = vec![DVec2::new(3.0, -5.0); disks.len()];
        sim.apply_force(&disks, &f, 40.0 * sim.dt()).unwrap();
        sim
    };
    let scenes = [
        (loaded(1), 400),
        (rows_between_floors(1, 0.0), 400),
        (lattice_spaced(true, 1, true, 1.99).0, SORT_INTERVAL + 100),
        // On two threads, over row blocks.
        (loaded(2), 400),
        (rows_between_floors(2, 0.0), 400),
        (lattice_spaced(true, 2, true, 1.99).0, SORT_INTERVAL + 100),
    ];
    for (k, (sim, steps)) in scenes.into_iter().enumerate() {
        assert!(sim.fuses(), "scene {k}: the scene takes the fused pass");
        if sim.threads() > 1 {
            assert!(sim.pairs.len() >= sim.parallel_min_pairs, "scene {k}: the pairs run in parallel");
            assert!(sim.blocks.len() > 3 && !sim.blocks.cross.is_empty(), "scene {k}: row blocks with cross pairs");
        }
        let (mut fused, mut apart) = (sim.clone(), sim);
        let mark = fused.energy_mark();
        fused.chunk(steps, &mark, true).unwrap();
        apart.chunk(steps, &mark, false).unwrap();
        assert!(fused.rebuild_count() > 1, "scene {k}: the run should rebuild its neighbour list");
        assert_eq!((fused.rebuild_count(), fused.sort_count()), (apart.rebuild_count(), apart.sort_count()));
        assert!(state(&mut fused) == state(&mut apart), "scene {k}: the fused pass and the passes apart differ");
    }
}

/// A chunk whose step fails in the fused pass (which has already drifted the disks
/// when it finds the overlap) replays with the passes apart: the error names the
/// step and the disks that the step-by-step loop names, and the state rolls back.
#[test]
fn a_failed_fused_chunk_reports_the_failed_step() {
    for threads in [1, 2] {
        failed_fused_chunk(threads);
    }
}

fn failed_fused_chunk(threads: usize) {
    let mut sim = rows_between_floors(threads, 0.5);
    assert!(sim.fuses());
    sim.run(50).unwrap();
    // Two free disks driven into each other, hard enough to pass the overlap bound
    // within a few steps, but not so fast that one step moves a disk too far.
    let (a, b) = (161usize, 162usize);
    let mut v = sim.velocities();
    (v[a], v[b]) = (DVec2::new(40.0, 0.0), DVec2::new(-40.0, 0.0));
    sim.set_velocities(&v).unwrap();
    let before = sim.export_state();
    let mut apart = sim.clone();
    let err = sim.run(200).unwrap_err().to_string();
    let mark = apart.energy_mark();
    let want = apart.chunk(200, &mark, false).unwrap_err().to_string();
    assert!(err.contains("overlap"), "the step should fail on an overlap: {err}");
    assert_eq!(err, want, "the fused chunk's error differs from the step-by-step one");
    assert!(sim.export_state() == before, "the failed chunk left its mark");
}

/// The elastic energy's own loop gives the bits of the contact reports' sum, in
/// the engine's pair order.
#[test]
fn elastic_energy_sums_the_reports() {
    let mut sim = lattice_spaced(true, 1, true, 1.99).0;
    sim.run(200).unwrap();
    let (kn, kt) = (sim.params.kn, sim.params.kt);
    let want: f64 = sim.reports().map(|c| 0.5 * kn * c.overlap * c.overlap + 0.5 * kt * c.xi * c.xi).sum();
    assert!(sim.reports().any(|c| c.xi != 0.0), "some contacts should carry a history");
    assert_eq!(sim.elastic_energy().to_bits(), want.to_bits());
}

/// A chunk leaves the energy balance's mark of the state after it, for the next
/// chunk: the mark a fresh evaluation gives, bit for bit; a mark of another step
/// is not taken.
#[test]
fn a_chunk_carries_the_mark_of_its_end() {
    let mut sim = lattice_spaced(true, 1, true, 1.99).0;
    let mut carried = None;
    for _ in 0..3 {
        sim.run_from(150, &mut carried).unwrap();
        assert_eq!(carried.as_ref(), Some(&sim.energy_mark()));
    }
    let stale = carried.clone();
    sim.run(10).unwrap();
    let mut twin = sim.clone();
    sim.run_from(50, &mut carried).unwrap();
    twin.run(50).unwrap();
    assert_ne!(stale.map(|m| m.step), Some(sim.step_count() - 50));
    assert!(state(&mut sim) == state(&mut twin));
}
