//! [`Plan`]: everything one GPU submission needs, built and checked on the CPU from a
//! frame's batches: the distinct regions (overlapping ones merged into their bounding
//! box), the union feature set's sums, the typed records of `layout.rs`, the bordered RGB
//! input and the buffer sizes. Every input is validated here into a clear [`Error`], so
//! the kernels only see requests they compute exactly. The engine uploads a plan; the
//! CPU twins (`twin.rs`) compute from the same plan.

use super::layout::{out_stride, BatchRec, InfoHeader, RegionRec, Term, WindowRec, NO_FEATURE, WG_1D};
use crate::engine::WindowBatch;
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::gpu::layout::MAX_FEATURES;
use crate::image::Frame;

/// Largest window (pixels) whose centred sums provably fit in 63 bits (see `mod.rs`).
pub const MAX_WINDOW_PIXELS: i64 = 554_000;
/// Largest workgroup count of one dispatch dimension.
pub const WG_LIMIT: u32 = 65535;

/// One submission's inputs and sizes (see the module header).
#[derive(Clone, Debug)]
pub struct Plan {
    /// union features
    pub d: usize,
    /// sums per integral corner, `d + d(d+1)/2`
    pub s: usize,
    /// the regions the sums are built over (frame coordinates)
    pub regions: Vec<IRect>,
    pub info: InfoHeader,
    /// the `s` sums, `info.terms` on the device
    pub terms: Vec<Term>,
    pub region_recs: Vec<RegionRec>,
    pub batch_recs: Vec<BatchRec>,
    pub window_recs: Vec<WindowRec>,
    /// every region with a one-pixel border (clamped to the frame), RGB packed in a u32
    pub rgb: Vec<u32>,
    pub nreg: u32,
    pub nwin: u32,
    pub max_w: u32,
    pub max_h: u32,
    /// words of the feature images (i32), the integral tensors (i64) and the output (f32)
    pub feat_words: u64,
    pub integ_words: u64,
    pub out_words: u64,
    /// per batch: (d_sub, output base, window count)
    pub outs: Vec<(usize, usize, usize)>,
}

