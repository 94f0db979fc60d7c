//! Multi-target tracking on the floor plane: a constant-velocity Kalman filter per
//! person (state `[x, y, vx, vy]`, height and centroid height smoothed beside it),
//! association by the Hungarian algorithm (`pathfinding`'s Kuhn-Munkres) on a cost of
//! the Mahalanobis distance (gated at a chi-square quantile, 2 dof) plus `lambda` times
//! the covariance-descriptor distance between the track's running descriptor and the
//! cluster's; confirmed tracks are matched first, tentative ones with what is left.
//! A track is born tentative, confirmed after `birth_hits` hits in a row, coasts on its
//! prediction through misses (occlusion), and dies after `max_coast` misses in a row.

use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};
use pathfinding::prelude::{kuhn_munkres_min, Matrix};

use super::cluster::Detection;
use crate::covariance::SymMat;
use crate::distance::{distance, Metric};

/// Settings of the tracker.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TrackerConfig {
    /// Frames per second of the input.
    pub fps: f64,
    /// Acceleration noise (m/s^2): children start, stop and turn.
    pub accel_noise: f64,
    /// Measurement noise of a cluster's floor position (m).
    pub meas_noise: f64,
    /// Gate on the squared Mahalanobis distance (chi-square, 2 dof; 13.8 = 99.9 %).
    pub gate: f64,
    /// Weight of the descriptor distance in the cost.
    pub lambda: f64,
    pub metric: Metric,
    /// Blend of a matched cluster's descriptor into the track's (0..1).
    pub descriptor_alpha: f64,
    /// Hits in a row that confirm a track.
    pub birth_hits: u32,
    /// Misses in a row after which a track dies. Long enough (5 s at 30 fps) for a child
    /// who pauses where no sensor sees (below a corner sensor, beyond the far one's
    /// range) to be recovered under the same id when seen again.
    pub max_coast: u32,
    /// Confirmed tracks are reported while coasting up to this many misses.
    pub report_coast: u32,
    /// No track is born this close to a confirmed one (m).
    pub birth_clearance: f64,
    /// A coasting track may take a cluster left over within this floor distance (m),
    /// before that cluster starts a new track: identities survive long occlusions.
    pub recover_radius: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            fps: 30.0,
            accel_noise: 2.0,
            meas_noise: 0.1,
            gate: 13.8,
            lambda: 1.0,
            metric: Metric::Jbld,
            descriptor_alpha: 0.05,
            birth_hits: 3,
            max_coast: 150,
            report_coast: 15,
            birth_clearance: 0.45,
            recover_radius: 1.0,
        }
    }
}

/// One track.
#[derive(Clone, Debug)]
pub struct Track {
    pub id: u32,
    pub x: Vector4<f64>,
    pub p: Matrix4<f64>,
    pub z: f64,
    pub height: f64,
    pub descriptor: SymMat,
    pub hits: u32,
    pub misses: u32,
    pub confirmed: bool,
}

/// A track's reported state in one frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrackState {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    /// Centroid height (metres).
    pub z: f64,
    /// Top of the head (metres).
    pub height: f64,
    pub vx: f64,
    pub vy: f64,
    /// Misses in a row (0: updated this frame).
    pub misses: u32,
}

/// The multi-target tracker.
#[derive(Clone, Debug)]
pub struct Tracker {
    pub config: TrackerConfig,
    pub tracks: Vec<Track>,
    next_id: u32,
    f: Matrix4<f64>,
    q: Matrix4<f64>,
}

const SCALE: f64 = 1000.0;

impl Tracker {
    pub fn new(config: TrackerConfig) -> Tracker {
        let dt = 1.0 / config.fps;
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt;
        f[(1, 3)] = dt;
        let s2 = config.accel_noise * config.accel_noise;
        let (a, b, c) = (dt.powi(4) / 4.0 * s2, dt.powi(3) / 2.0 * s2, dt * dt * s2);
        #[rustfmt::skip]
        let q = Matrix4::new(
            a, 0.0, b, 0.0,
            0.0, a, 0.0, b,
            b, 0.0, c, 0.0,
            0.0, b, 0.0, c,
        );
        Tracker { config, tracks: Vec::new(), next_id: 1, f, q }
    }

    /// Floor positions the confirmed, recently updated tracks predict for the next frame
    /// (for splitting a cluster that holds several people).
    pub fn predictions(&self, max_misses: u32) -> Vec<[f64; 2]> {
        self.tracks
            .iter()
            .filter(|t| t.confirmed && t.misses <= max_misses)
            .map(|t| {
                let x = self.f * t.x;
                [x[0], x[1]]
            })
            .collect()
    }

