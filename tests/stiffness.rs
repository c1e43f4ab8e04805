//! The stiffness of a static state against hand-derived matrices (two and three
//! disks) and against central finite differences of the engine's own force kernel
//! (relaxed piles, frictionless and frictional with sticking springs), plus the
//! consistent sliding test against one-sided differences at a contact on the
//! Coulomb bound and on a whole pile with contacts on it.

use glam::DVec2;
use granrs::contact::{self, Law, Pair, PairForce, Particles, Sink};
use granrs::relax::{self, RelaxOptions};
use granrs::space::PeriodicBox;
use granrs::stiffness::{Csr, Dofs, Floppy, Mode, StaticState, Stiffness};
use granrs::{ContactParams, Options, Scene, Simulation};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const KN: f64 = 1.5e4;
const KT: f64 = 0.75e4;

fn state(
    width: f64,
    pos: &[(f64, f64)],
    radius: &[f64],
    fixed: &[bool],
    mu: f64,
    history: &[(u32, u32, f64)],
) -> StaticState {
    StaticState {
        width,
        pos: pos.iter().map(|&(x, z)| DVec2::new(x, z)).collect(),
        radius: radius.to_vec(),
        fixed: fixed.to_vec(),
        params: ContactParams { kn: KN, kt: KT, mu, ..ContactParams::default() },
        history: history.to_vec(),
    }
}

fn dense(k: &Csr) -> Vec<Vec<f64>> {
    let mut m = vec![vec![0.0; k.n_cols]; k.n_rows];
    for (r, row) in m.iter_mut().enumerate() {
        for p in k.indptr[r]..k.indptr[r + 1] {
            row[k.indices[p]] = k.data[p];
        }
    }
    m
}

fn assert_matrix(got: &[Vec<f64>], want: &[Vec<f64>], what: &str) {
    // Entries are sums of a few products of numbers ~1e4: 1e-12 of the largest
    // entry is far above their round-off and far below any term of the stiffness
    // (the smallest, F/d ~ 1e-1 here, is 1e-5 of k_n).
    let scale = want.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
    for (r, (g, w)) in got.iter().zip(want).enumerate() {
        for (c, (a, b)) in g.iter().zip(w).enumerate() {
            assert!((a - b).abs() <= 1e-12 * scale, "{what}: K[{r}][{c}] = {a}, expected {b}\n{got:?}");
        }
    }
}

fn full(st: &Stiffness, modes: &[Mode]) -> (Dofs, Csr) {
    let dofs = st.dofs(&Floppy::default());
    let k = st.assemble(modes, &dofs).unwrap();
    (dofs, k)
}

