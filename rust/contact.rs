//! The linear Cundall–Strack contact law and the pair kernel.
//!
//! The law is stated once, for one pair, in [`pair_law`] (after
//! [`pair_geometry`]): the scalar force pass, the contact report
//! ([`report`]) and the stiffness of a static state ([`crate::stiffness`]) derive
//! from it; the AVX pass is its one four-lane copy, tested against it bit for bit.
//!
//! Conventions: `n = r_ij / |r_ij|` points from j to i, `t = (−n_z, n_x)`;
//! the force returned is the force **by j on i**; `F_n > 0` is repulsive;
//! the torques are `τ_i = −R_i F_t`, `τ_j = −R_j F_t`.
//!
//! Velocities inside a velocity-Verlet step: the tangential increment
//! `ξ ← ξ + v_t Δt` uses the half-step velocities `v(t + Δt/2)`, so that it is
//! exactly the relative displacement of the contact points over the step (the
//! positions advance by `v(t + Δt/2) Δt`). The normal dashpot uses the predicted
//! end-of-step velocity `v(t + Δt/2) + F(t)/m Δt/2`: with the half-step velocity
//! alone (as LAMMPS does) the dashpot lags by half a step and the restitution
//! coefficient is only first-order accurate (1.2% off at ζ = 0.2, Δt = t_c/50);
//! with the prediction it is second order.
//!
//! The pair kernel ([`block_forces`]) has two force passes: AVX, four pairs at a
//! time, where the CPU has it (detected at run time), and a portable scalar one
//! elsewhere (or with `Options::scalar_kernel`). Both do the same IEEE operations
//! in the same order (no fused multiply-add: it made the results differ in the last
//! bits, and that was enough to change which prepared samples rearrange under a
//! load), so they give the same bits for finite inputs, up to the sign of zero
//! contributions (which no sum sees); only NaN propagation may differ. The serial
//! and parallel paths, and every thread count, agree bit for bit either way (both
//! paths call the same kernel). A test checks the two passes against each other.

use glam::DVec2;

use crate::scene::ContactParams;
use crate::space::PeriodicBox;

/// One candidate pair of the neighbour list with its per-pair constants and the
/// contact history.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C)]
pub struct Pair {
    pub i: u32,
    pub j: u32,
    /// Normal dashpot `2 ζ sqrt(k_n m_eff)`.
    pub gamma: f64,
    /// Accumulated tangential displacement ξ (the history); 0 when not touching.
    pub xi: f64,
    /// Coulomb coefficient of this pair (the scene's `mu`, or `mu_fixed` for a pair
    /// with a fixed disk).
    pub mu: f64,
}

/// Contact-law constants in the form the kernel wants.
#[derive(Clone, Copy, Debug)]
pub struct Law {
    pub kn: f64,
    pub kt: f64,
    pub inv_kt: f64,
    pub clamp_normal: bool,
    /// Use the portable scalar force pass even where the AVX one is available
    /// (see [`block_forces`]); for testing the fallback.
    pub force_scalar: bool,
}

impl Law {
    pub fn new(p: &ContactParams) -> Self {
        Self {
            kn: p.kn,
            kt: p.kt,
            inv_kt: if p.kt > 0.0 { 1.0 / p.kt } else { 0.0 },
            clamp_normal: p.clamp_normal,
            force_scalar: false,
        }
    }
}

/// One pair as the contact law reads it: the separation, the velocity
/// differences and the pair's constants and history.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairInput {
    /// Minimum-image separation `r_i − r_j`, x component.
    pub dx: f64,
    /// Separation, z component.
    pub dz: f64,
    /// `R_i + R_j`.
    pub rs: f64,
    /// `v_i − v_j` for the normal dashpot.
    pub dvn: DVec2,
    /// `v_i − v_j` for the tangential increment.
    pub dv: DVec2,
    /// `R_i ω_i + R_j ω_j`.
    pub w: f64,
    /// Normal dashpot `γ_n`.
    pub gamma: f64,
    /// The history `ξ` before this evaluation.
    pub xi: f64,
    /// Coulomb coefficient of the pair.
    pub mu: f64,
}

/// The geometry stage of [`pair_law`] (kept apart so that a loop over many pairs
/// can run all the square roots and divisions first).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Geometry {
    /// `d = |r_ij|`.
    pub dist: f64,
    /// `1 / max(d, MIN_POSITIVE)`: coincident centres give `n = 0` (no force)
    /// instead of NaN.
    pub inv_d: f64,
    /// 1 if the disks touch (`d < R_i + R_j`), else 0.
    pub on: f64,
}