    fn innovation(&self, t: &Track, d: &Detection) -> (Vector2<f64>, Matrix2<f64>) {
        let y = Vector2::new(d.x - t.x[0], d.y - t.x[1]);
        let r = self.config.meas_noise * self.config.meas_noise;
        let s = t.p.fixed_view::<2, 2>(0, 0).into_owned() + Matrix2::identity() * r;
        (y, s)
    }

    fn cost(&self, t: &Track, d: &Detection, wide: bool) -> Option<f64> {
        let (y, s) = self.innovation(t, d);
        let m2 = if wide {
            // recovery: the floor distance, scaled so the radius costs the gate
            y.norm_squared() / (self.config.recover_radius * self.config.recover_radius) * self.config.gate
        } else {
            (y.transpose() * s.try_inverse()? * y)[0]
        };
        if !(m2 <= self.config.gate) {
            return None;
        }
        let dd =
            if self.config.lambda > 0.0 { distance(self.config.metric, &d.descriptor, &t.descriptor) } else { 0.0 };
        Some(m2 + self.config.lambda * dd.min(self.config.gate))
    }

    /// Matches `rows` (track indices) to `cols` (detection indices): pairs (row, col).
    fn assign(&self, rows: &[usize], cols: &[usize], dets: &[Detection], wide: bool) -> Vec<(usize, usize)> {
        if rows.is_empty() || cols.is_empty() {
            return Vec::new();
        }
        let nc = cols.len() + rows.len();
        let leave = ((self.config.gate * (1.0 + self.config.lambda)) * SCALE) as i64;
        let never = leave * 4;
        let mut m = Matrix::new(rows.len(), nc, never);
        for (r, &ti) in rows.iter().enumerate() {
            for (c, &di) in cols.iter().enumerate() {
                if let Some(v) = self.cost(&self.tracks[ti], &dets[di], wide) {
                    m[(r, c)] = (v * SCALE).round() as i64;
                }
            }
            m[(r, cols.len() + r)] = leave;
        }
        let (_, a) = kuhn_munkres_min(&m);
        a.iter()
            .enumerate()
            .filter(|&(r, &c)| c < cols.len() && m[(r, c)] < leave)
            .map(|(r, &c)| (rows[r], cols[c]))
            .collect()
    }

    fn update(&mut self, ti: usize, d: &Detection) {
        let (y, s) = self.innovation(&self.tracks[ti], d);
        let t = &mut self.tracks[ti];
        let Some(si) = s.try_inverse() else { return };
        let ph = t.p.fixed_view::<4, 2>(0, 0).into_owned();
        let k = ph * si;
        t.x += k * y;
        let mut h = nalgebra::Matrix2x4::zeros();
        h[(0, 0)] = 1.0;
        h[(1, 1)] = 1.0;
        t.p = (Matrix4::identity() - k * h) * t.p;
        t.p = (t.p + t.p.transpose()) * 0.5;
        t.z += 0.2 * (d.z - t.z);
        t.height += 0.2 * (d.top - t.height);
        let a = self.config.descriptor_alpha;
        let mut blended = SymMat::zeros(6);
        for i in 0..6 {
            for j in i..6 {
                blended.set(i, j, (1.0 - a) * t.descriptor.get(i, j) + a * d.descriptor.get(i, j));
            }
        }
        t.descriptor = blended;
        t.hits += 1;
        t.misses = 0;
        if t.hits >= self.config.birth_hits {
            t.confirmed = true;
        }
    }

