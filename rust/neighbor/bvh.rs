//! Candidate pairs from parry's bounding-volume hierarchy (`parry2d_f64::partitioning::Bvh`).
//!
//! Periodicity: disks within `2 R_max + skin` of the seam get an image leaf shifted
//! by `±width`; leaf data encodes the disk index and the image.

use glam::DVec2;
use parry2d_f64::bounding_volume::Aabb;
use parry2d_f64::math::Vector;
use parry2d_f64::partitioning::{Bvh, BvhBuildStrategy};

use super::is_candidate;
use crate::space::PeriodicBox;

pub fn candidate_pairs(bx: &PeriodicBox, pos: &[DVec2], radius: &[f64], fixed: &[bool], skin: f64) -> Vec<(u32, u32)> {
    let n = pos.len();
    if n < 2 {
        return vec![];
    }
    let rmax = radius.iter().cloned().fold(0.0, f64::max);
    let reach = 2.0 * rmax + skin;
    let mut leaves = Vec::with_capacity(n + n / 4);
    let mut owner = Vec::with_capacity(n + n / 4);
    let half = 0.5 * skin;
    let mut push = |k: usize, x: f64| {
        let r = radius[k] + half;
        let c = Vector::new(x, pos[k].y);
        leaves.push(Aabb::new(c - Vector::splat(r), c + Vector::splat(r)));
        owner.push(k as u32);
    };
    for (k, p) in pos.iter().enumerate().take(n) {
        let x = bx.wrap_x(p.x);
        push(k, x);
        if x < reach {
            push(k, x + bx.width);
        }
        if x > bx.width - reach {
            push(k, x - bx.width);
        }
    }
    let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &leaves);
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for (a, b) in bvh.leaf_pairs(&bvh, |na, nb| na.intersects(nb)) {
        let (i, j) = (owner[a as usize], owner[b as usize]);
        if i == j {
            continue;
        }
        let (i, j) = if i < j { (i, j) } else { (j, i) };
        if is_candidate(bx, pos, radius, fixed, skin, i as usize, j as usize) {
            pairs.push((i, j));
        }
    }
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}