/// What the contact law gives for one pair.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairLaw {
    /// Normal `n` (from j to i) and tangent `t = (−n_z, n_x)`.
    pub n: DVec2,
    pub t: DVec2,
    /// Overlap `δ = R_i + R_j − d` (negative when apart).
    pub overlap: f64,
    /// Normal force `F_n` (0 when apart).
    pub fnorm: f64,
    /// Tangential force `F_t` after the Coulomb clamp.
    pub ft: f64,
    /// The advanced history (0 when apart; unchanged by the frictionless law).
    pub xi: f64,
    /// The trial force exceeded the Coulomb bound, `|−k_t ξ| > μ |F_n|`: the
    /// contact slides in this evaluation and its spring was reset.
    pub sliding: bool,
    /// Force by j on i, `F_n n + F_t t`.
    pub f: DVec2,
}

/// The geometry stage of the contact law: distance, its inverse and whether the
/// disks touch.
#[inline(always)]
pub fn pair_geometry(dx: f64, dz: f64, rs: f64) -> Geometry {
    let r2 = dx * dx + dz * dz;
    let on = if r2 < rs * rs { 1.0 } else { 0.0 };
    let dist = r2.sqrt();
    Geometry { dist, inv_d: 1.0 / dist.max(f64::MIN_POSITIVE), on }
}

/// The contact law of one pair, in the physics' order: geometry (from
/// [`pair_geometry`]), normal spring, normal dashpot, tangential spring on the
/// history advanced by `v_t dt_hist`, Coulomb clamp (with the spring reset to what
/// the Coulomb force stretches it to). This is the one scalar statement of the law:
/// the scalar force pass, the contact report and the stiffness of a static state
/// use it, and the AVX pass of [`block_forces`] is its four-lane copy (the same
/// IEEE operations in the same order; a test checks the bits).
///
/// A pair that does not touch gets a zero normal force and history (its tangential
/// force is then a zero too: the bound is 0). `FRICTION = false` is the
/// frictionless law: no tangential force, the history left as it is.
#[inline(always)]
pub fn pair_law<const FRICTION: bool>(p: &PairInput, g: &Geometry, law: &Law, dt_hist: f64) -> PairLaw {
    let n = DVec2::new(p.dx * g.inv_d, p.dz * g.inv_d);
    let t = DVec2::new(-n.y, n.x);
    let overlap = p.rs - g.dist;
    let vn = p.dvn.dot(n);
    let mut fnorm = law.kn * overlap - p.gamma * vn;
    if law.clamp_normal {
        fnorm = fnorm.max(0.0);
    }
    fnorm *= g.on;
    if FRICTION {
        let vt = p.dv.dot(t) - p.w;
        let xi = p.xi + vt * dt_hist;
        let ft_trial = -law.kt * xi;
        let limit = p.mu * fnorm.abs();
        let ft = ft_trial.max(-limit).min(limit);
        let sliding = ft_trial.abs() > limit;
        let xi = if sliding { -ft * law.inv_kt } else { xi };
        PairLaw { n, t, overlap, fnorm, ft, xi: xi * g.on, sliding, f: n * fnorm + t * ft }
    } else {
        PairLaw { n, t, overlap, fnorm, ft: 0.0, xi: p.xi, sliding: false, f: n * fnorm }
    }
}

/// Read-only particle data the kernel needs: the disks `first..` (`pos[0]` is disk
/// `first`'s). The kernel reads no disk at or beyond `end`: a pair whose `j` lies
/// there (a cross pair of a row block, evaluated beforehand) is evaluated on disk
/// `i` twice, a placeholder that the sink replaces (see [`Sink::put`]).
pub struct Particles<'a> {
    pub pos: &'a [DVec2],
    /// Velocities for the tangential increment (half-step inside a step).
    pub vel: &'a [DVec2],
    /// Velocities for the normal dashpot (predicted end-of-step inside a step).
    pub vel_n: &'a [DVec2],
    pub omega: &'a [f64],
    /// Radii of every disk (from disk 0; never written during a step).
    pub radius: &'a [f64],
    pub first: usize,
    pub end: usize,
    /// Which disks' data the AVX pass fetches a block of pairs ahead.
    pub fetch: Fetch,
}

/// Which disks of the pairs a block ahead the AVX pass fetches into the cache while
/// a block computes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fetch {
    None,
    /// The second disks (the first come in order, and the hardware fetches them).
    Second,
    /// Both (pairs far apart in the disk order, such as a row block's cross pairs).
    Both,
}

impl<'a> Particles<'a> {
    /// Every disk.
    pub fn all(pos: &'a [DVec2], vel: &'a [DVec2], vel_n: &'a [DVec2], omega: &'a [f64], radius: &'a [f64]) -> Self {
        let fetch = if radius.len() >= PREFETCH_MIN_DISKS { Fetch::Second } else { Fetch::None };
        Self { pos, vel, vel_n, omega, radius, first: 0, end: usize::MAX, fetch }
    }