#[test]
fn two_free_disks_match_the_hand_derived_stiffness() {
    // Disk 0 (R = 0.6) right of disk 1 (R = 0.5), n = x̂ (from 1 to 0), t = ẑ,
    // across the periodic seam: disk 0 at x = 0.3, disk 1 at x = width − 0.75.
    // With u = Δr_0 − Δr_1, w = Δs_0 + Δs_1 and the normal tilted by
    // θ = (Δz_0 − Δz_1)/d, the force by 1 on 0 is, to first order,
    //   f_x = F_n − k_n (Δx_0 − Δx_1) − F_t θ,
    //   f_z = F_t + F_n θ − k_t [(Δz_0 − Δz_1) − (Δs_0 + Δs_1)]     (sticking),
    //   τ_0/R_0 = τ_1/R_1 = −F_t_new,
    // and on disk 1 the opposite force.
    let width = 10.0;
    let d = 1.05; // overlap 0.05
    let xi0 = 2e-3; // F_t = −k_t ξ = −15, inside μ F_n = 0.5 · 750
    let s = state(width, &[(0.3, 2.0), (0.3 - d + width, 2.0)], &[0.6, 0.5], &[false, false], 0.5, &[(0, 1, xi0)]);
    let st = Stiffness::new(&s).unwrap();
    assert_eq!(st.contacts().len(), 1);
    let (fnorm, ft) = (KN * 0.05, -KT * xi0);
    let c = &st.contacts()[0];
    assert!((c.fnorm - fnorm).abs() < 1e-9 && (c.ft - ft).abs() < 1e-9, "{c:?}");
    let (gn, gt) = (fnorm / d, ft / d);
    let want = vec![
        vec![KN, gt, 0.0, -KN, -gt, 0.0],
        vec![0.0, KT - gn, -KT, 0.0, gn - KT, -KT],
        vec![0.0, -KT, KT, 0.0, KT, KT],
        vec![-KN, -gt, 0.0, KN, gt, 0.0],
        vec![0.0, gn - KT, KT, 0.0, KT - gn, KT],
        vec![0.0, -KT, KT, 0.0, KT, KT],
    ];
    let (_, k) = full(&st, &[Mode::Stick]);
    assert_matrix(&dense(&k), &want, "stick");
    // Not symmetric: K[0][1] = F_t/d but K[1][0] = 0 (the tangential force turns
    // with the normal).
    assert!(dense(&k)[0][1] != dense(&k)[1][0]);

    // The same contact on the Coulomb bound, sliding: F_t = σ μ F_n, σ = −1:
    //   f_z = σ μ (F_n − k_n (Δx_0 − Δx_1)) + F_n θ, τ/R = −F_t_new.
    let xi_lim = 0.5 * fnorm / KT; // −k_t ξ = −μ F_n
    let s = state(width, &[(0.3, 2.0), (0.3 - d + width, 2.0)], &[0.6, 0.5], &[false, false], 0.5, &[(0, 1, xi_lim)]);
    let st = Stiffness::new(&s).unwrap();
    let c = st.contacts()[0];
    assert!(st.at_limit(0, 1e-12), "ratio {}", c.ratio);
    let (gt, smk) = (c.ft / d, -0.5 * KN);
    let want = vec![
        vec![KN, gt, 0.0, -KN, -gt, 0.0],
        vec![smk, -gn, 0.0, -smk, gn, 0.0],
        vec![-smk, 0.0, 0.0, smk, 0.0, 0.0],
        vec![-KN, -gt, 0.0, KN, gt, 0.0],
        vec![-smk, gn, 0.0, smk, -gn, 0.0],
        vec![-smk, 0.0, 0.0, smk, 0.0, 0.0],
    ];
    let (_, k) = full(&st, &[Mode::Slide]);
    assert_matrix(&dense(&k), &want, "slide");
}

#[test]
fn disk_in_a_pocket_matches_the_hand_derived_stiffness() {
    // Free disk 0 (R = 0.5) resting on fixed disks 1 and 2 (R = 0.5), their centres
    // at (±a, −b) from it: normals (from the support to disk 0) n₁ = (sin α, cos α),
    // n₂ = (−sin α, cos α), tangents t = (−n_z, n_x): t₁ = (−cos α, sin α),
    // t₂ = (−cos α, −sin α). Summing the two contacts by hand (F_n the same on both),
    //   Σ n nᵀ = diag(2 sin²α, 2 cos²α),  Σ t tᵀ = diag(2 cos²α, 2 sin²α),
    //   Σ t = (−2 cos α, 0):
    // frictionless  K = diag(2 (k_n s² − g c²), 2 (k_n c² − g s²)),  g = F_n/d;
    // sticking      K_xx = 2 (k_n s² + (k_t − g) c²), K_zz = 2 (k_n c² + (k_t − g) s²),
    //               K_xs = K_sx = 2 k_t cos α, K_ss = 2 k_t, K_zs = K_sz = 0
    //               (F_t = 0: no history).
    let d = 0.999;
    let alpha: f64 = 0.4;
    let (a, b) = (d * alpha.sin(), d * alpha.cos());
    let pos = [(5.0, 3.0), (5.0 - a, 3.0 - b), (5.0 + a, 3.0 - b)];
    let (s2, c2, c) = (alpha.sin().powi(2), alpha.cos().powi(2), alpha.cos());
    let g = KN * (1.0 - d) / d;
    for mu in [0.0, 0.5] {
        let s = state(20.0, &pos, &[0.5; 3], &[false, true, true], mu, &[]);
        let st = Stiffness::new(&s).unwrap();
        assert_eq!(st.contacts().len(), 2);
        let modes = if mu == 0.0 { vec![Mode::Frictionless; 2] } else { vec![Mode::Stick; 2] };
        let (dofs, k) = full(&st, &modes);
        let want = if mu == 0.0 {
            vec![vec![2.0 * (KN * s2 - g * c2), 0.0], vec![0.0, 2.0 * (KN * c2 - g * s2)]]
        } else {
            vec![
                vec![2.0 * (KN * s2 + (KT - g) * c2), 0.0, 2.0 * KT * c],
                vec![0.0, 2.0 * (KN * c2 + (KT - g) * s2), 0.0],
                vec![2.0 * KT * c, 0.0, 2.0 * KT],
            ]
        };
        assert_eq!(dofs.of.len(), want.len());
        assert_matrix(&dense(&k), &want, &format!("pocket, mu = {mu}"));
    }
}

