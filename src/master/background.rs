//! Per-pixel depth background model of one sensor and its foreground masks.
//!
//! The model is a temporal median and spread (1.4826 x the median absolute deviation)
//! of each pixel's valid readings over a learning window, not the original work's RPCA
//! (low-rank + sparse): the median ignores children who pass a pixel for less than half
//! the window, it costs one sort per pixel, and it can be kept up to date one frame at a
//! time, while RPCA is a batch decomposition of the whole window (an SVD per iteration).
//! Children are always in front of the background, so the model learns a high quantile
//! (`quantile`: 0.5 is the median; the default 0.7 keeps a child who stands still for a
//! third of the window out of it), and a pixel that reads farther than its background
//! for `reveal_frames` frames in a row takes the new reading (a child who stood still
//! while it was learnt leaves no ghost).
//!
//! A pixel is foreground when its reading is valid and closer than the background by
//! more than `max(k * spread, noise floor)`, the floor growing with `z^2` as the Kinect
//! v1's axial noise and disparity steps do; holes are never foreground; a pixel whose
//! background is a hole is a candidate when it reads a depth in range (the caller drops
//! floor points after back-projection). A minimum-support filter (`min_support` of the
//! 8 neighbours) removes speckle.

use crate::rgbd::SensorCalib;

/// Settings of the background model and the foreground test.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct BackgroundConfig {
    /// Quantile of a pixel's valid readings taken as its background (0.5 = median).
    pub quantile: f64,
    /// Foreground when closer than the background by more than `k` spreads...
    pub k: f64,
    /// ...and by more than `floor_a + 3 sigma(z) + z^2 / floor_fb` metres (Kinect v1:
    /// sigma = 0.0012 + 0.0019 (z - 0.4)^2, disparity steps z^2 / (8 f b) = z^2 / 315).
    pub floor_a: f64,
    pub floor_fb: f64,
    /// A pixel with fewer valid readings than this fraction of the window is a hole.
    pub min_valid: f64,
    /// Neighbours (of 8) a foreground pixel needs to be kept.
    pub min_support: u8,
    /// Frames in a row a pixel must read farther than its background to replace it.
    pub reveal_frames: u16,
}

impl Default for BackgroundConfig {
    fn default() -> Self {
        BackgroundConfig {
            quantile: 0.7,
            k: 4.0,
            floor_a: 0.03,
            floor_fb: 315.0,
            min_valid: 0.5,
            min_support: 3,
            reveal_frames: 15,
        }
    }
}

impl BackgroundConfig {
    /// The noise floor at depth `z` metres.
    pub fn noise_floor(&self, z: f32) -> f32 {
        let z = z as f64;
        let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
        (self.floor_a + 3.0 * sigma + z * z / self.floor_fb) as f32
    }
}

/// The learnt background of one sensor on a (possibly strided) pixel grid.
#[derive(Clone, Debug)]
pub struct Background {
    pub width: usize,
    pub height: usize,
    /// Background depth in metres; 0 where the background is a hole.
    pub depth: Vec<f32>,
    /// Robust spread in metres.
    pub spread: Vec<f32>,
    /// Foreground threshold per pixel (metres closer than the background).
    threshold: Vec<f32>,
    farther: Vec<u16>,
    config: BackgroundConfig,
}

/// Depth in metres (0 = hole or out of range) of a raw frame, sampled every `stride`
/// pixels: the grid the background and the foreground use.
pub fn depth_grid(raw: &[u16], width: usize, height: usize, stride: usize, calib: &SensorCalib) -> Vec<f32> {
    let (gw, gh) = (width.div_ceil(stride), height.div_ceil(stride));
    let mut out = Vec::with_capacity(gw * gh);
    for gy in 0..gh {
        let row = &raw[gy * stride * width..];
        for gx in 0..gw {
            out.push(calib.metres(row[gx * stride]).map_or(0.0, |z| z as f32));
        }
    }
    out
}

impl Background {
    /// Learns the background from `frames` (depth grids of `width x height`, metres, 0 =
    /// hole).
    pub fn learn(frames: &[Vec<f32>], width: usize, height: usize, config: &BackgroundConfig) -> Background {
        let n = width * height;
        let (mut depth, mut spread) = (vec![0f32; n], vec![0f32; n]);
        let mut buf = Vec::with_capacity(frames.len());
        for i in 0..n {
            buf.clear();
            buf.extend(frames.iter().map(|f| f[i]).filter(|&z| z > 0.0));
            if buf.is_empty() || (buf.len() as f64) < config.min_valid * frames.len() as f64 {
                continue;
            }
            buf.sort_by(f32::total_cmp);
            let q = ((buf.len() - 1) as f64 * config.quantile).round() as usize;
            let b = buf[q];
            for v in buf.iter_mut() {
                *v = (*v - b).abs();
            }
            buf.sort_by(f32::total_cmp);
            depth[i] = b;
            spread[i] = 1.4826 * buf[buf.len() / 2];
        }
        let mut bg = Background {
            width,
            height,
            threshold: vec![0.0; n],
            farther: vec![0; n],
            depth,
            spread,
            config: config.clone(),
        };
        for i in 0..n {
            bg.update_threshold(i);
        }
        bg
    }

