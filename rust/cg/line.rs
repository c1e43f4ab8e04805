//! Geometry and special functions of the closed-form line integrals.
//!
//! A segment from `A` to `B` (length `L`, unit vector `n̂ = (B − A)/L`) and a field
//! point `p = r − A` are reduced to `a = p·n̂` (along) and `d = |p × n̂|` (across).
//! `d` comes from the cross product, never from `√(|p|² − a²)`, which cancels to
//! noise near the line. A kernel of radius `ρ` (Heaviside `w`, Gaussian `c·w`) meets
//! the line on `t ∈ [a − h, a + h]` with `h = √((ρ − d)(ρ + d))`; clipping this to
//! `[0, L]` gives the part of the segment inside the support, which is all the
//! Heaviside needs (the chord) and the Gaussian's integration range.

use glam::DVec2;

use super::kernel::CgFunction;

/// `2/√π`.
const TWO_OVER_SQRT_PI: f64 = std::f64::consts::FRAC_2_SQRT_PI;

/// The part `[t0, t1]` of the segment `[0, len]` inside the disk of radius `rho`
/// around the field point; `None` when it is empty.
#[inline(always)]
pub fn clip(a: f64, d: f64, len: f64, rho: f64) -> Option<(f64, f64)> {
    if d >= rho {
        return None;
    }
    let h = ((rho - d) * (rho + d)).sqrt();
    let t0 = (a - h).max(0.0);
    let t1 = (a + h).min(len);
    if t1 > t0 { Some((t0, t1)) } else { None }
}

/// `erf(u0) − erf(u0 − du)` for `du ≥ 0`, to a few ulp of the result. The interval
/// `du` is passed on its own: recomputing it as `u0 − u1` from two nearby numbers
/// would lose exactly the digits that matter as `L → 0`.
///
/// The plain difference cancels: far out on one side both terms are ±1 to
/// the last bit, so we take `erfc` differences there (`erfc` keeps full relative
/// precision in its tail); and for a short interval (`|u0 − u1| → 0`, the `L → 0`
/// limit) we sum the Taylor series of `∫ exp(−t²)` about the midpoint, whose terms
/// are Hermite polynomials: `2h e^{−m²} Σ_{k even} H_k(m) h^k / ((k+1) k!)`.
#[inline(always)]
pub fn erf_diff(u0: f64, du: f64) -> f64 {
    let h = 0.5 * du;
    let m = u0 - h;
    let u1 = u0 - du;
    // With x = h max(1, |m|) < 0.02 the first omitted term (k = 8) is below
    // 2e−16 relative; above it the erf/erfc differences lose at most ~5 bits.
    if h * m.abs().max(1.0) < 0.02 {
        let m2 = m * m;
        let h2 = h * h;
        let h2_ = 4.0 * m2 - 2.0;
        let h4_ = (16.0 * m2 - 48.0) * m2 + 12.0;
        let h6_ = ((64.0 * m2 - 480.0) * m2 + 720.0) * m2 - 120.0;
        let series = 1.0 + h2 * (h2_ / 6.0 + h2 * (h4_ / 120.0 + h2 * (h6_ / 5040.0)));
        return TWO_OVER_SQRT_PI * 2.0 * h * (-m2).exp() * series;
    }
    if u1 >= 0.5 {
        libm::erfc(u1) - libm::erfc(u0)
    } else if u0 <= -0.5 {
        libm::erfc(-u0) - libm::erfc(-u1)
    } else {
        libm::erf(u0) - libm::erf(u1)
    }
}

/// Along/across coordinates of `p` for the unit direction `n`.
#[inline(always)]
pub fn along_across(p: DVec2, n: DVec2) -> (f64, f64) {
    (p.dot(n), (p.x * n.y - p.y * n.x).abs())
}

/// `ψ(r) = ∫₀¹ φ(r − a − s (b − a)) ds` for one segment (no periodic images);
/// `a == b` is the `L → 0` limit `φ(r − a)`.
#[inline]
pub fn segment<K: CgFunction>(k: &K, a: DVec2, b: DVec2, r: DVec2) -> f64 {
    let e = b - a;
    let len = e.length();
    let p = r - a;
    if len == 0.0 {
        return k.point(p.length_squared());
    }
    let (al, ac) = along_across(p, e / len);
    k.line(al, ac, len)
}
