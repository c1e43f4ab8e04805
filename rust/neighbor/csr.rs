//! The rows of a pair list: for each disk, where its pairs start in the list
//! sorted by `(i, j)` (its outgoing pairs, as `i`) and which pairs reach it as `j`
//! (its incoming pairs, in pair order). The force loop that gathers per disk reads
//! them. Knows only the `(i, j)` of each pair.

#[derive(Clone, Debug, Default)]
pub struct PairRows {
    /// Disk `i`'s pairs are `row_start[i]..row_start[i + 1]` of the pair list.
    pub row_start: Vec<u32>,
    /// Disk `j`'s incoming pairs are `in_pairs[in_start[j]..in_start[j + 1]]`.
    pub in_start: Vec<u32>,
    /// Indices into the pair list, grouped by `j`, in pair order within a group.
    pub in_pairs: Vec<u32>,
}

impl PairRows {
    /// The rows of `pairs` (sorted by `(i, j)`) over `n` disks.
    pub fn new(n: usize, pairs: &[(u32, u32)]) -> Self {
        let mut row_start = vec![0u32; n + 1];
        let mut in_start = vec![0u32; n + 1];
        for &(i, j) in pairs {
            row_start[i as usize + 1] += 1;
            in_start[j as usize + 1] += 1;
        }
        for k in 0..n {
            row_start[k + 1] += row_start[k];
            in_start[k + 1] += in_start[k];
        }
        let mut fill = in_start.clone();
        let mut in_pairs = vec![0; pairs.len()];
        for (p, &(_, j)) in pairs.iter().enumerate() {
            let s = &mut fill[j as usize];
            in_pairs[*s as usize] = p as u32;
            *s += 1;
        }
        Self { row_start, in_start, in_pairs }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_and_incoming_pairs_of_a_small_list() {
        let pairs = [(0, 1), (0, 3), (1, 2), (1, 3), (2, 3)];
        let r = PairRows::new(4, &pairs);
        assert_eq!(r.row_start, [0, 2, 4, 5, 5]);
        assert_eq!(r.in_start, [0, 0, 1, 2, 5]);
        // Disk 3 is reached by pairs 1, 3 and 4, in pair order.
        assert_eq!(r.in_pairs, [0, 2, 1, 3, 4]);
    }
}
