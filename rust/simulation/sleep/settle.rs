//! The integrator's passes of a sleeping step on the runs of awake disks (the kicks,
//! the drift, a quench's sums and mixing), the sleep check and the step counters.

use glam::DVec2;

use super::super::Simulation;
use super::super::integrate::kick_slice;

impl Simulation {
    /// The first half of a sleeping step on the awake disks: the half-kick (with
    /// local damping `damp`), the drift and the predicted velocities, the
    /// integrator's pass ([`Simulation::kick_drift`]) on the runs of awake disks.
    /// Returns its maxima.
    pub(in crate::simulation) fn sleep_kick_drift(&mut self, damp: f64) -> (f64, f64) {
        self.sleep.refresh_runs();
        let runs = std::mem::take(&mut self.sleep.awake_runs);
        let m = self.kick_drift_on(damp, &runs);
        self.sleep.awake_runs = runs;
        self.sleep.weighed = true;
        m
    }

    /// The second half-kick `v += F/m h` on the awake disks (with local damping), the
    /// integrator's kick on their runs.
    pub(in crate::simulation) fn sleep_kick(&mut self, h: f64, damp: f64) {
        self.sleep.refresh_runs();
        let frictional = self.frictional;
        let Self { vel, omega, force, torque, d, sleep, .. } = self;
        for &(s, e) in &sleep.awake_runs {
            let (v, f, im) = (&mut vel[s..e], &force[s..e], &d.inv_mass[s..e]);
            let (w, t, ii) = (&mut omega[s..e], &torque[s..e], &d.inv_inertia[s..e]);
            kick_slice(v, f, im, w, t, ii, h, damp, frictional);
        }
    }

    /// The runs of awake disks, ascending, while sleeping (brought up to date).
    pub(in crate::simulation) fn awake_runs_now(&mut self) -> &[(usize, usize)] {
        self.sleep.refresh_runs();
        &self.sleep.awake_runs
    }

    /// The runs of awake disks where they are up to date with the list.
    pub(in crate::simulation) fn awake_runs(&self) -> Option<&[(usize, usize)]> {
        self.sleep.runs_ok.then_some(&self.sleep.awake_runs[..])
    }

    /// The end of a step while sleeping: every awake disk whose residuals are below
    /// the sleep thresholds counts a quiet step, and goes to sleep (at rest) after a
    /// window of them; the lists follow. Nothing without sleeping.
    pub(crate) fn settle(&mut self) -> bool {
        self.settle_mixing(None)
    }

    /// A quench's velocity mixing on the awake disks (as
    /// [`Simulation::mix_velocities`]: `v ← keep v + mix F`, `ω ← keep ω + mix τ/R²`)
    /// and then [`Self::settle`], in one pass over them: per disk the mixing's
    /// operations and then the check's, in their order (the check of a disk reads
    /// its own mixed motion only), so the same bits as the two passes. Returns
    /// `None` without sleeping (nothing done), else whether a disk went to sleep.
    pub(crate) fn mix_and_settle(&mut self, keep: f64, mix: f64) -> Option<bool> {
        self.sleep.on().then(|| self.settle_mixing(Some((keep, mix))))
    }

    /// [`Self::settle`], with the mixing `(keep, mix)` of each disk first.
    fn settle_mixing(&mut self, mixing: Option<(f64, f64)>) -> bool {
        if !self.sleep.on() {
            return false;
        }
        let (f2, v2, _) = self.thresholds2();
        let window = self.sleep.params.expect("sleeping").window;
        let frictional = self.frictional;
        self.sleep.refresh_runs();
        let mut fell = std::mem::take(&mut self.sleep.fell);
        fell.clear();
        let Self { sleep, force, vel, torque, omega, radius, .. } = self;
        for &(s, e) in &sleep.awake_runs {
            // Without branches on the comparisons (the same decisions as `&&`).
            let (f, v, q) = (&force[s..e], &mut vel[s..e], &mut sleep.quiet[s..e]);
            let (t, w, r) = (&torque[s..e], &mut omega[s..e], &radius[s..e]);
            for o in 0..f.len() {
                if let Some((keep, mix)) = mixing {
                    v[o] = v[o] * keep + f[o] * mix;
                    if frictional {
                        let r2 = r[o] * r[o];
                        w[o] = w[o] * keep + t[o] / r2 * mix;
                    }
                }
                let mut quiet = (f[o].length_squared() < f2) & (v[o].length_squared() < v2);
                if frictional {
                    let (t, w) = (t[o] / r[o], w[o] * r[o]);
                    quiet &= (t * t < f2) & (w * w < v2);
                }
                q[o] = (q[o] + 1) * quiet as u32;
                if q[o] >= window {
                    fell.push(s + o);
                }
            }
        }
        let any = !fell.is_empty();
        for &k in &fell {
            self.sleep.asleep[k] = true;
            self.vel[k] = DVec2::ZERO;
            self.vel_pred[k] = DVec2::ZERO;
            self.omega[k] = 0.0;
            self.sleep.counters.sleeps += 1;
            self.flipped(k);
        }
        self.sleep.fell = fell;
        if any {
            self.sleep_lists();
        }
        any
    }

    /// Counts a step (with or without sleeping).
    pub(in crate::simulation) fn count_step(&mut self) {
        let c = &mut self.sleep.counters;
        c.steps += 1;
        if self.sleep.params.is_some() {
            c.awake_disk_steps += self.sleep.awake.len() as u64;
            c.pair_evals += self.sleep.n_active as u64;
        } else {
            c.awake_disk_steps += self.d.n_free as u64;
            c.pair_evals += self.pairs.len() as u64;
        }
    }
}
