//! The floor stress: `σ_zz(x) = −Σ_i f_iz K(x − x_i)`, summed over the
//! periodic images `x_i + k·width`, for many `x` and many widths at once, and its
//! exact first and second derivatives `−Σ_i f_iz K^{(n)}(x − x_i)`.
//!
//! `f_iz` is the vertical force acting on floor particle `i` (from the pile: negative
//! under a pile), so a pile pressing down gives `σ_zz > 0` (compressive positive);
//! `∫₀^width σ_zz dx = −Σ_i f_iz` exactly (the kernels have unit mass).
//!
//! Each value visits only the floor forces within the kernel's support: the forces
//! are sorted by wrapped `x` once, and each `(w, x)` finds its window per image by
//! bisection. Cost: `O(n_w · n_x · (n_in_support + log n_floor))`; rows (widths) and
//! chunks of `x` run on rayon threads, each value summed in a fixed order
//! (image, then position), so results do not depend on the thread count.

use rayon::prelude::*;

use super::cells::check_reach;
use super::kernel::{FloorFunction, FloorKernel, WithFloorKernel};
use crate::error::Result;
use crate::invalid;
use crate::space::PeriodicBox;

/// x values per rayon task.
const X_CHUNK: usize = 128;

/// Floor stress (or its `derivative`-th x-derivative, 0..=2) at `x` for each
/// kernel in `kernels`; returns `kernels.len() × x.len()` values, row-major.
/// `x_floor`/`fz` are the floor particles' positions and vertical forces.
pub fn floor_stress(
    x_floor: &[f64],
    fz: &[f64],
    width: f64,
    x: &[f64],
    kernels: &[FloorKernel],
    derivative: u8,
) -> Result<Vec<f64>> {
    if !(width.is_finite() && width > 0.0) {
        return Err(invalid!("width = {width}: must be a finite number > 0"));
    }
    if x_floor.len() != fz.len() {
        return Err(invalid!(
            "floor positions and forces must have the same length (got {} and {})",
            x_floor.len(),
            fz.len()
        ));
    }
    if derivative > 2 {
        return Err(invalid!("derivative = {derivative}: expected 0 (the stress), 1 or 2"));
    }
    if derivative > 0 && kernels.iter().any(|k| matches!(k, FloorKernel::Box(_))) {
        return Err(invalid!(
            "derivative = {derivative} with kernel \"heaviside\": the box profile is piecewise \
             constant and its derivatives are Dirac deltas; use kernel=\"gaussian\""
        ));
    }
    if let Some(k) = x_floor.iter().zip(fz).position(|(a, b)| !(a.is_finite() && b.is_finite())) {
        return Err(invalid!("floor particle {k}: position and force must be finite"));
    }
    if let Some(k) = x.iter().position(|v| !v.is_finite()) {
        return Err(invalid!("x[{k}] = {}: must be finite", x[k]));
    }
    for k in kernels {
        check_reach(width, k.support(), "the kernel's support")?;
    }
    let bx = PeriodicBox::new(width);
    let mut order: Vec<(f64, f64)> = x_floor.iter().zip(fz).map(|(&xi, &f)| (bx.wrap_x(xi), f)).collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0));
    let xs: Vec<f64> = order.iter().map(|p| p.0).collect();
    let fs: Vec<f64> = order.iter().map(|p| p.1).collect();
    let nx = x.len();
    let mut out = vec![0.0; kernels.len() * nx];
    if nx == 0 {
        return Ok(out);
    }
    out.par_chunks_mut(nx)
        .zip(kernels.par_iter())
        .for_each(|(row, k)| k.dispatch(Row { xs: &xs, fs: &fs, bx, x, row, derivative }));
    Ok(out)
}

struct Row<'a> {
    xs: &'a [f64],
    fs: &'a [f64],
    bx: PeriodicBox,
    x: &'a [f64],
    row: &'a mut [f64],
    derivative: u8,
}

impl WithFloorKernel for Row<'_> {
    type Output = ();
    fn run<K: FloorFunction>(self, k: K) {
        let (xs, fs, bx, d) = (self.xs, self.fs, self.bx, self.derivative);
        let l = bx.width;
        let s = k.support();
        self.row.par_chunks_mut(X_CHUNK).zip(self.x.par_chunks(X_CHUNK)).for_each(|(o, xq)| {
            for (o, &x) in o.iter_mut().zip(xq) {
                let xw = bx.wrap_x(x);
                let k0 = ((xw - s) / l).floor() as i64;
                let k1 = ((xw + s) / l).floor() as i64;
                let mut acc = 0.0;
                for img in k0..=k1 {
                    let base = xw - img as f64 * l;
                    let lo = xs.partition_point(|&v| v < base - s);
                    let hi = xs.partition_point(|&v| v <= base + s);
                    for q in lo..hi {
                        // `derivative` is validated above; the Gaussian never returns None.
                        let kv = match d {
                            0 => k.value(base - xs[q]),
                            _ => k.derivative(base - xs[q], d).unwrap_or(0.0),
                        };
                        acc += fs[q] * kv;
                    }
                }
                *o = -acc;
            }
        });
    }
}
