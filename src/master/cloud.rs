//! Foreground pixels to one world point cloud: back-projection through each sensor's
//! calibration, the colour of each point, a crop to the room (floor points dropped),
//! and a voxel grid that merges the sensors' clouds into one point per occupied voxel.

use std::collections::HashMap;

use crate::rgbd::SensorCalib;

/// A voxel's sums: position, colour, count, sensors.
type VoxelSum = ([f64; 3], [f32; 3], u32, u8);

/// One world point: position (metres), colour (0..1) and which sensors saw it (bit k =
/// sensor k).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub p: [f64; 3],
    pub rgb: [f32; 3],
    pub sensors: u8,
}

/// Settings of the cloud.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CloudConfig {
    /// Voxel side, metres.
    pub voxel: f64,
    /// Points at or below this height are floor (metres).
    pub min_z: f64,
    /// Points above this height are dropped (metres; the children are under 1.3 m).
    pub max_z: f64,
    /// Points closer than this to a wall (or outside the room) are dropped (metres): a
    /// wall beyond a sensor's range flickers between a hole and a reading.
    pub wall_margin: f64,
}

impl Default for CloudConfig {
    fn default() -> Self {
        CloudConfig { voxel: 0.05, min_z: 0.15, max_z: 1.8, wall_margin: 0.1 }
    }
}

/// Back-projects the foreground of one sensor. `mask` and `depth` are on the grid of
/// every `stride`-th pixel (`gw` columns); `rgb` is the full colour frame (`width` wide,
/// RGB8) or empty for grey points. `room` is the floor's `[x, y]` extent.
#[allow(clippy::too_many_arguments)]
pub fn back_project(
    mask: &[u8],
    depth: &[f32],
    gw: usize,
    stride: usize,
    rgb: &[u8],
    width: usize,
    calib: &SensorCalib,
    sensor: usize,
    room: [f64; 2],
    cfg: &CloudConfig,
    out: &mut Vec<Point>,
) {
    let bit = 1u8 << (sensor.min(7));
    let m = cfg.wall_margin;
    for (i, (&f, &z)) in mask.iter().zip(depth).enumerate() {
        if f == 0 {
            continue;
        }
        let (u, v) = ((i % gw) * stride, (i / gw) * stride);
        let p = calib.back_project(u as f64, v as f64, z as f64);
        if !(p[2] > cfg.min_z && p[2] <= cfg.max_z) || p[0] < m || p[1] < m || p[0] > room[0] - m || p[1] > room[1] - m
        {
            continue;
        }
        let c = if rgb.len() >= 3 * (v * width + u + 1) {
            let k = 3 * (v * width + u);
            [rgb[k] as f32 / 255.0, rgb[k + 1] as f32 / 255.0, rgb[k + 2] as f32 / 255.0]
        } else {
            [0.5; 3]
        };
        out.push(Point { p, rgb: c, sensors: bit });
    }
}

/// One point per occupied voxel (the mean position and colour of its points, the union
/// of their sensors), in voxel-key order (so the result does not depend on hashing).
pub fn voxel_downsample(points: &[Point], voxel: f64) -> Vec<Point> {
    let mut acc: HashMap<[i32; 3], VoxelSum> = HashMap::with_capacity(points.len() / 2);
    for pt in points {
        let key =
            [(pt.p[0] / voxel).floor() as i32, (pt.p[1] / voxel).floor() as i32, (pt.p[2] / voxel).floor() as i32];
        let e = acc.entry(key).or_insert(([0.0; 3], [0.0; 3], 0, 0));
        for k in 0..3 {
            e.0[k] += pt.p[k];
            e.1[k] += pt.rgb[k];
        }
        e.2 += 1;
        e.3 |= pt.sensors;
    }
    let mut v: Vec<([i32; 3], VoxelSum)> = acc.into_iter().collect();
    v.sort_unstable_by_key(|e| e.0);
    v.into_iter()
        .map(|(_, (p, c, n, s))| {
            let (nf, nc) = (n as f64, n as f32);
            Point { p: [p[0] / nf, p[1] / nf, p[2] / nf], rgb: [c[0] / nc, c[1] / nc, c[2] / nc], sensors: s }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voxels_merge_points_and_sensors_in_key_order() {
        let pt = |x: f64, s: u8| Point { p: [x, 0.01, 0.5], rgb: [1.0, 0.0, 0.0], sensors: s };
        let v = voxel_downsample(&[pt(0.31, 1), pt(0.02, 1), pt(0.04, 2)], 0.05);
        assert_eq!(v.len(), 2);
        assert!((v[0].p[0] - 0.03).abs() < 1e-12);
        assert_eq!(v[0].sensors, 3);
        assert_eq!(v[1].sensors, 1);
    }
}
