//! Velocity Verlet: `v += F/m Δt/2; x += v Δt; F = F(x, v); v += F/m Δt/2`. The
//! force evaluation sees the half-step velocities (see [`crate::contact`]). Fixed
//! disks are never integrated: the integrator walks only the contiguous runs of
//! free disks.
//!
//! The integrator reads each disk once per step: one pass does the previous
//! step's second half-kick (in [`Simulation::run`], which leaves it to the next
//! step), the first half-kick, the drift, and starts the next net forces at the
//! weights ([`Simulation::kick_drift`]). Per disk it does the operations of the
//! separate passes in their order, so fusing them changes no bit; its AVX copy
//! ([`kick_drift_avx`]) does the same IEEE operations, tested bit for bit.
//!
//! Also here: the contact time and the stability limit of a step, and the check of
//! a step against it. A quench's step, whose second half-kick carries FIRE's
//! sums, is in [`super::quench`]. Imports the periodic box, the contact parameters and the
//! thread pool.

use glam::DVec2;
use rayon::prelude::*;

use super::state::Derived;
use super::{CHUNK, Simulation};
use crate::contact::sign;
use crate::error::Result;
use crate::invalid;
use crate::pool;
use crate::scene::ContactParams;
use crate::space::PeriodicBox;

impl Simulation {
    // ----- integration -------------------------------------------------------------------

    /// `v += F/m h` (and ω) on the free disks; `damp` applies Cundall's local
    /// damping `F − α |F| sign(v)` per component (0: none). A non-finite velocity
    /// is caught by the next drift.
    pub(crate) fn kick(&mut self, h: f64, damp: f64) {
        if self.sleep.on() {
            return self.sleep_kick(h, damp);
        }
        let parallel = self.parallel_disks();
        let frictional = self.frictional;
        let Self { vel, omega, force, torque, d, pool, skips, .. } = self;
        let Derived { inv_mass, inv_inertia, .. } = &*d;
        for &(s, e) in d.walked(skips.fixed) {
            let (v, f, im) = (&mut vel[s..e], &force[s..e], &inv_mass[s..e]);
            let (w, t, ii) = (&mut omega[s..e], &torque[s..e], &inv_inertia[s..e]);
            if parallel {
                let body = || {
                    v.par_chunks_mut(CHUNK)
                        .zip(f.par_chunks(CHUNK))
                        .zip(im.par_chunks(CHUNK))
                        .zip(w.par_chunks_mut(CHUNK))
                        .zip(t.par_chunks(CHUNK))
                        .zip(ii.par_chunks(CHUNK))
                        .for_each(|(((((v, f), im), w), t), ii)| kick_slice(v, f, im, w, t, ii, h, damp, frictional));
                };
                pool::install(pool, body)
            } else {
                kick_slice(v, f, im, w, t, ii, h, damp, frictional);
            }
        }
    }

    /// Whether the weight pass runs: with gravity, or with the gravity skip off.
    pub(super) fn weighs(&self) -> bool {
        self.gravity != 0.0 || !self.skips.gravity
    }

    /// Large scenes on several threads also integrate in parallel (elementwise, so
    /// the results do not depend on it).
    pub(super) fn parallel_disks(&self) -> bool {
        self.d.n_free >= self.parallel_min_disks && self.threads() > 1
    }

    /// The first half of a step in one pass over the disks: the half-kick
    /// `v += F/m Δt/2` (and ω, with local damping `damp`), the drift `x += v Δt`
    /// (wrapped), the predicted velocities for the dashpot, and the start of the
    /// next force evaluation: the net force of each disk walked set to its weight
    /// (0 without gravity) and its torque to 0. Returns the largest squared
    /// displacement since the last neighbour-list build (NaN if any position or
    /// velocity is not finite) and the largest squared speed.
    ///
    /// One pass rather than three (kick, drift, weights) reads each disk once; per
    /// disk it does the operations of the three passes in their order, so the
    /// results are the same bits. The forces no longer hold the net forces
    /// afterwards: `forces_stale` says so until the evaluation completes them.
    pub(super) fn kick_drift(&mut self, damp: f64, pending: bool) -> (f64, f64) {
        let parallel = self.parallel_disks();
        let c = self.step_consts(damp, pending);
        let bx = self.bx;
        let Self { pos, vel, vel_pred, omega, force, torque, mass, fixed, ref_pos, d, pool, skips, .. } = self;
        let runs = d.walked(skips.fixed);
        let every = RunArrays {
            pos,
            vel,
            vel_pred,
            omega,
            force,
            torque,
            inv_mass: &d.inv_mass,
            inv_inertia: &d.inv_inertia,
            mass,
            ref_pos,
            fixed: (!skips.fixed).then_some(&fixed[..]),
        };
        // All runs in one parallel region (a tiled pile has a run per tile).
        let m = if parallel {
            pool::install(pool, || kick_drift_runs(&bx, &c, every, 0, runs, true))
        } else {
            kick_drift_runs(&bx, &c, every, 0, runs, false)
        };
        self.forces_stale = true;
        m
    }

