//! The linear Cundall–Strack contact law (SPEC section 2) and the pair kernel.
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
pub struct Pair {
    pub i: u32,
    pub j: u32,
    /// Normal dashpot `2 ζ sqrt(k_n m_eff)`.
    pub gamma: f64,
    /// Accumulated tangential displacement ξ (the history); 0 when not touching.
    pub xi: f64,
}

/// Contact-law constants in the form the kernel wants.
#[derive(Clone, Copy, Debug)]
pub struct Law {
    pub kn: f64,
    pub kt: f64,
    pub inv_kt: f64,
    pub mu: f64,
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
            mu: p.mu,
            clamp_normal: p.clamp_normal,
            force_scalar: false,
        }
    }
}

/// Read-only particle data the kernel needs.
pub struct Particles<'a> {
    pub pos: &'a [DVec2],
    /// Velocities for the tangential increment (half-step inside a step).
    pub vel: &'a [DVec2],
    /// Velocities for the normal dashpot (predicted end-of-step inside a step).
    pub vel_n: &'a [DVec2],
    pub omega: &'a [f64],
    pub radius: &'a [f64],
}

/// What one touching pair contributes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairForce {
    /// Force by j on i.
    pub f: DVec2,
    /// Tangential component `F_t` (for the torques).
    pub ft: f64,
    /// Overlap `δ` minus the allowed bound (> 0 flags an instability).
    pub excess: f64,
}

/// Pairs evaluated together by [`block_forces`].
const BLOCK: usize = 64;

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
    fx: [f64; BLOCK],
    fz: [f64; BLOCK],
    ft: [f64; BLOCK],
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
            fx: z,
            fz: z,
            ft: z,
            excess: z,
        }
    }
}

/// Whether this CPU runs [`forces_avx`] (the answer is cached by std).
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

/// Evaluates a run of pairs and hands each result to `sink(index, pair, force)`
/// in pair order. A pair that does not touch contributes a zero force and has its
/// history cleared (a contact that opens forgets its spring). `dt_hist` is the step
/// used for the history increment (0 evaluates without advancing it).
/// `FRICTION = false` is the frictionless kernel: no history, no torque.
///
/// Why blocks: per pair the critical path runs sqrt → divide → normal force →
/// Coulomb clamp, longer than the out-of-order window can hide when pairs are
/// evaluated one after another. A block of pairs is evaluated in three passes:
/// gather (the random loads of particle data, into lanes), forces (lane-wise, no
/// dependencies between pairs), scatter (`sink`, in pair order).
///
/// Two force passes: on x86-64 with AVX (detected at run time) four pairs at a time
/// (`forces_avx`); elsewhere, or with [`Law::force_scalar`], the portable scalar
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
#[inline(always)]
pub fn block_forces<const FRICTION: bool>(
    pairs: &mut [Pair],
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
    mut sink: impl FnMut(usize, &Pair, PairForce),
) {
    let simd = !law.force_scalar && has_avx();
    let mut l = Lanes::new();
    for (b, block) in pairs.chunks_mut(BLOCK).enumerate() {
        let m = block.len();
        for (k, pair) in block.iter().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            l.dx[k] = bx.min_image_x(p.pos[i].x - p.pos[j].x);
            l.dz[k] = p.pos[i].y - p.pos[j].y;
            let (ri, rj) = (p.radius[i], p.radius[j]);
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
            }
        }
        #[cfg(target_arch = "x86_64")]
        if simd {
            // SAFETY: `forces_avx` needs AVX, which `has_avx` has just detected on
            // this CPU.
            unsafe { forces_avx::<FRICTION>(&mut l, m, law, dt_hist, max_overlap) };
        } else {
            forces_scalar::<FRICTION>(&mut l, m, law, dt_hist, max_overlap);
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = simd;
            forces_scalar::<FRICTION>(&mut l, m, law, dt_hist, max_overlap);
        }
        for (k, pair) in block.iter_mut().enumerate() {
            if FRICTION {
                pair.xi = l.xi[k];
            }
            let pf = PairForce { f: DVec2::new(l.fx[k], l.fz[k]), ft: l.ft[k], excess: l.excess[k] };
            sink(b * BLOCK + k, pair, pf);
        }
    }
}

