//! Multi-object tracking metrics against ground truth, as the MOTChallenge toolkits
//! (py-motmetrics) compute them, with the floor-plane Euclidean distance (metres) in
//! place of box overlap: a pair is a candidate match when closer than `threshold`.
//!
//! Per frame, ground-truth objects keep last frame's hypothesis when that pair is still
//! a candidate; the rest are matched by the Hungarian algorithm on distance. A match
//! whose object was last matched to another hypothesis is an identity switch; objects
//! left unmatched are misses (FN), hypotheses left unmatched false positives (FP).
//! MOTA = 1 - (FN + FP + IDSW) / GT, MOTP = mean distance of the matches (metres, lower
//! is better). IDF1 comes from one global assignment of ground-truth identities to
//! hypothesis identities maximising the frames they share within `threshold` (IDTP):
//! IDF1 = 2 IDTP / (GT + hypotheses), IDP = IDTP / hypotheses, IDR = IDTP / GT.

use std::collections::{BTreeMap, BTreeSet};

use pathfinding::prelude::{kuhn_munkres, kuhn_munkres_min, Matrix};

use super::tracks::TrackRow;

/// The metrics of one evaluation.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct MotSummary {
    pub threshold: f64,
    pub frames: usize,
    /// Ground-truth objects over all frames.
    pub gt: usize,
    /// Hypotheses over all frames.
    pub hypotheses: usize,
    pub matches: usize,
    pub false_positives: usize,
    pub misses: usize,
    pub id_switches: usize,
    pub mota: f64,
    pub motp: f64,
    pub idtp: usize,
    pub idfp: usize,
    pub idfn: usize,
    pub idf1: f64,
    pub idp: f64,
    pub idr: f64,
    pub gt_ids: usize,
    pub hypothesis_ids: usize,
}

fn dist(a: &TrackRow, b: &TrackRow) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

const SCALE: f64 = 1e6;