impl Plan {
    /// Plans `batches` of `frame` over the union `set`; `cap` bounds any one buffer
    /// (bytes), `device` names the adapter in errors.
    pub fn new(frame: &Frame, set: FeatureSet, batches: &[WindowBatch], cap: u64, device: &str) -> Result<Plan> {
        if set.has_depth() {
            let depth: Vec<&str> = set.features().iter().filter(|f| f.is_depth()).map(|f| f.name()).collect();
            return Err(Error::input(format!(
                "GPU engine: depth features {} are not computed on the GPU yet (use --backend cpu)",
                depth.join(",")
            )));
        }
        let feats = set.features();
        let d = feats.len();
        if d == 0 {
            return Err(Error::input("GPU engine: empty feature set"));
        }
        if d > MAX_FEATURES {
            return Err(Error::input(format!("GPU engine: {d} features exceed MAX_FEATURES={MAX_FEATURES}")));
        }
        if frame.rgb.len() != frame.width as usize * frame.height as usize * 3 || frame.width == 0 || frame.height == 0
        {
            return Err(Error::input(format!(
                "GPU engine: frame {}x{} with {} bytes of RGB",
                frame.width,
                frame.height,
                frame.rgb.len()
            )));
        }
        let s = d + d * (d + 1) / 2;
        let bounds = frame.bounds();
        let mut regions: Vec<IRect> = Vec::new();
        let mut batch_region = Vec::with_capacity(batches.len());
        let mut nwin: usize = 0;
        for (bi, b) in batches.iter().enumerate() {
            if b.sub.is_empty() || !b.sub.is_subset_of(set) {
                return Err(Error::input(format!(
                    "batch {bi}: features {{{}}} are not a non-empty subset of {{{set}}}",
                    b.sub
                )));
            }
            let r = b.region;
            if r.w <= 0 || r.h <= 0 || !bounds.contains_rect(&r) {
                return Err(Error::input(format!(
                    "batch {bi}: region {},{} {}x{} is empty or not inside the {}x{} frame",
                    r.x, r.y, r.w, r.h, frame.width, frame.height
                )));
            }
            for (wi, w) in b.windows.iter().enumerate() {
                if w.w <= 0 || w.h <= 0 || !r.contains_rect(w) {
                    return Err(Error::input(format!(
                        "batch {bi}, window {wi}: {},{} {}x{} is empty or not inside the region {},{} {}x{}",
                        w.x, w.y, w.w, w.h, r.x, r.y, r.w, r.h
                    )));
                }
                let n = w.w as i64 * w.h as i64;
                if n < 2 {
                    return Err(Error::input(format!(
                        "batch {bi}, window {wi}: {}x{} has fewer than 2 pixels (no covariance)",
                        w.w, w.h
                    )));
                }
                if n > MAX_WINDOW_PIXELS {
                    return Err(Error::Gpu(format!(
                        "batch {bi}, window {wi}: {} pixels exceed the {MAX_WINDOW_PIXELS} px for which the GPU's exact sums are guaranteed; use --backend cpu",
                        n
                    )));
                }
            }
            nwin += b.windows.len();
            let ri = match regions.iter().position(|q| *q == r) {
                Some(i) => i,
                None => {
                    regions.push(r);
                    regions.len() - 1
                }
            };
            batch_region.push(ri);
        }
        // overlapping regions (many trackers near one target): one region, their
        // bounding box, where it has no more pixels than they have together; each batch
        // keeps its own region's X, Y through its offset (exact, see window_cov.wgsl)
        let mut offsets = vec![(0u32, 0u32); batches.len()];
        if regions.len() > 1 {
            let bbox = regions[1..].iter().fold(regions[0], |u, r| u.union(r));
            let px = |r: &IRect| (r.w as i64 + 1) * (r.h as i64 + 1);
            if px(&bbox) <= regions.iter().map(px).sum::<i64>() {
                for (bi, b) in batches.iter().enumerate() {
                    offsets[bi] = ((b.region.x - bbox.x) as u32, (b.region.y - bbox.y) as u32);
                    batch_region[bi] = 0;
                }
                regions = vec![bbox];
            }
        }
        if regions.len() > WG_LIMIT as usize {
            return Err(Error::Gpu(format!(
                "{} distinct regions in one call exceed the dispatch limit {WG_LIMIT}",
                regions.len()
            )));
        }
        // region records, bordered RGB input
        let mut region_recs = Vec::with_capacity(regions.len());
        let (mut in_words, mut feat_words, mut integ_words) = (0u64, 0u64, 0u64);
        let (mut max_w, mut max_h) = (0u32, 0u32);
        for r in &regions {
            let (w, h) = (r.w as u64, r.h as u64);
            region_recs.push(RegionRec {
                w: w as u32,
                h: h as u32,
                in_base: in_words as u32,
                feat_base: feat_words as u32,
                integ_base: integ_words as u32,
                pad: [0; 3],
            });
            in_words += (w + 2) * (h + 2);
            feat_words += d as u64 * w * h;
            integ_words += s as u64 * (w + 1) * (h + 1);
            max_w = max_w.max(w as u32);
            max_h = max_h.max(h as u32);
        }
        let out_words: u64 = batches.iter().map(|b| (b.windows.len() * out_stride(b.sub.len())) as u64).sum();
        for (what, bytes) in [
            ("integral tensors", integ_words * 8),
            ("feature images", feat_words * 4),
            ("frame upload", in_words * 4),
            ("covariance output", out_words * 4),
            ("window list", nwin as u64 * std::mem::size_of::<WindowRec>() as u64),
        ] {
            if bytes > cap || bytes / 4 > u32::MAX as u64 {
                return Err(Error::Gpu(format!(
                    "the {what} of this request need {:.1} MiB ({} regions, {} features, {} windows), more than the {:.1} MiB one buffer may hold on '{}'; use a smaller search region, fewer features or --backend cpu",
                    bytes as f64 / 1048576.0,
                    regions.len(),
                    d,
                    nwin,
                    cap as f64 / 1048576.0,
                    device
                )));
            }
        }
        let groups = nwin.div_ceil(WG_1D as usize) as u64;
        if groups > WG_LIMIT as u64 * WG_LIMIT as u64 {
            return Err(Error::Gpu(format!("{nwin} windows in one call exceed the dispatch limit")));
        }
        let mut rgb = Vec::with_capacity(in_words as usize);
        let (fw, fh) = (frame.width as i32, frame.height as i32);
        for r in &regions {
            for yy in -1..=r.h {
                let y = (r.y + yy).clamp(0, fh - 1) as usize;
                for xx in -1..=r.w {
                    let x = (r.x + xx).clamp(0, fw - 1) as usize;
                    let i = (y * fw as usize + x) * 3;
                    let p = &frame.rgb[i..i + 3];
                    rgb.push(p[0] as u32 | (p[1] as u32) << 8 | (p[2] as u32) << 16);
                }
            }
        }
        let mut info = InfoHeader {
            d: d as u32,
            s: s as u32,
            regions: regions.len() as u32,
            windows: nwin as u32,
            codes: [0; MAX_FEATURES],
        };
        for (k, f) in feats.iter().enumerate() {
            info.codes[k] = f.index() as u32;
        }
        // the sums: P_i of each feature, then Q_ij row by row of the upper triangle
        let mut terms = Vec::with_capacity(s);
        terms.extend((0..d).map(|i| Term { i: i as u32, j: NO_FEATURE }));
        for i in 0..d {
            terms.extend((i..d).map(|j| Term { i: i as u32, j: j as u32 }));
        }
        let mut batch_recs = Vec::with_capacity(batches.len());
        let mut window_recs = Vec::with_capacity(nwin);
        let mut outs = Vec::with_capacity(batches.len());
        let mut out_base = 0usize;
        for (bi, b) in batches.iter().enumerate() {
            let idx = b.sub.indices_in(set);
            let t = out_stride(idx.len());
            let mut rec = BatchRec {
                region: batch_region[bi] as u32,
                d_sub: idx.len() as u32,
                t_sub: t as u32,
                out_base: out_base as u32,
                ox: offsets[bi].0,
                oy: offsets[bi].1,
                ..Default::default()
            };
            for (a, &i) in idx.iter().enumerate() {
                rec.idx[a] = i as u32;
            }
            batch_recs.push(rec);
            // window positions in the region the sums are built over
            let r = regions[batch_region[bi]];
            for (li, w) in b.windows.iter().enumerate() {
                window_recs.push(WindowRec {
                    x: (w.x - r.x) as u32,
                    y: (w.y - r.y) as u32,
                    w: w.w as u32,
                    h: w.h as u32,
                    batch: bi as u32,
                    local: li as u32,
                    pad: [0; 2],
                });
            }
            outs.push((idx.len(), out_base, b.windows.len()));
            out_base += t * b.windows.len();
        }
        Ok(Plan {
            d,
            s,
            nreg: regions.len() as u32,
            regions,
            info,
            terms,
            region_recs,
            batch_recs,
            window_recs,
            rgb,
            nwin: nwin as u32,
            max_w,
            max_h,
            feat_words,
            integ_words,
            out_words,
            outs,
        })
    }

    /// The `info` buffer's bytes: the header, then the terms.
    pub fn info_bytes(&self) -> Vec<u8> {
        let mut v = bytemuck::bytes_of(&self.info).to_vec();
        v.extend_from_slice(bytemuck::cast_slice(&self.terms));
        v
    }
}
