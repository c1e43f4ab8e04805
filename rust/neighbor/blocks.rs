//! Row blocks of the pair list, for the parallel force loop.
//!
//! The pair list is sorted by `(i, j)`, `i < j`. A row block is a run of
//! consecutive rows `i ∈ [r₀, r₁)` with its pairs, about [`BLOCK_PAIRS`] of them;
//! the blocks depend on the pair list alone, never on the number of threads. A
//! pair whose `j` lies beyond its block's last row is a *cross pair*: its force on
//! `j` belongs to a later block. Every other contribution of a block's pairs lands
//! on the block's own disks, so the blocks can be summed at the same time, each
//! into its own slice of the force arrays.
//!
//! Summation order: a disk `p` of block B receives, in the order of the pair list,
//! first the pairs `(k, p)` of earlier blocks (all of them cross pairs), then the
//! pairs of B that touch it. The parallel force loop adds the cross pairs of earlier
//! blocks first (evaluated beforehand, in [`RowBlocks::cross_in`] order: by `p`,
//! then pair order), then runs B's pairs in order, so every disk sees exactly the
//! serial order and the sums are bit-identical to the serial loop.
//!
//! With a spatially coherent disk order (neighbours have nearby indices) cross
//! pairs are a few percent of all pairs; with a random order nearly every pair is
//! one, and the force loop falls back to another scheme (see
//! [`RowBlocks::worthwhile`]).

/// About this many pairs per block (blocks end at row boundaries).
pub const BLOCK_PAIRS: usize = 4096;

#[derive(Clone, Debug, Default)]
pub struct RowBlocks {
    /// Block `b` holds the rows `rows[b]..rows[b + 1]` ...
    pub rows: Vec<usize>,
    /// ... and the pairs `pairs[b]..pairs[b + 1]`.
    pub pairs: Vec<usize>,
    /// Indices of the cross pairs in the pair list, in pair order.
    pub cross: Vec<u32>,
    /// Block `b`'s incoming cross pairs, `cross_in[cross_in_start[b]..cross_in_start[b + 1]]`:
    /// indices into [`RowBlocks::cross`], sorted by `j`, then by pair order.
    pub cross_in: Vec<u32>,
    pub cross_in_start: Vec<usize>,
}

impl RowBlocks {
    /// The blocks of `pairs` (sorted by `(i, j)`) over `n` disks.
    pub fn new(n: usize, pairs: &[(u32, u32)]) -> Self {
        let (mut rows, mut starts) = (vec![0], vec![0]);
        let mut k = 0;
        while k < pairs.len() {
            let mut e = (k + BLOCK_PAIRS).min(pairs.len());
            // Extend to the end of the row of pair e − 1.
            while e < pairs.len() && pairs[e].0 == pairs[e - 1].0 {
                e += 1;
            }
            if e == pairs.len() {
                break;
            }
            rows.push(pairs[e].0 as usize);
            starts.push(e);
            k = e;
        }
        rows.push(n);
        starts.push(pairs.len());
        let nb = rows.len() - 1;
        let mut cross = Vec::new();
        let mut ends = Vec::new(); // (block of j, j, index into cross)
        for b in 0..nb {
            for (k, &(_, j)) in pairs.iter().enumerate().take(starts[b + 1]).skip(starts[b]) {
                if j as usize >= rows[b + 1] {
                    let bj = rows.partition_point(|&r| r <= j as usize) - 1;
                    ends.push((bj, j, cross.len() as u32));
                    cross.push(k as u32);
                }
            }
        }
        ends.sort_unstable();
        let mut cross_in_start = vec![0; nb + 1];
        for e in &ends {
            cross_in_start[e.0 + 1] += 1;
        }
        for b in 0..nb {
            cross_in_start[b + 1] += cross_in_start[b];
        }
        let cross_in = ends.into_iter().map(|e| e.2).collect();
        Self { rows, pairs: starts, cross, cross_in, cross_in_start }
    }

    pub fn len(&self) -> usize {
        self.rows.len() - 1
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Block `b`'s own cross pairs (those leaving it) in `cross_pairs` and
    /// `cross_out` (indexed as [`RowBlocks::cross`]): a run of them, in pair order.
    pub fn outgoing<'a, P, F>(&self, b: usize, cross_pairs: &'a [P], cross_out: &'a [F]) -> (&'a [P], &'a [F]) {
        let (lo, hi) = (self.pairs[b], self.pairs[b + 1]);
        let s = self.cross.partition_point(|&k| (k as usize) < lo);
        let e = self.cross.partition_point(|&k| (k as usize) < hi);
        (&cross_pairs[s..e], &cross_out[s..e])
    }

    /// Whether the cross pairs are few enough (at most a quarter of `n_pairs`) for
    /// the block scheme to pay: they go through a buffer, evaluated before the
    /// blocks, with their disks far apart in memory.
    pub fn worthwhile(&self, n_pairs: usize) -> bool {
        self.len() > 1 && 4 * self.cross.len() <= n_pairs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blocks_cover_the_rows_and_find_the_cross_pairs() {
        // A chain 0–1–2–…, each disk also paired with the one 3 further on.
        let n = 20_000;
        let mut pairs = Vec::new();
        for i in 0..n - 1 {
            pairs.push((i, i + 1));
            if i + 3 < n {
                pairs.push((i, i + 3));
            }
        }
        let b = RowBlocks::new(n as usize, &pairs);
        assert!(b.len() > 3);
        assert_eq!((b.rows[0], *b.rows.last().unwrap()), (0, n as usize));
        assert_eq!((b.pairs[0], *b.pairs.last().unwrap()), (0, pairs.len()));
        for k in 0..b.len() {
            // Blocks end at row boundaries and hold exactly their rows' pairs.
            let ps = &pairs[b.pairs[k]..b.pairs[k + 1]];
            assert!(ps.iter().all(|p| (b.rows[k]..b.rows[k + 1]).contains(&(p.0 as usize))));
        }
        // Cross pairs: exactly those leaving their block; four per block boundary here (i = r − 1: j = r, r + 2; i = r − 2: r + 1; i = r − 3: r).
        let (ps, bs) = (&pairs, &b);
        let expect: Vec<u32> = (0..b.len())
            .flat_map(|k| (bs.pairs[k]..bs.pairs[k + 1]).filter(move |&p| ps[p].1 as usize >= bs.rows[k + 1]))
            .map(|p| p as u32)
            .collect();
        assert_eq!(b.cross, expect);
        assert_eq!(b.cross.len(), 4 * (b.len() - 1));
        assert!(b.worthwhile(pairs.len()));
        // Incoming lists: in the block of j, sorted by j then pair.
        for k in 0..b.len() {
            let inc = &b.cross_in[b.cross_in_start[k]..b.cross_in_start[k + 1]];
            let keys: Vec<(u32, u32)> = inc.iter().map(|&c| (pairs[b.cross[c as usize] as usize].1, c)).collect();
            assert!(keys.windows(2).all(|w| w[0] < w[1]));
            assert!(keys.iter().all(|&(j, _)| (b.rows[k]..b.rows[k + 1]).contains(&(j as usize))));
        }
        assert_eq!(b.cross_in.len(), b.cross.len());
    }
}