/// Evaluates `hyp` against `gt` (both `frame,id,x,y,...` rows) over the frames either
/// holds.
pub fn evaluate(gt: &[TrackRow], hyp: &[TrackRow], threshold: f64) -> MotSummary {
    let mut frames: BTreeMap<usize, (Vec<&TrackRow>, Vec<&TrackRow>)> = BTreeMap::new();
    for r in gt {
        frames.entry(r.frame).or_default().0.push(r);
    }
    for r in hyp {
        frames.entry(r.frame).or_default().1.push(r);
    }
    let mut s = MotSummary { threshold, frames: frames.len(), ..Default::default() };
    let mut last: BTreeMap<u32, u32> = BTreeMap::new(); // gt id -> hypothesis id last matched
    let mut dist_sum = 0.0;
    // frames each (gt id, hyp id) pair spends within the threshold
    let mut shared: BTreeMap<(u32, u32), usize> = BTreeMap::new();
    let (mut gt_count, mut hyp_count): (BTreeMap<u32, usize>, BTreeMap<u32, usize>) = Default::default();
    for (o, h) in frames.values() {
        s.gt += o.len();
        s.hypotheses += h.len();
        for r in o {
            *gt_count.entry(r.id).or_default() += 1;
        }
        for r in h {
            *hyp_count.entry(r.id).or_default() += 1;
        }
        for a in o {
            for b in h {
                if dist(a, b) <= threshold {
                    *shared.entry((a.id, b.id)).or_default() += 1;
                }
            }
        }
        let mut o_used = vec![false; o.len()];
        let mut h_used = vec![false; h.len()];
        let mut matches: Vec<(usize, usize)> = Vec::new();
        // keep last frame's correspondences still within the threshold
        for (i, a) in o.iter().enumerate() {
            if let Some(&hid) = last.get(&a.id) {
                if let Some(j) = h.iter().position(|b| b.id == hid) {
                    if !h_used[j] && dist(a, h[j]) <= threshold {
                        o_used[i] = true;
                        h_used[j] = true;
                        matches.push((i, j));
                    }
                }
            }
        }
        // the Hungarian algorithm for the rest
        let oi: Vec<usize> = (0..o.len()).filter(|&i| !o_used[i]).collect();
        let hj: Vec<usize> = (0..h.len()).filter(|&j| !h_used[j]).collect();
        if !oi.is_empty() && !hj.is_empty() {
            let never = (threshold * SCALE * 10.0 + 1.0) as i64 * (oi.len() + hj.len()) as i64;
            let (rows, cols, transposed) = if oi.len() <= hj.len() { (&oi, &hj, false) } else { (&hj, &oi, true) };
            let mut m = Matrix::new(rows.len(), cols.len(), never);
            for (r, &a) in rows.iter().enumerate() {
                for (c, &b) in cols.iter().enumerate() {
                    let (ia, jb) = if transposed { (b, a) } else { (a, b) };
                    let d = dist(o[ia], h[jb]);
                    if d <= threshold {
                        m[(r, c)] = (d * SCALE).round() as i64;
                    }
                }
            }
            let (_, a) = kuhn_munkres_min(&m);
            for (r, &c) in a.iter().enumerate() {
                if m[(r, c)] < never {
                    let (ia, jb) = if transposed { (cols[c], rows[r]) } else { (rows[r], cols[c]) };
                    matches.push((ia, jb));
                    o_used[ia] = true;
                    h_used[jb] = true;
                }
            }
        }
        for &(i, j) in &matches {
            let (a, b) = (o[i], h[j]);
            if let Some(&prev) = last.get(&a.id) {
                if prev != b.id {
                    s.id_switches += 1;
                }
            }
            last.insert(a.id, b.id);
            dist_sum += dist(a, b);
        }
        s.matches += matches.len();
        s.misses += o_used.iter().filter(|u| !**u).count();
        s.false_positives += h_used.iter().filter(|u| !**u).count();
    }
    s.mota = if s.gt > 0 { 1.0 - (s.misses + s.false_positives + s.id_switches) as f64 / s.gt as f64 } else { 0.0 };
    s.motp = if s.matches > 0 { dist_sum / s.matches as f64 } else { 0.0 };
    // IDF1: the identity assignment maximising the shared frames
    let gids: Vec<u32> = gt_count.keys().copied().collect();
    let hids: Vec<u32> = hyp_count.keys().copied().collect();
    s.gt_ids = gids.len();
    s.hypothesis_ids = hids.len();
    if !gids.is_empty() && !hids.is_empty() {
        let (rows, cols, transposed) =
            if gids.len() <= hids.len() { (&gids, &hids, false) } else { (&hids, &gids, true) };
        let mut m = Matrix::new(rows.len(), cols.len(), 0i64);
        for (r, &a) in rows.iter().enumerate() {
            for (c, &b) in cols.iter().enumerate() {
                let key = if transposed { (b, a) } else { (a, b) };
                m[(r, c)] = shared.get(&key).copied().unwrap_or(0) as i64;
            }
        }
        let (total, _) = kuhn_munkres(&m);
        s.idtp = total as usize;
    }
    s.idfn = s.gt - s.idtp;
    s.idfp = s.hypotheses - s.idtp;
    let denom = (s.gt + s.hypotheses) as f64;
    s.idf1 = if denom > 0.0 { 2.0 * s.idtp as f64 / denom } else { 0.0 };
    s.idp = if s.hypotheses > 0 { s.idtp as f64 / s.hypotheses as f64 } else { 0.0 };
    s.idr = if s.gt > 0 { s.idtp as f64 / s.gt as f64 } else { 0.0 };
    s
}