    /// The slots of a pair's disks in the slices and their indices into `radius`.
    /// `SPAN`: the particles are a span (`first`, `end` as given; `j` is `i`'s for a
    /// pair beyond `end`); otherwise every disk (`first = 0`, no `end`), for which
    /// the kernel is compiled without the checks.
    #[inline(always)]
    fn slots<const SPAN: bool>(&self, pair: &Pair) -> (usize, usize, usize, usize) {
        let (i, j) = (pair.i as usize, pair.j as usize);
        if !SPAN {
            return (i, j, i, j);
        }
        let j = if j < self.end { j } else { i };
        (i - self.first, j - self.first, i, j)
    }

    /// Whether a pair's slots ([`Self::slots`]) lie in the arrays, so that the
    /// kernel may index them unchecked (see [`block_forces_unchecked`]).
    pub fn holds<const SPAN: bool>(&self, pair: &Pair) -> bool {
        let len = self.pos.len().min(self.vel.len()).min(self.vel_n.len()).min(self.omega.len());
        let (i, j) = (pair.i as usize, pair.j as usize);
        let radii = i < self.radius.len() && j < self.radius.len();
        if !SPAN {
            return radii && i < len && j < len;
        }
        let within = |k: usize| k >= self.first && k - self.first < len;
        radii && within(i) && (j >= self.end || within(j))
    }
}

/// What one touching pair contributes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairForce {
    /// Force by j on i.
    pub f: DVec2,
    /// Tangential component `F_t`.
    pub ft: f64,
    /// The torques of the pair on `i` and on `j`, `τ_i = −R_i F_t` and `τ_j = −R_j F_t`
    /// (multiplied as `R (−F_t)`, which is `−(R F_t)` exactly): a sink adds them.
    pub ti: f64,
    pub tj: f64,
    /// Overlap `δ` minus the allowed bound (> 0 flags an instability).
    pub excess: f64,
}

/// Pairs evaluated together by the scalar pass of [`block_forces`].
const BLOCK: usize = 64;

/// Groups of four pairs evaluated together by the AVX pass of [`block_forces`]
/// (its geometry pass, with the square roots and divisions, runs over all of
/// them before the force pass).
#[cfg(target_arch = "x86_64")]
const AVX_GROUPS: usize = 8;

/// One block of pairs as lanes (structure of arrays): the gathered inputs and
/// the per-pair results of the force passes.
struct Lanes {
    dx: [f64; BLOCK],
    dz: [f64; BLOCK],
    /// `R_i + R_j`.
    rs: [f64; BLOCK],
    /// `min(R_i, R_j)`.
    rmin: [f64; BLOCK],
    /// `v_n,i − v_n,j` (the dashpot's velocities).
    dvnx: [f64; BLOCK],
    dvnz: [f64; BLOCK],
    gamma: [f64; BLOCK],
    /// `v_i − v_j` (the history's velocities); frictional kernel only.
    dvx: [f64; BLOCK],
    dvz: [f64; BLOCK],
    /// `R_i ω_i + R_j ω_j`; frictional kernel only.
    w: [f64; BLOCK],
    /// The history in, the advanced history out; frictional kernel only.
    xi: [f64; BLOCK],
    /// The pair's Coulomb coefficient; frictional kernel only.
    mu: [f64; BLOCK],
    fx: [f64; BLOCK],
    fz: [f64; BLOCK],
    ft: [f64; BLOCK],
    ti: [f64; BLOCK],
    tj: [f64; BLOCK],
    /// `R_i`, `R_j`; frictional kernel only.
    ri: [f64; BLOCK],
    rj: [f64; BLOCK],
    excess: [f64; BLOCK],
}

impl Lanes {
    fn new() -> Self {
        let z = [0.0; BLOCK];
        Self {
            dx: z,
            dz: z,
            rs: z,
            rmin: z,
            dvnx: z,
            dvnz: z,
            gamma: z,
            dvx: z,
            dvz: z,
            w: z,
            xi: z,
            mu: z,
            fx: z,
            fz: z,
            ft: z,
            ti: z,
            tj: z,
            ri: z,
            rj: z,
            excess: z,
        }
    }
}

/// Whether this CPU runs [`pairs_avx`] (the answer is cached by std).
#[inline(always)]
fn has_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        is_x86_feature_detected!("avx")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