/// Collects the force on both disks of each pair, as the engine sums them
/// (the force by j on i on i, its opposite on j; τ/R = −F_t on both).
struct Net {
    q: Vec<[f64; 3]>,
}

impl Sink for Net {
    fn put(&mut self, _: usize, pair: &mut Pair, pf: PairForce) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        self.q[i][0] += pf.f.x;
        self.q[i][1] += pf.f.y;
        self.q[i][2] -= pf.ft;
        self.q[j][0] -= pf.f.x;
        self.q[j][1] -= pf.f.y;
        self.q[j][2] -= pf.ft;
    }
}

/// The engine's force kernel on the contacts of `st`, after the displacement
/// `h dq` taken in one step of length 1 (so the history advances by the kernel's
/// own `v_t Δt` with `v = h dq`), from the histories `xi`, with Coulomb
/// coefficients `mu`. Returns the contact part of `Q = (F_x, F_z, τ/R)` per disk.
fn engine_q(s: &StaticState, st: &Stiffness, xi: &[f64], mu: &[f64], dq: &[[f64; 3]], h: f64) -> Vec<[f64; 3]> {
    let n = s.pos.len();
    let pos: Vec<DVec2> = (0..n).map(|k| s.pos[k] + DVec2::new(dq[k][0], dq[k][1]) * h).collect();
    let vel: Vec<DVec2> = (0..n).map(|k| DVec2::new(dq[k][0], dq[k][1]) * h).collect();
    let omega: Vec<f64> = (0..n).map(|k| dq[k][2] * h / s.radius[k]).collect();
    let mut pairs = pairs_of(st, xi, mu);
    let parts = Particles::all(&pos, &vel, &vel, &omega, &s.radius);
    let law = Law::new(&s.params);
    let mut net = Net { q: vec![[0.0; 3]; n] };
    let bx = PeriodicBox::new(s.width);
    if st.frictional() {
        contact::block_forces::<true, false>(&mut pairs, &parts, &bx, &law, 1.0, 1.0, &mut net);
    } else {
        contact::block_forces::<false, false>(&mut pairs, &parts, &bx, &law, 1.0, 1.0, &mut net);
    }
    net.q
}

/// The state's contacts as engine pairs (no dashpot) with histories `xi` and
/// Coulomb coefficients `mu`.
fn pairs_of(st: &Stiffness, xi: &[f64], mu: &[f64]) -> Vec<Pair> {
    st.contacts().iter().enumerate().map(|(k, c)| Pair { i: c.i, j: c.j, gamma: 0.0, xi: xi[k], mu: mu[k] }).collect()
}

/// The histories of the state's contacts after one evaluation at rest by the
/// engine's kernel (a spring beyond the bound is reset to it, as the engine does).
fn settled(s: &StaticState, st: &Stiffness) -> Vec<f64> {
    let xi: Vec<f64> = st
        .contacts()
        .iter()
        .map(|c| s.history.iter().find(|h| (h.0, h.1) == (c.i, c.j)).map_or(0.0, |h| h.2))
        .collect();
    let mu: Vec<f64> = st.contacts().iter().map(|c| c.mu).collect();
    let n = s.pos.len();
    let zero = vec![DVec2::ZERO; n];
    let mut pairs = pairs_of(st, &xi, &mu);
    let spin = vec![0.0; n];
    let parts = Particles::all(&s.pos, &zero, &zero, &spin, &s.radius);
    let mut net = Net { q: vec![[0.0; 3]; n] };
    contact::block_forces::<true, false>(
        &mut pairs,
        &parts,
        &PeriodicBox::new(s.width),
        &Law::new(&s.params),
        0.0,
        1.0,
        &mut net,
    );
    pairs.iter().map(|p| p.xi).collect()
}