/// The hypothesis id each ground-truth id is paired with by the IDF1 assignment (the
/// identity correspondence the analytics compare per person).
pub fn id_mapping(gt: &[TrackRow], hyp: &[TrackRow], threshold: f64) -> BTreeMap<u32, u32> {
    let mut by: BTreeMap<usize, (Vec<&TrackRow>, Vec<&TrackRow>)> = BTreeMap::new();
    for r in gt {
        by.entry(r.frame).or_default().0.push(r);
    }
    for r in hyp {
        by.entry(r.frame).or_default().1.push(r);
    }
    let mut shared: BTreeMap<(u32, u32), i64> = BTreeMap::new();
    for (o, h) in by.values() {
        for a in o {
            for b in h {
                if dist(a, b) <= threshold {
                    *shared.entry((a.id, b.id)).or_default() += 1;
                }
            }
        }
    }
    let gids: Vec<u32> = gt.iter().map(|r| r.id).collect::<BTreeSet<_>>().into_iter().collect();
    let hids: Vec<u32> = hyp.iter().map(|r| r.id).collect::<BTreeSet<_>>().into_iter().collect();
    let mut out = BTreeMap::new();
    if gids.is_empty() || hids.is_empty() {
        return out;
    }
    let (rows, cols, tr) = if gids.len() <= hids.len() { (&gids, &hids, false) } else { (&hids, &gids, true) };
    let mut m = Matrix::new(rows.len(), cols.len(), 0i64);
    for (r, &a) in rows.iter().enumerate() {
        for (c, &b) in cols.iter().enumerate() {
            m[(r, c)] = shared.get(&if tr { (b, a) } else { (a, b) }).copied().unwrap_or(0);
        }
    }
    let (_, a) = kuhn_munkres(&m);
    for (r, &c) in a.iter().enumerate() {
        if m[(r, c)] > 0 {
            let (g, h) = if tr { (cols[c], rows[r]) } else { (rows[r], cols[c]) };
            out.insert(g, h);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(frame: usize, id: u32, x: f64, y: f64) -> TrackRow {
        TrackRow { frame, id, x, y, z: 0.5, height: 1.0 }
    }

    /// Two people walking apart along y = 0 and y = 2 for `n` frames.
    fn gt(n: usize) -> Vec<TrackRow> {
        (1..=n).flat_map(|f| [row(f, 1, f as f64 * 0.1, 0.0), row(f, 2, f as f64 * 0.1, 2.0)]).collect()
    }

    #[test]
    fn a_perfect_run_scores_one() {
        let g = gt(10);
        let h: Vec<TrackRow> = g.iter().map(|r| TrackRow { id: r.id + 10, x: r.x + 0.1, ..*r }).collect();
        let s = evaluate(&g, &h, 0.5);
        assert_eq!((s.misses, s.false_positives, s.id_switches), (0, 0, 0));
        assert_eq!(s.mota, 1.0);
        assert_eq!(s.idf1, 1.0);
        assert!((s.motp - 0.1).abs() < 1e-9);
    }

    #[test]
    fn a_swap_is_two_switches_and_halves_the_id_scores() {
        // hypotheses swap identities after frame 5 of 10
        let g = gt(10);
        let h: Vec<TrackRow> =
            g.iter().map(|r| TrackRow { id: if r.frame > 5 { 3 - r.id } else { r.id }, ..*r }).collect();
        let s = evaluate(&g, &h, 0.5);
        assert_eq!(s.id_switches, 2);
        assert_eq!((s.misses, s.false_positives), (0, 0));
        assert!((s.mota - (1.0 - 2.0 / 20.0)).abs() < 1e-12);
        assert_eq!(s.idtp, 10);
        assert!((s.idf1 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn misses_false_positives_and_a_far_hypothesis() {
        let g = gt(4);
        // person 2 missed in frames 3-4; a hypothesis 1 m away from person 1 in frame 1
        let mut h: Vec<TrackRow> = g.iter().filter(|r| r.id == 1 || r.frame <= 2).copied().collect();
        h.push(row(1, 9, 0.1, 1.0));
        let s = evaluate(&g, &h, 0.5);
        assert_eq!(s.misses, 2);
        assert_eq!(s.false_positives, 1);
        assert_eq!(s.id_switches, 0);
        assert!((s.mota - (1.0 - 3.0 / 8.0)).abs() < 1e-12);
        assert_eq!(s.idtp, 6);
        assert!((s.idf1 - 12.0 / 15.0).abs() < 1e-12);
    }

    #[test]
    fn a_kept_match_beats_a_closer_newcomer() {
        // hypothesis 1 follows the person at 0.3 m; hypothesis 2 appears at 0.05 m in frame 2:
        // the toolkits keep the earlier match, so no switch and hypothesis 2 is a false positive
        let g = vec![row(1, 1, 0.0, 0.0), row(2, 1, 0.0, 0.0)];
        let h = vec![row(1, 1, 0.3, 0.0), row(2, 1, 0.3, 0.0), row(2, 2, 0.05, 0.0)];
        let s = evaluate(&g, &h, 0.5);
        assert_eq!((s.id_switches, s.false_positives, s.matches), (0, 1, 2));
        assert_eq!(id_mapping(&g, &h, 0.5).get(&1), Some(&1));
    }
}