    /// [`Self::kick_drift`]'s pass on `runs` (sorted, disjoint `[start, end)` of free
    /// disks), serially and without a pending half-kick: the sleeping step's pass on
    /// its awake disks. The disks outside the runs are not touched.
    pub(super) fn kick_drift_on(&mut self, damp: f64, runs: &[(usize, usize)]) -> (f64, f64) {
        let c = self.step_consts(damp, false);
        let bx = self.bx;
        let Self { pos, vel, vel_pred, omega, force, torque, mass, ref_pos, d, .. } = self;
        let mut every = RunArrays {
            pos,
            vel,
            vel_pred,
            omega,
            force,
            torque,
            inv_mass: &d.inv_mass,
            inv_inertia: &d.inv_inertia,
            mass,
            ref_pos,
            fixed: None,
        };
        let mut acc = Maxima { disp2: 0.0, speed2: 0.0, finite: true };
        let mut m = (0.0, 0.0);
        for &(s, e) in runs {
            if e - s >= AVX_RUN_MIN {
                m = max_both(m, kick_drift_slice(&bx, &c, every.sub(s, e)));
            } else {
                for k in s..e {
                    kick_drift_one(&bx, &c, &mut every, k, &mut acc);
                }
            }
        }
        self.forces_stale = true;
        max_both(m, (if acc.finite { acc.disp2 } else { f64::NAN }, acc.speed2))
    }

    /// The constants of [`Self::kick_drift`]'s pass.
    pub(super) fn step_consts(&self, damp: f64, pending: bool) -> StepConsts {
        StepConsts {
            h: 0.5 * self.dt,
            dt: self.dt,
            damp,
            pending,
            frictional: self.frictional,
            weight: self.weighs().then_some(self.gravity),
            simd: !self.law.force_scalar,
        }
    }
}

pub(super) fn check_dt(dt: f64, d: &Derived, force: bool) -> Result<()> {
    if !dt.is_finite() || dt <= 0.0 {
        return Err(invalid!("dt = {dt}: the time step must be a finite number > 0"));
    }
    if dt > d.dt_limit && !force {
        return Err(invalid!(
            "dt = {dt} is above the stability limit {:.6e} of velocity Verlet for the stiffest contact \
             (t_c = {:.6e}; the default t_c/50 is {:.6e}); pass a smaller dt or force it",
            d.dt_limit,
            d.t_contact,
            d.t_contact / 50.0
        ));
    }
    Ok(())
}

/// `max` that propagates NaN (`f64::max` drops it).
#[inline]
fn max_nan(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() { f64::NAN } else { a.max(b) }
}

/// `v += F/m h` and `ω += τ/I h` on a run of free disks; `damp` is Cundall's local
/// damping `F − α |F| sign(v)` per component (0: none).
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn kick_slice(
    v: &mut [DVec2],
    f: &[DVec2],
    im: &[f64],
    w: &mut [f64],
    t: &[f64],
    ii: &[f64],
    h: f64,
    damp: f64,
    frictional: bool,
) {
    if damp > 0.0 {
        for ((v, f), im) in v.iter_mut().zip(f).zip(im) {
            *v += local_damping(*f, *v, damp) * (h * im);
        }
    } else {
        // Branch-free, so that it vectorises.
        for ((v, f), im) in v.iter_mut().zip(f).zip(im) {
            *v += *f * (h * im);
        }
    }
    if frictional {
        for ((w, t), ii) in w.iter_mut().zip(t).zip(ii) {
            let td = if damp > 0.0 { local_damping_torque(*t, *w, damp) } else { *t };
            *w += td * (h * ii);
        }
    }
}

/// Cundall's local damping of a disk's net force, `F − α |F| sign(v)` per
/// component: the one copy the half-kicks use.
#[inline(always)]
pub(super) fn local_damping(f: DVec2, v: DVec2, damp: f64) -> DVec2 {
    DVec2::new(f.x - damp * f.x.abs() * sign(v.x), f.y - damp * f.y.abs() * sign(v.y))
}

