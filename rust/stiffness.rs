//! The stiffness of a static state: the linear response of a packing at rest to
//! an infinitesimal load.
//!
//! # What is differentiated
//! The coordinates of a free disk are `q = (x, z, s)` with `s = R θ` (the arc its
//! rim turns through); their generalised forces are `Q = (F_x, F_z, τ / R)`, the
//! net force and the net torque over the radius (the conjugate of `s`). Fixed disks
//! carry no coordinate. The stiffness is `K = −∂Q/∂q`, the Jacobian of the engine's
//! own net forces (gravity and loads are constant and drop out) for a quasi-static
//! displacement `Δq` from the state at rest: positions move by `Δr`, rims turn by
//! `Δs`, and each contact's history advances exactly as the engine advances it over
//! such a displacement, `ξ ← ξ + v_t Δt = ξ + Δr_ij · t − (Δs_i + Δs_j)` (the
//! velocities are `Δq / Δt`; the dashpot vanishes at rest). The forces at rest
//! are those of [`crate::contact::pair_law`] with zero velocities.
//!
//! # One contact
//! With `u = Δr_i − Δr_j` (minimum image), `w = Δs_i + Δs_j`, `n`, `t = (−n_z, n_x)`,
//! `d = |r_ij|` and the forces at rest `F_n = k_n δ`, `F_t`:
//! `dF_n = −k_n n·u`, `dn = t (t·u)/d`, `dt = −n (t·u)/d`, and for a spring that
//! sticks `dF_t = −k_t (t·u − w)`. The force by j on i, `f = F_n n + F_t t`, changes by
//! `df = dF_n n + dF_t t + (F_n t − F_t n)(t·u)/d`, which gives the blocks
//! - sticking: `−∂f/∂u = k_n n nᵀ + (k_t − F_n/d) t tᵀ + (F_t/d) n tᵀ`, `−∂f/∂w = −k_t t`,
//!   and for the rim coordinates (`τ_i/R_i = τ_j/R_j = −F_t`)
//!   `−∂(τ/R)/∂u = −k_t tᵀ`, `−∂(τ/R)/∂w = k_t`;
//! - sliding (the tangential force follows `F_t = σ μ F_n` with `σ = sign F_t`):
//!   `−∂f/∂u = k_n n nᵀ − (F_n/d) t tᵀ + σ μ k_n t nᵀ + (F_t/d) n tᵀ`, `−∂f/∂w = 0`,
//!   `−∂(τ/R)/∂u = −σ μ k_n nᵀ`, `−∂(τ/R)/∂w = 0`;
//! - frictionless scenes: `k_n n nᵀ − (F_n/d) t tᵀ` on `(x, z)` only.
//!
//! The force on j is `−f`, so its rows are those of i negated; both rim rows are
//! the same. `−(F_n/d) t tᵀ` and `(F_t/d) n tᵀ` are the geometric (prestress) terms:
//! the forces turn with the contact normal.
//!
//! # Structure
//! Frictionless, `K` is the (symmetric) Hessian of the elastic energy. With
//! sticking tangential springs it is symmetric except for `(F_t/d) n tᵀ`: the
//! history is a scalar along the tangent and turns rigidly with the normal, so the
//! tangential force is not the gradient of an energy (an increment `t·u` of the
//! history is not an exact differential once the normal turns). Sliding contacts
//! add `σ μ k_n t nᵀ` (the tangential force follows the normal force) with no
//! transpose partner. `K` is therefore not symmetric in general, and the solver
//! uses an LU factorisation.
//!
//! # Contacts at the Coulomb bound
//! A contact is *at the bound* when `|−k_t ξ| ≥ (1 − limit_tol) μ F_n`; only those
//! may slide. A contact whose friction coefficient is 0 always slides (its
//! tangential force stays 0). The caller decides which of those at the bound slide
//! (see [`Stiffness::slip_drive`] for the test of a consistent choice).
//!
//! # Assembly
//! Rows of a disk are assembled from its own contacts, in contact order, so the
//! matrix is the same bits for any thread count; rows run in parallel on rayon.
//! The result is CSR with sorted column indices, one entry per (row, column).

