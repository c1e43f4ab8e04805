//! A quench's step: velocity Verlet whose second half-kick is fused with the sums
//! of FIRE's power `P = F·v`, `|v|²` and `|F|²` ([`Simulation::step_power`]), one
//! pass over the free disks instead of two; the serial sums in index order stay the
//! reference ([`Simulation::power`]). The fused pass does the kick's operations and
//! then the sums', per disk, in their order, so it changes no bit; its AVX copy
//! ([`kick_power_avx`]) does the same IEEE operations, tested bit for bit. Also the
//! deferred step of the damped quenches. Reads the integrator's kick
//! ([`super::integrate`]); imports nothing else of the engine.

use glam::DVec2;

use super::Simulation;
#[cfg(target_arch = "x86_64")]
use super::integrate::spread2;
use crate::error::Result;

impl Simulation {
    /// One velocity-Verlet step (as [`Self::step_once`], undamped) whose second
    /// half-kick is fused with the sums of a quench's power ([`Self::power`]): the
    /// same operations, in the same order, in one pass over the free disks instead
    /// of two. Returns the power of the state after the step, as [`Self::power`].
    pub(crate) fn step_power(&mut self) -> Result<(f64, f64, f64)> {
        self.step_to_forces(0.0, false)?;
        Ok(self.kick_power(0.5 * self.dt).sums())
    }

    /// One velocity-Verlet step with local damping `damp` (0: none) whose second
    /// half-kick is left to the next call's pass (`pending`: the previous call's
    /// is still to be done), as [`Simulation::run`] does; [`Self::kick`] with
    /// `0.5 dt` completes the last one. Whole steps and deferred ones give the same
    /// bits, the step not changing in between.
    pub(crate) fn step_deferred(&mut self, damp: f64, pending: bool) -> Result<()> {
        self.step_to_forces(damp, pending)
    }

    /// `P = F·v` and the squared norms `|v|²`, `|F|²` of the free disks (rotations
    /// as `ω R` and `τ/R`) with the forces of the last evaluation, summed serially
    /// in index order: deterministic for any thread count. The reference for the
    /// fused pass of [`Self::step_power`].
    pub(crate) fn power(&self) -> (f64, f64, f64) {
        self.power_sums().sums()
    }

    fn power_sums(&self) -> Power {
        let mut pw = Power::default();
        let (force, torque, vel, omega, radius) = (&self.force, &self.torque, &self.vel, &self.omega, &self.radius);
        if self.sleep.on() {
            // The awake disks, in index order: a sleeping disk adds nothing. Their
            // runs where up to date, the list otherwise (the same disks in the same order).
            if let Some(runs) = self.awake_runs() {
                for &(s, e) in runs {
                    for k in s..e {
                        pw.add(force[k], vel[k], torque[k], omega[k], radius[k], self.frictional);
                    }
                }
                return pw;
            }
            for &k in self.awake_disks() {
                let k = k as usize;
                pw.add(force[k], vel[k], torque[k], omega[k], radius[k], self.frictional);
            }
            return pw;
        }
        for &(s, e) in &self.d.free_runs {
            for k in s..e {
                pw.add(force[k], vel[k], torque[k], omega[k], radius[k], self.frictional);
            }
        }
        pw
    }

    /// The second half-kick `v += F/m h` (and ω) fused with [`Self::power`]'s sums,
    /// per disk the kick's operations and then the sums' (in the same order). Where
    /// the kick walks other disks than the free ones (the fixed-disk skip off) or
    /// runs in parallel, the two passes run apart instead (the same bits).
    ///
    /// While sleeping, the fused pass walks the runs of awake disks (serially, as
    /// the sleeping step runs): the disks and the order of [`Self::power`]'s sums.
    fn kick_power(&mut self, h: f64) -> Power {
        let sleeping = self.sleep.on();
        if !sleeping && (!self.skips.fixed || self.parallel_disks()) {
            self.kick(h, 0.0);
            return self.power_sums();
        }
        if sleeping {
            self.awake_runs_now();
        }
        let (frictional, simd) = (self.frictional, !self.law.force_scalar);
        let Self { vel, omega, force, torque, radius, d, .. } = self;
        let runs = if sleeping { self.sleep.runs() } else { &d.free_runs[..] };
        let mut pw = Power::default();
        for &(s, e) in runs {
            let run = KickRun {
                vel: &mut vel[s..e],
                omega: &mut omega[s..e],
                force: &force[s..e],
                torque: &torque[s..e],
                inv_mass: &d.inv_mass[s..e],
                inv_inertia: &d.inv_inertia[s..e],
                radius: &radius[s..e],
            };
            kick_power_slice(run, h, frictional, simd, &mut pw);
        }
        pw
    }
}

