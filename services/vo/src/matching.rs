//! Symmetric brute-force Hamming matching with the distance-ratio filter
//! (Eq. 3.5) and FREAK's coarse-to-fine cascade.
//!
//! For each query descriptor the two nearest train descriptors are found;
//! the match is kept when `d₁ ≤ ratio · d₂` (Eq. 3.5's "distance ratio ≤
//! thresh") and when it is also the nearest neighbour in the other direction
//! (symmetric / cross-check: `MatchSymKeypoints` of Algorithm 1).
//!
//! Cascade (FREAK paper Sec. 4.3): the first 128 bits (16 bytes) are the
//! coarse, highest-variance pairs. Their distance is a lower bound of the
//! full distance, so a candidate whose coarse distance already reaches the
//! current second-best distance cannot enter the two nearest neighbours and
//! is skipped without reading the remaining 384 bits. This makes the
//! cascade an exact acceleration: results equal the full brute force.

use serde::{Deserialize, Serialize};

use crate::freak::{DESCRIPTOR_BYTES, Descriptor};

/// Matching parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MatchParams {
    /// Eq. 3.5 threshold on `d₁/d₂` (≤ keeps). The seed's 0.28 was tuned for
    /// its images; the default is chosen by measurement (see crate docs).
    pub ratio: f32,
    /// Keep only mutual nearest neighbours.
    pub cross_check: bool,
    /// Absolute cap on the Hamming distance of a kept match (of 512 bits).
    pub max_distance: u32,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self { ratio: 0.8, cross_check: true, max_distance: 160 }
    }
}

/// A correspondence `query[q] ↔ train[t]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Match {
    pub query: usize,
    pub train: usize,
    pub distance: u32,
}

#[inline]
fn words(d: &Descriptor) -> [u64; 8] {
    let mut w = [0u64; 8];
    for (k, x) in w.iter_mut().enumerate() {
        *x = u64::from_le_bytes(d[8 * k..8 * k + 8].try_into().unwrap());
    }
    w
}

const COARSE_WORDS: usize = 2; // 128 bits
const _: () = assert!(DESCRIPTOR_BYTES == 64);

/// Nearest and second-nearest neighbour of each query: `(index, d₁, d₂)`.
/// `None` when `train` is empty. `d₂ = u32::MAX` when `train` has one element.
pub fn knn2(query: &[Descriptor], train: &[Descriptor]) -> Vec<Option<(usize, u32, u32)>> {
    let tw: Vec<[u64; 8]> = train.iter().map(words).collect();
    query
        .iter()
        .map(|q| {
            let qw = words(q);
            let (mut b1, mut d1, mut d2) = (usize::MAX, u32::MAX, u32::MAX);
            for (t, w) in tw.iter().enumerate() {
                let mut d = 0;
                for k in 0..COARSE_WORDS {
                    d += (qw[k] ^ w[k]).count_ones();
                }
                if d >= d2 {
                    continue; // cascade: cannot be among the two nearest
                }
                for k in COARSE_WORDS..8 {
                    d += (qw[k] ^ w[k]).count_ones();
                }
                if d < d1 {
                    d2 = d1;
                    d1 = d;
                    b1 = t;
                } else if d < d2 {
                    d2 = d;
                }
            }
            (b1 != usize::MAX).then_some((b1, d1, d2))
        })
        .collect()
}

/// Eq. 3.5 filter: keep when `d₁ ≤ ratio·d₂`.
#[inline]
pub fn passes_ratio(d1: u32, d2: u32, ratio: f32) -> bool {
    d2 == u32::MAX || (d1 as f32) <= ratio * d2 as f32
}

/// Symmetric brute-force matching with the ratio filter (Eq. 3.5).
pub fn match_symmetric(query: &[Descriptor], train: &[Descriptor], p: &MatchParams) -> Vec<Match> {
    let fwd = knn2(query, train);
    let bwd = if p.cross_check { knn2(train, query) } else { Vec::new() };
    let mut out = Vec::new();
    for (q, r) in fwd.iter().enumerate() {
        let Some((t, d1, d2)) = *r else { continue };
        if d1 > p.max_distance || !passes_ratio(d1, d2, p.ratio) {
            continue;
        }
        if p.cross_check && bwd[t].is_none_or(|(bq, _, _)| bq != q) {
            continue;
        }
        out.push(Match { query: q, train: t, distance: d1 });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_desc(rng: &mut ChaCha8Rng) -> Descriptor {
        let mut d = [0u8; 64];
        rng.fill(&mut d[..]);
        d
    }

    fn flip(d: &Descriptor, bits: &[usize]) -> Descriptor {
        let mut o = *d;
        for &b in bits {
            o[b / 8] ^= 1 << (b % 8);
        }
        o
    }

    #[test]
    fn cascade_equals_full_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let a: Vec<_> = (0..60).map(|_| random_desc(&mut rng)).collect();
        let b: Vec<_> = (0..80).map(|_| random_desc(&mut rng)).collect();
        let got = knn2(&a, &b);
        for (q, r) in got.iter().enumerate() {
            let mut ds: Vec<(u32, usize)> = b.iter().enumerate().map(|(t, d)| (crate::freak::hamming(&a[q], d), t)).collect();
            ds.sort();
            let (b1, d1, d2) = r.unwrap();
            assert_eq!((d1, d2), (ds[0].0, ds[1].0));
            assert_eq!(crate::freak::hamming(&a[q], &b[b1]), d1);
        }
    }

    #[test]
    fn ratio_and_cross_check() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let base: Vec<_> = (0..20).map(|_| random_desc(&mut rng)).collect();
        // train: each base descriptor with 10 flipped bits, shuffled order.
        let train: Vec<_> = base.iter().rev().map(|d| flip(d, &[1, 50, 99, 130, 200, 255, 300, 400, 450, 511])).collect();
        let m = match_symmetric(&base, &train, &MatchParams { ratio: 0.5, ..Default::default() });
        assert_eq!(m.len(), 20);
        for x in &m {
            assert_eq!(x.train, 19 - x.query);
            assert_eq!(x.distance, 10);
        }
        // An ambiguous query (equidistant from two train rows) fails Eq. 3.5.
        let q = [0u8; 64];
        let t1 = flip(&q, &[0, 1, 2, 3]);
        let t2 = flip(&q, &[10, 11, 12, 13]);
        assert!(match_symmetric(&[q], &[t1, t2], &MatchParams { ratio: 0.9, ..Default::default() }).is_empty());
        // Cross-check: two queries whose nearest neighbour is the same train row.
        let qa = flip(&t1, &[100]);
        let qb = flip(&t1, &[100, 101]);
        let m = match_symmetric(&[qa, qb], &[t1], &MatchParams { ratio: 1.0, ..Default::default() });
        assert_eq!(m, vec![Match { query: 0, train: 0, distance: 1 }]);
    }
}