use glam::DVec2;
use rayon::prelude::*;

use crate::contact::{Law, PairInput, pair_geometry, pair_law, sign};
use crate::error::Result;
use crate::invalid;
use crate::neighbor::{Finder, is_candidate};
use crate::scene::ContactParams;
use crate::simulation::Simulation;
use crate::space::PeriodicBox;

/// A static state as the stiffness needs it (owned copies of the engine's arrays).
#[derive(Clone, Debug)]
pub struct StaticState {
    pub width: f64,
    pub pos: Vec<DVec2>,
    pub radius: Vec<f64>,
    pub fixed: Vec<bool>,
    pub params: ContactParams,
    /// `(i, j, ξ)` with `i < j` of pairs with a stored history; other pairs start at 0.
    pub history: Vec<(u32, u32, f64)>,
}

impl StaticState {
    /// The state of a simulation (its velocities are ignored: the state at rest).
    pub fn of(sim: &Simulation) -> Self {
        Self { history: sim.pairs_history().into_iter().filter(|h| h.2 != 0.0).collect(), ..Self::scene_of(sim) }
    }

    /// The scene of a simulation at its positions, with no history (for a caller
    /// that brings its own: collecting the engine's would be wasted).
    pub fn scene_of(sim: &Simulation) -> Self {
        Self {
            width: sim.width(),
            pos: sim.positions().to_vec(),
            radius: sim.radius().to_vec(),
            fixed: sim.fixed().to_vec(),
            params: sim.contact_params().clone(),
            history: Vec::new(),
        }
    }

    fn check(&self) -> Result<()> {
        let n = self.pos.len();
        if self.radius.len() != n || self.fixed.len() != n {
            return Err(invalid!(
                "positions, radius and fixed must have one row per disk (got {n}, {}, {})",
                self.radius.len(),
                self.fixed.len()
            ));
        }
        if !(self.width.is_finite() && self.width > 0.0) {
            return Err(invalid!("width = {}: must be a finite number > 0", self.width));
        }
        self.params.validate()?;
        for (k, p) in self.pos.iter().enumerate() {
            if !p.is_finite() {
                return Err(invalid!("disk {k}: position ({}, {}) must be finite", p.x, p.y));
            }
        }
        for &(i, j, xi) in &self.history {
            if i as usize >= n || j as usize >= n || i >= j || !xi.is_finite() {
                return Err(invalid!("history entry ({i}, {j}, {xi}): needs i < j < {n} and a finite ξ"));
            }
        }
        Ok(())
    }
}

/// One touching pair of the state at rest.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    pub i: u32,
    pub j: u32,
    /// Normal (from j to i) and tangent.
    pub n: DVec2,
    pub t: DVec2,
    /// Centre distance `d`.
    pub dist: f64,
    /// Forces at rest: `F_n = k_n δ`, `F_t` after the Coulomb clamp.
    pub fnorm: f64,
    pub ft: f64,
    /// The pair's Coulomb coefficient.
    pub mu: f64,
    /// `|−k_t ξ| / (μ F_n)` (the stored spring against the bound; `inf` when μ = 0
    /// with a loaded spring, 0 without friction).
    pub ratio: f64,
    /// The history after the law's Coulomb clamp (as the engine would store it) and
    /// whether the clamp acted (the given spring was beyond the bound).
    pub xi: f64,
    pub sliding: bool,
}

/// How a contact's tangential spring responds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Elastic tangential spring.
    Stick,
    /// `F_t = σ μ F_n`.
    Slide,
    /// No tangential force at all (frictionless scene).
    Frictionless,
}