/// A relaxed pile: 24 floor disks, 150 grains, tight tolerances.
fn relaxed_pile(mu: f64) -> Simulation {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut xs, mut rs, mut x) = (vec![], vec![], 0.0);
    for _ in 0..24 {
        let r = rng.random_range(0.6..1.0);
        xs.push(x + r);
        rs.push(r);
        x += 2.0 * r + 0.05;
    }
    let width = x;
    let params = ContactParams { mu, ..ContactParams::default() };
    let mut s = Scene::new(width, 1.0, 1.0, params).unwrap();
    s.add_disks(&xs, &[0.0; 24], &rs, None, &[true; 24]).unwrap();
    let per_row = (width / 2.1).floor() as usize;
    let (mut fx, mut fz, mut fr) = (vec![], vec![], vec![]);
    for k in 0..150 {
        fx.push((k % per_row) as f64 * 2.1 + 1.05 + rng.random_range(-0.05..0.05));
        fz.push(2.5 + (k / per_row) as f64 * 2.1);
        fr.push(rng.random_range(0.5..1.0));
    }
    s.add_disks(&fx, &fz, &fr, None, &[false; 150]).unwrap();
    let mut sim = Simulation::new(&s, Options::default()).unwrap();
    let rep =
        relax::relax(&mut sim, RelaxOptions { tol_force: 1e-9, tol_velocity: 1e-9, ..Default::default() }).unwrap();
    assert!(rep.converged, "the pile should relax");
    sim
}

