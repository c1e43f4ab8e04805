//! CG functions `φ`: the 2-D kernels of Eq. (1), their exact line integrals `ψ`,
//! and the 1-D forms used for the floor stress.
//!
//! Every kernel is a small `Copy` struct implementing [`CgFunction`] (2-D) or
//! [`FloorFunction`] (1-D). Field code is generic over these traits, so the hot
//! loops are monomorphised (no trait objects); [`Kernel`] is the run-time choice
//! and is matched once per call by [`Kernel::dispatch`]. Adding a kernel (Lucy,
//! say) means one struct, one enum variant and one match arm here; the field code
//! in `stress.rs` / `floor.rs` does not change.
//!
//! Width convention: the paper's `w`, **not** a standard deviation. The Gaussian
//! is `exp(−R²/w²)/(π w²)` (per-axis standard deviation `w/√2`); the Heaviside
//! disk has radius `w`; the floor's box has full length `L = w`.
//!
//! Gaussian cutoff: `φ` is set to zero beyond `c·w` (`c` = `cutoff`, default
//! [`DEFAULT_CUTOFF`]). The untruncated kernel puts `exp(−c²)` of its mass beyond
//! `c·w` (1.6e−9 at the default 4.5; 4w would lose 1.1e−7, just above the 1e−7 we
//! aim for). We **renormalise** the truncated kernel to unit mass (2-D: divide by
//! `1 − exp(−c²)`; floor: by `erf(c)`), and integrate *that* function exactly, line
//! integrals clipped to the disk of radius `c·w`. Then the virial `∫σ d²r = ½Σ f⊗r`,
//! the floor integral `∫σ_zz dx = −Σ f_z` and the pointwise momentum balance all
//! hold to round-off, not to `exp(−c²)`; the price is that `φ` differs from the
//! paper's by the relative factor `1/(1 − exp(−c²))` inside the support.

use std::f64::consts::PI;

use crate::error::Result;
use crate::invalid;

use super::line;

/// Default Gaussian cutoff, in units of `w`: lost mass `exp(−4.5²)` = 1.6e−9.
pub const DEFAULT_CUTOFF: f64 = 4.5;

const SQRT_PI: f64 = 1.772_453_850_905_516;

/// A 2-D CG function `φ(R)` normalised to 1, with its exact line integral.
pub trait CgFunction: Copy + Send + Sync {
    /// Radius beyond which `φ` vanishes exactly.
    fn support(&self) -> f64;
    /// `φ(R)` for `|R|² = r2`.
    fn point(&self, r2: f64) -> f64;
    /// `ψ = (1/L) ∫₀ᴸ φ(p − t n̂) dt` for a segment of length `len > 0` along the unit
    /// vector `n̂`, with the field point `p` (relative to the segment's start) given
    /// by `a = p·n̂` and `d = |p × n̂| ≥ 0`.
    fn line(&self, a: f64, d: f64, len: f64) -> f64;
}

/// A 1-D CG function `K(x)` normalised to 1 (the floor stress), with derivatives.
pub trait FloorFunction: Copy + Send + Sync {
    /// Half-length beyond which `K` vanishes.
    fn support(&self) -> f64;
    /// `K(x)`.
    fn value(&self, x: f64) -> f64;
    /// `d^k K/dx^k` for `k = 0, 1, 2`. `None` where the derivative is not a function
    /// (the box's derivatives are Dirac deltas).
    fn derivative(&self, x: f64, k: u8) -> Option<f64>;
}

/// Gaussian `exp(−R²/w²) / (π w² (1 − e^{−c²}))` for `|R| < c w`, else 0.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gaussian {
    pub w: f64,
    pub cutoff: f64,
    inv_w: f64,
    inv_w2: f64,
    rc: f64,
    rc2: f64,
    /// `1/(π w² (1 − e^{−c²}))`.
    norm: f64,
    /// `norm · √π w / 2`: turns an erf difference into `ψ · L`.
    line_norm: f64,
}

impl Gaussian {
    pub fn new(w: f64, cutoff: f64) -> Result<Self> {
        check_width(w)?;
        if !(cutoff.is_finite() && (1.0..=25.0).contains(&cutoff)) {
            return Err(invalid!(
                "cutoff = {cutoff}: the Gaussian cutoff, in units of w, must be in [1, 25] \
                 (lost mass exp(-cutoff^2); 25 is where exp(-cutoff^2) still has full precision)"
            ));
        }
        // 1 − e^{−c²} without cancellation.
        let kept = -(-cutoff * cutoff).exp_m1();
        let norm = 1.0 / (PI * w * w * kept);
        Ok(Self {
            w,
            cutoff,
            inv_w: 1.0 / w,
            inv_w2: 1.0 / (w * w),
            rc: cutoff * w,
            rc2: cutoff * w * cutoff * w,
            norm,
            line_norm: norm * SQRT_PI * w * 0.5,
        })
    }

