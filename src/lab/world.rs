//! The lab-school world: a room (floor, four walls, ceiling) with textured furniture, and
//! children of toddler height walking smooth paths (Catmull-Rom splines through seeded
//! waypoints, walked at a constant speed) with pauses and turns. Two of them always wear
//! the same clothes and their paths cross at right angles near the room's centre, the
//! second 0.7 s behind the first and walking along the room's diagonal, so a corner
//! sensor sees one pass in front of the other (the case colour alone cannot tell apart). Everything follows from `WorldSettings`: the same
//! seed gives the same world, frame by frame.
//!
//! A child's body is seven primitives (two legs, torso, two arms as capsules, the head as
//! a sphere) posed per frame from its position, heading and gait phase; materials are
//! procedural functions of the surface point (tiles, stripes, posters, wood grain), so
//! the renderer needs no texture images.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{add, mul, sub, V3};
use crate::error::{Error, Result};

/// What a world is made from; written to `world.json` with the room's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldSettings {
    pub seed: u64,
    /// Number of children (at least 2: the same-clothes pair).
    pub people: usize,
    pub frames: usize,
    pub fps: f64,
    /// Room size `[x, y, z]` in metres (width, depth, height).
    pub room: [f64; 3],
}

impl Default for WorldSettings {
    fn default() -> Self {
        WorldSettings { seed: 1, people: 4, frames: 600, fps: 30.0, room: [6.0, 5.0, 2.8] }
    }
}

/// Most children a world holds (the free floor of a small room).
pub const MAX_PEOPLE: usize = 12;

impl WorldSettings {
    /// Refuses settings the world cannot be built from, naming the value.
    pub fn check(&self) -> Result<()> {
        if self.people < 2 || self.people > MAX_PEOPLE {
            return Err(Error::input(format!(
                "--people {}: the lab school holds 2 to {MAX_PEOPLE} children (2 always wear the same clothes)",
                self.people
            )));
        }
        if self.frames == 0 {
            return Err(Error::input("--frames 0: a recording needs at least one frame"));
        }
        if !(self.fps > 0.0 && self.fps <= 240.0) {
            return Err(Error::input(format!("--fps {}: must be in (0, 240]", self.fps)));
        }
        let [w, d, h] = self.room;
        if !((4.0..=20.0).contains(&w) && (4.0..=20.0).contains(&d) && (2.4..=5.0).contains(&h)) {
            return Err(Error::input(format!("room {w}x{d}x{h} m: width and depth must be 4-20 m, height 2.4-5 m")));
        }
        Ok(())
    }
}

/// A surface's look: the albedo (linear RGB in 0..1) at a world point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Material {
    Plain([f64; 3]),
    /// Square floor tiles of side `size` in two colours with darker grout.
    Tiles {
        size: f64,
        a: [f64; 3],
        b: [f64; 3],
    },
    /// A wall: a dado (`dado` below `dado_height`), vertical stripes above.
    Wall {
        base: [f64; 3],
        stripe: [f64; 3],
        dado: [f64; 3],
        dado_height: f64,
        period: f64,
    },
    /// A checker of cell `size` (toy boxes, posters).
    Checker {
        size: f64,
        a: [f64; 3],
        b: [f64; 3],
    },
    /// Stripes along world axis `axis` with period `period` (wood grain, book spines).
    Stripes {
        axis: usize,
        period: f64,
        a: [f64; 3],
        b: [f64; 3],
    },
}

