//! The coarse-grained stress field: Eq. (1) (contact part) and the kinetic part,
//! at arbitrary field points, plus CG densities `Σ_i v_i φ(r − r_i)` of any
//! per-particle quantity (mass, momentum, forces — what the momentum balance needs).
//!
//! ## Conventions
//! Compressive stress is positive. A contact enters as a [`Segment`] from `a` to `b`
//! carrying the force `f` exerted on the particle at `a`; it contributes
//! `σ_αβ(r) += f_α (a − b)_β ψ(r)` with `ψ` the exact line integral of `φ` over the
//! segment (summed over periodic images in x). For a pair of particles `(i, j)` this
//! is Eq. (1): `½ Σ_{i≠j}` counts each pair twice with the same value, so one
//! segment per pair, `a = r_i`, `b = r_i − r_ij`, `f = f_ij` (by j on i).
//!
//! With the identity `(b − a)·∇ψ = φ(r − a) − φ(r − b)`, each segment's divergence is
//! `∂_β σ_αβ = −f_α [φ(r − a) − φ(r − b)]`: the pair's two forces, smeared by `φ`
//! at the segment's ends. Summed, this is the exact pointwise momentum balance.
//!
//! ## Fixed particles (the floor): [`Boundary`]
//! - `ContactPoint` (default): a fixed particle is a boundary, not material. Its
//!   contact with a free disk `i` is the segment from `r_i` to the contact point
//!   `c = r_i − (R_i − δ/2) n` (the middle of the overlap), carrying the boundary
//!   force on `i`. The momentum balance reads
//!   `∂_β σ_αβ = −Σ_free F^contact_iα φ(r − r_i) + Σ_b f_bα φ(r − c_b)`: the boundary
//!   forces act where they are applied, and no stress is put inside the floor.
//!   Pairs of two fixed particles carry no stress.
//! - `Centre`: fixed particles are particles like the others (branch vector between
//!   centres); then `∂_β σ_αβ = −Σ_all F^contact_iα φ(r − r_i)`, the floor's forces
//!   appear at the floor disks' centres, and `∫σ d²r` is the full virial.
//!
//! External forces and gravity act at particle centres: they never enter the
//! contact stress, only the balance, through `F^contact_i = −(m_i g + F^ext_i)` in a
//! static state.
//!
//! ## Kinetic stress
//! `σ^kin_αβ(r) = Σ_i m_i v'_iα v'_iβ φ(r − r_i)`, `v'_i = v_i − V(r)`, `V = p/ρ` the CG
//! velocity at the field point; computed as `Σ m v v φ − p p/ρ`. This is positive
//! (a pressure) in the compressive-positive convention of Eq. (1): Goldhirsch's
//! tensile-positive form is `−Σ m v'v' φ − ½Σ f r ψ`, and Eq. (1) is minus it.

use glam::DVec2;
use rayon::prelude::*;

use super::cells::{Cells, check_reach};
use super::kernel::{CgFunction, Kernel, WithKernel};
use super::line::along_across;
use crate::error::Result;
use crate::invalid;
use crate::space::PeriodicBox;

/// Points per rayon task: big enough to hide scheduling, small enough to balance.
const POINT_CHUNK: usize = 64;

/// How contacts with fixed particles enter the stress (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Boundary {
    #[default]
    ContactPoint,
    Centre,
}

impl Boundary {
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "contact" => Ok(Self::ContactPoint),
            "center" | "centre" => Ok(Self::Centre),
            _ => Err(invalid!(
                "boundary = {s:?}: expected \"contact\" (branch vector to the contact point) \
                 or \"center\" (fixed disks as ordinary particles)"
            )),
        }
    }
}

/// One bond of Eq. (1): the force `force` on the particle at `a`, branch `a − b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    pub a: DVec2,
    pub b: DVec2,
    pub force: DVec2,
}

/// Contacts as raw arrays (from a `Simulation` or from another code).
/// `force[k]` is the force by `j[k]` on `i[k]`.
pub struct Contacts<'a> {
    pub width: f64,
    pub positions: &'a [DVec2],
    pub radius: &'a [f64],
    pub fixed: &'a [bool],
    pub i: &'a [usize],
    pub j: &'a [usize],
    pub force: &'a [DVec2],
}

