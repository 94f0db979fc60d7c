//! A small deterministic ray caster for the lab world, from any pinhole camera
//! (`rgbd::Intrinsics` + `rgbd::Extrinsics`): RGB8 (Lambert + ambient), metric depth
//! (sensor `z`, the value a depth camera reports) and the object id of every pixel (0 the
//! room and furniture, a child's id otherwise) for ground truth.
//!
//! The room and its furniture do not move, so a `Renderer` casts them once per camera
//! (the background); a frame copies the background and casts only the children's
//! primitives, each over the pixels of its exact projected bounds (a capsule lies inside
//! the bounds of its two end spheres), rows in parallel. A pixel's ray is
//! `eye + t R^T [(u - cx)/fx, (v - cy)/fy, 1]`, so `t` is the sensor depth itself. Every
//! pixel is computed by one thread, in one fixed order (nearer hits win, ties to the
//! earlier primitive), so the output is the same bytes for any number of threads.

use rayon::prelude::*;

use super::world::{body_albedo, Body, Material, Prim, World};
use super::{add, dot, mul, sub, V3};
use crate::rgbd::{Extrinsics, Intrinsics};

/// One rendered view. Pixel `(u, v)` is at index `v * width + u`.
#[derive(Clone, Debug, PartialEq)]
pub struct Render {
    pub width: usize,
    pub height: usize,
    /// RGB8, row-major.
    pub rgb: Vec<u8>,
    /// Sensor depth `z` in metres of the surface each pixel sees.
    pub depth: Vec<f32>,
    /// Object id: 0 room and furniture, `k` child `k`.
    pub id: Vec<u16>,
    /// Albedo luminance of the surface, 0..255 (the depth sensor loses dark surfaces).
    pub albedo: Vec<u8>,
}

impl Render {
    /// A black view of `width` x `height` (every pixel the room, at depth 0).
    pub fn new(width: usize, height: usize) -> Render {
        let n = width * height;
        Render { width, height, rgb: vec![0; 3 * n], depth: vec![0.0; n], id: vec![0; n], albedo: vec![0; n] }
    }
}

/// The first surface one ray meets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter = sensor depth, metres.
    pub z: f64,
    /// World point.
    pub point: V3,
    pub normal: V3,
    pub id: u16,
    pub albedo: [f64; 3],
}

/// How much of a child one view shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Coverage {
    /// Pixels the child would cover with nothing in front of it (inside the image).
    pub unoccluded: usize,
    /// Pixels where it is the nearest surface.
    pub visible: usize,
    /// Of the rest: `(id, pixels)` of what hides it (0: furniture), by id.
    pub hidden_by: Vec<(u16, usize)>,
}

impl Coverage {
    /// Visible share of the unoccluded silhouette (0 when out of view).
    pub fn fraction(&self) -> f64 {
        if self.unoccluded == 0 {
            0.0
        } else {
            self.visible as f64 / self.unoccluded as f64
        }
    }
}

/// Renders one camera's views of a world.
pub struct Renderer {
    pub intrinsics: Intrinsics,
    pub extrinsics: Extrinsics,
    eye: V3,
    background: Render,
}

/// Nearest accepted hit distance (metres in front of the sensor).
const NEAR: f64 = 0.05;
const AMBIENT: f64 = 0.45;
const DIFFUSE: f64 = 0.6;

fn light() -> V3 {
    let l = [0.35, 0.25, 0.9];
    let n = super::norm(l);
    mul(l, 1.0 / n)
}

fn shade(albedo: [f64; 3], n: V3, l: V3) -> [u8; 3] {
    let k = AMBIENT + DIFFUSE * dot(n, l).max(0.0);
    let c = |a: f64| (a * k * 255.0).round().clamp(0.0, 255.0) as u8;
    [c(albedo[0]), c(albedo[1]), c(albedo[2])]
}

fn luminance(a: [f64; 3]) -> u8 {
    ((0.299 * a[0] + 0.587 * a[1] + 0.114 * a[2]) * 255.0).round().clamp(0.0, 255.0) as u8
}