impl Material {
    pub fn albedo(&self, p: V3) -> [f64; 3] {
        match self {
            Material::Plain(c) => *c,
            Material::Tiles { size, a, b } => {
                let (fx, fy) = (p[0] / size, p[1] / size);
                let (gx, gy) = (fx - fx.floor(), fy - fy.floor());
                if gx < 0.03 || gy < 0.03 {
                    return mul(*a, 0.55);
                }
                if (fx.floor() as i64 + fy.floor() as i64).rem_euclid(2) == 0 {
                    *a
                } else {
                    *b
                }
            }
            Material::Wall { base, stripe, dado, dado_height, period } => {
                if p[2] < *dado_height {
                    return if p[2] > dado_height - 0.05 { mul(*dado, 0.6) } else { *dado };
                }
                let s = p[0] + p[1];
                let f = s / period - (s / period).floor();
                if f < 0.3 {
                    *stripe
                } else {
                    *base
                }
            }
            Material::Checker { size, a, b } => {
                let k = (p[0] / size).floor() as i64 + (p[1] / size).floor() as i64 + (p[2] / size).floor() as i64;
                if k.rem_euclid(2) == 0 {
                    *a
                } else {
                    *b
                }
            }
            Material::Stripes { axis, period, a, b } => {
                let s = p[*axis] / period;
                if s - s.floor() < 0.5 {
                    *a
                } else {
                    *b
                }
            }
        }
    }
}

/// An axis-aligned box of furniture.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Block {
    pub name: String,
    pub min: V3,
    pub max: V3,
    pub material: Material,
}

/// A child's clothes (albedos).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Clothes {
    pub shirt: [f64; 3],
    /// Horizontal stripes of this colour on the shirt, if any.
    pub stripes: Option<[f64; 3]>,
    pub trousers: [f64; 3],
    pub hair: [f64; 3],
    pub skin: [f64; 3],
}

/// One child: standing height, clothes, walking speed and path.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Child {
    /// 1-based; also the child's object id in rendered id buffers (0 is the room).
    pub id: u16,
    pub height: f64,
    pub clothes: Clothes,
    /// Walking speed, m/s.
    pub speed: f64,
    /// The spline's waypoints on the floor.
    pub waypoints: Vec<[f64; 2]>,
    #[serde(skip)]
    states: Vec<ChildState>,
}

/// Where a child is at one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChildState {
    pub x: f64,
    pub y: f64,
    /// Facing direction, radians from the x axis.
    pub heading: f64,
    /// Gait phase (radians) and amplitude (0 standing .. 1 walking).
    pub phase: f64,
    pub gait: f64,
}

/// The part of a child's body a primitive is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Head,
    Torso,
    Arm,
    Leg,
}

/// A body primitive: a capsule (segment `a`-`b`, radius `r`) or, with `a == b`, a sphere.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prim {
    pub a: V3,
    pub b: V3,
    pub r: f64,
    pub part: Part,
}

/// A child posed at one frame.
#[derive(Clone, Debug)]
pub struct Body {
    pub id: u16,
    pub prims: Vec<Prim>,
    /// Unit facing direction on the floor.
    pub forward: V3,
    pub height: f64,
}

impl Body {
    /// The body's centroid: the primitives' centres weighted by their volumes.
    pub fn centroid(&self) -> V3 {
        let (mut c, mut wsum) = ([0.0; 3], 0.0);
        for p in &self.prims {
            let len = super::norm(sub(p.b, p.a));
            let vol = std::f64::consts::PI * p.r * p.r * (len + 4.0 / 3.0 * p.r);
            c = add(c, mul(mul(add(p.a, p.b), 0.5), vol));
            wsum += vol;
        }
        mul(c, 1.0 / wsum)
    }
}

/// The whole world: room, furniture, children and their paths over all frames.
#[derive(Clone, Debug)]
pub struct World {
    pub settings: WorldSettings,
    pub floor: Material,
    pub ceiling: Material,
    /// Walls at `x = 0`, `x = W`, `y = 0`, `y = D`.
    pub walls: [Material; 4],
    pub blocks: Vec<Block>,
    pub children: Vec<Child>,
    /// The two children in the same clothes whose paths cross (ids).
    pub pair: (u16, u16),
}