thread_local! {
    /// Pairs evaluated by the AVX pass on this thread (see [`avx_pairs_on_this_thread`]).
    static AVX_PAIRS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many pairs the AVX pass of [`block_forces`] has evaluated on the calling
/// thread since it started: a test that compares the AVX and scalar passes reads it
/// to know that the AVX pass really ran (a serial run evaluates its pairs on the one
/// thread of its pool). One thread-local add per call of [`block_forces`], not per pair.
pub fn avx_pairs_on_this_thread() -> u64 {
    AVX_PAIRS.with(|c| c.get())
}

/// Evaluates a run of pairs and hands each result to `sink.put(index, pair, force)`
/// in pair order. A pair that does not touch contributes a zero force and has its
/// history cleared (a contact that opens forgets its spring). `dt_hist` is the step
/// used for the history increment (0 evaluates without advancing it).
/// `FRICTION = false` is the frictionless kernel: no history, no torque.
///
/// Why blocks: per pair the critical path runs sqrt → divide → normal force →
/// Coulomb clamp, longer than the out-of-order window can hide when pairs are
/// evaluated one after another. The scalar pass evaluates a block of pairs in three
/// passes: gather (the random loads of particle data, into lanes), forces
/// (lane-wise, no dependencies between pairs), scatter (`sink`, in pair order). The
/// AVX pass gathers straight into registers and splits each block into a geometry
/// pass (with the square roots and divisions) and a force-and-scatter pass.
///
/// Two force passes: on x86-64 with AVX (detected at run time) four pairs at a time
/// (`pairs_avx`); elsewhere, or with [`Law::force_scalar`], the portable scalar
/// pass (`forces_scalar`). They do the same operations in the same order and give
/// the same bits (see the module doc); the choice is made per machine, never per
/// thread or per block, so the serial and parallel paths (which both come here)
/// agree bit for bit in any case.
///
/// The kernel has no data-dependent branch: about a fifth of the candidate pairs
/// do not touch, and a mispredicted "touching?" branch cost more than evaluating
/// them and multiplying by 0 (masking, in the AVX pass). The zero (possibly
/// `−0.0`) contributions leave every sum unchanged, since the sums start at `+0.0`
/// and never become `−0.0`. Each pair's result depends on that pair alone, so
/// blocking changes no bit.
///
/// Returns the largest overlap excess of the pairs ([`PairForce::excess`]; `−∞`
/// for none), taken lane-wise in the force pass rather than pair by pair in the
/// sink (a maximum is exact in any order). With `SPAN` it returns `−∞`: a span's
/// placeholder pairs (see [`Particles`]) carry a false excess, so the sink takes
/// each pair's own from the [`PairForce`] it is handed.
///
/// Checks first that every pair's disks lie in `p`'s arrays (a pass over the pairs;
/// the engine, whose pair list holds that by construction, calls
/// [`block_forces_unchecked`]). Panics if one does not.
pub fn block_forces<const FRICTION: bool, const SPAN: bool>(
    pairs: &mut [Pair],
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
    sink: &mut impl Sink,
) -> f64 {
    if let Some(bad) = pairs.iter().find(|pair| !p.holds::<SPAN>(pair)) {
        panic!("pair ({}, {}) names a disk outside the particle arrays", bad.i, bad.j);
    }
    // SAFETY: every pair's slots lie in the arrays (just checked).
    unsafe { block_forces_unchecked::<FRICTION, SPAN>(pairs, p, bx, law, dt_hist, max_overlap, sink) }
}

/// [`block_forces`] without its check of the pairs: the AVX pass indexes the disk
/// arrays without bounds checks, which cost 8% of the serial step at 3,760 disks
/// (twelve per pair).
///
/// # Safety
/// Every pair's slots ([`Particles::slots`]) lie in `p`'s arrays, as
/// [`Particles::holds`] checks: without `SPAN` `i` and `j` index every array; with
/// `SPAN`, `first ≤ i`, `i − first` and (where `j < end`) `j − first` index the
/// span's arrays, and `i`, `j` the radii.
#[inline(always)]
pub unsafe fn block_forces_unchecked<const FRICTION: bool, const SPAN: bool>(
    pairs: &mut [Pair],
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
    sink: &mut impl Sink,
) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if !law.force_scalar && has_avx() {
        let done = pairs.len() / 4 * 4;
        let (head, tail) = pairs.split_at_mut(done);
        // SAFETY: `pairs_avx` needs AVX, which `has_avx` has just detected on this
        // CPU, and pairs within the arrays (the caller's promise).
        let excess = unsafe { pairs_avx::<FRICTION, SPAN>(head, p, bx, law, dt_hist, max_overlap, sink) };
        AVX_PAIRS.with(|c| c.set(c.get() + done as u64));
        if tail.is_empty() {
            return excess;
        }
        // The last few pairs through the scalar pass, which gives the same bits.
        let sink = &mut Offset { sink, by: done };
        return excess.max(lanes_forces::<FRICTION, SPAN>(tail, p, bx, law, dt_hist, max_overlap, sink));
    }
    lanes_forces::<FRICTION, SPAN>(pairs, p, bx, law, dt_hist, max_overlap, sink)
}

/// Where [`block_forces`] hands the result of each pair, in pair order. (A trait
/// with inlined methods rather than a closure: the AVX pass is large enough that a
/// closure sink was left out of line, a call per pair.)
pub trait Sink {
    /// Pair number `k` of the run (its history already advanced) and its force. A
    /// pair whose `j` lies beyond [`Particles::end`] comes with a placeholder force
    /// and history, which the sink replaces by the pair's own (evaluated beforehand).
    fn put(&mut self, k: usize, pair: &mut Pair, pf: PairForce);

    /// A hint that a pair of disk `j` comes soon: the sink may fetch what it will
    /// write for it into the cache.
    #[inline(always)]
    fn prefetch(&self, _j: usize) {}
}