/// The stiffness of one static state: its contacts and coordinates.
#[derive(Clone, Debug)]
pub struct Stiffness {
    n_disks: usize,
    kn: f64,
    kt: f64,
    frictional: bool,
    fixed: Vec<bool>,
    contacts: Vec<Contact>,
    /// Contacts of each disk, in contact order (CSR by disk).
    adj_start: Vec<usize>,
    adj: Vec<u32>,
}

/// A sparse matrix in compressed sparse rows (sorted columns).
#[derive(Clone, Debug, PartialEq)]
pub struct Csr {
    pub n_rows: usize,
    pub n_cols: usize,
    pub indptr: Vec<usize>,
    pub indices: Vec<usize>,
    pub data: Vec<f64>,
}

impl Csr {
    /// `y = A x`.
    pub fn mul(&self, x: &[f64]) -> Vec<f64> {
        (0..self.n_rows)
            .map(|r| (self.indptr[r]..self.indptr[r + 1]).map(|k| self.data[k] * x[self.indices[k]]).sum())
            .collect()
    }
}

/// Which coordinates take part: a free disk's `(x, z)` unless it is removed, its
/// `s` unless it is removed or its rotation is free. Coordinates are numbered disk
/// by disk in index order, `(x, z[, s])` within a disk.
#[derive(Clone, Debug, PartialEq)]
pub struct Dofs {
    /// Coordinate number of `(disk, component)`, `None` when it takes no part.
    pub index: Vec<[Option<usize>; 3]>,
    /// `(disk, component)` of each coordinate.
    pub of: Vec<(usize, usize)>,
}

/// Zero modes found from the contact network.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Floppy {
    /// Free disks held by fewer than two contacts (found iteratively: a contact with
    /// such a disk does not hold the other one): all their coordinates are removed.
    pub rattlers: Vec<usize>,
    /// Free disks (not rattlers) none of whose contacts sticks: nothing resists
    /// their rotation, so their `s` is removed.
    pub free_rotations: Vec<usize>,
}

impl Stiffness {
    /// The contacts of `state` at rest (a clear error for coincident centres).
    pub fn new(state: &StaticState) -> Result<Self> {
        Self::with_candidates(state, None)
    }