/// The ray's `t` where it meets primitive `p` (sphere when `a == b`), if in front.
#[inline]
fn hit_prim(o: V3, d: V3, dd: f64, p: &Prim) -> Option<f64> {
    let oa = sub(o, p.a);
    if p.a == p.b {
        let b = dot(d, oa);
        let c = dot(oa, oa) - p.r * p.r;
        let h = b * b - dd * c;
        if h < 0.0 {
            return None;
        }
        let t = (-b - h.sqrt()) / dd;
        return (t > NEAR).then_some(t);
    }
    let ba = sub(p.b, p.a);
    let baba = dot(ba, ba);
    let bard = dot(ba, d);
    let baoa = dot(ba, oa);
    let rdoa = dot(d, oa);
    let oaoa = dot(oa, oa);
    let a = baba * dd - bard * bard;
    let b = baba * rdoa - baoa * bard;
    let c = baba * oaoa - baoa * baoa - p.r * p.r * baba;
    let h = b * b - a * c;
    if h < 0.0 {
        return None;
    }
    let y = if a > 1e-12 {
        let t = (-b - h.sqrt()) / a;
        let y = baoa + t * bard;
        if y > 0.0 && y < baba {
            return (t > NEAR).then_some(t);
        }
        y
    } else if bard > 0.0 {
        -1.0 // along the axis, towards `b`: end `a` comes first
    } else {
        baba + 1.0
    };
    // the end caps
    let oc = if y <= 0.0 { oa } else { sub(o, p.b) };
    let b = dot(d, oc);
    let c = dot(oc, oc) - p.r * p.r;
    let h = b * b - dd * c;
    if h < 0.0 {
        return None;
    }
    let t = (-b - h.sqrt()) / dd;
    (t > NEAR).then_some(t)
}

fn prim_normal(p: &Prim, x: V3) -> V3 {
    let ba = sub(p.b, p.a);
    let baba = dot(ba, ba);
    let h = if baba > 0.0 { (dot(sub(x, p.a), ba) / baba).clamp(0.0, 1.0) } else { 0.0 };
    let n = sub(x, add(p.a, mul(ba, h)));
    mul(n, 1.0 / super::norm(n).max(1e-12))
}

/// Where the ray `o + t d` first meets the room (walls, floor, ceiling) or furniture.
fn hit_static(world: &World, o: V3, d: V3) -> Hit {
    let room = world.settings.room;
    // leaving the room box
    let (mut t, mut axis) = (f64::INFINITY, 0);
    for i in 0..3 {
        let ti = if d[i] > 0.0 {
            (room[i] - o[i]) / d[i]
        } else if d[i] < 0.0 {
            -o[i] / d[i]
        } else {
            f64::INFINITY
        };
        if ti < t {
            (t, axis) = (ti, i);
        }
    }
    let positive = d[axis] > 0.0;
    let mut normal = [0.0; 3];
    normal[axis] = if positive { -1.0 } else { 1.0 };
    let mut mat: &Material = match (axis, positive) {
        (2, false) => &world.floor,
        (2, true) => &world.ceiling,
        (0, false) => &world.walls[0],
        (0, true) => &world.walls[1],
        (1, false) => &world.walls[2],
        _ => &world.walls[3],
    };
    for b in &world.blocks {
        let (mut near, mut far, mut nax) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        let mut miss = false;
        for i in 0..3 {
            if d[i] == 0.0 {
                if o[i] < b.min[i] || o[i] > b.max[i] {
                    miss = true;
                    break;
                }
                continue;
            }
            let (t1, t2) = ((b.min[i] - o[i]) / d[i], (b.max[i] - o[i]) / d[i]);
            let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
            if lo > near {
                (near, nax) = (lo, i);
            }
            far = far.min(hi);
        }
        if !miss && near <= far && near > NEAR && near < t {
            t = near;
            normal = [0.0; 3];
            normal[nax] = if d[nax] > 0.0 { -1.0 } else { 1.0 };
            mat = &b.material;
        }
    }
    let point = add(o, mul(d, t));
    Hit { z: t, point, normal, id: 0, albedo: mat.albedo(point) }
}

