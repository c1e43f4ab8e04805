//! Uniform cell list, periodic in x. Cells are at least `2 R_max + skin` wide, so
//! every candidate of a disk lies in its own cell or one of the eight around it.

use glam::DVec2;
use rayon::prelude::*;

use super::is_candidate;
use crate::space::PeriodicBox;

pub fn candidate_pairs(bx: &PeriodicBox, pos: &[DVec2], radius: &[f64], fixed: &[bool], skin: f64) -> Vec<(u32, u32)> {
    let n = pos.len();
    if n < 2 {
        return vec![];
    }
    let rmax = radius.iter().cloned().fold(0.0, f64::max);
    let cell = (2.0 * rmax + skin).max(f64::MIN_POSITIVE);
    // At most 4 n + 1 columns too (a box 1e20 wide): wider cells find the same pairs,
    // and the pairs come out sorted whatever the cells.
    let nx = ((bx.width / cell).floor() as usize).clamp(1, 4 * n + 1);
    let cw = bx.width / nx as f64;
    let zmin = pos.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    let zmax = pos.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    // Cap the number of rows so that a very tall, sparse scene does not allocate
    // an enormous grid; taller cells stay correct, only slower.
    // (saturating: a height of 1e308 cells is usize::MAX rows, not 0 after the + 1)
    let nz_ideal = (((zmax - zmin) / cell).floor() as usize).saturating_add(1);
    let nz = nz_ideal.min(4 * n + 1);
    let ch = if nz == nz_ideal { cell } else { (zmax - zmin) / (nz - 1).max(1) as f64 * 1.000001 };

    let cell_of = |p: DVec2| -> (usize, usize) {
        let cx = ((bx.wrap_x(p.x) / cw) as usize).min(nx - 1);
        let cz = (((p.y - zmin) / ch) as usize).min(nz - 1);
        (cx, cz)
    };

    // Counting sort of the disks into cells.
    let ncell = nx * nz;
    let mut start = vec![0u32; ncell + 1];
    let cells: Vec<usize> = pos
        .iter()
        .map(|&p| {
            let (cx, cz) = cell_of(p);
            cz * nx + cx
        })
        .collect();
    for &c in &cells {
        start[c + 1] += 1;
    }
    for c in 0..ncell {
        start[c + 1] += start[c];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; n];
    for (i, &c) in cells.iter().enumerate() {
        members[fill[c] as usize] = i as u32;
        fill[c] += 1;
    }

    // Neighbouring x cells, without repeats when the box is less than three cells wide.
    let x_stencil = |cx: usize| -> ([usize; 3], usize) {
        match nx {
            1 => ([0; 3], 1),
            2 => ([0, 1, 0], 2),
            _ => ([(cx + nx - 1) % nx, cx, (cx + 1) % nx], 3),
        }
    };

    // The rows of `ROWS` disks at a time, each row sorted by `j`, into one buffer per
    // run of rows: no allocation per disk (which was most of a rebuild's cost at a
    // few thousand disks).
    const ROWS: usize = 1024;
    let runs: Vec<Vec<(u32, u32)>> = (0..n.div_ceil(ROWS))
        .into_par_iter()
        .map(|r| {
            let mut out = Vec::new();
            for (i, &c) in cells.iter().enumerate().skip(r * ROWS).take(ROWS) {
                let (cx, cz) = (c % nx, c / nx);
                let row = out.len();
                let (xs, m) = x_stencil(cx);
                for zz in cz.saturating_sub(1)..=(cz + 1).min(nz - 1) {
                    for &xx in &xs[..m] {
                        let cc = zz * nx + xx;
                        for &j in &members[start[cc] as usize..start[cc + 1] as usize] {
                            let j = j as usize;
                            if j > i && is_candidate(bx, pos, radius, fixed, skin, i, j) {
                                out.push((i as u32, j as u32));
                            }
                        }
                    }
                }
                out[row..].sort_unstable_by_key(|&(_, j)| j);
            }
            out
        })
        .collect();
    let mut pairs = Vec::with_capacity(runs.iter().map(Vec::len).sum());
    for run in runs {
        pairs.extend(run);
    }
    pairs
}