/// The force pass, portable: lanes `0..m`.
#[inline(always)]
fn forces_scalar<const FRICTION: bool>(l: &mut Lanes, m: usize, law: &Law, dt_hist: f64, max_overlap: f64) {
    let mut inv_d = [0.0f64; BLOCK];
    let mut dist = [0.0f64; BLOCK];
    let mut on = [0.0f64; BLOCK];
    // Geometry first, in a loop that vectorises and keeps the sqrt and divide
    // pipelines full.
    for k in 0..m {
        let r2 = l.dx[k] * l.dx[k] + l.dz[k] * l.dz[k];
        on[k] = if r2 < l.rs[k] * l.rs[k] { 1.0 } else { 0.0 };
        dist[k] = r2.sqrt();
        // Coincident centres give n = 0 (no force) instead of NaN.
        inv_d[k] = 1.0 / dist[k].max(f64::MIN_POSITIVE);
    }
    for k in 0..m {
        let n = DVec2::new(l.dx[k] * inv_d[k], l.dz[k] * inv_d[k]);
        let overlap = l.rs[k] - dist[k];
        let vn = DVec2::new(l.dvnx[k], l.dvnz[k]).dot(n);
        let mut fnorm = law.kn * overlap - l.gamma[k] * vn;
        if law.clamp_normal {
            fnorm = fnorm.max(0.0);
        }
        fnorm *= on[k];
        // Negative for pairs that do not touch, so needs no mask.
        l.excess[k] = overlap - max_overlap * l.rmin[k];
        if FRICTION {
            let t = DVec2::new(-n.y, n.x);
            let vt = DVec2::new(l.dvx[k], l.dvz[k]).dot(t) - l.w[k];
            let xi = l.xi[k] + vt * dt_hist;
            let ft_trial = -law.kt * xi;
            let limit = law.mu * fnorm.abs();
            let ft = ft_trial.max(-limit).min(limit);
            // Sliding: the spring is reset to what the Coulomb force stretches it to.
            let xi = if ft_trial.abs() > limit { -ft * law.inv_kt } else { xi };
            l.xi[k] = xi * on[k];
            let f = n * fnorm + t * ft;
            (l.fx[k], l.fz[k], l.ft[k]) = (f.x, f.y, ft);
        } else {
            let f = n * fnorm;
            (l.fx[k], l.fz[k], l.ft[k]) = (f.x, f.y, 0.0);
        }
    }
}