/// `K dq` against central differences of the engine's forces, for random
/// displacements (and rim turns) of the disks whose contacts all overlap by more
/// than 100 h, so that no contact opens within the difference.
fn check_against_differences(mu: f64, seed: u64) {
    let sim = relaxed_pile(mu);
    let s = StaticState::of(&sim);
    let st = Stiffness::new(&s).unwrap();
    let n = s.pos.len();
    let modes = vec![if st.frictional() { Mode::Stick } else { Mode::Frictionless }; st.contacts().len()];
    let (dofs, k) = full(&st, &modes);
    // Position round-off (|x| < 50: 7e-15) over h = 1e-7 gives a relative error of
    // about 1e-7 in the difference; the truncation error is O(h²/d²) ~ 1e-14.
    let h = 1e-7;
    let mut weak = vec![false; n];
    for c in st.contacts() {
        if c.fnorm / KN < 100.0 * h {
            weak[c.i as usize] = true;
            weak[c.j as usize] = true;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let xi = settled(&s, &st);
    // Sticking: Coulomb coefficients that no spring reaches.
    let mu_stick = vec![1e12; st.contacts().len()];
    for _ in 0..3 {
        let mut dq = vec![[0.0; 3]; n];
        let mut moved = 0;
        for d in 0..n {
            if !s.fixed[d] && !weak[d] {
                dq[d] = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
                if !st.frictional() {
                    dq[d][2] = 0.0;
                }
                moved += 1;
            }
        }
        assert!(moved > 100, "only {moved} disks moved");
        let plus = engine_q(&s, &st, &xi, &mu_stick, &dq, h);
        let minus = engine_q(&s, &st, &xi, &mu_stick, &dq, -h);
        let x: Vec<f64> = dofs.of.iter().map(|&(d, c)| dq[d][c]).collect();
        let kx = k.mul(&x);
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (r, &(d, c)) in dofs.of.iter().enumerate() {
            let fd = -(plus[d][c] - minus[d][c]) / (2.0 * h);
            err = err.max((fd - kx[r]).abs());
            norm = norm.max(kx[r].abs());
        }
        eprintln!("mu = {mu}: max |K dq − differences| / max |K dq| = {:.1e}", err / norm);
        assert!(err <= 1e-6 * norm, "mu = {mu}: max |K dq − differences| = {err:e}, max |K dq| = {norm:e}");
    }
}

#[test]
fn frictionless_pile_matches_central_differences() {
    check_against_differences(0.0, 1);
}

#[test]
fn frictional_sticking_pile_matches_central_differences() {
    check_against_differences(0.5, 2);
}

#[test]
fn contact_on_the_bound_slides_or_sticks_as_the_engine_does() {
    // A free disk on a fixed one with its spring exactly on the Coulomb bound
    // (F_t = +μ F_n after the engine's reset). A displacement that loads the spring
    // further makes it slide (F_t follows μ F_n), one that unloads it makes it stick;
    // `slip_drive` tells the two apart, and K with the chosen mode matches one-sided
    // second-order differences of the engine's kernel with its real clamp.
    let d = 0.999;
    let fnorm = KN * (1.0 - d);
    let xi_beyond = -0.5 * fnorm / KT * 1.001; // beyond the bound: the engine resets it
    let s = state(20.0, &[(5.0, 3.0), (5.0, 3.0 - d)], &[0.5, 0.5], &[false, true], 0.5, &[(0, 1, xi_beyond)]);
    let st = Stiffness::new(&s).unwrap();
    assert!(st.at_limit(0, 1e-12));
    let xi = settled(&s, &st);
    let mu = vec![0.5];
    // n = ẑ, t = (−1, 0); F_t > 0. Moving disk 0 by +x: t·u < 0 → dF_t^stick > 0,
    // loading the spring (slides). Moving by −x unloads it (sticks).
    for (dir, slides) in [(1.0, true), (-1.0, false)] {
        let dq = vec![[dir, 0.3, 0.1], [0.0; 3]];
        let drive = st.slip_drive(&dq).unwrap()[0];
        assert_eq!(drive > 0.0, slides, "drive {drive} for direction {dir}");
        let mode = if slides { Mode::Slide } else { Mode::Stick };
        let (dofs, k) = full(&st, &[mode]);
        let x: Vec<f64> = dofs.of.iter().map(|&(dd, c)| dq[dd][c]).collect();
        let kx = k.mul(&x);
        let h = 1e-6;
        let q0 = engine_q(&s, &st, &xi, &mu, &dq, 0.0);
        let q1 = engine_q(&s, &st, &xi, &mu, &dq, h);
        let q2 = engine_q(&s, &st, &xi, &mu, &dq, 2.0 * h);
        for (r, &(dd, c)) in dofs.of.iter().enumerate() {
            let fd = -(-3.0 * q0[dd][c] + 4.0 * q1[dd][c] - q2[dd][c]) / (2.0 * h);
            // Truncation O(h² k_n / d²) ~ 1e-8, round-off ~ 1e-16 k_n / h ~ 1e-6.
            assert!((fd - kx[r]).abs() < 1e-5, "{mode:?}: coordinate {r}: K dq = {}, differences {fd}", kx[r]);
        }
        // The other mode is wrong by the tangential stiffness, far beyond that.
        let other = if slides { Mode::Stick } else { Mode::Slide };
        let (_, k2) = full(&st, &[other]);
        let kx2 = k2.mul(&x);
        let fd = -(-3.0 * q0[0][0] + 4.0 * q1[0][0] - q2[0][0]) / (2.0 * h);
        assert!((fd - kx2[0]).abs() > 100.0, "{other:?} should not match");
    }
}

#[test]
fn assembly_is_the_same_on_any_number_of_threads() {
    let sim = relaxed_pile(0.5);
    let s = StaticState::of(&sim);
    let st = Stiffness::new(&s).unwrap();
    let modes = vec![Mode::Stick; st.contacts().len()];
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| full(&st, &modes).1);
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| full(&st, &modes).1);
    assert_eq!(one, two);
    // Every column index sorted within its row, one entry per (row, column).
    for r in 0..one.n_rows {
        assert!(one.indices[one.indptr[r]..one.indptr[r + 1]].windows(2).all(|w| w[0] < w[1]));
    }
}

#[test]
fn candidates_with_a_skin_give_the_grids_contacts() {
    // The pile's pairs within a skin (the caller's list) and the grid's own search
    // must give the same contacts in the same order, to the bit; a list out of order
    // or with a pair i >= j is refused with the pair named.
    let sim = relaxed_pile(0.5);
    let s = StaticState::of(&sim);
    let grid = Stiffness::new(&s).unwrap();
    assert!(grid.contacts().len() > 100);
    let bx = PeriodicBox::new(s.width);
    let n = s.pos.len();
    let mut cand = vec![];
    for i in 0..n {
        for j in i + 1..n {
            let cut = s.radius[i] + s.radius[j] + 0.3;
            if !(s.fixed[i] && s.fixed[j]) && bx.delta(s.pos[i], s.pos[j]).length() < cut {
                cand.push((i as u32, j as u32));
            }
        }
    }
    assert!(cand.len() > grid.contacts().len(), "the skin should add pairs that do not touch");
    let listed = Stiffness::with_candidates(&s, Some(&cand)).unwrap();
    assert_eq!(listed.contacts(), grid.contacts());
    let modes = vec![Mode::Stick; grid.contacts().len()];
    assert_eq!(full(&listed, &modes).1, full(&grid, &modes).1);
    let mut shuffled = cand.clone();
    shuffled.swap(0, 1);
    let e = Stiffness::with_candidates(&s, Some(&shuffled)).unwrap_err().to_string();
    assert!(e.contains("must be sorted"), "{e}");
    let e = Stiffness::with_candidates(&s, Some(&[(3, 3)])).unwrap_err().to_string();
    assert!(e.contains("(3, 3)") && e.contains("i < j"), "{e}");
}