/// Projected extent `[lo, hi]` of a sphere on one image axis, as tangents (`x/z`), from
/// its sensor coordinates along that axis and `z`; `None` when it is not bounded (the
/// sphere reaches behind the camera's side planes).
fn span(x: f64, z: f64, r: f64) -> Option<(f64, f64)> {
    let dist = (x * x + z * z).sqrt();
    if dist <= r * 1.0001 {
        return None;
    }
    let theta = x.atan2(z);
    let alpha = (r / dist).asin();
    let (lo, hi) = (theta - alpha, theta + alpha);
    let lim = std::f64::consts::FRAC_PI_2 - 1e-3;
    (lo > -lim && hi < lim).then(|| (lo.tan(), hi.tan()))
}

/// A primitive's pixel bounds `[u0, u1] x [v0, v1]` (inclusive), `None` if off screen.
fn bounds(k: &Intrinsics, e: &Extrinsics, p: &Prim) -> Option<[usize; 4]> {
    let (w, h) = (k.width as f64, k.height as f64);
    let mut r = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
    for c in [p.a, p.b] {
        let s = e.to_sensor(c);
        if s[2] + p.r < NEAR {
            continue; // this end is behind the camera
        }
        match (span(s[0], s[2], p.r), span(s[1], s[2], p.r)) {
            (Some((x0, x1)), Some((y0, y1))) => {
                r[0] = r[0].min(k.fx * x0 + k.cx);
                r[1] = r[1].max(k.fx * x1 + k.cx);
                r[2] = r[2].min(k.fy * y0 + k.cy);
                r[3] = r[3].max(k.fy * y1 + k.cy);
            }
            _ => r = [0.0, w - 1.0, 0.0, h - 1.0],
        }
    }
    if !(r[0] <= r[1] && r[2] <= r[3]) || r[1] < -1.0 || r[3] < -1.0 || r[0] > w || r[2] > h {
        return None;
    }
    let lo = |x: f64, n: f64| (x - 1.0).floor().clamp(0.0, n - 1.0) as usize;
    let hi = |x: f64, n: f64| (x + 1.0).ceil().clamp(0.0, n - 1.0) as usize;
    Some([lo(r[0], w), hi(r[1], w), lo(r[2], h), hi(r[3], h)])
}

struct Job<'a> {
    body: &'a Body,
    prim: &'a Prim,
    rect: [usize; 4],
}

impl Renderer {
    /// A renderer for one camera: casts the room and furniture now (the background).
    pub fn new(world: &World, intrinsics: Intrinsics, extrinsics: Extrinsics) -> Renderer {
        let mut r = Renderer { intrinsics, extrinsics, eye: extrinsics.eye(), background: Render::new(0, 0) };
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        let mut bg = Render::new(w, h);
        let l = light();
        bg.rgb
            .par_chunks_mut(3 * w)
            .zip(bg.depth.par_chunks_mut(w))
            .zip(bg.albedo.par_chunks_mut(w))
            .enumerate()
            .for_each(|(v, ((rgb, dep), alb))| {
                for u in 0..w {
                    let hit = hit_static(world, r.eye, r.ray(u as f64, v as f64));
                    rgb[3 * u..3 * u + 3].copy_from_slice(&shade(hit.albedo, hit.normal, l));
                    dep[u] = hit.z as f32;
                    alb[u] = luminance(hit.albedo);
                }
            });
        r.background = bg;
        r
    }

    /// The world direction of pixel `(u, v)`'s ray, scaled to unit sensor depth.
    #[inline]
    pub fn ray(&self, u: f64, v: f64) -> V3 {
        let k = &self.intrinsics;
        let e = &self.extrinsics.r;
        let (a, b) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
        add(add(mul(e[0], a), mul(e[1], b)), e[2])
    }

    /// The camera's centre in the world.
    pub fn eye(&self) -> V3 {
        self.eye
    }