/// A walkable floor region test: inside the room's margin, outside furniture (inflated).
fn free(p: [f64; 2], room: [f64; 3], blocks: &[Block]) -> bool {
    let m = 0.45;
    if p[0] < m || p[1] < m || p[0] > room[0] - m || p[1] > room[1] - m {
        return false;
    }
    let pad = 0.35;
    !blocks
        .iter()
        .any(|b| p[0] > b.min[0] - pad && p[0] < b.max[0] + pad && p[1] > b.min[1] - pad && p[1] < b.max[1] + pad)
}

fn segment_free(a: [f64; 2], b: [f64; 2], room: [f64; 3], blocks: &[Block]) -> bool {
    (0..=20).all(|i| {
        let s = i as f64 / 20.0;
        free([a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s], room, blocks)
    })
}

const PALETTE: [[f64; 3]; 10] = [
    [0.80, 0.12, 0.10], // red
    [0.10, 0.35, 0.80], // blue
    [0.95, 0.80, 0.15], // yellow
    [0.15, 0.60, 0.25], // green
    [0.95, 0.50, 0.10], // orange
    [0.55, 0.20, 0.65], // purple
    [0.90, 0.45, 0.65], // pink
    [0.20, 0.70, 0.75], // teal
    [0.85, 0.85, 0.82], // white
    [0.35, 0.35, 0.38], // grey
];
const TROUSERS: [[f64; 3]; 5] =
    [[0.15, 0.20, 0.45], [0.30, 0.22, 0.15], [0.25, 0.25, 0.28], [0.55, 0.45, 0.30], [0.12, 0.30, 0.20]];
const HAIR: [[f64; 3]; 4] = [[0.18, 0.12, 0.08], [0.45, 0.30, 0.15], [0.75, 0.60, 0.35], [0.10, 0.08, 0.07]];
const SKIN: [[f64; 3]; 4] = [[0.92, 0.75, 0.62], [0.80, 0.60, 0.45], [0.60, 0.42, 0.30], [0.40, 0.27, 0.18]];

fn pick<T: Copy>(rng: &mut ChaCha8Rng, xs: &[T]) -> T {
    xs[rng.gen_range(0..xs.len())]
}

