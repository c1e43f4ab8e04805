//! The instability checks' messages: an overlap beyond the bound, a non-finite
//! state, a disk too fast for the step. Each names the step, the disk and what to
//! change. Reads the state only.

use super::Simulation;
use crate::error::Error;

impl Simulation {
    pub(super) fn overlap_error(&self, as_given: bool) -> Error {
        let mut worst = (0.0, 0usize, 0usize);
        for p in &self.pairs {
            let (i, j) = (p.i as usize, p.j as usize);
            let d = self.bx.delta(self.pos[i], self.pos[j]).length();
            let ratio = (self.radius[i] + self.radius[j] - d) / self.radius[i].min(self.radius[j]);
            if ratio > worst.0 {
                worst = (ratio, i, j);
            }
        }
        let (ratio, i, j) = worst;
        let particle = if self.fixed[i] { j } else { i };
        let other = if particle == i { j } else { i };
        let cause = if as_given {
            format!(
                "the disks as given overlap: disk {particle} and disk {other} by {ratio:.3} of the smaller radius \
                 (bound max_overlap = {}); move them apart or raise max_overlap",
                self.max_overlap
            )
        } else {
            format!(
                "overlap with disk {other} reached {ratio:.3} of the smaller radius (bound {}); the step is too \
                 large (dt = {:.3e}, limit {:.3e}) or the load too strong for kn = {}",
                self.max_overlap, self.dt, self.d.dt_limit, self.params.kn
            )
        };
        Error::Instability { step: self.step, particle, cause }
    }

    pub(super) fn nonfinite_error(&self) -> Error {
        let k = (0..self.len())
            .find(|&k| !(self.pos[k].is_finite() && self.vel[k].is_finite() && self.omega[k].is_finite()))
            .unwrap_or(0);
        Error::Instability {
            step: self.step,
            particle: k,
            cause: format!(
                "non-finite state (position ({}, {}), velocity ({}, {}), omega {})",
                self.pos[k].x, self.pos[k].y, self.vel[k].x, self.vel[k].y, self.omega[k]
            ),
        }
    }

    /// A disk moved more than the overlap bound in one step: a collision at that
    /// speed would pass the bound (or tunnel through) between two force evaluations.
    pub(super) fn too_fast_error(&self, bound: f64) -> Error {
        let k = (0..self.len())
            .filter(|&k| !self.fixed[k])
            .max_by(|&a, &b| self.vel[a].length_squared().total_cmp(&self.vel[b].length_squared()))
            .unwrap_or(0);
        let v = self.vel[k].length();
        Error::Instability {
            step: self.step,
            particle: k,
            cause: format!(
                "moved {:.3e} in one step (speed {v:.3e}, dt = {:.3e}), more than the overlap bound {} × R_min = {bound:.3e}: \
                 a collision at this speed is not resolved (it would pass the bound or tunnel through within one step); \
                 the step is too large (limit {:.3e}) or the disk was launched too fast",
                v * self.dt,
                self.dt,
                self.max_overlap,
                self.d.dt_limit
            ),
        }
    }
}