    /// Mass the untruncated Gaussian has beyond the cutoff, `exp(−c²)`.
    pub fn lost_mass(&self) -> f64 {
        (-self.cutoff * self.cutoff).exp()
    }
}

impl CgFunction for Gaussian {
    #[inline(always)]
    fn support(&self) -> f64 {
        self.rc
    }
    #[inline(always)]
    fn point(&self, r2: f64) -> f64 {
        if r2 < self.rc2 { self.norm * (-r2 * self.inv_w2).exp() } else { 0.0 }
    }
    #[inline(always)]
    fn line(&self, a: f64, d: f64, len: f64) -> f64 {
        let Some((t0, t1)) = line::clip(a, d, len, self.rc) else {
            return 0.0;
        };
        // exp(−|p − t n̂|²/w²) = exp(−d²/w²) exp(−(a − t)²/w²); the t-integral over
        // [t0, t1] is (√π w/2)[erf((a − t0)/w) − erf((a − t1)/w)].
        let e = line::erf_diff((a - t0) * self.inv_w, (t1 - t0) * self.inv_w);
        self.line_norm * (-d * d * self.inv_w2).exp() * e / len
    }
}

/// Heaviside disk `H(w − |R|) / (π w²)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Heaviside {
    pub w: f64,
    w2: f64,
    norm: f64,
}

impl Heaviside {
    pub fn new(w: f64) -> Result<Self> {
        check_width(w)?;
        Ok(Self { w, w2: w * w, norm: 1.0 / (PI * w * w) })
    }
}

impl CgFunction for Heaviside {
    #[inline(always)]
    fn support(&self) -> f64 {
        self.w
    }
    #[inline(always)]
    fn point(&self, r2: f64) -> f64 {
        if r2 < self.w2 { self.norm } else { 0.0 }
    }
    #[inline(always)]
    fn line(&self, a: f64, d: f64, len: f64) -> f64 {
        // The chord of the segment inside the disk, over the segment's length.
        match line::clip(a, d, len, self.w) {
            Some((t0, t1)) => self.norm * (t1 - t0) / len,
            None => 0.0,
        }
    }
}

/// 1-D Gaussian `exp(−x²/w²) / (√π w erf(c))` for `|x| < c w` (the floor's form of
/// [`Gaussian`], renormalised the same way).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gaussian1d {
    pub w: f64,
    pub cutoff: f64,
    inv_w2: f64,
    xc: f64,
    norm: f64,
}

impl Gaussian1d {
    pub fn new(w: f64, cutoff: f64) -> Result<Self> {
        let g = Gaussian::new(w, cutoff)?;
        Ok(Self { w, cutoff, inv_w2: g.inv_w2, xc: g.rc, norm: 1.0 / (SQRT_PI * w * libm::erf(cutoff)) })
    }
}

impl FloorFunction for Gaussian1d {
    #[inline(always)]
    fn support(&self) -> f64 {
        self.xc
    }
    #[inline(always)]
    fn value(&self, x: f64) -> f64 {
        if x.abs() < self.xc { self.norm * (-x * x * self.inv_w2).exp() } else { 0.0 }
    }
    #[inline(always)]
    fn derivative(&self, x: f64, k: u8) -> Option<f64> {
        // Derivatives of the smooth part; the jumps of the truncated kernel at ±c w
        // (relative size exp(−c²)) are left out, as they are below its accuracy.
        let g = self.value(x);
        Some(match k {
            0 => g,
            1 => -2.0 * x * self.inv_w2 * g,
            _ => (4.0 * x * x * self.inv_w2 - 2.0) * self.inv_w2 * g,
        })
    }
}

/// The experiment-style box `H(L/2 − |x|) / L` with `L = w`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box1d {
    pub len: f64,
    half: f64,
    inv: f64,
}

impl Box1d {
    pub fn new(len: f64) -> Result<Self> {
        check_width(len)?;
        Ok(Self { len, half: 0.5 * len, inv: 1.0 / len })
    }
}

impl FloorFunction for Box1d {
    #[inline(always)]
    fn support(&self) -> f64 {
        self.half
    }
    #[inline(always)]
    fn value(&self, x: f64) -> f64 {
        if x.abs() < self.half { self.inv } else { 0.0 }
    }
    #[inline(always)]
    fn derivative(&self, x: f64, k: u8) -> Option<f64> {
        if k == 0 { Some(self.value(x)) } else { None }
    }
}