/// When the AVX pass fetches the second disks' data a block ahead.
///
/// Scenes from this many disks up fetch the data of each block's second disks (and
/// the sink's net forces of them) while the block before computes. Below, the data
/// is in the caches and the fetches cost instructions: on an Intel Xeon VM (2 MiB of
/// L2 per core, a large shared L3) they cost 20% at 3,760 disks and 10% at 120k, and
/// saved 10% at 300k and 25% at 10⁶ disks. The choice changes no result.
const PREFETCH_MIN_DISKS: usize = 200_000;

/// A sink seen from a later start: pair `k` of a sub-run is pair `k + by` of the run.
struct Offset<'a, S: Sink> {
    sink: &'a mut S,
    by: usize,
}

impl<S: Sink> Sink for Offset<'_, S> {
    #[inline(always)]
    fn put(&mut self, k: usize, pair: &mut Pair, pf: PairForce) {
        self.sink.put(k + self.by, pair, pf);
    }
}

/// [`block_forces`] with the portable scalar force pass: gather into lanes,
/// forces, scatter, a block of `BLOCK` pairs at a time.
#[inline(always)]
fn lanes_forces<const FRICTION: bool, const SPAN: bool>(
    pairs: &mut [Pair],
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
    sink: &mut impl Sink,
) -> f64 {
    let mut l = Lanes::new();
    let mut excess = f64::NEG_INFINITY;
    for (b, block) in pairs.chunks_mut(BLOCK).enumerate() {
        let m = block.len();
        for (k, pair) in block.iter().enumerate() {
            let (i, j, gi, gj) = p.slots::<SPAN>(pair);
            l.dx[k] = bx.min_image_x(p.pos[i].x - p.pos[j].x);
            l.dz[k] = p.pos[i].y - p.pos[j].y;
            let (ri, rj) = (p.radius[gi], p.radius[gj]);
            l.rs[k] = ri + rj;
            l.rmin[k] = ri.min(rj);
            l.dvnx[k] = p.vel_n[i].x - p.vel_n[j].x;
            l.dvnz[k] = p.vel_n[i].y - p.vel_n[j].y;
            l.gamma[k] = pair.gamma;
            if FRICTION {
                l.dvx[k] = p.vel[i].x - p.vel[j].x;
                l.dvz[k] = p.vel[i].y - p.vel[j].y;
                l.w[k] = ri * p.omega[i] + rj * p.omega[j];
                l.xi[k] = pair.xi;
                l.mu[k] = pair.mu;
                (l.ri[k], l.rj[k]) = (ri, rj);
            }
        }
        forces_scalar::<FRICTION>(&mut l, m, law, dt_hist, max_overlap);
        for (k, pair) in block.iter_mut().enumerate() {
            if FRICTION {
                pair.xi = l.xi[k];
            }
            let pf = PairForce {
                f: DVec2::new(l.fx[k], l.fz[k]),
                ft: l.ft[k],
                ti: l.ti[k],
                tj: l.tj[k],
                excess: l.excess[k],
            };
            if !SPAN {
                excess = excess.max(pf.excess);
            }
            sink.put(b * BLOCK + k, pair, pf);
        }
    }
    excess
}

/// The force pass, portable: lanes `0..m`, each through [`pair_geometry`] and
/// [`pair_law`].
#[inline(always)]
fn forces_scalar<const FRICTION: bool>(l: &mut Lanes, m: usize, law: &Law, dt_hist: f64, max_overlap: f64) {
    let mut geo = [Geometry::default(); BLOCK];
    // Geometry first, in a loop that vectorises and keeps the sqrt and divide
    // pipelines full.
    for (k, g) in geo[..m].iter_mut().enumerate() {
        *g = pair_geometry(l.dx[k], l.dz[k], l.rs[k]);
    }
    for (k, g) in geo[..m].iter().enumerate() {
        let input = PairInput {
            dx: l.dx[k],
            dz: l.dz[k],
            rs: l.rs[k],
            dvn: DVec2::new(l.dvnx[k], l.dvnz[k]),
            dv: DVec2::new(l.dvx[k], l.dvz[k]),
            w: l.w[k],
            gamma: l.gamma[k],
            xi: l.xi[k],
            mu: l.mu[k],
        };
        let out = pair_law::<FRICTION>(&input, g, law, dt_hist);
        // Negative for pairs that do not touch, so needs no mask.
        l.excess[k] = out.overlap - max_overlap * l.rmin[k];
        if FRICTION {
            l.xi[k] = out.xi;
        }
        (l.fx[k], l.fz[k], l.ft[k]) = (out.f.x, out.f.y, out.ft);
        if FRICTION {
            (l.ti[k], l.tj[k]) = (l.ri[k] * -out.ft, l.rj[k] * -out.ft);
        }
    }
}