impl Contacts<'_> {
    fn check(&self) -> Result<()> {
        let n = self.positions.len();
        if !(self.width.is_finite() && self.width > 0.0) {
            return Err(invalid!("width = {}: must be a finite number > 0", self.width));
        }
        if self.radius.len() != n || self.fixed.len() != n {
            return Err(invalid!(
                "positions, radius and fixed must have the same length (got {n}, {}, {})",
                self.radius.len(),
                self.fixed.len()
            ));
        }
        if self.i.len() != self.j.len() || self.force.len() != self.i.len() {
            return Err(invalid!(
                "i, j and force must have the same length (got {}, {}, {})",
                self.i.len(),
                self.j.len(),
                self.force.len()
            ));
        }
        for (k, p) in self.positions.iter().enumerate() {
            if !p.is_finite() {
                return Err(invalid!("positions[{k}] = {p}: must be finite"));
            }
        }
        for (k, (&i, &j)) in self.i.iter().zip(self.j).enumerate() {
            if i >= n || j >= n || i == j {
                return Err(invalid!("contact {k}: (i, j) = ({i}, {j}) must be two different indices below {n}"));
            }
            if !self.force[k].is_finite() {
                return Err(invalid!("contact {k}: force {} must be finite", self.force[k]));
            }
        }
        Ok(())
    }
}

/// The segments of Eq. (1) for these contacts, with fixed particles treated as
/// `boundary` says. `a` lies in `[0, width)` in x (wrapped); `b` is its unwrapped
/// partner.
pub fn contact_segments(c: &Contacts, boundary: Boundary) -> Result<Vec<Segment>> {
    c.check()?;
    let bx = PeriodicBox::new(c.width);
    let wrap = |p: DVec2| DVec2::new(bx.wrap_x(p.x), p.y);
    let mut out = Vec::with_capacity(c.i.len());
    for k in 0..c.i.len() {
        let (i, j) = (c.i[k], c.j[k]);
        let f = c.force[k];
        let ri = wrap(c.positions[i]);
        let rj = wrap(c.positions[j]);
        let rij = bx.delta(ri, rj);
        let (fi, fj) = (c.fixed[i], c.fixed[j]);
        if boundary == Boundary::Centre || (!fi && !fj) {
            out.push(Segment { a: ri, b: ri - rij, force: f });
            continue;
        }
        if fi && fj {
            continue;
        }
        let d = rij.length();
        if d == 0.0 {
            return Err(invalid!("contact {k}: disks {i} and {j} have the same centre, so no contact point"));
        }
        let n = rij / d; // from j to i
        let overlap = c.radius[i] + c.radius[j] - d;
        if fj {
            // free i on fixed j: from r_i towards j, to the middle of the overlap
            let arm = c.radius[i] - 0.5 * overlap;
            out.push(Segment { a: ri, b: ri - arm * n, force: f });
        } else {
            let arm = c.radius[j] - 0.5 * overlap;
            out.push(Segment { a: rj, b: rj + arm * n, force: -f });
        }
    }
    Ok(out)
}

/// The virial `Σ_segments f ⊗ (a − b)` as `[xx, xz, zx, zz]`: what `∫σ d²r` equals.
pub fn virial(segments: &[Segment]) -> [f64; 4] {
    let mut v = [0.0; 4];
    for s in segments {
        let r = s.a - s.b;
        v[0] += s.force.x * r.x;
        v[1] += s.force.x * r.y;
        v[2] += s.force.y * r.x;
        v[3] += s.force.y * r.y;
    }
    v
}

/// A segment prepared for the field loop: start `a` (x shifted so that the
/// midpoint lies in `[0, width)`), unit direction, length and `f ⊗ (a − b)`.
#[derive(Clone, Copy)]
struct Bond {
    a: DVec2,
    n: DVec2,
    len: f64,
    t: [f64; 4],
}

/// Eq. (1) at each point, `[σ_xx, σ_xz, σ_zx, σ_zz]` with `σ_αβ = Σ f_α (a − b)_β ψ`.
/// Points may lie anywhere (x is periodic). Cost: one pass over the bonds within
/// the kernel's support (plus half the longest bond) of each point.
pub fn stress_at(segments: &[Segment], width: f64, points: &[DVec2], kernel: &Kernel) -> Result<Vec<[f64; 4]>> {
    stress_at_with(segments, width, points, kernel, true)
}