/// [`local_damping`] of a torque against the spin.
#[inline(always)]
pub(super) fn local_damping_torque(t: f64, w: f64, damp: f64) -> f64 {
    t - damp * t.abs() * sign(w)
}

/// The constants of the first half of a step (see [`Simulation::kick_drift`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct StepConsts {
    /// The half step `Δt/2`, of the half-kick and of the dashpot's prediction.
    h: f64,
    dt: f64,
    /// Cundall's local damping (0: none).
    damp: f64,
    /// The previous step's second half-kick is still to be done: the pass does it
    /// first, with the same forces and step, as [`Simulation::kick`] would have
    /// (one pass less per step in [`Simulation::run`]).
    pending: bool,
    frictional: bool,
    /// Gravity where the weight pass runs; `None`: net forces start at 0.
    weight: Option<f64>,
    /// Run the AVX pass where the CPU has it (see [`Options::scalar_kernel`]).
    simd: bool,
}

/// One run of disks, as [`Simulation::kick_drift`] walks it.
pub(super) struct RunArrays<'a> {
    pub(super) pos: &'a mut [DVec2],
    pub(super) vel: &'a mut [DVec2],
    pub(super) vel_pred: &'a mut [DVec2],
    pub(super) omega: &'a mut [f64],
    pub(super) force: &'a mut [DVec2],
    pub(super) torque: &'a mut [f64],
    pub(super) inv_mass: &'a [f64],
    pub(super) inv_inertia: &'a [f64],
    pub(super) mass: &'a [f64],
    pub(super) ref_pos: &'a [DVec2],
    /// The fixed flags where the run may hold fixed disks (`None`: all are free).
    pub(super) fixed: Option<&'a [bool]>,
}

/// The shortest run of awake disks that [`Simulation::kick_drift_on`] hands to the
/// AVX pass as a run of its own; shorter ones go disk by disk through the scalar
/// pass (the same bits), which saves cutting the arrays for them.
const AVX_RUN_MIN: usize = 16;

impl<'a> RunArrays<'a> {
    fn len(&self) -> usize {
        self.pos.len()
    }