#[test]
fn rattlers_and_free_rotations_are_found() {
    // Disk 0 rests on two fixed disks; disk 3 touches only disk 0 (a rattler);
    // disk 4 touches nothing. With both of disk 0's contacts sliding, nothing
    // resists its rotation.
    let d = 0.999;
    let alpha: f64 = 0.4;
    let (a, b) = (d * alpha.sin(), d * alpha.cos());
    let pos = [(5.0, 3.0), (5.0 - a, 3.0 - b), (5.0 + a, 3.0 - b), (5.0, 3.0 + d), (15.0, 9.0)];
    let s = state(30.0, &pos, &[0.5; 5], &[false, true, true, false, false], 0.5, &[]);
    let st = Stiffness::new(&s).unwrap();
    assert_eq!(st.contacts().len(), 3);
    let stick = st.modes(&[false; 3]).unwrap();
    let f = st.floppy(&stick);
    assert_eq!(f.rattlers, vec![3, 4]);
    assert!(f.free_rotations.is_empty());
    let slide = st.modes(&[true; 3]).unwrap();
    let f = st.floppy(&slide);
    assert_eq!(f.free_rotations, vec![0]);
    let dofs = st.dofs(&f);
    assert_eq!(dofs.of, vec![(0, 0), (0, 1)]);
}

#[test]
fn relaxed_pile_has_contacts_on_the_bound_and_no_rattlers() {
    // Under gravity every grain of a static pile rests on at least two contacts.
    let sim = relaxed_pile(0.5);
    let st = Stiffness::new(&StaticState::of(&sim)).unwrap();
    let modes = st.modes(&vec![false; st.contacts().len()]).unwrap();
    assert!(st.floppy(&modes).rattlers.is_empty());
    let n_free = sim.fixed().iter().filter(|f| !**f).count();
    assert_eq!(st.dofs(&Floppy::default()).of.len(), 3 * n_free);
}