/// [`stress_at`] with the binning switchable: `cull = false` visits every bond
/// from every point (the general path; the same field up to the order of the
/// sums, for checking and measuring what the binning saves).
pub fn stress_at_with(
    segments: &[Segment],
    width: f64,
    points: &[DVec2],
    kernel: &Kernel,
    cull: bool,
) -> Result<Vec<[f64; 4]>> {
    check_points(points)?;
    for (k, s) in segments.iter().enumerate() {
        if !(s.a.is_finite() && s.b.is_finite() && s.force.is_finite()) {
            return Err(invalid!("segment {k}: non-finite end or force"));
        }
    }
    let bx = PeriodicBox::new(width);
    let mut half_max = 0.0f64;
    let mut mids = Vec::with_capacity(segments.len());
    let mut bonds = Vec::with_capacity(segments.len());
    for s in segments {
        let e = s.b - s.a;
        let len = e.length();
        half_max = half_max.max(0.5 * len);
        let mid = s.a + 0.5 * e;
        let shift = bx.wrap_x(mid.x) - mid.x;
        mids.push(DVec2::new(mid.x + shift, mid.y));
        let r = s.a - s.b;
        bonds.push(Bond {
            a: DVec2::new(s.a.x + shift, s.a.y),
            n: if len > 0.0 { e / len } else { DVec2::ZERO },
            len,
            t: [s.force.x * r.x, s.force.x * r.y, s.force.y * r.x, s.force.y * r.y],
        });
    }
    let reach = kernel.support() + half_max;
    check_reach(width, reach, "the kernel's support plus half the longest bond")?;
    let (cells, perm) = if cull { Cells::build(width, &mids, reach) } else { Cells::everything(width, mids.len()) };
    let bonds: Vec<Bond> = perm.iter().map(|&k| bonds[k]).collect();
    Ok(kernel.dispatch(StressJob { bonds: &bonds, cells: &cells, reach, points }))
}

struct StressJob<'a> {
    bonds: &'a [Bond],
    cells: &'a Cells,
    reach: f64,
    points: &'a [DVec2],
}

impl WithKernel for StressJob<'_> {
    type Output = Vec<[f64; 4]>;
    fn run<K: CgFunction>(self, k: K) -> Self::Output {
        let mut out = vec![[0.0; 4]; self.points.len()];
        out.par_chunks_mut(POINT_CHUNK).zip(self.points.par_chunks(POINT_CHUNK)).for_each(|(o, pts)| {
            for (o, &r) in o.iter_mut().zip(pts) {
                *o = stress_point(&k, self.bonds, self.cells, self.reach, r);
            }
        });
        out
    }
}

#[inline]
fn stress_point<K: CgFunction>(k: &K, bonds: &[Bond], cells: &Cells, reach: f64, r: DVec2) -> [f64; 4] {
    let mut s = [0.0; 4];
    cells.visit(r, reach, |range, shift| {
        for b in &bonds[range] {
            let p = DVec2::new(r.x - b.a.x - shift, r.y - b.a.y);
            let psi = if b.len > 0.0 {
                let (al, ac) = along_across(p, b.n);
                k.line(al, ac, b.len)
            } else {
                k.point(p.length_squared())
            };
            if psi != 0.0 {
                for (sc, tc) in s.iter_mut().zip(&b.t) {
                    *sc += tc * psi;
                }
            }
        }
    });
    s
}

fn check_points(points: &[DVec2]) -> Result<()> {
    for (k, p) in points.iter().enumerate() {
        if !p.is_finite() {
            return Err(invalid!("points[{k}] = {p}: field points must be finite"));
        }
    }
    Ok(())
}