    /// Disks `s..e` as a run of their own (borrowed).
    fn sub(&mut self, s: usize, e: usize) -> RunArrays<'_> {
        RunArrays {
            pos: &mut self.pos[s..e],
            vel: &mut self.vel[s..e],
            vel_pred: &mut self.vel_pred[s..e],
            omega: &mut self.omega[s..e],
            force: &mut self.force[s..e],
            torque: &mut self.torque[s..e],
            inv_mass: &self.inv_mass[s..e],
            inv_inertia: &self.inv_inertia[s..e],
            mass: &self.mass[s..e],
            ref_pos: &self.ref_pos[s..e],
            fixed: self.fixed.map(|f| &f[s..e]),
        }
    }

    /// The disks before `mid` and those from `mid` on.
    fn split_at(self, mid: usize) -> (Self, Self) {
        let (pos, pos2) = self.pos.split_at_mut(mid);
        let (vel, vel2) = self.vel.split_at_mut(mid);
        let (vel_pred, vel_pred2) = self.vel_pred.split_at_mut(mid);
        let (omega, omega2) = self.omega.split_at_mut(mid);
        let (force, force2) = self.force.split_at_mut(mid);
        let (torque, torque2) = self.torque.split_at_mut(mid);
        let (inv_mass, inv_mass2) = self.inv_mass.split_at(mid);
        let (inv_inertia, inv_inertia2) = self.inv_inertia.split_at(mid);
        let (mass, mass2) = self.mass.split_at(mid);
        let (ref_pos, ref_pos2) = self.ref_pos.split_at(mid);
        let (fixed, fixed2) = match self.fixed {
            Some(f) => {
                let (a, b) = f.split_at(mid);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        (
            Self { pos, vel, vel_pred, omega, force, torque, inv_mass, inv_inertia, mass, ref_pos, fixed },
            Self {
                pos: pos2,
                vel: vel2,
                vel_pred: vel_pred2,
                omega: omega2,
                force: force2,
                torque: torque2,
                inv_mass: inv_mass2,
                inv_inertia: inv_inertia2,
                mass: mass2,
                ref_pos: ref_pos2,
                fixed: fixed2,
            },
        )
    }
}

/// The maxima of two parts of a run: exact in any order; NaN is carried explicitly.
pub(super) fn max_both(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (max_nan(a.0, b.0), a.1.max(b.1))
}

/// [`kick_drift_slice`] on `CHUNK`-sized pieces of a run, in parallel (by halving,
/// which allocates nothing). Each disk is handled on its own and the maxima are
/// exact, so the results do not depend on how the run is cut.
fn kick_drift_par(bx: &PeriodicBox, c: &StepConsts, run: RunArrays) -> (f64, f64) {
    let n = run.len();
    if n <= CHUNK {
        return kick_drift_slice(bx, c, run);
    }
    let (a, b) = run.split_at((n / CHUNK).div_ceil(2) * CHUNK);
    let (ma, mb) = rayon::join(|| kick_drift_par(bx, c, a), || kick_drift_par(bx, c, b));
    max_both(ma, mb)
}

/// [`kick_drift_slice`] on `runs` (sorted, disjoint `[start, end)`) of `arrays`,
/// which hold the disks from `first` on; in parallel (split between runs, and
/// within a run by [`kick_drift_par`]) or not. The disks between runs are not
/// touched.
fn kick_drift_runs(
    bx: &PeriodicBox,
    c: &StepConsts,
    arrays: RunArrays,
    first: usize,
    runs: &[(usize, usize)],
    parallel: bool,
) -> (f64, f64) {
    match runs {
        [] => (0.0, 0.0),
        &[(s, e)] => {
            let run = arrays.split_at(s - first).1.split_at(e - s).0;
            if parallel { kick_drift_par(bx, c, run) } else { kick_drift_slice(bx, c, run) }
        }
        _ if !parallel => {
            let mut rest = (arrays, first);
            let mut m = (0.0, 0.0);
            for &(s, e) in runs {
                let (_, tail) = rest.0.split_at(s - rest.1);
                let (run, tail) = tail.split_at(e - s);
                m = max_both(m, kick_drift_slice(bx, c, run));
                rest = (tail, e);
            }
            m
        }
        _ => {
            let (left, right) = runs.split_at(runs.len() / 2);
            let (a, b) = arrays.split_at(right[0].0 - first);
            let (ma, mb) = rayon::join(
                || kick_drift_runs(bx, c, a, first, left, true),
                || kick_drift_runs(bx, c, b, right[0].0, right, true),
            );
            max_both(ma, mb)
        }
    }
}

/// The maxima as a pass accumulates them: the largest squared displacement and
/// speed, and whether every displacement was finite.
#[derive(Clone, Copy)]
struct Maxima {
    disp2: f64,
    speed2: f64,
    finite: bool,
}

/// The fused half-kick, drift and weight of a run of disks (see
/// [`Simulation::kick_drift`]); returns the largest squared displacement since the
/// last build (NaN if any is not finite) and the largest squared speed.
///
/// On x86-64 with AVX, undamped runs of free disks go two disks at a time through
/// [`kick_drift_avx`], which does the same IEEE operations as the scalar
/// [`kick_drift_one`] (no fused multiply-add, the same order, the same wrap), so
/// the choice changes no bit; `tests` check this on wrapped, edge and non-finite
/// positions.
#[inline]
pub(super) fn kick_drift_slice(bx: &PeriodicBox, c: &StepConsts, mut run: RunArrays) -> (f64, f64) {
    let mut acc = Maxima { disp2: 0.0, speed2: 0.0, finite: true };
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if c.simd && c.damp == 0.0 && run.fixed.is_none() && is_x86_feature_detected!("avx") {
        // SAFETY: AVX has just been detected on this CPU.
        (done, acc) = unsafe { kick_drift_avx(bx, c, &mut run) };
    }
    for k in done..run.len() {
        kick_drift_one(bx, c, &mut run, k, &mut acc);
    }
    (if acc.finite { acc.disp2 } else { f64::NAN }, acc.speed2)
}

/// Disk `k` of a run: the reference for the operations of the fused pass (those
/// of the separate kick, drift and weight passes it replaces, in their order).
#[inline(always)]
fn kick_drift_one(bx: &PeriodicBox, c: &StepConsts, r: &mut RunArrays, k: usize, acc: &mut Maxima) {
    let (h, damp, im) = (c.h, c.damp, r.inv_mass[k]);
    let f = r.force[k];
    // The pending half-kick of the previous step, then this step's.
    for _ in 0..1 + c.pending as usize {
        if damp > 0.0 {
            r.vel[k] += local_damping(f, r.vel[k], damp) * (h * im);
        } else {
            r.vel[k] += f * (h * im);
        }
        if c.frictional {
            let (t, w) = (r.torque[k], r.omega[k]);
            let td = if damp > 0.0 { local_damping_torque(t, w, damp) } else { t };
            r.omega[k] += td * (h * r.inv_inertia[k]);
        }
    }
    if c.frictional {
        r.torque[k] = 0.0;
    }
    // Drift.
    let v = r.vel[k];
    r.vel_pred[k] = v + f * (h * im);
    let mut p = r.pos[k] + v * c.dt;
    p.x = bx.wrap_x(p.x);
    r.pos[k] = p;
    let d2 = bx.delta(p, r.ref_pos[k]).length_squared();
    acc.disp2 = acc.disp2.max(d2);
    acc.speed2 = acc.speed2.max(v.length_squared());
    // ω only acts through positions, so a bad spin is caught a step later.
    acc.finite &= d2.is_finite();
    // The start of the next net force.
    r.force[k] = match c.weight {
        Some(g) if !r.fixed.is_some_and(|fx| fx[k]) => DVec2::new(0.0, -(r.mass[k] * g)),
        _ => DVec2::ZERO,
    };
}

/// [`kick_drift_one`] on disks `[0, 4⌊n/4⌋)` of an undamped run of free disks,
/// four at a time (an AVX register holds `x, z` of two disks). Returns how many
/// disks it did and the maxima so far.
///
/// Every lane does the scalar operations: products and sums are rounded one by one
/// (AVX without FMA), `x² + z²` is one horizontal add (in the scalar order), and
/// the minimum image is [`PeriodicBox::min_image_x`]'s two compare-and-select
/// steps. Two rare cases leave the straight path, for four disks at once: a disk
/// outside `[0, width)` after the drift goes through [`PeriodicBox::wrap_x`]
/// itself (which keeps an `x` inside as it is), and the compare-and-select runs
/// only where a separation from the reference position exceeds half the width (a
/// disk that crossed the seam since the last build; elsewhere it selects nothing).
/// The maxima take `vmaxpd` with the running maximum second, which keeps it where
/// the new value is NaN as `f64::max` does; non-finite displacements are counted
/// apart.
///
/// Four disks rather than two: one branch for the rare cases, and the horizontal
/// adds and maxima of four disks in one register, on a core that splits 256-bit
/// operations in halves (two disks at a time took 1.5 times as long).
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn kick_drift_avx(bx: &PeriodicBox, c: &StepConsts, r: &mut RunArrays) -> (usize, Maxima) {
    use std::arch::x86_64::*;
    let n4 = r.len() / 4 * 4;
    // DVec2 is `repr(C)` `{x, y}`: the disks' coordinates as a flat f64 array.
    let pos = r.pos.as_mut_ptr() as *mut f64;
    let vel = r.vel.as_mut_ptr() as *mut f64;
    let vel_pred = r.vel_pred.as_mut_ptr() as *mut f64;
    let force = r.force.as_mut_ptr() as *mut f64;
    let ref_pos = r.ref_pos.as_ptr() as *const f64;
    let (im, mass) = (r.inv_mass.as_ptr(), r.mass.as_ptr());
    let (omega, torque, ii) = (r.omega.as_mut_ptr(), r.torque.as_mut_ptr(), r.inv_inertia.as_ptr());
    let (w, half) = (bx.width, 0.5 * bx.width);
    let inf = f64::INFINITY;
    let hv = _mm256_set1_pd(c.h);
    let dtv = _mm256_set1_pd(c.dt);
    let zero = _mm256_setzero_pd();
    let width = _mm256_set1_pd(w);
    // The minimum image acts on x only: the z lanes compare against ±∞, never true.
    let half_hi = _mm256_setr_pd(half, inf, half, inf);
    let half_lo = _mm256_setr_pd(-half, -inf, -half, -inf);
    let infv = _mm256_set1_pd(inf);
    let sign_bit = _mm256_set1_pd(-0.0);
    let g = _mm256_set1_pd(c.weight.unwrap_or(0.0));
    let (mut disp2, mut speed2, mut bad) = (zero, zero, zero);
    let pending = c.pending;
    // Two disks of a register, `x, z` each, with `h / m` of both: `[h/m_k, h/m_k, h/m_k+1, h/m_k+1]`.
    let step = |k: usize, fc: __m256d| {
        // SAFETY (all loads and stores): k + 1 < n4 <= len of every array of the run.
        unsafe {
            let x2 = 2 * k;
            let mut v = _mm256_loadu_pd(vel.add(x2));
            if pending {
                v = _mm256_add_pd(v, fc);
            }
            let v = _mm256_add_pd(v, fc);
            _mm256_storeu_pd(vel.add(x2), v);
            _mm256_storeu_pd(vel_pred.add(x2), _mm256_add_pd(v, fc));
            let p = _mm256_add_pd(_mm256_loadu_pd(pos.add(x2)), _mm256_mul_pd(v, dtv));
            let inside = _mm256_and_pd(_mm256_cmp_pd(p, zero, _CMP_GE_OQ), _mm256_cmp_pd(p, width, _CMP_LT_OQ));
            (v, p, inside)
        }
    };
    let mut k = 0;
    while k < n4 {
        // SAFETY (all loads and stores): k + 3 < n4 <= len of every array of the run.
        unsafe {
            let (xa, xb) = (2 * k, 2 * k + 4);
            let fa = _mm256_loadu_pd(force.add(xa));
            let fb = _mm256_loadu_pd(force.add(xb));
            let fca = _mm256_mul_pd(fa, _mm256_mul_pd(hv, spread2(im.add(k))));
            let fcb = _mm256_mul_pd(fb, _mm256_mul_pd(hv, spread2(im.add(k + 2))));
            let (va, mut pa, ina) = step(k, fca);
            let (vb, mut pb, inb) = step(k + 2, fcb);
            if _mm256_movemask_pd(_mm256_and_pd(ina, inb)) & 0b0101 != 0b0101 {
                // A disk leaves the box: `wrap_x` itself (which keeps an x inside as it is).
                let mut l = [0.0; 8];
                _mm256_storeu_pd(l.as_mut_ptr(), pa);
                _mm256_storeu_pd(l.as_mut_ptr().add(4), pb);
                for x in l.iter_mut().step_by(2) {
                    *x = bx.wrap_x(*x);
                }
                pa = _mm256_loadu_pd(l.as_ptr());
                pb = _mm256_loadu_pd(l.as_ptr().add(4));
            }
            _mm256_storeu_pd(pos.add(xa), pa);
            _mm256_storeu_pd(pos.add(xb), pb);
            let mut da = _mm256_sub_pd(pa, _mm256_loadu_pd(ref_pos.add(xa)));
            let mut db = _mm256_sub_pd(pb, _mm256_loadu_pd(ref_pos.add(xb)));
            let far = |d| _mm256_or_pd(_mm256_cmp_pd(d, half_hi, _CMP_GT_OQ), _mm256_cmp_pd(d, half_lo, _CMP_LT_OQ));
            if _mm256_movemask_pd(_mm256_or_pd(far(da), far(db))) != 0 {
                // The minimum image of a disk that crossed the seam since the last build.
                let image = |mut d| {
                    d = _mm256_blendv_pd(d, _mm256_sub_pd(d, width), _mm256_cmp_pd(d, half_hi, _CMP_GT_OQ));
                    _mm256_blendv_pd(d, _mm256_add_pd(d, width), _mm256_cmp_pd(d, half_lo, _CMP_LT_OQ))
                };
                (da, db) = (image(da), image(db));
            }
            // Lanes [k, k+2, k+1, k+3] (the order does not matter to the maxima).
            let d2 = _mm256_hadd_pd(_mm256_mul_pd(da, da), _mm256_mul_pd(db, db));
            disp2 = _mm256_max_pd(d2, disp2);
            bad = _mm256_or_pd(bad, _mm256_cmp_pd(d2, infv, _CMP_NLT_UQ));
            speed2 = _mm256_max_pd(_mm256_hadd_pd(_mm256_mul_pd(va, va), _mm256_mul_pd(vb, vb)), speed2);
            // Weights `(0, −m g)`, the sign flipped as `-` does: [w_k, w_k+1, w_k+2, w_k+3]
            // interleaved with the zero x components, two disks per 128-bit store.
            let (lo, hi) = if c.weight.is_some() {
                let wk = _mm256_xor_pd(_mm256_mul_pd(_mm256_loadu_pd(mass.add(k)), g), sign_bit);
                (_mm256_unpacklo_pd(zero, wk), _mm256_unpackhi_pd(zero, wk))
            } else {
                (zero, zero)
            };
            _mm_storeu_pd(force.add(xa), _mm256_castpd256_pd128(lo));
            _mm_storeu_pd(force.add(xa + 2), _mm256_castpd256_pd128(hi));
            _mm_storeu_pd(force.add(xb), _mm256_extractf128_pd(lo, 1));
            _mm_storeu_pd(force.add(xb + 2), _mm256_extractf128_pd(hi, 1));
            if c.frictional {
                let tc = _mm256_mul_pd(_mm256_loadu_pd(torque.add(k)), _mm256_mul_pd(hv, _mm256_loadu_pd(ii.add(k))));
                let mut wk = _mm256_loadu_pd(omega.add(k));
                if pending {
                    wk = _mm256_add_pd(wk, tc);
                }
                let wk = _mm256_add_pd(wk, tc);
                _mm256_storeu_pd(omega.add(k), wk);
                _mm256_storeu_pd(torque.add(k), zero);
            }
        }
        k += 4;
    }
    let mut l = [[0.0; 4]; 2];
    // SAFETY: stores into local arrays of four.
    unsafe {
        _mm256_storeu_pd(l[0].as_mut_ptr(), disp2);
        _mm256_storeu_pd(l[1].as_mut_ptr(), speed2);
    }
    let acc = Maxima {
        disp2: l[0].iter().copied().fold(0.0, f64::max),
        speed2: l[1].iter().copied().fold(0.0, f64::max),
        finite: _mm256_movemask_pd(bad) == 0,
    };
    (n4, acc)
}

/// `[x_k, x_k, x_{k+1}, x_{k+1}]` from two adjacent scalars at `p` (for `h/m` of the
/// two disks of a register, multiplied by `h` as the scalar pass does): the one copy
/// both AVX passes use.
///
/// # Safety
/// The CPU must have AVX; `p` and `p + 1` must be readable.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
pub(super) unsafe fn spread2(p: *const f64) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    // SAFETY: the caller guarantees AVX and two readable f64 at p.
    unsafe { _mm256_permute_pd(_mm256_broadcast_pd(&_mm_loadu_pd(p)), 0b1100) }
}