    /// The contacts of `state` at rest among `candidates`: pairs `i < j` sorted by
    /// `(i, j)` that must hold every touching pair (a caller that keeps a list with a
    /// skin, valid while no disk has moved half of it); `None` finds them on a grid.
    /// Either way the same pairs in the same order, so the same contacts to the bit;
    /// the list saves the grid's search (the most of a call on a paper sample).
    pub fn with_candidates(state: &StaticState, candidates: Option<&[(u32, u32)]>) -> Result<Self> {
        state.check()?;
        let n = state.pos.len();
        let p = &state.params;
        let bx = PeriodicBox::new(state.width);
        let pos: Vec<DVec2> = state.pos.iter().map(|q| DVec2::new(bx.wrap_x(q.x), q.y)).collect();
        // Touching pairs: candidates with no skin use the law's own test (d < R_i + R_j).
        let pairs = match candidates {
            None => Finder::Grid.find(&bx, &pos, &state.radius, &state.fixed, 0.0),
            Some(c) => {
                if let Some(w) = c.windows(2).find(|w| w[0] >= w[1]) {
                    return Err(invalid!(
                        "candidates: ({}, {}) then ({}, {}): must be sorted and unique",
                        w[0].0,
                        w[0].1,
                        w[1].0,
                        w[1].1
                    ));
                }
                if let Some(&(i, j)) = c.iter().find(|&&(i, j)| i >= j || j as usize >= n) {
                    return Err(invalid!("candidates: pair ({i}, {j}) needs i < j < {n}"));
                }
                c.iter()
                    .copied()
                    .filter(|&(i, j)| is_candidate(&bx, &pos, &state.radius, &state.fixed, 0.0, i as usize, j as usize))
                    .collect()
            }
        };
        let mut hist = state.history.clone();
        hist.sort_by_key(|h| (h.0, h.1));
        let frictional = p.frictional();
        let law = Law::new(p);
        let mut contacts = Vec::with_capacity(pairs.len());
        let mut h = 0;
        for (i, j) in pairs {
            while h < hist.len() && (hist[h].0, hist[h].1) < (i, j) {
                h += 1;
            }
            let xi = if h < hist.len() && (hist[h].0, hist[h].1) == (i, j) { hist[h].2 } else { 0.0 };
            let (a, b) = (i as usize, j as usize);
            let d = bx.delta(pos[a], pos[b]);
            let mu = if state.fixed[a] || state.fixed[b] { p.mu_of_fixed() } else { p.mu };
            let input =
                PairInput { dx: d.x, dz: d.y, rs: state.radius[a] + state.radius[b], xi, mu, ..Default::default() };
            let g = pair_geometry(input.dx, input.dz, input.rs);
            if g.on == 0.0 {
                continue;
            }
            if g.dist == 0.0 {
                return Err(invalid!("disks {i} and {j} have coincident centres: the contact has no normal"));
            }
            let out = if frictional {
                pair_law::<true>(&input, &g, &law, 0.0)
            } else {
                pair_law::<false>(&input, &g, &law, 0.0)
            };
            let ratio = if !frictional {
                0.0
            } else if mu * out.fnorm > 0.0 {
                (p.kt * xi).abs() / (mu * out.fnorm)
            } else if xi != 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            contacts.push(Contact {
                i,
                j,
                n: out.n,
                t: out.t,
                dist: g.dist,
                fnorm: out.fnorm,
                ft: out.ft,
                mu,
                ratio,
                xi: out.xi,
                sliding: out.sliding,
            });
        }
        let mut adj_start = vec![0usize; n + 1];
        for c in &contacts {
            adj_start[c.i as usize + 1] += 1;
            adj_start[c.j as usize + 1] += 1;
        }
        for k in 0..n {
            adj_start[k + 1] += adj_start[k];
        }
        let mut fill = adj_start.clone();
        let mut adj = vec![0u32; adj_start[n]];
        for (k, c) in contacts.iter().enumerate() {
            for d in [c.i as usize, c.j as usize] {
                adj[fill[d]] = k as u32;
                fill[d] += 1;
            }
        }
        Ok(Self { n_disks: n, kn: p.kn, kt: p.kt, frictional, fixed: state.fixed.clone(), contacts, adj_start, adj })
    }

    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }
    pub fn n_disks(&self) -> usize {
        self.n_disks
    }
    /// True when the scene has tangential springs (then each free disk has the rim
    /// coordinate `s`).
    pub fn frictional(&self) -> bool {
        self.frictional
    }
    /// Coordinates per free disk: 3 with friction, 2 without.
    pub fn dofs_per_disk(&self) -> usize {
        if self.frictional { 3 } else { 2 }
    }

    /// The generalised contact forces `Q = (F_x, F_z, τ/R)` on each disk (rows of
    /// fixed disks included), summed contact by contact in contact order: the force
    /// by j on i, `f = F_n n + F_t t`, on i and `−f` on j, and `τ/R = −F_t` on both.
    /// Gravity and loads are not included.
    pub fn contact_forces(&self) -> Vec<[f64; 3]> {
        let mut q = vec![[0.0; 3]; self.n_disks];
        for c in &self.contacts {
            let f = c.n * c.fnorm + c.t * c.ft;
            let (a, b) = (c.i as usize, c.j as usize);
            q[a][0] += f.x;
            q[a][1] += f.y;
            q[a][2] -= c.ft;
            q[b][0] -= f.x;
            q[b][1] -= f.y;
            q[b][2] -= c.ft;
        }
        q
    }

    /// Whether contact `k` is at the Coulomb bound within `limit_tol` (relative):
    /// only those may slide. A contact with `μ = 0` in a frictional scene always is.
    pub fn at_limit(&self, k: usize, limit_tol: f64) -> bool {
        let c = &self.contacts[k];
        self.frictional && (c.mu == 0.0 || c.ratio >= 1.0 - limit_tol)
    }

    /// The mode of each contact: `sliding[k]` picks [`Mode::Slide`] for a contact at
    /// the bound; a contact with `μ = 0` always slides; without friction every contact
    /// is [`Mode::Frictionless`].
    pub fn modes(&self, sliding: &[bool]) -> Result<Vec<Mode>> {
        if sliding.len() != self.contacts.len() {
            return Err(invalid!("sliding: {} values for {} contacts", sliding.len(), self.contacts.len()));
        }
        Ok(self
            .contacts
            .iter()
            .zip(sliding)
            .map(|(c, &s)| {
                if !self.frictional {
                    Mode::Frictionless
                } else if s || c.mu == 0.0 {
                    Mode::Slide
                } else {
                    Mode::Stick
                }
            })
            .collect())
    }

    /// Zero modes of the contact network for these modes (see [`Floppy`]).
    pub fn floppy(&self, modes: &[Mode]) -> Floppy {
        let n = self.n_disks;
        let mut out = vec![false; n];
        loop {
            let mut changed = false;
            for d in 0..n {
                if self.fixed[d] || out[d] {
                    continue;
                }
                let held = self.disk_contacts(d).filter(|&k| !out[self.other(k, d)]).count();
                if held < 2 {
                    out[d] = true;
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        let rattlers: Vec<usize> = (0..n).filter(|&d| out[d]).collect();
        let free_rotations = if self.frictional {
            (0..n)
                .filter(|&d| {
                    !self.fixed[d]
                        && !out[d]
                        && !self.disk_contacts(d).any(|k| modes[k] == Mode::Stick && !out[self.other(k, d)])
                })
                .collect()
        } else {
            vec![]
        };
        Floppy { rattlers, free_rotations }
    }

    /// The coordinates that take part once `floppy` is removed.
    pub fn dofs(&self, floppy: &Floppy) -> Dofs {
        let mut removed = vec![false; self.n_disks];
        floppy.rattlers.iter().for_each(|&d| removed[d] = true);
        let mut no_rot = vec![!self.frictional; self.n_disks];
        floppy.free_rotations.iter().for_each(|&d| no_rot[d] = true);
        let (mut index, mut of) = (vec![[None; 3]; self.n_disks], vec![]);
        for d in 0..self.n_disks {
            if self.fixed[d] || removed[d] {
                continue;
            }
            for (c, slot) in index[d].iter_mut().enumerate() {
                if c == 2 && no_rot[d] {
                    continue;
                }
                *slot = Some(of.len());
                of.push((d, c));
            }
        }
        Dofs { index, of }
    }

    fn disk_contacts(&self, d: usize) -> impl Iterator<Item = usize> + '_ {
        self.adj[self.adj_start[d]..self.adj_start[d + 1]].iter().map(|&k| k as usize)
    }

    fn other(&self, k: usize, d: usize) -> usize {
        let c = &self.contacts[k];
        if c.i as usize == d { c.j as usize } else { c.i as usize }
    }

    /// The blocks of contact `k` in `mode` (module doc): `A = −∂f/∂u`, `b = −∂f/∂w`,
    /// `c = −∂(τ/R)/∂u`, `e = −∂(τ/R)/∂w`, as `[[A_xx, A_xz], [A_zx, A_zz]]`.
    pub fn blocks(&self, k: usize, mode: Mode) -> ([[f64; 2]; 2], [f64; 2], [f64; 2], f64) {
        let c = &self.contacts[k];
        let (n, t) = (c.n, c.t);
        let outer = |a: DVec2, b: DVec2| [[a.x * b.x, a.x * b.y], [a.y * b.x, a.y * b.y]];
        let (nn, tt, nt, tn) = (outer(n, n), outer(t, t), outer(n, t), outer(t, n));
        let geo_n = c.fnorm / c.dist;
        let geo_t = c.ft / c.dist;
        let mut a = [[0.0; 2]; 2];
        let (b, cc, e);
        match mode {
            Mode::Frictionless => {
                for r in 0..2 {
                    for s in 0..2 {
                        a[r][s] = self.kn * nn[r][s] - geo_n * tt[r][s];
                    }
                }
                (b, cc, e) = ([0.0; 2], [0.0; 2], 0.0);
            }
            Mode::Stick => {
                for r in 0..2 {
                    for s in 0..2 {
                        a[r][s] = self.kn * nn[r][s] + (self.kt - geo_n) * tt[r][s] + geo_t * nt[r][s];
                    }
                }
                (b, cc, e) = ([-self.kt * t.x, -self.kt * t.y], [-self.kt * t.x, -self.kt * t.y], self.kt);
            }
            Mode::Slide => {
                let smk = sign(c.ft) * c.mu * self.kn;
                for r in 0..2 {
                    for s in 0..2 {
                        a[r][s] = self.kn * nn[r][s] - geo_n * tt[r][s] + smk * tn[r][s] + geo_t * nt[r][s];
                    }
                }
                (b, cc, e) = ([0.0; 2], [-smk * n.x, -smk * n.y], 0.0);
            }
        }
        (a, b, cc, e)
    }

    /// The 6 × 6 (or 4 × 4 without friction) block of contact `k` over
    /// `(x_i, z_i, s_i, x_j, z_j, s_j)`: rows are `−∂Q/∂q` for the generalised forces of
    /// i then j.
    pub fn local(&self, k: usize, mode: Mode) -> [[f64; 6]; 6] {
        let (a, b, c, e) = self.blocks(k, mode);
        let mut m = [[0.0; 6]; 6];
        for r in 0..2 {
            for s in 0..2 {
                m[r][s] = a[r][s];
                m[r][3 + s] = -a[r][s];
                m[3 + r][s] = -a[r][s];
                m[3 + r][3 + s] = a[r][s];
            }
            m[r][2] = b[r];
            m[r][5] = b[r];
            m[3 + r][2] = -b[r];
            m[3 + r][5] = -b[r];
        }
        for s in 0..2 {
            m[2][s] = c[s];
            m[2][3 + s] = -c[s];
            m[5][s] = c[s];
            m[5][3 + s] = -c[s];
        }
        m[2][2] = e;
        m[2][5] = e;
        m[5][2] = e;
        m[5][5] = e;
        m
    }

    /// `K` over the coordinates `dofs` for these modes, in CSR (rows in parallel;
    /// the same bits for any thread count).
    pub fn assemble(&self, modes: &[Mode], dofs: &Dofs) -> Result<Csr> {
        if modes.len() != self.contacts.len() {
            return Err(invalid!("modes: {} values for {} contacts", modes.len(), self.contacts.len()));
        }
        let nd = dofs.of.len();
        let rows: Vec<Vec<(usize, f64)>> = (0..nd)
            .into_par_iter()
            .with_min_len(256)
            .map(|r| {
                let (d, comp) = dofs.of[r];
                let mut entries: Vec<(usize, f64)> = Vec::with_capacity(32);
                for k in self.disk_contacts(d) {
                    let c = &self.contacts[k];
                    let m = self.local(k, modes[k]);
                    let row = if c.i as usize == d { comp } else { 3 + comp };
                    for (side, disk) in [(0, c.i as usize), (3, c.j as usize)] {
                        for cc in 0..3 {
                            if let Some(col) = dofs.index[disk][cc] {
                                let v = m[row][side + cc];
                                if v != 0.0 {
                                    entries.push((col, v));
                                }
                            }
                        }
                    }
                }
                // A stable sort keeps each column's contributions in contact order.
                entries.sort_by_key(|e| e.0);
                let mut merged: Vec<(usize, f64)> = Vec::with_capacity(entries.len());
                for (col, v) in entries {
                    match merged.last_mut() {
                        Some(last) if last.0 == col => last.1 += v,
                        _ => merged.push((col, v)),
                    }
                }
                merged
            })
            .collect();
        let mut indptr = Vec::with_capacity(nd + 1);
        indptr.push(0);
        let nnz: usize = rows.iter().map(|r| r.len()).sum();
        let (mut indices, mut data) = (Vec::with_capacity(nnz), Vec::with_capacity(nnz));
        for r in rows {
            for (c, v) in r {
                indices.push(c);
                data.push(v);
            }
            indptr.push(indices.len());
        }
        Ok(Csr { n_rows: nd, n_cols: nd, indptr, indices, data })
    }

    /// The relative displacement `(u, w)` of contact `k` from the coordinates `dq`
    /// (per disk `(Δx, Δz, Δs)`; fixed disks must have zeros).
    fn relative(&self, k: usize, dq: &[[f64; 3]]) -> (DVec2, f64) {
        let c = &self.contacts[k];
        let (a, b) = (&dq[c.i as usize], &dq[c.j as usize]);
        (DVec2::new(a[0] - b[0], a[1] - b[1]), a[2] + b[2])
    }

    /// The force increments of every contact for the displacement `dq` (per disk,
    /// `(Δx, Δz, Δs)`): `(df, dF_n, dF_t)` with `df` the increment of the force by j
    /// on i.
    pub fn increments(&self, modes: &[Mode], dq: &[[f64; 3]]) -> Result<Vec<(DVec2, f64, f64)>> {
        if dq.len() != self.n_disks || modes.len() != self.contacts.len() {
            return Err(invalid!(
                "displacements: {} rows for {} disks, modes: {} for {} contacts",
                dq.len(),
                self.n_disks,
                modes.len(),
                self.contacts.len()
            ));
        }
        Ok((0..self.contacts.len())
            .into_par_iter()
            .with_min_len(1024)
            .map(|k| {
                let c = &self.contacts[k];
                let (u, w) = self.relative(k, dq);
                let dfn = -self.kn * c.n.dot(u);
                let dft = match modes[k] {
                    Mode::Frictionless => 0.0,
                    Mode::Stick => -self.kt * (c.t.dot(u) - w),
                    Mode::Slide => sign(c.ft) * c.mu * dfn,
                };
                let turn = c.t.dot(u) / c.dist;
                let df = c.n * dfn + c.t * dft + (c.t * c.fnorm - c.n * c.ft) * turn;
                (df, dfn, dft)
            })
            .collect())
    }

    /// For each contact, how far the displacement `dq` drives its spring past the
    /// Coulomb bound: `σ dF_t^stick − μ dF_n` with `dF_t^stick = −k_t (t·u − w)` the
    /// increment a sticking spring would take and `σ = sign F_t` (for a contact with
    /// `F_t = 0`, the sign of the increment). A contact at the bound slides
    /// consistently when this is > 0 and sticks consistently when it is ≤ 0.
    pub fn slip_drive(&self, dq: &[[f64; 3]]) -> Result<Vec<f64>> {
        if dq.len() != self.n_disks {
            return Err(invalid!("displacements: {} rows for {} disks", dq.len(), self.n_disks));
        }
        Ok((0..self.contacts.len())
            .map(|k| {
                let c = &self.contacts[k];
                let (u, w) = self.relative(k, dq);
                let dft = -self.kt * (c.t.dot(u) - w);
                let dfn = -self.kn * c.n.dot(u);
                let s = if c.ft != 0.0 { sign(c.ft) } else { sign(dft) };
                s * dft - c.mu * dfn
            })
            .collect())
    }
}