/// The force pass with AVX, four lanes at a time: lanes `0..m` rounded up to a
/// multiple of 4 (lanes past `m` hold stale but finite-or-not numbers that nobody
/// reads; `BLOCK` is a multiple of 4). Exactly the operations of [`forces_scalar`],
/// in its order (no FMA, on purpose: see the module doc); masks and selects replace
/// its branches and its multiplications by 0 or 1:
/// `max(F_n, 0)` is blended in when `law.clamp_normal`, a pair that does not touch
/// has its normal force and history masked to `+0.0`, and the sliding history is
/// blended in lane by lane.
///
/// # Safety
/// The CPU must support AVX. (`unsafe` only for that, and for the raw-pointer
/// loads and stores the intrinsics take; those go through bounds-checked
/// `[f64; 4]` sub-arrays.)
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn forces_avx<const FRICTION: bool>(l: &mut Lanes, m: usize, law: &Law, dt_hist: f64, max_overlap: f64) {
    use std::arch::x86_64::*;
    const _: () = assert!(BLOCK % 4 == 0);
    // SAFETY: the intrinsics need AVX (the caller's promise); every load
    // and store goes through a bounds-checked `&[f64; 4]` / `&mut [f64; 4]`.
    unsafe {
        let ld = |a: &[f64; BLOCK], k: usize| -> __m256d {
            let c: &[f64; 4] = a[k..k + 4].try_into().unwrap();
            _mm256_loadu_pd(c.as_ptr())
        };
        let st = |a: &mut [f64; BLOCK], k: usize, v: __m256d| {
            let c: &mut [f64; 4] = (&mut a[k..k + 4]).try_into().unwrap();
            _mm256_storeu_pd(c.as_mut_ptr(), v)
        };
        let zero = _mm256_setzero_pd();
        let sign = _mm256_set1_pd(-0.0);
        let tiny = _mm256_set1_pd(f64::MIN_POSITIVE);
        let one = _mm256_set1_pd(1.0);
        let kn = _mm256_set1_pd(law.kn);
        let neg_kt = _mm256_set1_pd(-law.kt);
        let neg_inv_kt = _mm256_set1_pd(-law.inv_kt);
        let mu = _mm256_set1_pd(law.mu);
        let dt = _mm256_set1_pd(dt_hist);
        let max_ov = _mm256_set1_pd(max_overlap);
        // All ones where `max(F_n, 0)` applies.
        let clamp = _mm256_castsi256_pd(_mm256_set1_epi64x(if law.clamp_normal { -1 } else { 0 }));
        for k in (0..m.div_ceil(4) * 4).step_by(4) {
            let (dx, dz, rs) = (ld(&l.dx, k), ld(&l.dz, k), ld(&l.rs, k));
            let r2 = _mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dz, dz));
            let on = _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_mul_pd(rs, rs));
            let dist = _mm256_sqrt_pd(r2);
            // Coincident centres give n = 0 (no force) instead of NaN.
            let inv_d = _mm256_div_pd(one, _mm256_max_pd(dist, tiny));
            let (nx, nz) = (_mm256_mul_pd(dx, inv_d), _mm256_mul_pd(dz, inv_d));
            let overlap = _mm256_sub_pd(rs, dist);
            let vn = _mm256_add_pd(_mm256_mul_pd(ld(&l.dvnx, k), nx), _mm256_mul_pd(ld(&l.dvnz, k), nz));
            let fnorm = _mm256_sub_pd(_mm256_mul_pd(kn, overlap), _mm256_mul_pd(ld(&l.gamma, k), vn));
            // `max_pd(x, 0)` gives 0 for NaN, like `f64::max`.
            let fnorm = _mm256_blendv_pd(fnorm, _mm256_max_pd(fnorm, zero), clamp);
            let fnorm = _mm256_and_pd(fnorm, on);
            // Negative for pairs that do not touch, so needs no mask.
            st(&mut l.excess, k, _mm256_sub_pd(overlap, _mm256_mul_pd(max_ov, ld(&l.rmin, k))));
            if FRICTION {
                // t = (−n_z, n_x): v_t = Δv_z n_x − Δv_x n_z − (R_i ω_i + R_j ω_j).
                let vt = _mm256_sub_pd(
                    _mm256_sub_pd(_mm256_mul_pd(ld(&l.dvz, k), nx), _mm256_mul_pd(ld(&l.dvx, k), nz)),
                    ld(&l.w, k),
                );
                let xi = _mm256_add_pd(ld(&l.xi, k), _mm256_mul_pd(vt, dt));
                let ft_trial = _mm256_mul_pd(neg_kt, xi);
                let limit = _mm256_mul_pd(mu, _mm256_andnot_pd(sign, fnorm));
                let ft = _mm256_min_pd(_mm256_max_pd(ft_trial, _mm256_xor_pd(limit, sign)), limit);
                // Sliding: the spring is reset to what the Coulomb force stretches it to.
                let sliding = _mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_andnot_pd(sign, ft_trial), limit);
                let xi = _mm256_blendv_pd(xi, _mm256_mul_pd(neg_inv_kt, ft), sliding);
                st(&mut l.xi, k, _mm256_and_pd(xi, on));
                st(&mut l.fx, k, _mm256_sub_pd(_mm256_mul_pd(nx, fnorm), _mm256_mul_pd(nz, ft)));
                st(&mut l.fz, k, _mm256_add_pd(_mm256_mul_pd(nz, fnorm), _mm256_mul_pd(nx, ft)));
                st(&mut l.ft, k, ft);
            } else {
                st(&mut l.fx, k, _mm256_mul_pd(nx, fnorm));
                st(&mut l.fz, k, _mm256_mul_pd(nz, fnorm));
                st(&mut l.ft, k, zero);
            }
        }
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

pub fn report(pair: &Pair, p: &Particles, bx: &PeriodicBox, law: &Law, frictional: bool) -> Option<ContactReport> {
    let (i, j) = (pair.i as usize, pair.j as usize);
    let d = bx.delta(p.pos[i], p.pos[j]);
    let rsum = p.radius[i] + p.radius[j];
    let r2 = d.length_squared();
    if r2 >= rsum * rsum {
        return None;
    }
    let dist = r2.sqrt();
    let n = d / dist;
    let overlap = rsum - dist;
    let vrel = p.vel[i] - p.vel[j];
    let mut fnorm = law.kn * overlap - pair.gamma * vrel.dot(n);
    if law.clamp_normal {
        fnorm = fnorm.max(0.0);
    }
    let (ft, sliding) = if frictional {
        let limit = law.mu * fnorm.abs();
        let trial = -law.kt * pair.xi;
        // `>=`: a contact whose spring sits exactly at the Coulomb bound is sliding.
        (trial.max(-limit).min(limit), trial.abs() >= limit * (1.0 - 1e-12) && limit > 0.0)
    } else {
        (0.0, false)
    };
    let t = DVec2::new(-n.y, n.x);
    Some(ContactReport {
        i: pair.i,
        j: pair.j,
        f: n * fnorm + t * ft,
        fn_: fnorm,
        ft,
        overlap,
        n,
        xi: pair.xi,
        sliding,
    })
}