#[test]
fn pile_on_the_bound_matches_one_sided_differences_along_the_slip() {
    // The relaxed frictional pile (μ = 0.5) holds 2 springs at the Coulomb bound and
    // 20 more within 10% of it: with μ = 0.45 these are on the bound too, held there
    // by the engine's clamp (`settled`). For a random displacement `dq` of the disks,
    // `slip_drive` says which of them slide (> 0) and which stick; K assembled with
    // those modes must match one-sided second-order differences of the engine's
    // kernel with its real clamp, taken along `dq` (h > 0: a contact that slides
    // keeps sliding, one that sticks leaves the bound). With every contact on the
    // bound sticking instead, or every one sliding, K must miss them.
    let sim = relaxed_pile(0.5);
    let mut s = StaticState::of(&sim);
    s.params.mu = 0.45;
    let st = Stiffness::new(&s).unwrap();
    let (n, nc) = (s.pos.len(), st.contacts().len());
    let xi = settled(&s, &st);
    let mu: Vec<f64> = st.contacts().iter().map(|c| c.mu).collect();
    // On the bound to 1e-9: a contact 1e-9 inside it that is driven outwards sticks
    // for the first ~1e-9 μ F_n / (k_t |dq|) ~ 1e-13 of the step h = 1e-7 only.
    let on: Vec<bool> = (0..nc).map(|k| st.at_limit(k, 1e-9)).collect();
    let h = 1e-7;
    // Disks left in place: those of contacts that could open within 2h (as above), then
    // those of contacts the differences would see change status within 2h (a contact
    // inside the bound reaching it, one on the bound driven by less than 1e-3 k_t per
    // unit displacement, where the O(h²) terms could decide), until none is left.
    let mut still = vec![false; n];
    for c in st.contacts() {
        if c.fnorm / KN < 200.0 * h {
            still[c.i as usize] = true;
            still[c.j as usize] = true;
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let random: Vec<[f64; 3]> = (0..n)
        .map(|_| [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)])
        .collect();
    let stick = vec![Mode::Stick; nc];
    let (dq, drive) = loop {
        let dq: Vec<[f64; 3]> = (0..n).map(|d| if s.fixed[d] || still[d] { [0.0; 3] } else { random[d] }).collect();
        let drive = st.slip_drive(&dq).unwrap();
        let inc = st.increments(&stick, &dq).unwrap();
        let mut changed = false;
        for (k, c) in st.contacts().iter().enumerate() {
            let (a, b) = (c.i as usize, c.j as usize);
            if (s.fixed[a] || still[a]) && (s.fixed[b] || still[b]) {
                continue; // neither disk moves
            }
            let (_, dfn, dft) = inc[k];
            let reaches = !on[k] && (c.ft + 2.0 * h * dft).abs() >= c.mu * (c.fnorm + 2.0 * h * dfn) * (1.0 - 1e-9);
            if reaches || on[k] && drive[k].abs() < 1e-3 * KT {
                still[a] = true;
                still[b] = true;
                changed = true;
            }
        }
        if !changed {
            break (dq, drive);
        }
    };
    let moving = |k: usize| {
        let c = st.contacts()[k];
        dq[c.i as usize] != [0.0; 3] || dq[c.j as usize] != [0.0; 3]
    };
    let sliding: Vec<bool> = (0..nc).map(|k| on[k] && drive[k] > 0.0).collect();
    let n_slide = (0..nc).filter(|&k| sliding[k] && moving(k)).count();
    let n_stick_on = (0..nc).filter(|&k| on[k] && !sliding[k] && moving(k)).count();
    let n_moved = (0..n).filter(|&d| dq[d] != [0.0; 3]).count();
    eprintln!(
        "pile: {nc} contacts, {} on the bound: {n_slide} sliding and {n_stick_on} sticking under dq; {n_moved} disks moved",
        on.iter().filter(|&&o| o).count()
    );
    assert!(n_slide >= 5 && n_stick_on >= 5 && n_moved > 100, "too few contacts on the bound to test");

    let q0 = engine_q(&s, &st, &xi, &mu, &dq, 0.0);
    let q1 = engine_q(&s, &st, &xi, &mu, &dq, h);
    let q2 = engine_q(&s, &st, &xi, &mu, &dq, 2.0 * h);
    let mismatch = |modes: &[Mode]| {
        let (dofs, k) = full(&st, modes);
        let x: Vec<f64> = dofs.of.iter().map(|&(d, c)| dq[d][c]).collect();
        let kx = k.mul(&x);
        let (mut err, mut norm) = (0.0f64, 0.0f64);
        for (r, &(d, c)) in dofs.of.iter().enumerate() {
            let fd = -(-3.0 * q0[d][c] + 4.0 * q1[d][c] - q2[d][c]) / (2.0 * h);
            err = err.max((fd - kx[r]).abs());
            norm = norm.max(kx[r].abs());
        }
        err / norm
    };
    let consistent = mismatch(&st.modes(&sliding).unwrap());
    let all_stick = mismatch(&st.modes(&vec![false; nc]).unwrap());
    let all_slide = mismatch(&st.modes(&on).unwrap());
    eprintln!(
        "pile on the bound: max |K dq − differences| / max |K dq| = {consistent:.1e} (slip_drive's modes), \
               {all_stick:.1e} (all sticking), {all_slide:.1e} (all on the bound sliding)"
    );
    // Round-off: forces ~1e2 known to ~1e−14 over h = 1e−7 give ~1e−5 against
    // |K dq| ~ k_n = 1.5e4, i.e. ~1e−9, and the truncation error is O(h²/d²): measured
    // 2.7e−8 (25 contacts on the bound, 11 sliding and 13 sticking under dq, one not
    // moved). A wrong status costs about k_t |dq| at that contact's disks: measured
    // 0.21 (all sticking) and 0.40 (all sliding) of the norm.
    assert!(consistent <= 1e-6, "slip_drive's modes: relative mismatch {consistent:e}");
    assert!(all_stick > 1e-3 && all_slide > 1e-3, "a wrong status must show: {all_stick:e}, {all_slide:e}");
}
