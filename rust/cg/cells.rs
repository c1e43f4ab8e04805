//! A bin structure over the periodic strip, so that a field point visits only the
//! items (segments or particles) that can reach it.
//!
//! Items are binned by a *centre* (segment midpoint, particle centre) wrapped into
//! `[0, width)`. A query of radius `reach` around `r` walks the unwrapped cell
//! columns `u` covering `[r.x − reach, r.x + reach]`; column `u` is the stored
//! column `u mod ncx` seen through the periodic image shifted by
//! `(u div ncx) · width`. Because the cell width divides `width` exactly, every
//! image of every item within `reach` is met exactly once, whatever `reach` is
//! compared with the box (wide kernels simply see several images).

use glam::DVec2;

use crate::error::Result;
use crate::invalid;

/// The most periodic widths a query's reach may span. Each field point sums over
/// every periodic image within its reach, about `2 reach / width` of them; beyond
/// this many (a kernel 400 box widths wide at the largest Gaussian cutoff, or a box
/// far narrower than the kernel) the sum would take hours or never end, so it is
/// refused instead.
pub const MAX_REACH_WIDTHS: f64 = 1e4;

/// Checks that `width` is a finite number > 0 and that a query of radius `reach`
/// (`what` says what it is made of, for the message) spans at most
/// [`MAX_REACH_WIDTHS`] periodic widths.
pub fn check_reach(width: f64, reach: f64, what: &str) -> Result<()> {
    if !(width.is_finite() && width > 0.0) {
        return Err(invalid!("width = {width}: must be a finite number > 0"));
    }
    // (as a ratio: `MAX_REACH_WIDTHS · width` overflows to inf for a box 1e305 wide)
    if !(reach.is_finite() && reach / width <= MAX_REACH_WIDTHS) {
        return Err(invalid!(
            "{what} = {reach} spans more than {MAX_REACH_WIDTHS:e} periodic widths ({width}): each field point \
             would sum over every periodic image within it; use a narrower kernel or a wider box"
        ));
    }
    Ok(())
}

pub struct Cells {
    width: f64,
    ncx: usize,
    ncz: usize,
    /// Cell size in x (`width / ncx`) and z.
    sx: f64,
    sz: f64,
    z0: f64,
    /// Items of cell `iz * ncx + ix` are `start[c]..start[c + 1]` in the sorted order.
    start: Vec<usize>,
}

impl Cells {
    /// Bins `centres` (x already in `[0, width)`) for queries of radius `reach`.
    /// Returns the index and the permutation that sorts the items cell by cell
    /// (stable, so equal cells keep the caller's order: deterministic).
    pub fn build(width: f64, centres: &[DVec2], reach: f64) -> (Self, Vec<usize>) {
        let n = centres.len();
        let (mut zmin, mut zmax) = (f64::INFINITY, f64::NEG_INFINITY);
        for c in centres {
            zmin = zmin.min(c.y);
            zmax = zmax.max(c.y);
        }
        if n == 0 {
            (zmin, zmax) = (0.0, 0.0);
        }
        // Half the reach: a query then scans about (2·2+1)² = 25 cells of area
        // (reach/2)², 2.0× the disk it needs, instead of 9 cells of reach², 2.9×.
        // At least the least normal double: for a box and a kernel a few subnormals
        // wide both terms underflow to 0, which the loop below would never grow.
        let mut s = (0.5 * reach).max(1e-12 * width).max(f64::MIN_POSITIVE);
        let max_cells = 4 * n + 64;
        loop {
            let ncx = ((width / s).floor() as usize).max(1);
            // (saturating: a height of 1e308 cells is usize::MAX rows, not 0 after the + 1)
            let ncz = (((zmax - zmin) / s).floor() as usize).saturating_add(1);
            if ncx.saturating_mul(ncz) <= max_cells {
                break;
            }
            s *= 1.5;
        }
        let ncx = ((width / s).floor() as usize).max(1);
        let sx = width / ncx as f64;
        let ncz = (((zmax - zmin) / s).floor() as usize).saturating_add(1);
        let mut cells = Self { width, ncx, ncz, sx, sz: s, z0: zmin, start: vec![0; ncx * ncz + 1] };
        let ids: Vec<usize> = centres.iter().map(|c| cells.cell_of(*c)).collect();
        for &c in &ids {
            cells.start[c + 1] += 1;
        }
        for c in 0..ncx * ncz {
            cells.start[c + 1] += cells.start[c];
        }
        let mut fill = cells.start.clone();
        let mut perm = vec![0; n];
        for (k, &c) in ids.iter().enumerate() {
            perm[fill[c]] = k;
            fill[c] += 1;
        }
        (cells, perm)
    }

    /// One cell holding every item, seen through every periodic image a query can
    /// reach: the unculled general path (each query visits all items), for checking
    /// and measuring what the binning saves.
    pub fn everything(width: f64, n: usize) -> (Self, Vec<usize>) {
        let cells = Self { width, ncx: 1, ncz: 1, sx: width, sz: f64::INFINITY, z0: 0.0, start: vec![0, n] };
        (cells, (0..n).collect())
    }

    fn cell_of(&self, c: DVec2) -> usize {
        let ix = ((c.x / self.sx) as usize).min(self.ncx - 1);
        let iz = (((c.y - self.z0) / self.sz) as usize).min(self.ncz - 1);
        iz * self.ncx + ix
    }

    /// Calls `f(range, shift_x)` for every cell (sorted-item range) within `reach`
    /// of `r`, with the x shift of the periodic image it is seen through.
    #[inline]
    pub fn visit(&self, r: DVec2, reach: f64, mut f: impl FnMut(std::ops::Range<usize>, f64)) {
        let zlo = ((r.y - reach - self.z0) / self.sz).floor();
        let zhi = ((r.y + reach - self.z0) / self.sz).floor();
        if zhi < 0.0 || zlo > (self.ncz - 1) as f64 {
            return;
        }
        let iz0 = zlo.max(0.0) as usize;
        let iz1 = (zhi as usize).min(self.ncz - 1);
        let u0 = ((r.x - reach) / self.sx).floor() as i64;
        let u1 = ((r.x + reach) / self.sx).floor() as i64;
        let ncx = self.ncx as i64;
        for iz in iz0..=iz1 {
            let row = iz * self.ncx;
            for u in u0..=u1 {
                let ix = u.rem_euclid(ncx) as usize;
                let shift = u.div_euclid(ncx) as f64 * self.width;
                let c = row + ix;
                let (a, b) = (self.start[c], self.start[c + 1]);
                if a < b {
                    f(a..b, shift);
                }
            }
        }
    }
}
