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
}

impl Law {
    pub fn new(p: &ContactParams) -> Self {
        Self {
            kn: p.kn,
            kt: p.kt,
            inv_kt: if p.kt > 0.0 { 1.0 / p.kt } else { 0.0 },
            mu: p.mu,
            clamp_normal: p.clamp_normal,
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

/// Evaluates a run of pairs and hands each result to `sink(index, pair, force)`
/// in pair order. A pair that does not touch contributes a zero force and has its
/// history cleared (a contact that opens forgets its spring). `dt_hist` is the step
/// used for the history increment (0 evaluates without advancing it).
/// `FRICTION = false` is the frictionless kernel: no history, no torque.
///
/// Why blocks: per pair the critical path runs sqrt → divide → normal force →
/// Coulomb clamp, longer than the out-of-order window can hide when pairs are
/// evaluated one after another. The geometry (separation, distance, 1/distance) of
/// a block of pairs is computed first, in loops without dependencies between
/// pairs (the sqrt and divide pipeline, and vectorise), then the forces.
///
/// The kernel has no data-dependent branch: about a fifth of the candidate pairs
/// do not touch, and a mispredicted "touching?" branch cost more than evaluating
/// them and multiplying by 0. The zero (possibly `−0.0`) contributions leave every
/// sum unchanged, since the sums start at `+0.0` and never become `−0.0`. Each
/// pair's result depends on that pair alone, so blocking changes no bit.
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
    let mut dx = [0.0f64; BLOCK];
    let mut dz = [0.0f64; BLOCK];
    let mut rs = [0.0f64; BLOCK];
    let mut inv_d = [0.0f64; BLOCK];
    let mut dist = [0.0f64; BLOCK];
    let mut on = [0.0f64; BLOCK];
    for (b, block) in pairs.chunks_mut(BLOCK).enumerate() {
        let m = block.len();
        for (k, pair) in block.iter().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            dx[k] = bx.min_image_x(p.pos[i].x - p.pos[j].x);
            dz[k] = p.pos[i].y - p.pos[j].y;
            rs[k] = p.radius[i] + p.radius[j];
        }
        for k in 0..m {
            let r2 = dx[k] * dx[k] + dz[k] * dz[k];
            on[k] = if r2 < rs[k] * rs[k] { 1.0 } else { 0.0 };
            dist[k] = r2.sqrt();
            // Coincident centres give n = 0 (no force) instead of NaN.
            inv_d[k] = 1.0 / dist[k].max(f64::MIN_POSITIVE);
        }
        for (k, pair) in block.iter_mut().enumerate() {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let n = DVec2::new(dx[k] * inv_d[k], dz[k] * inv_d[k]);
            let overlap = rs[k] - dist[k];
            let vn = (p.vel_n[i] - p.vel_n[j]).dot(n);
            let mut fnorm = law.kn * overlap - pair.gamma * vn;
            if law.clamp_normal {
                fnorm = fnorm.max(0.0);
            }
            fnorm *= on[k];
            // Negative for pairs that do not touch, so needs no mask.
            let excess = overlap - max_overlap * p.radius[i].min(p.radius[j]);
            let pf = if FRICTION {
                let t = DVec2::new(-n.y, n.x);
                let vt = (p.vel[i] - p.vel[j]).dot(t) - (p.radius[i] * p.omega[i] + p.radius[j] * p.omega[j]);
                let xi = pair.xi + vt * dt_hist;
                let ft_trial = -law.kt * xi;
                let limit = law.mu * fnorm.abs();
                let ft = ft_trial.max(-limit).min(limit);
                // Sliding: the spring is reset to what the Coulomb force stretches it to.
                let xi = if ft_trial.abs() > limit { -ft * law.inv_kt } else { xi };
                pair.xi = xi * on[k];
                PairForce { f: n * fnorm + t * ft, ft, excess }
            } else {
                PairForce { f: n * fnorm, ft: 0.0, excess }
            };
            sink(b * BLOCK + k, pair, pf);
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