    fn jobs<'a>(&self, bodies: &'a [Body]) -> Vec<Job<'a>> {
        let mut jobs = Vec::new();
        for body in bodies {
            for prim in &body.prims {
                if let Some(rect) = bounds(&self.intrinsics, &self.extrinsics, prim) {
                    jobs.push(Job { body, prim, rect });
                }
            }
        }
        jobs
    }

    /// Renders the world with `bodies` (the children at one frame) into `out`.
    pub fn render(&self, world: &World, bodies: &[Body], out: &mut Render) {
        let bg = &self.background;
        if out.width != bg.width || out.height != bg.height {
            *out = Render::new(bg.width, bg.height);
        }
        out.rgb.copy_from_slice(&bg.rgb);
        out.depth.copy_from_slice(&bg.depth);
        out.id.fill(0);
        out.albedo.copy_from_slice(&bg.albedo);
        let jobs = self.jobs(bodies);
        let w = bg.width;
        let l = light();
        out.rgb
            .par_chunks_mut(3 * w)
            .zip(out.depth.par_chunks_mut(w))
            .zip(out.id.par_chunks_mut(w))
            .zip(out.albedo.par_chunks_mut(w))
            .enumerate()
            .with_min_len(4)
            .for_each(|(v, (((rgb, dep), ids), alb))| {
                for job in jobs.iter().filter(|j| j.rect[2] <= v && v <= j.rect[3]) {
                    for u in job.rect[0]..=job.rect[1] {
                        let d = self.ray(u as f64, v as f64);
                        let Some(t) = hit_prim(self.eye, d, dot(d, d), job.prim) else { continue };
                        if (t as f32) < dep[u] {
                            let p = add(self.eye, mul(d, t));
                            let a = body_albedo(clothes(world, job.body), job.body, job.prim, p);
                            rgb[3 * u..3 * u + 3].copy_from_slice(&shade(a, prim_normal(job.prim, p), l));
                            dep[u] = t as f32;
                            ids[u] = job.body.id;
                            alb[u] = luminance(a);
                        }
                    }
                }
            });
    }

    /// A new render of the world with `bodies`.
    pub fn render_new(&self, world: &World, bodies: &[Body]) -> Render {
        let mut out = Render::new(self.background.width, self.background.height);
        self.render(world, bodies, &mut out);
        out
    }

    /// One ray, cast on its own against everything (the reference `render` must agree
    /// with, and the world point a pixel's depth should back-project to).
    pub fn cast(&self, world: &World, bodies: &[Body], u: usize, v: usize) -> Hit {
        let d = self.ray(u as f64, v as f64);
        let mut hit = hit_static(world, self.eye, d);
        let mut z32 = hit.z as f32;
        for body in bodies {
            for prim in &body.prims {
                if let Some(t) = hit_prim(self.eye, d, dot(d, d), prim) {
                    if (t as f32) < z32 {
                        z32 = t as f32;
                        let p = add(self.eye, mul(d, t));
                        let a = body_albedo(clothes(world, body), body, prim, p);
                        hit = Hit { z: t, point: p, normal: prim_normal(prim, p), id: body.id, albedo: a };
                    }
                }
            }
        }
        hit
    }

    /// How much of `body` the render `out` (of the same frame) shows.
    pub fn coverage(&self, body: &Body, out: &Render) -> Coverage {
        let jobs = self.jobs(std::slice::from_ref(body));
        let mut cov = Coverage::default();
        if jobs.is_empty() {
            return cov;
        }
        let u0 = jobs.iter().map(|j| j.rect[0]).min().unwrap();
        let u1 = jobs.iter().map(|j| j.rect[1]).max().unwrap();
        let v0 = jobs.iter().map(|j| j.rect[2]).min().unwrap();
        let v1 = jobs.iter().map(|j| j.rect[3]).max().unwrap();
        let mut hidden = std::collections::BTreeMap::<u16, usize>::new();
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d = self.ray(u as f64, v as f64);
                let dd = dot(d, d);
                let inside = jobs.iter().any(|j| {
                    j.rect[0] <= u
                        && u <= j.rect[1]
                        && j.rect[2] <= v
                        && v <= j.rect[3]
                        && hit_prim(self.eye, d, dd, j.prim).is_some()
                });
                if inside {
                    cov.unoccluded += 1;
                    let id = out.id[v * out.width + u];
                    if id == body.id {
                        cov.visible += 1;
                    } else {
                        *hidden.entry(id).or_default() += 1;
                    }
                }
            }
        }
        cov.hidden_by = hidden.into_iter().collect();
        cov
    }
}

