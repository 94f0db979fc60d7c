//! Quality indicators of sets of objective points (both objectives minimised): Pareto
//! dominance, successive non-dominated fronts, the exact 2-D hypervolume and its
//! reference point against a table, and evaluations until a front was found.

use super::objectives::{Objectives, Record};
use crate::features::FeatureSet;

/// `a` Pareto-dominates `b` (both minimised).
#[inline]
pub fn dominates(a: &[f64; 2], b: &[f64; 2]) -> bool {
    a[0] <= b[0] && a[1] <= b[1] && (a[0] < b[0] || a[1] < b[1])
}

/// Pareto rank of every point by successive non-dominated fronts (1 = first front).
pub fn pareto_ranks(pts: &[[f64; 2]]) -> Vec<usize> {
    let n = pts.len();
    let mut rank = vec![0usize; n];
    let mut left: Vec<usize> = (0..n).collect();
    let mut r = 1;
    while !left.is_empty() {
        let front: Vec<usize> =
            left.iter().copied().filter(|&i| !left.iter().any(|&j| j != i && dominates(&pts[j], &pts[i]))).collect();
        for &i in &front {
            rank[i] = r;
        }
        left.retain(|i| rank[*i] == 0);
        r += 1;
    }
    rank
}

/// Indices of the non-dominated points.
pub fn nondominated(pts: &[[f64; 2]]) -> Vec<usize> {
    (0..pts.len()).filter(|&i| !pts.iter().any(|p| dominates(p, &pts[i]))).collect()
}

/// Exact hypervolume (area) dominated by `pts` and bounded by the reference point
/// `r` (both objectives minimised); points not strictly better than `r` add nothing.
pub fn hypervolume(pts: &[[f64; 2]], r: [f64; 2]) -> f64 {
    let mut p: Vec<[f64; 2]> = pts.iter().copied().filter(|p| p[0] < r[0] && p[1] < r[1]).collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let mut hv = 0.0;
    let mut best = r[1];
    for q in p {
        if q[1] < best {
            hv += (r[0] - q[0]) * (best - q[1]);
            best = q[1];
        }
    }
    hv
}

/// Distinct evaluations until every member of `exact` had been evaluated (None if some never was).
pub fn evaluations_to_find(order: &[FeatureSet], exact: &[FeatureSet]) -> Option<usize> {
    let mut last = 0;
    for e in exact {
        last = last.max(order.iter().position(|s| s == e)? + 1);
    }
    Some(last)
}

/// The reference point used for hypervolumes against a table: the worst cost and the
/// worst accuracy over the whole table (its nadir over all descriptors).
pub fn table_reference(all: &[Record], obj: &Objectives) -> [f64; 2] {
    let pts: Vec<[f64; 2]> = all.iter().map(|r| obj.point(r)).filter(|p| p[0] < 1e299 && p[1] < 1e299).collect();
    [
        pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max),
        pts.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max),
    ]
}

pub fn front_hypervolume(recs: &[Record], obj: &Objectives, r: [f64; 2]) -> f64 {
    let pts: Vec<[f64; 2]> = recs.iter().map(|x| obj.point(x)).collect();
    hypervolume(&pts, r)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_and_hypervolume() {
        let pts = [[1.0, 5.0], [2.0, 2.0], [5.0, 1.0], [3.0, 3.0], [6.0, 6.0]];
        assert_eq!(pareto_ranks(&pts), vec![1, 1, 1, 2, 3]);
        assert_eq!(nondominated(&pts), vec![0, 1, 2]);
        // staircase under reference (6, 6): 5*1 + 4*3 + 1*1 = 18
        assert!((hypervolume(&pts, [6.0, 6.0]) - 18.0).abs() < 1e-12);
    }
}
