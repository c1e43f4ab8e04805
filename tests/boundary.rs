//! The Rust boundary: random scenes, options and loads, with NaN, infinities,
//! negative, zero and absurdly large values mixed into every number. Each call is
//! either carried out or refused with an [`Error`]; none may panic (a panic would
//! cross pyo3 as a `PanicException`, not as the documented `ValueError`,
//! `InstabilityError` or `RuntimeError`).
//!
//! The cases are drawn from a fixed seed (the same quick set on every run, like the
//! Python fuzz tests' seeded set); `PROPTEST_CASES=5000 cargo test --release --test
//! boundary` runs a longer search, and `BOUNDARY_SEED=n` another seed. CI also runs
//! it without `--release` (`cargo test --test boundary`), in the test profile, whose
//! overflow checks and debug assertions turn an integer overflow or a misaligned or
//! out-of-bounds access in unsafe code into a panic here.

use glam::DVec2;
use granrs::cg::{self, Boundary, Contacts, KernelKind};
use granrs::neighbor::Finder;
use granrs::relax::{self, Method, RelaxOptions};
use granrs::stiffness::{Mode, StaticState, Stiffness};
use granrs::{ContactParams, Error, Options, Scene, Simulation, Skips};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed, TestCaseError, TestRunner};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

fn config(cases: u32) -> Config {
    let seed = std::env::var("BOUNDARY_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(27);
    let cases = std::env::var("PROPTEST_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(cases);
    Config { cases, rng_seed: RngSeed::Fixed(seed), failure_persistence: None, ..Config::default() }
}

/// A number drawn from `normal`, or, with a weight of `bad` in 1,000 each, one of
/// the values a boundary must refuse or survive: NaN, ±inf, 0, negative, huge, tiny,
/// or any bit pattern at all. Each case picks its `bad` (see [`BAD`]): mostly sound
/// scenes that run, with a few wild values in them, and some that are wild throughout.
fn wild(normal: std::ops::Range<f64>, bad: u32) -> BoxedStrategy<f64> {
    if bad == 0 {
        return normal.boxed(); // (proptest refuses a weight of 0)
    }
    prop_oneof![
        1000 => normal,
        bad => Just(f64::NAN),
        bad => Just(f64::INFINITY),
        bad => Just(f64::NEG_INFINITY),
        bad => Just(0.0),
        bad => Just(-0.0),
        bad => Just(-1.0),
        bad => Just(1e300),
        bad => Just(-1e300),
        bad => Just(f64::MAX),
        bad => Just(1e-300),
        bad => Just(f64::MIN_POSITIVE),
        bad => Just(5e-324),
        2 * bad => proptest::num::f64::ANY,
    ]
    .boxed()
}

/// The weights of a wild value per case: none (sound scenes, which must run and stay
/// finite), a few, many.
const BAD: [u32; 4] = [0, 1, 6, 60];

fn vec2(x: std::ops::Range<f64>, y: std::ops::Range<f64>, bad: u32) -> impl Strategy<Value = DVec2> {
    (wild(x, bad), wild(y, bad)).prop_map(|(x, y)| DVec2::new(x, y))
}

#[derive(Clone, Debug)]
struct Disk {
    x: f64,
    z: f64,
    r: f64,
    m: f64,
    fixed: bool,
}

fn disks(max: usize, bad: u32) -> impl Strategy<Value = Vec<Disk>> {
    prop::collection::vec(
        (
            wild(-5.0..25.0, bad),
            wild(-2.0..12.0, bad),
            wild(0.2..1.0, bad),
            wild(0.1..3.0, bad),
            prop::bool::weighted(0.3),
        )
            .prop_map(|(x, z, r, m, fixed)| Disk { x, z, r, m, fixed }),
        0..max,
    )
}

fn params(bad: u32) -> impl Strategy<Value = ContactParams> {
    (
        wild(1e2..1e5, bad),
        wild(0.0..1e5, bad),
        wild(0.0..1.0, bad),
        prop::option::of(wild(0.0..1.0, bad)),
        wild(0.0..2.0, bad),
        any::<bool>(),
    )
        .prop_map(|(kn, kt, mu, mu_fixed, damping_ratio, clamp_normal)| ContactParams {
            kn,
            kt,
            mu,
            mu_fixed,
            damping_ratio,
            clamp_normal,
        })
}

#[derive(Clone, Debug)]
struct Opts {
    dt: Option<f64>,
    force_dt: bool,
    skin: Option<f64>,
    bvh: bool,
    threads: Option<usize>,
    max_overlap: f64,
    skips: [bool; 4],
    sort: bool,
    scalar: bool,
}

fn options(bad: u32) -> impl Strategy<Value = Opts> {
    (
        prop::option::of(wild(1e-5..1e-2, bad)),
        prop::bool::weighted(0.3),
        prop::option::of(wild(0.0..0.5, bad)),
        any::<bool>(),
        prop::option::of(0usize..3),
        wild(0.01..0.5, bad),
        any::<[bool; 4]>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(|(dt, force_dt, skin, bvh, threads, max_overlap, skips, sort, scalar)| Opts {
            dt,
            force_dt,
            skin,
            bvh,
            threads,
            max_overlap,
            skips,
            sort,
            scalar,
        })
}

impl Opts {
    fn build(&self) -> Options {
        Options {
            dt: self.dt,
            force_dt: self.force_dt,
            skin: self.skin,
            finder: if self.bvh { Finder::Bvh } else { Finder::Grid },
            threads: self.threads,
            max_overlap: self.max_overlap,
            skips: Skips {
                friction: self.skips[0],
                gravity: self.skips[1],
                fixed: self.skips[2],
                rebuild: self.skips[3],
                sleep: true,
            },
            sort: self.sort,
            scalar_kernel: self.scalar,
            ..Options::default()
        }
    }
}

/// What a run may load a simulation with, between steps.
#[derive(Clone, Debug)]
enum Action {
    Run(u64),
    SetDt(f64, bool),
    Velocities(Vec<DVec2>),
    Omega(Vec<f64>),
    Force(Vec<usize>, Vec<DVec2>, f64),
    AddDisks(Vec<Disk>),
    Relax(u64, u8),
}

fn actions(bad: u32) -> impl Strategy<Value = Vec<Action>> {
    let action = prop_oneof![
        4 => (0u64..60).prop_map(Action::Run),
        1 => (wild(1e-5..1e-2, bad), any::<bool>()).prop_map(|(dt, f)| Action::SetDt(dt, f)),
        1 => prop::collection::vec(vec2(-3.0..3.0, -3.0..3.0, bad), 0..14).prop_map(Action::Velocities),
        1 => prop::collection::vec(wild(-3.0..3.0, bad), 0..14).prop_map(Action::Omega),
        2 => (
            prop::collection::vec(0usize..14, 0..4),
            prop::collection::vec(vec2(-50.0..50.0, -50.0..50.0, bad), 0..4),
            wild(0.0..1.0, bad)
        )
            .prop_map(|(d, f, ramp)| Action::Force(d, f, ramp)),
        1 => disks(4, bad).prop_map(Action::AddDisks),
        1 => (0u64..300, 0u8..4).prop_map(|(n, m)| Action::Relax(n, m)),
    ];
    prop::collection::vec(action, 0..6)
}

/// Adds `d` to a scene or a running simulation through `add`, with masses given or not.
fn add_with(d: &[Disk], given_mass: bool, add: impl FnOnce(&[f64], &[f64], &[f64], Option<&[f64]>, &[bool])) {
    let x: Vec<f64> = d.iter().map(|d| d.x).collect();
    let z: Vec<f64> = d.iter().map(|d| d.z).collect();
    let r: Vec<f64> = d.iter().map(|d| d.r).collect();
    let m: Vec<f64> = d.iter().map(|d| d.m).collect();
    let fixed: Vec<bool> = d.iter().map(|d| d.fixed).collect();
    add(&x, &z, &r, given_mass.then_some(&m[..]), &fixed);
}

/// Every error carries a message (the Python side shows it to the user).
fn refused<T>(r: Result<T, Error>) -> Option<T> {
    match r {
        Ok(v) => Some(v),
        Err(e) => {
            assert!(!e.to_string().is_empty(), "an error without a message: {e:?}");
            None
        }
    }
}

/// A simulation that accepted a call is in a finite state: a non-finite position or
/// velocity must be refused (an `Instability`), never kept silently.
fn assert_finite(sim: &Simulation, after: &str) {
    for (k, (p, v)) in sim.positions().iter().zip(sim.velocities()).enumerate() {
        assert!(p.is_finite() && v.is_finite(), "after {after}: disk {k} at {p} with velocity {v}");
    }
    for (k, w) in sim.omega().iter().enumerate() {
        assert!(w.is_finite(), "after {after}: disk {k} spins at {w}");
    }
}

/// The linear response of whatever state a simulation reached: built or refused.
fn stiffness_of(sim: &Simulation, sliding_bits: u64, dq: &[[f64; 3]]) {
    let state = StaticState::of(sim);
    let Some(k) = refused(Stiffness::new(&state)) else { return };
    let sliding: Vec<bool> = (0..k.contacts().len()).map(|c| sliding_bits >> (c % 64) & 1 == 1).collect();
    let Some(modes) = refused(k.modes(&sliding)) else { return };
    let floppy = k.floppy(&modes);
    let dofs = k.dofs(&floppy);
    let _ = refused(k.assemble(&modes, &dofs));
    let _ = refused(k.increments(&modes, dq));
    let _ = refused(k.slip_drive(dq));
    // The wrong number of modes, too.
    let _ = refused(k.assemble(&[Mode::Stick], &dofs));
}

#[derive(Clone, Debug)]
struct SceneCase {
    width: f64,
    gravity: f64,
    density: f64,
    p: ContactParams,
    d: Vec<Disk>,
    given_mass: bool,
    o: Opts,
    acts: Vec<Action>,
    sliding_bits: u64,
    dq: Vec<[f64; 3]>,
}

fn scene_case() -> impl Strategy<Value = SceneCase> {
    (0..BAD.len()).prop_flat_map(|level| {
        let bad = BAD[level];
        (
            (wild(4.0..40.0, bad), wild(-2.0..2.0, bad), wild(0.1..10.0, bad), params(bad), disks(14, bad)),
            (any::<bool>(), options(bad), actions(bad), any::<u64>()),
            prop::collection::vec(
                (wild(-1e-3..1e-3, bad), wild(-1e-3..1e-3, bad), wild(-1e-3..1e-3, bad))
                    .prop_map(|(a, b, c)| [a, b, c]),
                0..20,
            ),
        )
            .prop_map(|((width, gravity, density, p, d), (given_mass, o, acts, sliding_bits), dq)| SceneCase {
                width,
                gravity,
                density,
                p,
                d,
                given_mass,
                o,
                acts,
                sliding_bits,
                dq,
            })
    })
}

/// How far the cases of a test got: a test whose cases are all refused at the first
/// call would prove nothing.
#[derive(Default)]
struct Reached {
    cases: AtomicUsize,
    built: AtomicUsize,
    ran: AtomicUsize,
}

impl Reached {
    fn check(&self, what: &str) {
        let (n, b, r) = (self.cases.load(Relaxed), self.built.load(Relaxed), self.ran.load(Relaxed));
        eprintln!("{what}: {n} cases, {b} built, {r} ran");
        // About a quarter of the cases have no wild value at all (`BAD[0]`), and most
        // of those with few: at least a fifth must get through.
        assert!(b * 5 >= n && r * 5 >= n, "{what}: only {b} of {n} cases built and {r} ran");
    }
}

fn run_cases<S: Strategy>(cases: u32, strategy: S, test: impl Fn(S::Value) -> Result<(), TestCaseError>) {
    let mut runner = TestRunner::new(config(cases));
    if let Err(e) = runner.run(&strategy, test) {
        panic!("{e}");
    }
}

/// Scenes (box, gravity, density, contact law, disks), options and a sequence of
/// loads, runs and relaxations; then the linear response of where they ended.
#[test]
fn scenes_and_loads_run_or_are_refused() {
    let reached = Reached::default();
    run_cases(240, scene_case(), |c| {
        reached.cases.fetch_add(1, Relaxed);
        let Some(mut scene) = refused(Scene::new(c.width, c.gravity, c.density, c.p.clone())) else { return Ok(()) };
        add_with(&c.d, c.given_mass, |x, z, r, m, f| {
            let _ = refused(scene.add_disks(x, z, r, m, f));
        });
        let Some(mut sim) = refused(Simulation::new(&scene, c.o.build())) else { return Ok(()) };
        reached.built.fetch_add(1, Relaxed);
        assert_finite(&sim, "Simulation::new");
        if refused(sim.run(5)).is_some() {
            reached.ran.fetch_add(1, Relaxed);
            assert_finite(&sim, "run(5)");
        }
        for a in &c.acts {
            let ok = match a {
                Action::Run(n) => refused(sim.run(*n)).is_some(),
                Action::SetDt(dt, f) => refused(sim.set_dt(*dt, *f)).is_some(),
                Action::Velocities(v) => refused(sim.set_velocities(v)).is_some(),
                Action::Omega(w) => refused(sim.set_omega(w)).is_some(),
                Action::Force(disks, f, ramp) => refused(sim.apply_force(disks, f, *ramp)).is_some(),
                Action::AddDisks(d) => {
                    let mut ok = false;
                    add_with(d, c.given_mass, |x, z, r, m, f| ok = refused(sim.add_disks(x, z, r, m, f)).is_some());
                    ok
                }
                Action::Relax(n, m) => {
                    let method = [Method::Fire, Method::Fire2, Method::LocalDamping(0.7), Method::Viscous][*m as usize];
                    let opts = RelaxOptions { max_steps: *n, method, ..RelaxOptions::default() };
                    refused(relax::relax(&mut sim, opts)).is_some()
                }
            };
            // An accepted call leaves a finite state (a refused run may stop in the
            // middle of a step: its error says where).
            if ok {
                assert_finite(&sim, &format!("{a:?}"));
            }
        }
        let _ = refused(sim.net_forces());
        let _ = refused(sim.net_torques());
        let _ = refused(relax::residuals(&mut sim));
        let _ = sim.contacts();
        let _ = sim.elastic_energy();
        let _ = sim.kinetic_energy();
        let _ = sim.potential_energy();
        let _ = sim.memory_bytes();
        let state = sim.export_state();
        let _ = refused(sim.import_state(state));
        stiffness_of(&sim, c.sliding_bits, &c.dq);
        Ok(())
    });
    reached.check("scenes");
}

#[derive(Clone, Debug)]
struct CgCase {
    width: f64,
    pos: Vec<DVec2>,
    radius: Vec<f64>,
    fixed: Vec<bool>,
    pairs: Vec<(usize, usize, DVec2)>,
    points: Vec<DVec2>,
    gaussian: bool,
    w: f64,
    cutoff: Option<f64>,
    centre: bool,
    values: Vec<f64>,
    ncomp: usize,
    derivative: u8,
}

fn cg_case() -> impl Strategy<Value = CgCase> {
    (0..BAD.len()).prop_flat_map(|level| {
        let bad = BAD[level];
        (
            (
                wild(4.0..40.0, bad),
                prop::collection::vec(vec2(-5.0..25.0, -2.0..12.0, bad), 0..12),
                prop::collection::vec(wild(0.2..1.0, bad), 0..12),
                prop::collection::vec(any::<bool>(), 0..12),
                prop::collection::vec((0usize..13, 0usize..13, vec2(-5.0..5.0, -5.0..5.0, bad)), 0..16),
                prop::collection::vec(vec2(-5.0..25.0, -3.0..13.0, bad), 0..10),
            ),
            (
                any::<bool>(),
                wild(0.1..5.0, bad),
                prop::option::of(wild(1.0..6.0, bad)),
                any::<bool>(),
                prop::collection::vec(wild(-2.0..2.0, bad), 0..30),
                0usize..4,
                0u8..4,
            ),
        )
            .prop_map(
                |(
                    (width, pos, radius, fixed, pairs, points),
                    (gaussian, w, cutoff, centre, values, ncomp, derivative),
                )| {
                    CgCase {
                        width,
                        pos,
                        radius,
                        fixed,
                        pairs,
                        points,
                        gaussian,
                        w,
                        cutoff,
                        centre,
                        values,
                        ncomp,
                        derivative,
                    }
                },
            )
    })
}

/// Coarse graining of arbitrary contacts, bonds and particles, with every kernel,
/// width and cutoff, at arbitrary field points (a kernel or a bond far wider than the
/// box must be refused, not summed over 10^300 periodic images).
#[test]
fn coarse_graining_runs_or_is_refused() {
    let reached = Reached::default();
    run_cases(240, cg_case(), |c| {
        reached.cases.fetch_add(1, Relaxed);
        if std::env::var_os("BOUNDARY_TRACE").is_some() {
            eprintln!("{c:?}");
        }
        let kind = if c.gaussian { KernelKind::Gaussian } else { KernelKind::Heaviside };
        let Some(kernel) = refused(kind.with_width(c.w, c.cutoff)) else { return Ok(()) };
        reached.built.fetch_add(1, Relaxed);
        let (pos, width, points) = (&c.pos, c.width, &c.points);
        let n = pos.len();
        let (i, j): (Vec<usize>, Vec<usize>) = c.pairs.iter().map(|&(i, j, _)| (i, j)).unzip();
        let force: Vec<DVec2> = c.pairs.iter().map(|p| p.2).collect();
        let contacts =
            Contacts { width, positions: pos, radius: &c.radius, fixed: &c.fixed, i: &i, j: &j, force: &force };
        let boundary = if c.centre { Boundary::Centre } else { Boundary::ContactPoint };
        if let Some(segments) = refused(cg::contact_segments(&contacts, boundary)) {
            let _ = cg::virial(&segments);
            let _ = refused(cg::stress_at(&segments, width, points, &kernel));
            let _ = refused(cg::stress_at_with(&segments, width, points, &kernel, false));
        }
        // Segments straight from the caller, not only those of checked contacts.
        let raw: Vec<cg::Segment> = c
            .pairs
            .iter()
            .map(|&(a, b, f)| cg::Segment {
                a: pos.get(a).copied().unwrap_or(f),
                b: pos.get(b).copied().unwrap_or(-f),
                force: f,
            })
            .collect();
        if refused(cg::stress_at(&raw, width, points, &kernel)).is_some() {
            reached.ran.fetch_add(1, Relaxed);
        }
        let _ = refused(cg::stress_at_with(&raw, width, points, &kernel, false));
        let _ = refused(cg::density_at(width, pos, &c.values, c.ncomp, points, &kernel));
        let vel: Vec<DVec2> = pos.iter().map(|p| p.perp()).collect();
        let mass: Vec<f64> = c.values.iter().copied().chain(std::iter::repeat(1.0)).take(n).collect();
        let _ = refused(cg::kinetic_stress_at(width, pos, &vel, &mass, points, &kernel));
        if let Some(fk) = refused(kind.floor(c.w, c.cutoff)) {
            let xf: Vec<f64> = pos.iter().map(|p| p.x).collect();
            let fz: Vec<f64> = c.values.iter().take(n).copied().collect();
            let x: Vec<f64> = points.iter().map(|p| p.x).collect();
            let _ = refused(cg::floor_stress(&xf, &fz, width, &x, &[fk], c.derivative));
        }
        Ok(())
    });
    reached.check("coarse graining");
}