fn clothes<'a>(world: &'a World, body: &Body) -> &'a super::world::Clothes {
    world.child(body.id).map_or(&world.children[0].clothes, |c| &c.clothes)
}

/// Pixel bounds `(u0, v0, u1, v1)` (inclusive, 0-based) and pixel count of object `id`
/// in a render, `None` when no pixel shows it.
pub fn extent(out: &Render, id: u16) -> Option<([usize; 4], usize)> {
    let (mut r, mut n) = ([usize::MAX, usize::MAX, 0, 0], 0);
    for (v, row) in out.id.chunks(out.width).enumerate() {
        for (u, &x) in row.iter().enumerate() {
            if x == id {
                r = [r[0].min(u), r[1].min(v), r[2].max(u), r[3].max(v)];
                n += 1;
            }
        }
    }
    (n > 0).then_some((r, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_and_sphere_hits_match_the_geometry() {
        let o = [0.0, 0.0, 0.0];
        let sphere = Prim { a: [0.0, 0.0, 3.0], b: [0.0, 0.0, 3.0], r: 0.5, part: super::super::world::Part::Head };
        let t = hit_prim(o, [0.0, 0.0, 1.0], 1.0, &sphere).unwrap();
        assert!((t - 2.5).abs() < 1e-12);
        // rays passing 3 |d x z| / |d| from the centre: 0.445 m (inside the 0.5 m radius),
        // 0.588 m (outside)
        assert!(hit_prim(o, [0.15, 0.0, 1.0], 1.0225, &sphere).is_some());
        assert!(hit_prim(o, [0.2, 0.0, 1.0], 1.04, &sphere).is_none());
        // a vertical capsule 2 m ahead: the body, and a cap seen from below its end
        let cap = Prim { a: [0.0, -0.5, 2.0], b: [0.0, 0.5, 2.0], r: 0.2, part: super::super::world::Part::Leg };
        let t = hit_prim(o, [0.0, 0.0, 1.0], 1.0, &cap).unwrap();
        assert!((t - 1.8).abs() < 1e-12, "{t}");
        let d = [0.0, 0.3, 1.0];
        let t = hit_prim(o, d, dot(d, d), &cap).unwrap();
        let p = mul(d, t);
        let to_end = super::super::norm(sub(p, cap.b));
        assert!((to_end - 0.2).abs() < 1e-9, "cap hit {p:?} is {to_end} from the end");
        assert!(hit_prim(o, [0.0, 0.5, 1.0], 1.25, &cap).is_none());
    }

    #[test]
    fn bounds_contain_every_hit_pixel() {
        let k = Intrinsics { width: 80, height: 60, fx: 60.0, fy: 60.0, cx: 39.5, cy: 29.5 };
        let e = Extrinsics::look_at([0.0, 0.0, 0.0], [0.3, 0.2, 2.0], [0.0, -1.0, 0.0]).unwrap();
        let prim = Prim { a: [0.3, -0.2, 1.5], b: [0.6, 0.5, 2.0], r: 0.1, part: super::super::world::Part::Arm };
        let rect = bounds(&k, &e, &prim).unwrap();
        let eye = e.eye();
        let mut n = 0;
        for v in 0..60 {
            for u in 0..80 {
                let (a, b) = ((u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy);
                let d = add(add(mul(e.r[0], a), mul(e.r[1], b)), e.r[2]);
                if hit_prim(eye, d, dot(d, d), &prim).is_some() {
                    n += 1;
                    assert!(rect[0] <= u && u <= rect[1] && rect[2] <= v && v <= rect[3], "({u},{v}) outside {rect:?}");
                }
            }
        }
        assert!(n > 20, "{n}");
    }
}