/// [`block_forces`] with AVX, four pairs at a time straight from the particle
/// arrays (`pairs.len()` must be a multiple of 4). Exactly the operations of
/// [`lanes_forces`] with [`forces_scalar`], in their order (no FMA, on purpose: see
/// the module doc); masks and selects replace their branches and their
/// multiplications by 0 or 1: the minimum image is two blends, a pair that does
/// not touch has its normal force and history masked to `+0.0`, and the sliding
/// history is blended in lane by lane; `max(F_n, 0)` (`law.clamp_normal`) is the
/// one branch, the same way for every pair.
///
/// The particle data of a pair (position, velocities, radius and spin of both
/// disks) is loaded as 128-bit pairs, subtracted where the kernel wants a
/// difference, and transposed into four-lane vectors in registers; the results are
/// transposed back for the sink. Compared with gathering into lanes in memory this
/// saves most of the stores, which limited the gather (one store per cycle).
///
/// # Safety
/// The CPU must support AVX, and every pair's slots lie in `p`'s arrays (see
/// [`block_forces_unchecked`]): the disk data is read without bounds checks. The
/// other pointers the intrinsics take come from references to the values they read
/// or write.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn pairs_avx<const FRICTION: bool, const SPAN: bool>(
    pairs: &mut [Pair],
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
    sink: &mut impl Sink,
) -> f64 {
    use std::arch::x86_64::*;
    // SAFETY: the intrinsics need AVX (the caller's promise); the loads read a
    // `DVec2` (`repr(C)`: x, y), two `f64`s behind references, or `Pair::gamma`
    // and the `Pair::xi` right behind it (`repr(C)`, checked below) through a
    // pointer to the whole pair; the stores write `[f64; 4]` and `DVec2` locals.
    unsafe {
        const _: () = assert!(std::mem::offset_of!(Pair, xi) == std::mem::offset_of!(Pair, gamma) + 8);
        let vec2 = |v: &DVec2| _mm_loadu_pd(v as *const DVec2 as *const f64);
        let two = |a: &f64, b: &f64| _mm_loadh_pd(_mm_load_sd(a), b);
        // Four (x, y) into (x₀, x₁, x₂, x₃), (y₀, y₁, y₂, y₃).
        let transpose = |a: [__m128d; 4]| {
            let lo = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a[0]), a[2]);
            let hi = _mm256_insertf128_pd::<1>(_mm256_castpd128_pd256(a[1]), a[3]);
            (_mm256_unpacklo_pd(lo, hi), _mm256_unpackhi_pd(lo, hi))
        };
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let tiny = _mm256_set1_pd(f64::MIN_POSITIVE);
        let one = _mm256_set1_pd(1.0);
        let width = _mm256_set1_pd(bx.width);
        let half = _mm256_set1_pd(0.5 * bx.width);
        let neg_half = _mm256_set1_pd(-(0.5 * bx.width));
        let kn = _mm256_set1_pd(law.kn);
        let neg_kt = _mm256_set1_pd(-law.kt);
        let neg_inv_kt = _mm256_set1_pd(-law.inv_kt);
        let dt = _mm256_set1_pd(dt_hist);
        let max_ov = _mm256_set1_pd(max_overlap);
        // The largest excess of each lane (without `SPAN`).
        let mut excess_max = _mm256_set1_pd(f64::NEG_INFINITY);
        let z2 = _mm_setzero_pd();
        let z4 = _mm256_setzero_pd();
        // Pass 1's results for pass 2 (set up once: filling it per block was a
        // measurable memset).
        let mut geo = [[z4; 6]; AVX_GROUPS];
        let per = 4 * AVX_GROUPS;
        let np = pairs.len();

        let nb = np.div_ceil(per);
        for b in 0..nb {
            // The second disks of the next block into the cache while this one
            // computes (the first disks come in order, and the hardware fetches them).
            if p.fetch != Fetch::None {
                let both = p.fetch == Fetch::Both;
                for pair in &pairs[((b + 1) * per).min(np)..((b + 2) * per).min(np)] {
                    let (i, j, gi, gj) = p.slots::<SPAN>(pair);
                    let fetch = |a: *const f64| _mm_prefetch::<_MM_HINT_T0>(a as *const i8);
                    for (k, gk) in [(j, gj), (i, gi)].into_iter().take(1 + both as usize) {
                        fetch(p.pos.as_ptr().add(k) as *const f64);
                        fetch(p.vel_n.as_ptr().add(k) as *const f64);
                        fetch(p.radius.as_ptr().add(gk));
                        if FRICTION {
                            fetch(p.vel.as_ptr().add(k) as *const f64);
                            fetch(p.omega.as_ptr().add(k));
                        }
                    }
                    sink.prefetch(gj);
                }
            }
            let block = &mut pairs[b * per..((b + 1) * per).min(np)];
            // Pass 1, geometry: n, the overlap and the touching mask of every group, and
            // the radii (loaded once for both passes: 2% of the serial step).
            for (g, quad) in block.chunks_exact(4).enumerate() {
                let (mut d, mut r) = ([z2; 4], [z2; 4]);
                for (k, pair) in quad.iter().enumerate() {
                    let (i, j, gi, gj) = p.slots::<SPAN>(pair);
                    d[k] = _mm_sub_pd(vec2(p.pos.get_unchecked(i)), vec2(p.pos.get_unchecked(j)));
                    r[k] = two(p.radius.get_unchecked(gi), p.radius.get_unchecked(gj));
                }
                let (dx, dz) = transpose(d);
                let dx = _mm256_blendv_pd(dx, _mm256_sub_pd(dx, width), _mm256_cmp_pd::<_CMP_GT_OQ>(dx, half));
                let dx = _mm256_blendv_pd(dx, _mm256_add_pd(dx, width), _mm256_cmp_pd::<_CMP_LT_OQ>(dx, neg_half));
                let (ri, rj) = transpose(r);
                let rs = _mm256_add_pd(ri, rj);
                let r2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dz, dz));
                let on = _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_mul_pd(rs, rs));
                let dist = _mm256_sqrt_pd(r2);
                // Coincident centres give n = 0 (no force) instead of NaN.
                let inv_d = _mm256_div_pd(one, _mm256_max_pd(dist, tiny));
                geo[g] = [_mm256_mul_pd(dx, inv_d), _mm256_mul_pd(dz, inv_d), _mm256_sub_pd(rs, dist), on, ri, rj];
            }
            // Pass 2, forces and scatter.
            for (g, quad) in block.chunks_exact_mut(4).enumerate() {
                let [nx, nz, overlap, on, ri, rj] = geo[g];
                let (mut dvn, mut dv, mut w, mut gx) = ([z2; 4], [z2; 4], [z2; 4], [z2; 4]);
                for (k, pair) in quad.iter().enumerate() {
                    let (i, j, _, _) = p.slots::<SPAN>(pair);
                    dvn[k] = _mm_sub_pd(vec2(p.vel_n.get_unchecked(i)), vec2(p.vel_n.get_unchecked(j)));
                    if FRICTION {
                        dv[k] = _mm_sub_pd(vec2(p.vel.get_unchecked(i)), vec2(p.vel.get_unchecked(j)));
                        w[k] = two(p.omega.get_unchecked(i), p.omega.get_unchecked(j));
                        let gamma = (pair as *const Pair as *const u8).add(std::mem::offset_of!(Pair, gamma));
                        gx[k] = _mm_loadu_pd(gamma as *const f64);
                    } else {
                        gx[k] = _mm_load_sd(&pair.gamma);
                    }
                }
                let (dvnx, dvnz) = transpose(dvn);
                let (gamma, xi_in) = transpose(gx);
                let vn = _mm256_add_pd(_mm256_mul_pd(dvnx, nx), _mm256_mul_pd(dvnz, nz));
                let fnorm = _mm256_sub_pd(_mm256_mul_pd(kn, overlap), _mm256_mul_pd(gamma, vn));
                // `max_pd(x, 0)` gives 0 for NaN, like `f64::max`. (A branch the same
                // way for every pair: a blend with the mask cost 5 instructions a group
                // to rebuild the mask.)
                let fnorm = if law.clamp_normal { _mm256_max_pd(fnorm, zero) } else { fnorm };
                let fnorm = _mm256_and_pd(fnorm, on);
                // Negative for pairs that do not touch, so needs no mask.
                let excess = _mm256_sub_pd(overlap, _mm256_mul_pd(max_ov, _mm256_min_pd(ri, rj)));
                if !SPAN {
                    // `max_pd(x, m)` keeps `m` where `x` is NaN, like `f64::max`.
                    excess_max = _mm256_max_pd(excess, excess_max);
                }
                let (fx, fz, ft, xi, ti, tj) = if FRICTION {
                    let (dvx, dvz) = transpose(dv);
                    let (wi, wj) = transpose(w);
                    let mu = _mm256_set_pd(quad[3].mu, quad[2].mu, quad[1].mu, quad[0].mu);
                    let w = _mm256_add_pd(_mm256_mul_pd(ri, wi), _mm256_mul_pd(rj, wj));
                    // t = (−n_z, n_x): v_t = Δv_z n_x − Δv_x n_z − (R_i ω_i + R_j ω_j).
                    let vt = _mm256_sub_pd(_mm256_sub_pd(_mm256_mul_pd(dvz, nx), _mm256_mul_pd(dvx, nz)), w);
                    let xi = _mm256_add_pd(xi_in, _mm256_mul_pd(vt, dt));
                    let ft_trial = _mm256_mul_pd(neg_kt, xi);
                    let limit = _mm256_mul_pd(mu, _mm256_andnot_pd(sign, fnorm));
                    let ft = _mm256_min_pd(_mm256_max_pd(ft_trial, _mm256_xor_pd(limit, sign)), limit);
                    // Sliding: the spring is reset to what the Coulomb force stretches it to.
                    let sliding = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_andnot_pd(sign, ft_trial), limit);
                    let xi = _mm256_blendv_pd(xi, _mm256_mul_pd(neg_inv_kt, ft), sliding);
                    let fx = _mm256_sub_pd(_mm256_mul_pd(nx, fnorm), _mm256_mul_pd(nz, ft));
                    let fz = _mm256_add_pd(_mm256_mul_pd(nz, fnorm), _mm256_mul_pd(nx, ft));
                    // The torques `R (−F_t)`: a sink adds them (an add takes its operand
                    // from memory, a subtraction from it does not).
                    let neg_ft = _mm256_xor_pd(ft, sign);
                    (fx, fz, ft, _mm256_and_pd(xi, on), _mm256_mul_pd(ri, neg_ft), _mm256_mul_pd(rj, neg_ft))
                } else {
                    (_mm256_mul_pd(nx, fnorm), _mm256_mul_pd(nz, fnorm), zero, zero, zero, zero)
                };
                // Scatter, in pair order.
                let (lo, hi) = (_mm256_unpacklo_pd(fx, fz), _mm256_unpackhi_pd(fx, fz));
                let mut f = [DVec2::ZERO; 4];
                for (k, v) in [
                    _mm256_castpd256_pd128(lo),
                    _mm256_castpd256_pd128(hi),
                    _mm256_extractf128_pd::<1>(lo),
                    _mm256_extractf128_pd::<1>(hi),
                ]
                .into_iter()
                .enumerate()
                {
                    _mm_storeu_pd(&mut f[k] as *mut DVec2 as *mut f64, v);
                }
                let (mut fto, mut xio, mut exo) = ([0.0f64; 4], [0.0f64; 4], [0.0f64; 4]);
                let (mut tio, mut tjo) = ([0.0f64; 4], [0.0f64; 4]);
                _mm256_storeu_pd(fto.as_mut_ptr(), ft);
                _mm256_storeu_pd(tio.as_mut_ptr(), ti);
                _mm256_storeu_pd(tjo.as_mut_ptr(), tj);
                _mm256_storeu_pd(xio.as_mut_ptr(), xi);
                _mm256_storeu_pd(exo.as_mut_ptr(), excess);
                for (k, pair) in quad.iter_mut().enumerate() {
                    if FRICTION {
                        pair.xi = xio[k];
                    }
                    let pf = PairForce { f: f[k], ft: fto[k], ti: tio[k], tj: tjo[k], excess: exo[k] };
                    sink.put(4 * (AVX_GROUPS * b + g) + k, pair, pf);
                }
            }
        }
        let mut lanes = [0.0f64; 4];
        _mm256_storeu_pd(lanes.as_mut_ptr(), excess_max);
        lanes.into_iter().fold(f64::NEG_INFINITY, f64::max)
    }
}