fn furniture(rng: &mut ChaCha8Rng, room: [f64; 3]) -> Vec<Block> {
    let [w, d, _] = room;
    let mut j = |s: f64| rng.gen_range(-s..s);
    let mut v = Vec::new();
    // a children's table with four legs, in the room's north-west quarter
    let (tx, ty) = (0.25 * w + j(0.2), 0.75 * d + j(0.15));
    let (hw, hd, th) = (0.6, 0.35, 0.55);
    let wood = Material::Stripes { axis: 0, period: 0.035, a: [0.70, 0.50, 0.30], b: [0.62, 0.43, 0.25] };
    v.push(Block {
        name: "table top".into(),
        min: [tx - hw, ty - hd, th - 0.04],
        max: [tx + hw, ty + hd, th],
        material: wood,
    });
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let (lx, ly) = (tx + sx * (hw - 0.06), ty + sy * (hd - 0.06));
        v.push(Block {
            name: "table leg".into(),
            min: [lx - 0.025, ly - 0.025, 0.0],
            max: [lx + 0.025, ly + 0.025, th - 0.04],
            material: Material::Plain([0.55, 0.38, 0.22]),
        });
    }
    // shelves of books against the east wall, a low shelf against the south wall
    let sy = 0.35 * d + j(0.3);
    v.push(Block {
        name: "bookshelf".into(),
        min: [w - 0.35, sy - 0.8, 0.0],
        max: [w, sy + 0.8, 1.2],
        material: Material::Stripes { axis: 1, period: 0.07, a: [0.70, 0.20, 0.15], b: [0.20, 0.45, 0.70] },
    });
    let sx = 0.55 * w + j(0.4);
    v.push(Block {
        name: "low shelf".into(),
        min: [sx - 0.7, 0.0, 0.0],
        max: [sx + 0.7, 0.4, 0.6],
        material: Material::Stripes { axis: 0, period: 0.18, a: [0.85, 0.80, 0.70], b: [0.30, 0.55, 0.35] },
    });
    // toy boxes along the walls
    let toys = [
        ([0.45 + j(0.1), 0.45 + j(0.1)], 0.40, [0.90, 0.30, 0.20], [0.95, 0.85, 0.30]),
        ([w - 0.5 + j(0.1), d - 0.5 + j(0.1)], 0.35, [0.20, 0.50, 0.85], [0.95, 0.95, 0.95]),
        ([0.4 + j(0.05), 0.45 * d + j(0.3)], 0.30, [0.25, 0.70, 0.30], [0.90, 0.60, 0.15]),
    ];
    for (c, s, a, b) in toys {
        let h = s * 0.5;
        v.push(Block {
            name: "toy box".into(),
            min: [c[0] - h, c[1] - h, 0.0],
            max: [c[0] + h, c[1] + h, s],
            material: Material::Checker { size: s / 3.0, a, b },
        });
    }
    // a blackboard on the west wall (dark: the depth sensor sees no depth there) and
    // posters on the north and south walls
    let by = 0.7 * d + j(0.2);
    v.push(Block {
        name: "blackboard".into(),
        min: [0.0, by - 0.6, 0.8],
        max: [0.015, by + 0.6, 1.6],
        material: Material::Plain([0.03, 0.04, 0.035]),
    });
    let px = 0.7 * w + j(0.3);
    v.push(Block {
        name: "poster".into(),
        min: [px - 0.35, d - 0.01, 1.1],
        max: [px + 0.35, d, 1.9],
        material: Material::Checker { size: 0.1, a: [0.95, 0.90, 0.20], b: [0.20, 0.30, 0.80] },
    });
    let px = 0.3 * w + j(0.3);
    v.push(Block {
        name: "poster".into(),
        min: [px - 0.3, 0.0, 1.2],
        max: [px + 0.3, 0.01, 1.8],
        material: Material::Stripes { axis: 2, period: 0.08, a: [0.90, 0.40, 0.60], b: [0.95, 0.95, 0.90] },
    });
    v
}

