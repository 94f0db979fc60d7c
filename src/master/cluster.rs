//! Euclidean clustering of the merged cloud (region growing over a k-d tree, `kiddo`)
//! and each cluster's summary: a 3D box, a box in every sensor's image, a floor-plane
//! position, the top (head) height, and the covariance descriptor of its points'
//! features `[x - cx, y - cy, z, R, G, B]` (position relative to the cluster, height
//! above the floor, colour), compared with the project's own distances.

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use super::cloud::Point;
use crate::covariance::{covariance_direct, SymMat};
use crate::rgbd::SensorCalib;

/// Settings of the clustering.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ClusterConfig {
    /// Points closer than this join one cluster (metres).
    pub tolerance: f64,
    /// Clusters with fewer points are dropped.
    pub min_points: usize,
    /// Clusters whose top is lower than this are dropped (metres).
    pub min_top: f64,
    /// How far the visible surface lies in front of a body's axis (metres): the
    /// floor-plane position is moved this far away from the sensors that saw it.
    pub surface_offset: f64,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        ClusterConfig { tolerance: 0.12, min_points: 20, min_top: 0.5, surface_offset: 0.06 }
    }
}

/// The point indices of each cluster (each sorted; clusters in order of their first
/// point), from region growing with radius `tolerance`.
pub fn euclidean_clusters(points: &[Point], tolerance: f64, min_points: usize) -> Vec<Vec<usize>> {
    if points.is_empty() {
        return Vec::new();
    }
    let xyz: Vec<[f64; 3]> = points.iter().map(|p| p.p).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&xyz);
    let r2 = tolerance * tolerance;
    let mut label = vec![usize::MAX; points.len()];
    let mut out = Vec::new();
    let mut queue = Vec::new();
    for seed in 0..points.len() {
        if label[seed] != usize::MAX {
            continue;
        }
        let id = out.len();
        label[seed] = id;
        queue.clear();
        queue.push(seed);
        let mut members = vec![seed];
        while let Some(i) = queue.pop() {
            for nb in tree.within_unsorted::<SquaredEuclidean>(&xyz[i], r2) {
                let j = nb.item as usize;
                if label[j] == usize::MAX {
                    label[j] = id;
                    queue.push(j);
                    members.push(j);
                }
            }
        }
        members.sort_unstable();
        out.push(members);
    }
    out.retain(|m| m.len() >= min_points);
    out
}

/// One cluster, summarised.
#[derive(Clone, Debug)]
pub struct Detection {
    /// Floor-plane position (metres).
    pub x: f64,
    pub y: f64,
    /// Mean height of the points (metres).
    pub z: f64,
    /// Highest point (metres).
    pub top: f64,
    pub min: [f64; 3],
    pub max: [f64; 3],
    /// Box `[x, y, w, h]` (pixels) of the 3D box in each sensor's image; `None` where it
    /// is behind the sensor or outside the image.
    pub boxes: Vec<Option<[f64; 4]>>,
    pub descriptor: SymMat,
    pub n: usize,
}

/// Features of one point for the descriptor.
fn features(p: &Point, cx: f64, cy: f64) -> [f64; 6] {
    [p.p[0] - cx, p.p[1] - cy, p.p[2], p.rgb[0] as f64, p.rgb[1] as f64, p.rgb[2] as f64]
}

/// The summary of the points `idx` of `points`.
pub fn detection(points: &[Point], idx: &[usize], calibs: &[SensorCalib], cfg: &ClusterConfig) -> Detection {
    let n = idx.len().max(1) as f64;
    let (mut c, mut min, mut max) = ([0.0; 3], [f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    let mut seen = vec![0usize; calibs.len()];
    for &i in idx {
        let p = &points[i];
        for k in 0..3 {
            c[k] += p.p[k] / n;
            min[k] = min[k].min(p.p[k]);
            max[k] = max[k].max(p.p[k]);
        }
        for (s, cnt) in seen.iter_mut().enumerate() {
            if p.sensors & (1 << s.min(7)) != 0 {
                *cnt += 1;
            }
        }
    }
    // move the position behind the visible surface, away from the sensors that saw it
    let (mut ox, mut oy) = (0.0, 0.0);
    let total: usize = seen.iter().sum();
    for (s, &cnt) in seen.iter().enumerate() {
        if cnt == 0 {
            continue;
        }
        let e = calibs[s].sensor_from_world.eye();
        let (dx, dy) = (c[0] - e[0], c[1] - e[1]);
        let d = (dx * dx + dy * dy).sqrt().max(1e-9);
        let w = cnt as f64 / total as f64;
        ox += w * dx / d;
        oy += w * dy / d;
    }
    let (x, y) = (c[0] + cfg.surface_offset * ox, c[1] + cfg.surface_offset * oy);
    let feats: Vec<[f64; 6]> = idx.iter().map(|&i| features(&points[i], c[0], c[1])).collect();
    let rows: Vec<&[f64]> = feats.iter().map(|f| &f[..]).collect();
    let mut descriptor = if rows.len() >= 2 { covariance_direct(&rows) } else { SymMat::identity(6) };
    descriptor.regularise();
    for k in 0..6 {
        // a floor under the variances: a flat or one-coloured cluster stays positive definite
        let v = descriptor.get(k, k);
        descriptor.set(k, k, v + 1e-4);
    }
    let boxes = calibs.iter().map(|cal| image_box(cal, min, max)).collect();
    Detection { x, y, z: c[2], top: max[2], min, max, boxes, descriptor, n: idx.len() }
}

/// The image box of a world box in one sensor (clipped to the image), `None` when a
/// corner is behind the sensor or nothing is left after clipping.
pub fn image_box(cal: &SensorCalib, min: [f64; 3], max: [f64; 3]) -> Option<[f64; 4]> {
    let (mut u0, mut v0, mut u1, mut v1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for k in 0..8 {
        let p = [
            if k & 1 == 0 { min[0] } else { max[0] },
            if k & 2 == 0 { min[1] } else { max[1] },
            if k & 4 == 0 { min[2] } else { max[2] },
        ];
        let (u, v, _) = cal.project(p)?;
        u0 = u0.min(u);
        v0 = v0.min(v);
        u1 = u1.max(u);
        v1 = v1.max(v);
    }
    let (w, h) = (cal.intrinsics.width as f64, cal.intrinsics.height as f64);
    let (u0, v0, u1, v1) = (u0.max(0.0), v0.max(0.0), u1.min(w), v1.min(h));
    (u1 > u0 && v1 > v0).then_some([u0, v0, u1 - u0, v1 - v0])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_separated_blobs_are_two_clusters_and_noise_is_dropped() {
        let mut pts = Vec::new();
        for (cx, cy) in [(1.0, 1.0), (2.0, 1.2)] {
            for i in 0..6 {
                for j in 0..6 {
                    for k in 0..10 {
                        let p = [cx + 0.05 * i as f64, cy + 0.05 * j as f64, 0.2 + 0.08 * k as f64];
                        pts.push(Point { p, rgb: [0.5; 3], sensors: 1 });
                    }
                }
            }
        }
        pts.push(Point { p: [4.0, 4.0, 0.5], rgb: [0.5; 3], sensors: 1 });
        let c = euclidean_clusters(&pts, 0.1, 5);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].len(), 360);
        assert_eq!(c[1].len(), 360);
        assert!(c[0].iter().all(|&i| pts[i].p[0] < 1.5));
    }
}