fn check_width(w: f64) -> Result<()> {
    if w.is_finite() && w > 0.0 {
        Ok(())
    } else {
        Err(invalid!("w = {w}: the coarse-graining width must be a finite number > 0"))
    }
}

/// Which kernel family; with a width it becomes a [`Kernel`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelKind {
    Gaussian,
    Heaviside,
}

impl KernelKind {
    /// Parses the user's name: `"gaussian"` or `"heaviside"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "gaussian" => Ok(Self::Gaussian),
            "heaviside" => Ok(Self::Heaviside),
            _ => Err(invalid!("kernel = {name:?}: expected \"gaussian\" or \"heaviside\"")),
        }
    }

    /// The 2-D kernel of width `w`; `cutoff` (units of `w`, Gaussian only) defaults
    /// to [`DEFAULT_CUTOFF`].
    pub fn with_width(self, w: f64, cutoff: Option<f64>) -> Result<Kernel> {
        Ok(match self {
            Self::Gaussian => Kernel::Gaussian(Gaussian::new(w, cutoff.unwrap_or(DEFAULT_CUTOFF))?),
            Self::Heaviside => Kernel::Heaviside(Heaviside::new(w)?),
        })
    }

    /// The floor (1-D) kernel of width `w` (box length `L = w` for the Heaviside).
    pub fn floor(self, w: f64, cutoff: Option<f64>) -> Result<FloorKernel> {
        Ok(match self {
            Self::Gaussian => FloorKernel::Gaussian(Gaussian1d::new(w, cutoff.unwrap_or(DEFAULT_CUTOFF))?),
            Self::Heaviside => FloorKernel::Box(Box1d::new(w)?),
        })
    }
}

/// A 2-D CG function chosen at run time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kernel {
    Gaussian(Gaussian),
    Heaviside(Heaviside),
}

/// A generic computation over a [`CgFunction`], so that [`Kernel::dispatch`] can
/// hand it the concrete kernel (closures cannot be generic).
pub trait WithKernel {
    type Output;
    fn run<K: CgFunction>(self, k: K) -> Self::Output;
}

impl Kernel {
    pub fn new(name: &str, w: f64, cutoff: Option<f64>) -> Result<Self> {
        KernelKind::parse(name)?.with_width(w, cutoff)
    }
    /// Runs `f` monomorphised for the concrete kernel: the one `match` per call.
    pub fn dispatch<F: WithKernel>(&self, f: F) -> F::Output {
        match *self {
            Kernel::Gaussian(k) => f.run(k),
            Kernel::Heaviside(k) => f.run(k),
        }
    }
    pub fn support(&self) -> f64 {
        match self {
            Kernel::Gaussian(k) => k.support(),
            Kernel::Heaviside(k) => k.support(),
        }
    }
    /// `φ(R)` (for tests and one-off use; field code goes through `dispatch`).
    pub fn point(&self, r: glam::DVec2) -> f64 {
        match self {
            Kernel::Gaussian(k) => k.point(r.length_squared()),
            Kernel::Heaviside(k) => k.point(r.length_squared()),
        }
    }
    /// `ψ(r) = ∫₀¹ φ(r − a − s (b − a)) ds` for the segment from `a` to `b` (no
    /// periodicity); `a == b` gives `φ(r − a)`.
    pub fn line_integral(&self, a: glam::DVec2, b: glam::DVec2, r: glam::DVec2) -> f64 {
        match self {
            Kernel::Gaussian(k) => line::segment(k, a, b, r),
            Kernel::Heaviside(k) => line::segment(k, a, b, r),
        }
    }
}

/// A 1-D floor kernel chosen at run time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FloorKernel {
    Gaussian(Gaussian1d),
    Box(Box1d),
}

/// Like [`WithKernel`], for floor kernels.
pub trait WithFloorKernel {
    type Output;
    fn run<K: FloorFunction>(self, k: K) -> Self::Output;
}

impl FloorKernel {
    pub fn dispatch<F: WithFloorKernel>(&self, f: F) -> F::Output {
        match *self {
            FloorKernel::Gaussian(k) => f.run(k),
            FloorKernel::Box(k) => f.run(k),
        }
    }
    pub fn support(&self) -> f64 {
        match self {
            FloorKernel::Gaussian(k) => k.support(),
            FloorKernel::Box(k) => k.support(),
        }
    }
    pub fn value(&self, x: f64) -> f64 {
        match self {
            FloorKernel::Gaussian(k) => k.value(x),
            FloorKernel::Box(k) => k.value(x),
        }
    }
}