    fn update_threshold(&mut self, i: usize) {
        let b = self.depth[i];
        self.threshold[i] =
            if b > 0.0 { (self.config.k as f32 * self.spread[i]).max(self.config.noise_floor(b)) } else { 0.0 };
    }

    /// Foreground mask of one depth grid (1 = foreground), after the speckle filter; also
    /// lets revealed background replace the model (see the module header).
    pub fn foreground(&mut self, z: &[f32]) -> Vec<u8> {
        let n = self.width * self.height;
        assert_eq!(z.len(), n, "depth grid of the wrong size");
        let mut raw = vec![0u8; n];
        for i in 0..n {
            let (zi, b) = (z[i], self.depth[i]);
            if zi <= 0.0 {
                continue;
            }
            if b <= 0.0 || b - zi > self.threshold[i] {
                raw[i] = 1;
            } else if zi - b > self.threshold[i] {
                self.farther[i] += 1;
                if self.farther[i] >= self.config.reveal_frames {
                    self.depth[i] = zi;
                    self.spread[i] = 0.0;
                    self.farther[i] = 0;
                    self.update_threshold(i);
                }
                continue;
            }
            self.farther[i] = 0;
        }
        support_filter(&raw, self.width, self.height, self.config.min_support)
    }
}

/// Keeps the set pixels of `mask` with at least `min` set 8-neighbours.
pub fn support_filter(mask: &[u8], w: usize, h: usize, min: u8) -> Vec<u8> {
    let mut out = vec![0u8; mask.len()];
    if min == 0 {
        out.copy_from_slice(mask);
        return out;
    }
    for y in 0..h {
        for x in 0..w {
            if mask[y * w + x] == 0 {
                continue;
            }
            let mut c = 0u8;
            for yy in y.saturating_sub(1)..(y + 2).min(h) {
                for xx in x.saturating_sub(1)..(x + 2).min(w) {
                    c += mask[yy * w + xx];
                }
            }
            if c > min {
                out[y * w + x] = 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_passer_during_learning_stays_out_of_the_model_and_shows_as_foreground() {
        let (w, h) = (8, 6);
        let wall = 3.0f32;
        // a blob passes pixel columns 2..5 in 4 of 20 learning frames
        let frames: Vec<Vec<f32>> = (0..20)
            .map(|f| {
                (0..w * h)
                    .map(|i| if (2..5).contains(&(i % w)) && f < 4 { 2.0 } else { wall + 0.002 * ((i + f) % 3) as f32 })
                    .collect()
            })
            .collect();
        let mut bg = Background::learn(&frames, w, h, &BackgroundConfig::default());
        assert!(bg.depth.iter().all(|&d| (d - wall).abs() < 0.01), "{:?}", bg.depth);
        // a child 0.8 m in front of the wall over a 3x3 square, a hole, a noisy reading
        let mut z = vec![wall; w * h];
        for y in 1..4 {
            for x in 2..5 {
                z[y * w + x] = 2.2;
            }
        }
        z[5 * w] = 0.0;
        z[5 * w + 7] = wall - 0.05;
        let m = bg.foreground(&z);
        assert_eq!(m.iter().map(|&v| v as usize).sum::<usize>(), 9);
        assert_eq!(m[2 * w + 3], 1);
        assert_eq!(m[5 * w], 0, "a hole is never foreground");
    }

    #[test]
    fn revealed_background_replaces_a_ghost() {
        let (w, h) = (4, 4);
        let frames = vec![vec![2.0f32; w * h]; 10];
        let mut bg = Background::learn(&frames, w, h, &BackgroundConfig { reveal_frames: 3, ..Default::default() });
        for _ in 0..3 {
            let _ = bg.foreground(&vec![3.0; w * h]);
        }
        assert!(bg.depth.iter().all(|&d| d == 3.0));
        assert!(bg.foreground(&vec![2.0; w * h]).iter().all(|&v| v == 1));
    }

    #[test]
    fn the_support_filter_drops_isolated_pixels() {
        let mut m = vec![0u8; 25];
        m[0] = 1;
        for y in 2..5 {
            for x in 2..5 {
                m[y * 5 + x] = 1;
            }
        }
        let f = support_filter(&m, 5, 5, 3);
        assert_eq!(f[0], 0);
        assert_eq!(f[3 * 5 + 3], 1);
    }
}