/// A quench's power `P = F·v` and squared norms `|v|²`, `|F|²` over the free disks
/// (rotations as `ω R` against `τ/R`; see [`Simulation::power`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Power {
    p: f64,
    v2: f64,
    f2: f64,
}

impl Power {
    fn sums(self) -> (f64, f64, f64) {
        (self.p, self.v2, self.f2)
    }

    /// One disk's terms, added in the one order every pass uses.
    #[inline(always)]
    fn add(&mut self, f: DVec2, v: DVec2, t: f64, w: f64, r: f64, frictional: bool) {
        self.p += f.dot(v);
        self.v2 += v.length_squared();
        self.f2 += f.length_squared();
        if frictional {
            self.p += t * w;
            self.v2 += (w * r).powi(2);
            self.f2 += (t / r).powi(2);
        }
    }
}

/// One run of free disks, as [`Simulation::kick_power`] walks it.
struct KickRun<'a> {
    vel: &'a mut [DVec2],
    omega: &'a mut [f64],
    force: &'a [DVec2],
    torque: &'a [f64],
    inv_mass: &'a [f64],
    inv_inertia: &'a [f64],
    radius: &'a [f64],
}

/// The fused second half-kick and power sums of a run of free disks, in index
/// order (see [`Simulation::kick_power`]). On x86-64 with AVX the disks go four at
/// a time through [`kick_power_avx`], which does the operations of the scalar
/// [`kick_power_one`] (no fused multiply-add, the sums in the same order), so the
/// choice changes no bit; `tests` check this.
#[inline]
fn kick_power_slice(mut run: KickRun, h: f64, frictional: bool, simd: bool, pw: &mut Power) {
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if simd && is_x86_feature_detected!("avx") {
        // SAFETY: AVX has just been detected on this CPU.
        done = unsafe { kick_power_avx(&mut run, h, frictional, pw) };
    }
    let _ = simd;
    for k in done..run.vel.len() {
        kick_power_one(&mut run, k, h, frictional, pw);
    }
}

/// Disk `k` of a run: the kick's operations (the integrator's `kick_slice`,
/// undamped), then its terms of the sums ([`Power::add`]).
#[inline(always)]
fn kick_power_one(r: &mut KickRun, k: usize, h: f64, frictional: bool, pw: &mut Power) {
    r.vel[k] += r.force[k] * (h * r.inv_mass[k]);
    if frictional {
        r.omega[k] += r.torque[k] * (h * r.inv_inertia[k]);
    }
    pw.add(r.force[k], r.vel[k], r.torque[k], r.omega[k], r.radius[k], frictional);
}

