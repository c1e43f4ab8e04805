//! The instability checks' messages: an overlap beyond the bound, a non-finite
//! state, a disk too fast for the step. Each names the step, the disk and what to
//! change. Reads the state only.
//!
//! And the energy balance, checked once per chunk (a call of
//! [`Simulation::run`], a chunk of [`crate::relax::Relaxer::advance`]), off the
//! step loop. Over a chunk the energy `E = kinetic + elastic + gravitational`
//! may only change by the work of the external loads minus what the dashpots,
//! Coulomb sliding and the quench dissipate: `ΔE − W ≤ 0`. A stable integration
//! breaks that only by its own error: bounded, O((Δt/t_c)²) of the energy in
//! play (measured: 5e−4 for a collision at t_c/50, 4.6e−5 over 10⁵ steps of an
//! elastic gas), plus the first-order jump when a damped contact opens or closes
//! inside a step (at most π ζ Δt/t_c of the restitution coefficient). An
//! integration beyond its stability limit creates energy without bound. A chunk
//! that creates more than [`ENERGY_TOLERANCE`] of the energy in play (the
//! kinetic and elastic energy at its start and end, the potential energy it
//! converted and the work of the loads) is an instability. What slips through:
//! growth slower than that per chunk (the Python layer's chunks are about 0.1 s of
//! work, hundreds to thousands of steps).

use glam::DVec2;

use super::Simulation;
use crate::error::{Error, Result};

/// Energy a chunk may create, as a fraction of the energy in play in it (see the
/// module doc): far above the integration error of a stable step (≤ 5e−4 of it),
/// far below what an unstable one creates in a chunk.
pub const ENERGY_TOLERANCE: f64 = 0.25;

/// The energy balance's view of the start of a chunk.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct EnergyMark {
    pub(super) step: u64,
    time: f64,
    kinetic: f64,
    elastic: f64,
    potential: f64,
    /// Positions and speeds of the loaded disks, in the order of the loads.
    loaded: Vec<(DVec2, f64)>,
}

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
        let (particle, other) = if self.fixed[i] { (j, i) } else { (i, j) };
        let (particle, other) = (self.user_id(particle), self.user_id(other));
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
        // The first such disk in the user's numbering.
        let k = (0..self.len())
            .map(|u| self.internal(u))
            .find(|&k| !(self.pos[k].is_finite() && self.vel[k].is_finite() && self.omega[k].is_finite()))
            .unwrap_or(0);
        Error::Instability {
            step: self.step,
            particle: self.user_id(k),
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
            particle: self.user_id(k),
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

    /// The energies and the loaded disks' positions now: the start of a chunk.
    pub(crate) fn energy_mark(&self) -> EnergyMark {
        EnergyMark {
            step: self.step,
            time: self.time,
            kinetic: self.kinetic_energy(),
            elastic: self.elastic_energy(),
            potential: self.potential_energy(),
            loaded: self
                .loads
                .iter()
                .map(|l| (self.pos[l.disk as usize], self.vel[l.disk as usize].length()))
                .collect(),
        }
    }

    /// The energy balance of the chunk since `mark` (see the module doc): an
    /// instability error naming the chunk's last step and the disk with the most
    /// kinetic energy when the chunk created more energy than it may. Otherwise the
    /// mark of the state now, the start of a next chunk.
    pub(crate) fn check_energy(&self, mark: &EnergyMark) -> Result<EnergyMark> {
        if self.step == mark.step && self.loads.len() == mark.loaded.len() {
            return Ok(mark.clone());
        }
        let now = self.energy_mark();
        if self.loads.len() != mark.loaded.len() {
            return Ok(now);
        }
        let (kinetic, elastic, potential) = (now.kinetic, now.elastic, now.potential);
        // Work of the loads: a constant force does F·Δr over any path; a ramped one
        // is taken at the mean of its end values, off by at most |ΔF|/2 times the
        // path (estimated from the end speeds), which goes into the slack.
        let (mut work, mut work_err) = (0.0, 0.0);
        for (l, (r0, v0)) in self.loads.iter().zip(&mark.loaded) {
            let k = l.disk as usize;
            let dr = self.bx.delta(self.pos[k], *r0);
            let (f0, f1) = (l.force * l.factor(mark.time), l.force * l.factor(self.time));
            work += (0.5 * (f0 + f1)).dot(dr);
            let path = dr.length().max(0.5 * (v0 + self.vel[k].length()) * (self.time - mark.time));
            work_err += (f1 - f0).length() * path;
        }
        let (e0, e1) = (mark.kinetic + mark.elastic + mark.potential, kinetic + elastic + potential);
        let created = e1 - e0 - work;
        let in_play = mark.kinetic + mark.elastic + kinetic + elastic + (potential - mark.potential).abs() + work.abs();
        // Rounding of sums of terms as large as the potential energy.
        let rounding = 1e-12 * (mark.potential.abs() + potential.abs() + in_play);
        let slack = ENERGY_TOLERANCE * in_play + work_err + rounding;
        if created.is_finite() && created <= slack {
            return Ok(now);
        }
        let particle = (0..self.len())
            .filter(|&k| !self.fixed[k])
            .max_by(|&a, &b| {
                (self.mass[a] * self.vel[a].length_squared()).total_cmp(&(self.mass[b] * self.vel[b].length_squared()))
            })
            .unwrap_or(0);
        Err(Error::Instability {
            step: self.step,
            particle: self.user_id(particle),
            cause: format!(
                "energy created: over steps {}..{} kinetic + elastic + potential energy went from {e0:.6e} to \
                 {e1:.6e} while the loads did {work:.3e} of work, a gain of {created:.3e}, more than {} of the \
                 energy in play ({in_play:.3e}); the integration is unstable: the step is too large (dt = {:.3e}, \
                 limit {:.3e}, and a dense packing is unstable from about half of it)",
                mark.step + 1,
                self.step,
                ENERGY_TOLERANCE,
                self.dt,
                self.d.dt_limit
            ),
        })
    }
}