    /// One frame: predicts every track, associates the detections, updates, births and
    /// deaths; returns the confirmed tracks reported this frame, by id.
    pub fn step(&mut self, dets: &[Detection]) -> Vec<TrackState> {
        for t in &mut self.tracks {
            t.x = self.f * t.x;
            t.p = self.f * t.p * self.f.transpose() + self.q;
        }
        let confirmed: Vec<usize> = (0..self.tracks.len()).filter(|&i| self.tracks[i].confirmed).collect();
        let tentative: Vec<usize> = (0..self.tracks.len()).filter(|&i| !self.tracks[i].confirmed).collect();
        let all: Vec<usize> = (0..dets.len()).collect();
        let mut pairs = self.assign(&confirmed, &all, dets, false);
        let left = |pairs: &[(usize, usize)]| -> (Vec<usize>, Vec<usize>) {
            let mut dt = vec![false; dets.len()];
            let mut tt = vec![false; self.tracks.len()];
            for &(t, d) in pairs {
                dt[d] = true;
                tt[t] = true;
            }
            let rest = all.iter().copied().filter(|&d| !dt[d]).collect();
            let lost = confirmed.iter().copied().filter(|&t| !tt[t] && self.tracks[t].misses > 0).collect();
            (rest, lost)
        };
        let (rest, lost) = left(&pairs);
        if self.config.recover_radius > 0.0 {
            pairs.extend(self.assign(&lost, &rest, dets, true));
        }
        let (rest, _) = left(&pairs);
        pairs.extend(self.assign(&tentative, &rest, dets, false));
        let mut matched_track = vec![false; self.tracks.len()];
        let mut matched_det = vec![false; dets.len()];
        for &(t, d) in &pairs {
            self.update(t, &dets[d]);
            matched_track[t] = true;
            matched_det[d] = true;
        }
        for (t, m) in self.tracks.iter_mut().zip(&matched_track) {
            if !m {
                t.misses += 1;
                t.hits = 0;
            }
        }
        let max_coast = self.config.max_coast;
        self.tracks.retain(|t| if t.confirmed { t.misses <= max_coast } else { t.misses == 0 });
        // births: unmatched detections clear of every confirmed track
        for (d, det) in dets.iter().enumerate() {
            if matched_det[d] {
                continue;
            }
            let clear = self.tracks.iter().filter(|t| t.confirmed).all(|t| {
                let (dx, dy) = (t.x[0] - det.x, t.x[1] - det.y);
                (dx * dx + dy * dy).sqrt() >= self.config.birth_clearance
            });
            if !clear {
                continue;
            }
            let mut p = Matrix4::identity() * (self.config.meas_noise * self.config.meas_noise);
            p[(2, 2)] = 0.5;
            p[(3, 3)] = 0.5;
            self.tracks.push(Track {
                id: 0,
                x: Vector4::new(det.x, det.y, 0.0, 0.0),
                p,
                z: det.z,
                height: det.top,
                descriptor: det.descriptor,
                hits: 1,
                misses: 0,
                confirmed: self.config.birth_hits <= 1,
            });
        }
        // ids are given at confirmation, so tentative tracks that die use none
        for t in &mut self.tracks {
            if t.confirmed && t.id == 0 {
                t.id = self.next_id;
                self.next_id += 1;
            }
        }
        let mut out: Vec<TrackState> = self
            .tracks
            .iter()
            .filter(|t| t.confirmed && t.misses <= self.config.report_coast)
            .map(|t| TrackState {
                id: t.id,
                x: t.x[0],
                y: t.x[1],
                z: t.z,
                height: t.height,
                vx: t.x[2],
                vy: t.x[3],
                misses: t.misses,
            })
            .collect();
        out.sort_by_key(|s| s.id);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn det(x: f64, y: f64, colour: f64) -> Detection {
        let mut d = SymMat::identity(6);
        for k in 3..6 {
            d.set(k, k, 0.01 + colour);
        }
        Detection {
            x,
            y,
            z: 0.5,
            top: 1.0,
            min: [x - 0.1, y - 0.1, 0.0],
            max: [x + 0.1, y + 0.1, 1.0],
            boxes: vec![],
            descriptor: d,
            n: 100,
        }
    }

    #[test]
    fn two_walkers_keep_their_ids_and_a_short_occlusion_is_coasted() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut last = Vec::new();
        for f in 0..90 {
            let s = f as f64 / 30.0;
            let mut d = vec![det(1.0 + 0.7 * s, 1.0, 0.0), det(3.0, 1.0 + 0.6 * s, 0.5)];
            if (40..50).contains(&f) {
                d.pop(); // the second walker is hidden for a third of a second
            }
            last = t.step(&d);
            if f >= 2 {
                assert_eq!(last.len(), 2, "frame {f}: {last:?}");
            }
        }
        assert_eq!(last[0].id, 1);
        assert!((last[0].x - (1.0 + 0.7 * 89.0 / 30.0)).abs() < 0.05);
        assert!((last[1].y - (1.0 + 0.6 * 89.0 / 30.0)).abs() < 0.05);
        assert!((last[0].vx - 0.7).abs() < 0.1);
    }

    #[test]
    fn a_child_pausing_out_of_view_for_three_seconds_keeps_its_id() {
        let mut t = Tracker::new(TrackerConfig::default());
        let mut last = Vec::new();
        for f in 0..260 {
            // standing at (2, 2); unseen for frames 60..160 (3.3 s), then seen 10 cm away
            let d = if f < 60 {
                vec![det(2.0, 2.0, 0.0)]
            } else if f < 160 {
                vec![]
            } else {
                vec![det(2.1, 2.0, 0.0)]
            };
            last = t.step(&d);
        }
        assert_eq!(last.len(), 1, "{last:?}");
        assert_eq!(last[0].id, 1, "a new identity after the pause: {last:?}");
        assert!((last[0].x - 2.1).abs() < 0.05, "{last:?}");
    }
}