/// The forces of one pair as a user wants to see them, from the current state
/// without advancing the history: normal and tangential components, overlap
/// and normal (for `Simulation::contacts`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactReport {
    pub i: u32,
    pub j: u32,
    pub f: DVec2,
    pub fn_: f64,
    pub ft: f64,
    pub overlap: f64,
    pub n: DVec2,
    pub xi: f64,
    pub sliding: bool,
}

/// The contact report of one pair (`None` when the disks do not touch): the law
/// ([`pair_law`]) evaluated on the current state without advancing the history,
/// the dashpot on the current velocities. `sliding` is the law's test: the stored
/// spring is beyond the Coulomb bound of the current normal force.
pub fn report(pair: &Pair, p: &Particles, bx: &PeriodicBox, law: &Law, frictional: bool) -> Option<ContactReport> {
    let (i, j) = (pair.i as usize, pair.j as usize);
    let d = bx.delta(p.pos[i], p.pos[j]);
    let (ri, rj) = (p.radius[i], p.radius[j]);
    let input = PairInput {
        dx: d.x,
        dz: d.y,
        rs: ri + rj,
        dvn: p.vel_n[i] - p.vel_n[j],
        dv: p.vel[i] - p.vel[j],
        w: ri * p.omega[i] + rj * p.omega[j],
        gamma: pair.gamma,
        xi: pair.xi,
        mu: pair.mu,
    };
    let g = pair_geometry(input.dx, input.dz, input.rs);
    if g.on == 0.0 {
        return None;
    }
    let out = if frictional { pair_law::<true>(&input, &g, law, 0.0) } else { pair_law::<false>(&input, &g, law, 0.0) };
    Some(ContactReport {
        i: pair.i,
        j: pair.j,
        f: out.f,
        fn_: out.fnorm,
        ft: out.ft,
        overlap: out.overlap,
        n: out.n,
        xi: pair.xi,
        sliding: out.sliding,
    })
}

/// The sign of `x` with `sign(0) = 0` (unlike `f64::signum`): the direction of a
/// sliding contact's force and of Cundall's local damping, where a zero must
/// contribute nothing.
#[inline(always)]
pub fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}
