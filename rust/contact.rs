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

/// Evaluates one pair; `None` when the disks do not touch (the history is then
/// cleared, so a contact that opens forgets its spring). `dt_hist` is the step
/// used for the history increment (0 evaluates without advancing it).
/// `FRICTION = false` is the frictionless kernel: no history, no torque.
#[inline(always)]
pub fn pair_force<const FRICTION: bool>(
    pair: &mut Pair,
    p: &Particles,
    bx: &PeriodicBox,
    law: &Law,
    dt_hist: f64,
    max_overlap: f64,
) -> Option<PairForce> {
    let (i, j) = (pair.i as usize, pair.j as usize);
    let (pi, pj) = (p.pos[i], p.pos[j]);
    let dx = bx.min_image_x(pi.x - pj.x);
    let dz = pi.y - pj.y;
    let (ri, rj) = (p.radius[i], p.radius[j]);
    let rsum = ri + rj;
    let r2 = dx * dx + dz * dz;
    if r2 >= rsum * rsum {
        pair.xi = 0.0;
        return None;
    }
    let d = r2.sqrt();
    let inv_d = 1.0 / d;
    let n = DVec2::new(dx * inv_d, dz * inv_d);
    let overlap = rsum - d;
    let vn = (p.vel_n[i] - p.vel_n[j]).dot(n);
    let mut fnorm = law.kn * overlap - pair.gamma * vn;
    if law.clamp_normal {
        fnorm = fnorm.max(0.0);
    }
    let excess = overlap - max_overlap * ri.min(rj);
    if !FRICTION {
        return Some(PairForce { f: n * fnorm, ft: 0.0, excess });
    }
    let t = DVec2::new(-n.y, n.x);
    let vt = (p.vel[i] - p.vel[j]).dot(t) - (ri * p.omega[i] + rj * p.omega[j]);
    let xi = pair.xi + vt * dt_hist;
    let ft_trial = -law.kt * xi;
    let limit = law.mu * fnorm.abs();
    let ft = ft_trial.clamp(-limit, limit);
    // Sliding: the spring is reset to what the Coulomb force stretches it to.
    pair.xi = if ft_trial.abs() > limit { -ft * law.inv_kt } else { xi };
    Some(PairForce { f: n * fnorm + t * ft, ft, excess })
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
        (trial.clamp(-limit, limit), trial.abs() >= limit * (1.0 - 1e-12) && limit > 0.0)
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