/// [`kick_power_one`] on disks `[0, 4⌊n/4⌋)` of a run, four at a time; returns how
/// many it did. The kicks and each disk's terms are computed in AVX registers with
/// the scalar operations (products and quotients rounded one by one, `x·x' + z·z'`
/// as one horizontal add in the scalar order); the sums then take the terms disk
/// by disk in index order, in scalar adds, as the scalar pass does. What this
/// saves is the scalar pass's throughput (one division and a dozen products per
/// disk), not the chain of the sums, which stays serial.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn kick_power_avx(r: &mut KickRun, h: f64, frictional: bool, pw: &mut Power) -> usize {
    use std::arch::x86_64::*;
    let n4 = r.vel.len() / 4 * 4;
    // DVec2 is `repr(C)` `{x, y}`: the disks' coordinates as a flat f64 array.
    let vel = r.vel.as_mut_ptr() as *mut f64;
    let force = r.force.as_ptr() as *const f64;
    let (im, ii, rad) = (r.inv_mass.as_ptr(), r.inv_inertia.as_ptr(), r.radius.as_ptr());
    let (omega, torque) = (r.omega.as_mut_ptr(), r.torque.as_ptr());
    let hv = _mm256_set1_pd(h);
    // Each disk's terms: [f·v, |v|², |F|²] of disks [k, k+2, k+1, k+3] (the lanes of a
    // horizontal add of two registers of two disks), [τ ω, (ω R)², (τ/R)²] of [k .. k+3].
    let mut terms = [0.0f64; 24];
    let mut k = 0;
    while k < n4 {
        // SAFETY (all loads and stores): k + 3 < n4 <= len of every array of the run.
        unsafe {
            let (xa, xb) = (2 * k, 2 * k + 4);
            let fa = _mm256_loadu_pd(force.add(xa));
            let fb = _mm256_loadu_pd(force.add(xb));
            let va =
                _mm256_add_pd(_mm256_loadu_pd(vel.add(xa)), _mm256_mul_pd(fa, _mm256_mul_pd(hv, spread2(im.add(k)))));
            let vb = _mm256_add_pd(
                _mm256_loadu_pd(vel.add(xb)),
                _mm256_mul_pd(fb, _mm256_mul_pd(hv, spread2(im.add(k + 2)))),
            );
            _mm256_storeu_pd(vel.add(xa), va);
            _mm256_storeu_pd(vel.add(xb), vb);
            let t = terms.as_mut_ptr();
            _mm256_storeu_pd(t, _mm256_hadd_pd(_mm256_mul_pd(fa, va), _mm256_mul_pd(fb, vb)));
            _mm256_storeu_pd(t.add(4), _mm256_hadd_pd(_mm256_mul_pd(va, va), _mm256_mul_pd(vb, vb)));
            _mm256_storeu_pd(t.add(8), _mm256_hadd_pd(_mm256_mul_pd(fa, fa), _mm256_mul_pd(fb, fb)));
            if frictional {
                let tk = _mm256_loadu_pd(torque.add(k));
                let rk = _mm256_loadu_pd(rad.add(k));
                let wk = _mm256_add_pd(
                    _mm256_loadu_pd(omega.add(k)),
                    _mm256_mul_pd(tk, _mm256_mul_pd(hv, _mm256_loadu_pd(ii.add(k)))),
                );
                _mm256_storeu_pd(omega.add(k), wk);
                let wr = _mm256_mul_pd(wk, rk);
                let tr = _mm256_div_pd(tk, rk);
                _mm256_storeu_pd(t.add(12), _mm256_mul_pd(tk, wk));
                _mm256_storeu_pd(t.add(16), _mm256_mul_pd(wr, wr));
                _mm256_storeu_pd(t.add(20), _mm256_mul_pd(tr, tr));
            }
        }
        for (j, lane) in [0, 2, 1, 3].into_iter().enumerate() {
            pw.p += terms[lane];
            pw.v2 += terms[4 + lane];
            pw.f2 += terms[8 + lane];
            if frictional {
                pw.p += terms[12 + j];
                pw.v2 += terms[16 + j];
                pw.f2 += terms[20 + j];
            }
        }
        k += 4;
    }
    n4
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX pass of the fused half-kick and power sums gives the scalar pass's
    /// bits (velocities, spins and the three sums), with and without friction, on an
    /// odd count (the last disks go through the scalar pass in both), on values of a
    /// few magnitudes (so that any other order of the sums would round differently)
    /// and with non-finite values (which the sums carry alike).
    #[test]
    fn fused_kick_power_avx_matches_scalar() {
        let mut next = crate::xorshift(1234567);
        let n = 1003;
        let scale = |x: f64| (x - 0.5) * 2f64.powi((1e4 * x) as i32 % 7 - 3);
        let mut vel: Vec<DVec2> = (0..n).map(|_| DVec2::new(scale(next()), scale(next()))).collect();
        let mut force: Vec<DVec2> = (0..n).map(|_| DVec2::new(scale(next()), scale(next()))).collect();
        let mut omega: Vec<f64> = (0..n).map(|_| scale(next())).collect();
        let mut torque: Vec<f64> = (0..n).map(|_| scale(next())).collect();
        let radius: Vec<f64> = (0..n).map(|_| 0.5 + next()).collect();
        let inv_mass: Vec<f64> = radius.iter().map(|r| 1.0 / (std::f64::consts::PI * r * r)).collect();
        let inv_inertia: Vec<f64> = radius.iter().zip(&inv_mass).map(|(r, im)| 2.0 * im / (r * r)).collect();
        for finite in [true, false] {
            if !finite {
                force[501] = DVec2::new(f64::INFINITY, 0.0);
                vel[502] = DVec2::new(0.0, f64::NAN);
                torque[503] = f64::NEG_INFINITY;
                omega[997] = f64::NAN;
            }
            for frictional in [false, true] {
                let run = |simd: bool| {
                    let (mut v, mut w) = (vel.clone(), omega.clone());
                    let r = KickRun {
                        vel: &mut v,
                        omega: &mut w,
                        force: &force,
                        torque: &torque,
                        inv_mass: &inv_mass,
                        inv_inertia: &inv_inertia,
                        radius: &radius,
                    };
                    let mut pw = Power { p: 0.25, v2: 0.5, f2: 1.0 };
                    kick_power_slice(r, 0.05, frictional, simd, &mut pw);
                    let bits = v.iter().flat_map(|d| [d.x.to_bits(), d.y.to_bits()]);
                    let bits: Vec<u64> = bits.chain(w.iter().map(|x| x.to_bits())).collect();
                    (bits, [pw.p.to_bits(), pw.v2.to_bits(), pw.f2.to_bits()])
                };
                let (simd, scalar) = (run(true), run(false));
                assert!(simd == scalar, "AVX and scalar passes differ (finite {finite}, friction {frictional})");
                let sums = scalar.1.map(f64::from_bits);
                assert_eq!(sums.iter().all(|x| x.is_finite()), finite, "{sums:?}");
            }
        }
    }
}