/// CG densities `Σ_i values[i] φ(r − r_i)` at each point, for `ncomp` components per
/// particle (`values` is row-major `(N, ncomp)`); periodic in x. Returns `(P, ncomp)`
/// row-major. Mass gives `ρ`, momentum gives `p`, a force gives a force density.
pub fn density_at(
    width: f64,
    positions: &[DVec2],
    values: &[f64],
    ncomp: usize,
    points: &[DVec2],
    kernel: &Kernel,
) -> Result<Vec<f64>> {
    check_points(points)?;
    if ncomp == 0 || values.len() != positions.len() * ncomp {
        return Err(invalid!(
            "values must have shape (N, k) with N = {} positions and k >= 1 (got {} numbers)",
            positions.len(),
            values.len()
        ));
    }
    if !(width.is_finite() && width > 0.0) {
        return Err(invalid!("width = {width}: must be a finite number > 0"));
    }
    let bx = PeriodicBox::new(width);
    let mut centres = Vec::with_capacity(positions.len());
    for (k, p) in positions.iter().enumerate() {
        if !p.is_finite() {
            return Err(invalid!("positions[{k}] = {p}: must be finite"));
        }
        centres.push(DVec2::new(bx.wrap_x(p.x), p.y));
    }
    if let Some(k) = values.iter().position(|v| !v.is_finite()) {
        return Err(invalid!("values[{}]: must be finite", k / ncomp));
    }
    let reach = kernel.support();
    check_reach(width, reach, "the kernel's support")?;
    let (cells, perm) = Cells::build(width, &centres, reach);
    let centres: Vec<DVec2> = perm.iter().map(|&k| centres[k]).collect();
    let vals: Vec<f64> = perm.iter().flat_map(|&k| values[k * ncomp..(k + 1) * ncomp].iter().copied()).collect();
    Ok(kernel.dispatch(DensityJob { centres: &centres, values: &vals, ncomp, cells: &cells, reach, points }))
}

struct DensityJob<'a> {
    centres: &'a [DVec2],
    values: &'a [f64],
    ncomp: usize,
    cells: &'a Cells,
    reach: f64,
    points: &'a [DVec2],
}

impl WithKernel for DensityJob<'_> {
    type Output = Vec<f64>;
    fn run<K: CgFunction>(self, k: K) -> Self::Output {
        let nc = self.ncomp;
        let mut out = vec![0.0; self.points.len() * nc];
        out.par_chunks_mut(POINT_CHUNK * nc).zip(self.points.par_chunks(POINT_CHUNK)).for_each(|(o, pts)| {
            for (o, &r) in o.chunks_mut(nc).zip(pts) {
                self.cells.visit(r, self.reach, |range, shift| {
                    for q in range {
                        let c = self.centres[q];
                        let dx = r.x - c.x - shift;
                        let dz = r.y - c.y;
                        let phi = k.point(dx * dx + dz * dz);
                        if phi != 0.0 {
                            let v = &self.values[q * nc..(q + 1) * nc];
                            for (o, v) in o.iter_mut().zip(v) {
                                *o += v * phi;
                            }
                        }
                    }
                });
            }
        });
        out
    }
}

/// Kinetic stress `Σ m v'v' φ` (compressive positive, see the module doc) at each
/// point, `[xx, xz, zx, zz]`; zero where the CG density vanishes.
pub fn kinetic_stress_at(
    width: f64,
    positions: &[DVec2],
    velocities: &[DVec2],
    mass: &[f64],
    points: &[DVec2],
    kernel: &Kernel,
) -> Result<Vec<[f64; 4]>> {
    if velocities.len() != positions.len() || mass.len() != positions.len() {
        return Err(invalid!(
            "positions, velocities and mass must have the same length (got {}, {}, {})",
            positions.len(),
            velocities.len(),
            mass.len()
        ));
    }
    let vals: Vec<f64> = mass
        .iter()
        .zip(velocities)
        .flat_map(|(&m, v)| [m, m * v.x, m * v.y, m * v.x * v.x, m * v.x * v.y, m * v.y * v.y])
        .collect();
    let d = density_at(width, positions, &vals, 6, points, kernel)?;
    Ok(d.chunks(6)
        .map(|c| {
            let (rho, px, pz) = (c[0], c[1], c[2]);
            if rho > 0.0 {
                let xz = c[4] - px * pz / rho;
                [c[3] - px * px / rho, xz, xz, c[5] - pz * pz / rho]
            } else {
                [0.0; 4]
            }
        })
        .collect())
}