/// Waypoints on the floor starting with `start` (then `forced`), random free ones after,
/// until the path is at least `length` metres long.
fn waypoints(
    rng: &mut ChaCha8Rng,
    room: [f64; 3],
    blocks: &[Block],
    start: [f64; 2],
    forced: &[[f64; 2]],
    length: f64,
) -> Vec<[f64; 2]> {
    let mut w = vec![start];
    w.extend_from_slice(forced);
    let mut total: f64 = w.windows(2).map(|s| dist2(s[0], s[1])).sum();
    while total < length {
        let last = *w.last().unwrap();
        let mut next = None;
        for _ in 0..200 {
            let p = [rng.gen_range(0.0..room[0]), rng.gen_range(0.0..room[1])];
            let l = dist2(last, p);
            if (0.8..3.5).contains(&l) && free(p, room, blocks) && segment_free(last, p, room, blocks) {
                next = Some(p);
                break;
            }
        }
        // a cornered child turns back
        let p = next.unwrap_or(w[w.len().saturating_sub(2)]);
        total += dist2(last, p).max(0.1);
        w.push(p);
    }
    w
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// A path sampled densely: points, cumulative arc length, and the arc length of each
/// waypoint (node).
struct Polyline {
    pts: Vec<[f64; 2]>,
    s: Vec<f64>,
    nodes: Vec<f64>,
}

const SAMPLES_PER_SEGMENT: usize = 40;

fn catmull_rom(w: &[[f64; 2]]) -> Polyline {
    let n = w.len();
    let at = |i: isize| -> [f64; 2] {
        if i < 0 {
            // reflect the first point so the curve starts towards the second
            [2.0 * w[0][0] - w[1][0], 2.0 * w[0][1] - w[1][1]]
        } else if i as usize >= n {
            [2.0 * w[n - 1][0] - w[n - 2][0], 2.0 * w[n - 1][1] - w[n - 2][1]]
        } else {
            w[i as usize]
        }
    };
    let mut pts = vec![w[0]];
    let mut s = vec![0.0];
    let mut nodes = vec![0.0];
    for i in 0..n - 1 {
        let (p0, p1, p2, p3) = (at(i as isize - 1), at(i as isize), at(i as isize + 1), at(i as isize + 2));
        for k in 1..=SAMPLES_PER_SEGMENT {
            let t = k as f64 / SAMPLES_PER_SEGMENT as f64;
            let (t2, t3) = (t * t, t * t * t);
            let c = |a: f64, b: f64, c: f64, d: f64| {
                0.5 * (2.0 * b
                    + (-a + c) * t
                    + (2.0 * a - 5.0 * b + 4.0 * c - d) * t2
                    + (-a + 3.0 * b - 3.0 * c + d) * t3)
            };
            let p = [c(p0[0], p1[0], p2[0], p3[0]), c(p0[1], p1[1], p2[1], p3[1])];
            let last = *pts.last().unwrap();
            s.push(s.last().unwrap() + dist2(last, p));
            pts.push(p);
        }
        nodes.push(*s.last().unwrap());
    }
    Polyline { pts, s, nodes }
}

impl Polyline {
    /// Point and tangent direction (radians) at arc length `s`.
    fn at(&self, s: f64) -> ([f64; 2], Option<f64>) {
        let s = s.clamp(0.0, *self.s.last().unwrap());
        let i = match self.s.partition_point(|&x| x <= s) {
            0 => 0,
            k => (k - 1).min(self.pts.len() - 2),
        };
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        let l = self.s[i + 1] - self.s[i];
        let f = if l > 1e-12 { (s - self.s[i]) / l } else { 0.0 };
        let p = [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f];
        let dir = (l > 1e-9).then(|| (b[1] - a[1]).atan2(b[0] - a[0]));
        (p, dir)
    }
}

/// Walks a path frame by frame: constant speed, pauses at waypoints (`pauses[k]` seconds
/// at node `k`), the gait easing in and out.
fn walk(poly: &Polyline, pauses: &[f64], speed: f64, frames: usize, fps: f64, height: f64) -> Vec<ChildState> {
    let dt = 1.0 / fps;
    let stride = 0.9 * height; // metres per gait cycle
    let mut out = Vec::with_capacity(frames);
    let (mut s, mut wait, mut node) = (0.0, pauses[0], 1usize);
    let (mut phase, mut gait) = (0.0f64, 0.0f64);
    let (_, d0) = poly.at(0.0);
    let mut heading = d0.unwrap_or(0.0);
    let end = *poly.s.last().unwrap();
    for _ in 0..frames {
        let (p, dir) = poly.at(s);
        if let Some(d) = dir {
            heading = d;
        }
        out.push(ChildState { x: p[0], y: p[1], heading, phase, gait });
        let moving = wait <= 0.0 && s < end;
        if moving {
            let ds = speed * dt;
            let mut ns = s + ds;
            if node < poly.nodes.len() && ns >= poly.nodes[node] {
                ns = poly.nodes[node];
                wait = pauses.get(node).copied().unwrap_or(0.0);
                node += 1;
            }
            phase += 2.0 * std::f64::consts::PI * (ns - s) / stride;
            s = ns;
        } else {
            wait -= dt;
        }
        let target = if moving { 1.0 } else { 0.0 };
        gait += (target - gait).clamp(-4.0 * dt, 4.0 * dt);
    }
    out
}

impl World {
    /// Builds the world of `settings` (checked first).
    pub fn new(settings: &WorldSettings) -> Result<World> {
        settings.check()?;
        let room = settings.room;
        let mut rng = ChaCha8Rng::seed_from_u64(settings.seed);
        let blocks = furniture(&mut rng, room);
        let duration = settings.frames as f64 / settings.fps;
        let mut children = Vec::new();
        let mut pauses_of = Vec::new();

        // the same-clothes pair: two paths crossing at right angles (plus a seeded
        // rotation) near the centre, the second child 0.7 s behind the first
        let shared = Clothes {
            shirt: pick(&mut rng, &PALETTE),
            stripes: Some([0.95, 0.95, 0.92]),
            trousers: pick(&mut rng, &TROUSERS),
            hair: pick(&mut rng, &HAIR),
            skin: pick(&mut rng, &SKIN),
        };
        let base_height = rng.gen_range(1.0..1.1);
        let pair_speed = 0.7;
        let lead = 1.8; // metres from the start to the crossing (0.6 m on to the next waypoint)
        let mut crossing = None;
        for _ in 0..400 {
            let c = [room[0] / 2.0 + rng.gen_range(-0.4..0.4), room[1] / 2.0 + rng.gen_range(-0.3..0.3)];
            // the second child walks along the room's diagonal (near the line of sight
            // of the corner sensors), the first across it
            let flip = |b: bool| if b { std::f64::consts::PI } else { 0.0 };
            let a = room[1].atan2(room[0]) + rng.gen_range(-0.15..0.15) + flip(rng.gen_bool(0.5));
            let s = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let dirs = [[-s * a.sin(), s * a.cos()], [a.cos(), a.sin()]];
            let ends: Vec<([f64; 2], [f64; 2])> = dirs
                .iter()
                .map(|d| ([c[0] - d[0] * lead, c[1] - d[1] * lead], [c[0] + d[0] * 0.6, c[1] + d[1] * 0.6]))
                .collect();
            if ends.iter().all(|(s, e)| segment_free(*s, *e, room, &blocks)) {
                crossing = Some((c, ends));
                break;
            }
        }
        let (c, ends) = crossing.ok_or_else(|| Error::input("lab world: no free floor for the crossing pair"))?;
        for (k, (start, end)) in ends.into_iter().enumerate() {
            let height = base_height + rng.gen_range(-0.03..0.03);
            // the path is long enough for the whole recording even without pauses
            let w = waypoints(&mut rng, room, &blocks, start, &[c, end], pair_speed * duration + 2.0);
            let mut pauses: Vec<f64> =
                (0..w.len()).map(|i| if i >= 3 && rng.gen_bool(0.5) { rng.gen_range(0.5..2.5) } else { 0.0 }).collect();
            pauses[0] = if k == 0 { 0.0 } else { 0.7 };
            children.push(Child {
                id: k as u16 + 1,
                height,
                clothes: shared.clone(),
                speed: pair_speed,
                waypoints: w,
                states: Vec::new(),
            });
            pauses_of.push(pauses);
        }
        for k in 2..settings.people {
            let height = rng.gen_range(0.9..1.2);
            let speed = rng.gen_range(0.5..0.9);
            let mut start = [room[0] / 2.0, room[1] / 2.0];
            for _ in 0..400 {
                let p = [rng.gen_range(0.0..room[0]), rng.gen_range(0.0..room[1])];
                let far = children.iter().all(|ch: &Child| dist2(ch.waypoints[0], p) > 0.7);
                if free(p, room, &blocks) && far {
                    start = p;
                    break;
                }
            }
            let w = waypoints(&mut rng, room, &blocks, start, &[], speed * duration + 2.0);
            let pauses: Vec<f64> =
                (0..w.len()).map(|_| if rng.gen_bool(0.5) { rng.gen_range(0.5..3.0) } else { 0.0 }).collect();
            let clothes = Clothes {
                shirt: pick(&mut rng, &PALETTE),
                stripes: if rng.gen_bool(0.3) { Some(pick(&mut rng, &PALETTE)) } else { None },
                trousers: pick(&mut rng, &TROUSERS),
                hair: pick(&mut rng, &HAIR),
                skin: pick(&mut rng, &SKIN),
            };
            children.push(Child { id: k as u16 + 1, height, clothes, speed, waypoints: w, states: Vec::new() });
            pauses_of.push(pauses);
        }
        for (ch, pauses) in children.iter_mut().zip(&pauses_of) {
            let poly = catmull_rom(&ch.waypoints);
            ch.states = walk(&poly, pauses, ch.speed, settings.frames, settings.fps, ch.height);
        }
        let walls = [
            Material::Wall {
                base: [0.85, 0.82, 0.70],
                stripe: [0.78, 0.74, 0.60],
                dado: [0.45, 0.60, 0.50],
                dado_height: 0.9,
                period: 0.3,
            },
            Material::Wall {
                base: [0.80, 0.84, 0.88],
                stripe: [0.70, 0.76, 0.84],
                dado: [0.55, 0.45, 0.60],
                dado_height: 0.9,
                period: 0.25,
            },
            Material::Wall {
                base: [0.88, 0.80, 0.78],
                stripe: [0.82, 0.70, 0.66],
                dado: [0.40, 0.50, 0.65],
                dado_height: 0.9,
                period: 0.35,
            },
            Material::Wall {
                base: [0.82, 0.86, 0.76],
                stripe: [0.74, 0.80, 0.66],
                dado: [0.60, 0.50, 0.40],
                dado_height: 0.9,
                period: 0.28,
            },
        ];
        Ok(World {
            settings: settings.clone(),
            floor: Material::Tiles { size: 0.4, a: [0.78, 0.72, 0.62], b: [0.62, 0.55, 0.46] },
            ceiling: Material::Plain([0.92, 0.92, 0.90]),
            walls,
            blocks,
            children,
            pair: (1, 2),
        })
    }

    /// A child's state at frame `frame` (0-based).
    pub fn state(&self, id: u16, frame: usize) -> Option<ChildState> {
        self.children.get((id as usize).checked_sub(1)?)?.states.get(frame).copied()
    }

    /// Every child posed at frame `frame` (0-based; past the end, the last frame).
    pub fn bodies(&self, frame: usize) -> Vec<Body> {
        self.children
            .iter()
            .map(|ch| {
                let st = ch.states[frame.min(ch.states.len() - 1)];
                pose(ch, st)
            })
            .collect()
    }

    /// The child with object id `id`.
    pub fn child(&self, id: u16) -> Option<&Child> {
        self.children.get((id as usize).checked_sub(1)?)
    }
}

/// The seven primitives of `ch` in state `st`.
fn pose(ch: &Child, st: ChildState) -> Body {
    let h = ch.height;
    let f = [st.heading.cos(), st.heading.sin(), 0.0];
    let l = [-f[1], f[0], 0.0];
    let base = [st.x, st.y, 0.0];
    let at = |fw: f64, lat: f64, z: f64| add(add(add(base, mul(f, fw)), mul(l, lat)), [0.0, 0.0, z]);
    let swing = 0.45 * st.gait * st.phase.sin();
    let mut prims = Vec::with_capacity(7);
    // legs: hip to ankle, swinging fore and aft in opposition
    let (r_leg, hip) = (0.055 * h, 0.47 * h);
    let leg_len = hip - r_leg;
    for (side, sgn) in [(1.0, 1.0), (-1.0, -1.0)] {
        let a = at(0.0, side * 0.06 * h, hip);
        let ang = sgn * swing;
        let b = add(a, add(mul(f, ang.sin() * leg_len), [0.0, 0.0, -ang.cos() * leg_len]));
        prims.push(Prim { a, b, r: r_leg, part: Part::Leg });
    }
    // torso
    let r_t = 0.12 * h;
    prims.push(Prim {
        a: at(0.0, 0.0, hip + 0.02 * h),
        b: at(0.0, 0.0, 0.74 * h - 0.5 * r_t),
        r: r_t,
        part: Part::Torso,
    });
    // arms: shoulder to hand, swinging against the legs
    let (r_arm, sh) = (0.035 * h, 0.72 * h);
    let arm_len = 0.3 * h;
    for (side, sgn) in [(1.0, -1.0), (-1.0, 1.0)] {
        let a = at(0.0, side * (r_t + r_arm + 0.005), sh);
        let ang = sgn * swing * 0.8;
        let b =
            add(a, add(mul(f, ang.sin() * arm_len), add(mul(l, side * 0.04 * h), [0.0, 0.0, -ang.cos() * arm_len])));
        prims.push(Prim { a, b, r: r_arm, part: Part::Arm });
    }
    // head (a toddler's is large)
    let r_h = 0.105 * h;
    let c = at(0.0, 0.0, h - r_h);
    prims.push(Prim { a: c, b: c, r: r_h, part: Part::Head });
    Body { id: ch.id, prims, forward: f, height: h }
}

/// Albedo of a body's surface point `p` on primitive `prim`.
pub fn body_albedo(clothes: &Clothes, body: &Body, prim: &Prim, p: V3) -> [f64; 3] {
    match prim.part {
        Part::Head => {
            let d = sub(p, prim.a);
            let back = super::dot(d, body.forward) < -0.35 * prim.r;
            if d[2] > 0.15 * prim.r || (back && d[2] > -0.6 * prim.r) {
                clothes.hair
            } else {
                clothes.skin
            }
        }
        Part::Torso => match clothes.stripes {
            Some(s) if ((p[2] / 0.05).floor() as i64).rem_euclid(2) == 0 => s,
            _ => clothes.shirt,
        },
        Part::Arm => {
            // the hand: the last fifth of the arm towards `b`
            let ab = sub(prim.b, prim.a);
            let t = super::dot(sub(p, prim.a), ab) / super::dot(ab, ab).max(1e-12);
            if t > 0.85 {
                clothes.skin
            } else {
                clothes.shirt
            }
        }
        Part::Leg => {
            if p[2] < 0.07 * body.height {
                [0.22, 0.20, 0.20] // shoes
            } else {
                clothes.trousers
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_world_and_children_stay_in_the_room() {
        let s = WorldSettings { frames: 300, ..Default::default() };
        let a = World::new(&s).unwrap();
        let b = World::new(&s).unwrap();
        let c = World::new(&WorldSettings { seed: 2, ..s.clone() }).unwrap();
        for f in [0, 100, 299] {
            assert_eq!(a.state(3, f), b.state(3, f));
        }
        assert_ne!(a.state(3, 100), c.state(3, 100));
        assert_eq!(a.child(1).unwrap().clothes, a.child(2).unwrap().clothes);
        for id in 1..=4u16 {
            let mut moved = 0.0;
            for f in 0..300 {
                let st = a.state(id, f).unwrap();
                assert!(st.x > 0.2 && st.y > 0.2 && st.x < 5.8 && st.y < 4.8, "child {id} at {st:?}");
                if f > 0 {
                    let p = a.state(id, f - 1).unwrap();
                    let d = ((st.x - p.x).powi(2) + (st.y - p.y).powi(2)).sqrt();
                    assert!(d < 0.04, "child {id} jumped {d} m at frame {f}");
                    moved += d;
                }
            }
            assert!(moved > 3.0, "child {id} walked only {moved} m");
        }
        let body = &a.bodies(50)[0];
        let c = body.centroid();
        assert!(c[2] > 0.3 * body.height && c[2] < 0.7 * body.height, "{c:?}");
        assert!(World::new(&WorldSettings { people: 1, ..s.clone() }).is_err());
        assert!(World::new(&WorldSettings { frames: 0, ..s }).is_err());
    }
}