/// Fraction of the two-body stability limit ([`stability`]) a step should stay
/// under in a packing: a disk pressed by several neighbours has a higher top
/// frequency than one contact, and whole piles measured unstable from 0.55
/// (damped) to 0.80 (undamped) of the two-body limit. FIRE's step never grows
/// past it; the Python front warns above it.
pub const PACKING_LIMIT_FRACTION: f64 = 0.5;

/// The contact time `t_c = π / sqrt(k_n / m_eff)` of two disks of masses `m_a` and
/// `m_b` (`m_eff = m_a m_b / (m_a + m_b)`); `m_b = ∞` is a fixed partner.
pub fn contact_time(kn: f64, m_a: f64, m_b: f64) -> f64 {
    let m_eff = if m_b.is_infinite() { m_a } else { m_a * m_b / (m_a + m_b) };
    std::f64::consts::PI / (kn / m_eff).sqrt()
}

/// Shortest contact time `t_c = π sqrt(m_eff,min / k_n)` and the stability limit
/// of velocity Verlet for the stiffest two-body contact.
///
/// Normal mode: a damped oscillator `ω_n = sqrt(k_n/m_eff)`, damping ratio ζ. With
/// the dashpot on the predicted end-of-step velocity (see [`crate::contact`]) the
/// amplification matrix of one step has spectral radius 1 at
/// `ω_n Δt = 2 (sqrt(1 + 4ζ²) − 2ζ)` (the limit of the half-step dashpot at 2ζ:
/// 2 for ζ = 0, 0.83 for ζ = 0.5, 0.47 for ζ = 1). Tangential mode: the contact
/// points of two solid disks see an inverse mass `3/m_eff` (translation plus
/// rotation, `I = m R²/2`), so `ω_t = sqrt(3 k_t / m_eff)`, undamped: `ω_t Δt < 2`.
/// Both are checked empirically by a test. Dense packings, where a disk has
/// several contacts, are stiffer than this two-body bound: keep `Δt` well below it
/// (the default `t_c/50` is 0.02 t_c; the limit is 0.15 t_c for ζ = 1).
pub fn stability(p: &ContactParams, m_eff_min: f64) -> (f64, f64) {
    if !m_eff_min.is_finite() {
        return (f64::INFINITY, f64::INFINITY);
    }
    let wn = (p.kn / m_eff_min).sqrt();
    let z = p.damping_ratio;
    let limit_n = 2.0 * ((1.0 + 4.0 * z * z).sqrt() - 2.0 * z) / wn;
    let limit_t = if p.frictional() { 2.0 / (3.0 * p.kt / m_eff_min).sqrt() } else { f64::INFINITY };
    (contact_time(p.kn, m_eff_min, f64::INFINITY), limit_n.min(limit_t))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX pass of the fused kick and drift gives the scalar pass's bits: for
    /// disks that stay inside, cross the seam either way, land on the edges (a tiny
    /// negative `x`, one just below the width), move far from their reference
    /// position either way round, and have non-finite values; with and without
    /// friction and weight, and an odd count (the last disk goes through the scalar
    /// pass in both), with and without the previous step's pending half-kick.
    #[test]
    fn fused_drift_avx_matches_scalar() {
        let bx = PeriodicBox::new(10.0);
        let mut next = crate::xorshift(987654321);
        let n = 1001;
        let mut pos: Vec<DVec2> = (0..n).map(|_| DVec2::new(10.0 * next(), 5.0 * next() - 1.0)).collect();
        let mut vel: Vec<DVec2> = (0..n).map(|_| DVec2::new(next() - 0.5, next() - 0.5)).collect();
        let force: Vec<DVec2> = (0..n).map(|_| DVec2::new(next() - 0.5, next() - 0.5) * 100.0).collect();
        let mut ref_pos: Vec<DVec2> = pos.iter().map(|p| *p + DVec2::new(next() - 0.5, next() - 0.5)).collect();
        let edges = [0.0, -0.0, -1e-18, 1e-300, 10.0 - 1e-15, 9.999_999, 10.0, 10.5, -0.5, 25.0, -13.0];
        for (k, &x) in edges.iter().enumerate() {
            pos[3 * k] = DVec2::new(x, 1.0);
            vel[3 * k] = DVec2::ZERO;
            // Just beyond half the width from the reference, both ways round.
            ref_pos[3 * k + 1] = DVec2::new(pos[3 * k + 1].x + if k % 2 == 0 { 5.000_001 } else { -5.000_001 }, 0.0);
        }
        pos[40] = DVec2::new(f64::NAN, 1.0);
        vel[43] = DVec2::new(f64::INFINITY, 0.0);
        vel[47] = DVec2::new(0.0, f64::NAN);
        let omega: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
        let torque: Vec<f64> = (0..n).map(|_| next() - 0.5).collect();
        let mass: Vec<f64> = (0..n).map(|_| 0.5 + next()).collect();
        let inv_mass: Vec<f64> = mass.iter().map(|m| 1.0 / m).collect();
        let inv_inertia: Vec<f64> = mass.iter().map(|m| 2.0 / m).collect();
        for finite_only in [true, false] {
            for frictional in [false, true] {
                for (weight, pending) in [(None, false), (Some(1.0), false), (None, true), (Some(1.0), true)] {
                    let run = |simd: bool| {
                        let c = StepConsts { h: 0.05, dt: 0.1, damp: 0.0, pending, frictional, weight, simd };
                        let (mut p, mut v, mut vp) = (pos.clone(), vel.clone(), vec![DVec2::ZERO; n]);
                        let (mut w, mut f, mut t) = (omega.clone(), force.clone(), torque.clone());
                        if finite_only {
                            for k in [40, 43, 47] {
                                p[k] = DVec2::ONE;
                                v[k] = DVec2::ONE;
                            }
                        }
                        let r = RunArrays {
                            pos: &mut p,
                            vel: &mut v,
                            vel_pred: &mut vp,
                            omega: &mut w,
                            force: &mut f,
                            torque: &mut t,
                            inv_mass: &inv_mass,
                            inv_inertia: &inv_inertia,
                            mass: &mass,
                            ref_pos: &ref_pos,
                            fixed: None,
                        };
                        let m = kick_drift_slice(&bx, &c, r);
                        let bits2 =
                            |a: &[DVec2]| a.iter().flat_map(|d| [d.x.to_bits(), d.y.to_bits()]).collect::<Vec<_>>();
                        let bits = |a: &[f64]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                        (m.0.to_bits(), m.1.to_bits(), bits2(&p), bits2(&v), bits2(&vp), bits2(&f), bits(&w), bits(&t))
                    };
                    let (simd, scalar) = (run(true), run(false));
                    assert!(
                        simd == scalar,
                        "AVX and scalar passes differ (finite {finite_only}, friction {frictional}, weight {weight:?}, pending {pending})"
                    );
                    assert_eq!(
                        f64::from_bits(scalar.0).is_nan(),
                        !finite_only,
                        "NaN displacement iff a disk is not finite"
                    );
                }
            }
        }
        assert!(pos.iter().zip(&vel).any(|(p, v)| !(0.0..10.0).contains(&(p.x + 0.1 * v.x))), "some disk must wrap");
    }
}
