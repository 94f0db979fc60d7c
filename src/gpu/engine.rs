//! [`GpuEngine`]: the [`CovEngine`] of the GPU. Plans a frame's batches (distinct
//! regions, union feature set, record buffers; validates every input into a clear
//! [`Error`]), uploads, records the four kernels in one submission and reads the packed
//! upper triangles back. Buffers persist across frames and only grow.

use super::context::GpuContext;
use super::feature_scale;
use crate::engine::{CovEngine, PackedCovs, RawCovs, WindowBatch};
use crate::error::{Error, Result};
use crate::features::{FeatureSet, Frame, MAX_FEATURES};
use crate::geometry::IRect;
use std::sync::Arc;
use std::time::{Duration, Instant};

const REGION_STRIDE: usize = 8;
const BATCH_STRIDE: usize = 24;
const WINDOW_STRIDE: usize = 8;
const META_TERMS: usize = 20;
/// Largest window (pixels) whose centred sums provably fit in 63 bits (see `mod.rs`).
pub const MAX_WINDOW_PIXELS: i64 = 554_000;
const WG_LIMIT: u32 = 65535;

/// Wall-clock times of one profiled call (each stage submitted and awaited alone).
#[derive(Clone, Copy, Debug, Default)]
pub struct StageTimes {
    pub upload: Duration,
    pub features: Duration,
    pub integral: Duration,
    pub windows: Duration,
    pub readback: Duration,
}

impl StageTimes {
    pub fn kernels(&self) -> Duration {
        self.features + self.integral + self.windows
    }
    pub fn total(&self) -> Duration {
        self.upload + self.kernels() + self.readback
    }
}

struct Buf {
    buf: wgpu::Buffer,
    cap: u64,
}

#[derive(Default)]
struct Buffers {
    info: Option<Buf>,
    regions: Option<Buf>,
    batches: Option<Buf>,
    windows: Option<Buf>,
    rgb: Option<Buf>,
    feats: Option<Buf>,
    integ: Option<Buf>,
    out: Option<Buf>,
    staging: Option<Buf>,
}

/// Everything one submission needs, built and checked on the CPU.
struct Plan {
    s: usize,
    regions: Vec<IRect>,
    info: Vec<u32>,
    region_recs: Vec<u32>,
    batch_recs: Vec<u32>,
    window_recs: Vec<u32>,
    rgb: Vec<u32>,
    nreg: u32,
    nwin: u32,
    max_w: u32,
    max_h: u32,
    feat_words: u64,
    integ_words: u64,
    out_words: u64,
    /// per batch: (d_sub, output base, window count)
    outs: Vec<(usize, usize, usize)>,
}

/// What to read back after the kernels.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Readback {
    Covs,
    Features,
    Integral,
}

pub struct GpuEngine {
    ctx: Arc<GpuContext>,
    bufs: Buffers,
    mem_cap: Option<u64>,
    /// Per-stage times of the last call made with [`GpuEngine::set_profiling`] on.
    pub last_times: StageTimes,
    profile: bool,
    bind_groups: Option<[wgpu::BindGroup; 4]>,
}

impl GpuEngine {
    /// An engine on the shared device (created on first use).
    pub fn new() -> Result<GpuEngine> {
        let ctx = GpuContext::shared()?;
        Ok(GpuEngine {
            ctx,
            bufs: Buffers::default(),
            mem_cap: None,
            last_times: StageTimes::default(),
            profile: false,
            bind_groups: None,
        })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Caps any single device buffer at `bytes` (below the device limit): requests that
    /// need more fail with a clear error instead of exhausting device memory.
    pub fn set_memory_cap(&mut self, bytes: Option<u64>) {
        self.mem_cap = bytes;
    }

    /// Submits and awaits each stage separately and records [`StageTimes`] (slower:
    /// for benchmarks only).
    pub fn set_profiling(&mut self, on: bool) {
        self.profile = on;
    }

    fn max_buffer(&self) -> u64 {
        let m = self.ctx.max_binding();
        self.mem_cap.map_or(m, |c| c.min(m))
    }

    fn plan(&self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Plan> {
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
        let mut region_recs = Vec::with_capacity(regions.len() * REGION_STRIDE);
        let (mut in_words, mut feat_words, mut integ_words) = (0u64, 0u64, 0u64);
        let (mut max_w, mut max_h) = (0u32, 0u32);
        for r in &regions {
            let (w, h) = (r.w as u64, r.h as u64);
            region_recs.extend_from_slice(&[
                w as u32,
                h as u32,
                in_words as u32,
                feat_words as u32,
                integ_words as u32,
                0,
                0,
                0,
            ]);
            in_words += (w + 2) * (h + 2);
            feat_words += d as u64 * w * h;
            integ_words += s as u64 * (w + 1) * (h + 1);
            max_w = max_w.max(w as u32);
            max_h = max_h.max(h as u32);
        }
        let out_words: u64 = batches.iter().map(|b| (b.windows.len() * out_stride(b.sub.len())) as u64).sum();
        let cap = self.max_buffer();
        for (what, bytes) in [
            ("integral tensors", integ_words * 8),
            ("feature images", feat_words * 4),
            ("frame upload", in_words * 4),
            ("covariance output", out_words * 4),
            ("window list", nwin as u64 * WINDOW_STRIDE as u64 * 4),
        ] {
            if bytes > cap || bytes / 4 > u32::MAX as u64 {
                return Err(Error::Gpu(format!(
                    "the {what} of this request need {:.1} MiB ({} regions, {} features, {} windows), more than the {:.1} MiB one buffer may hold on '{}'; use a smaller search region, fewer features or --backend cpu",
                    bytes as f64 / 1048576.0,
                    regions.len(),
                    d,
                    nwin,
                    cap as f64 / 1048576.0,
                    self.ctx.info.name
                )));
            }
        }
        let groups = nwin.div_ceil(64) as u64;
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
        // info: d, s, regions, windows, codes, terms
        let mut info = vec![0u32; META_TERMS + 2 * s];
        info[0] = d as u32;
        info[1] = s as u32;
        info[2] = regions.len() as u32;
        info[3] = nwin as u32;
        for (k, f) in feats.iter().enumerate() {
            info[4 + k] = f.index() as u32;
        }
        let mut k = 0;
        for i in 0..d {
            info[META_TERMS + 2 * k] = i as u32;
            info[META_TERMS + 2 * k + 1] = u32::MAX;
            k += 1;
        }
        for i in 0..d {
            for j in i..d {
                info[META_TERMS + 2 * k] = i as u32;
                info[META_TERMS + 2 * k + 1] = j as u32;
                k += 1;
            }
        }
        let mut batch_recs = Vec::with_capacity(batches.len() * BATCH_STRIDE);
        let mut window_recs = Vec::with_capacity(nwin * WINDOW_STRIDE);
        let mut outs = Vec::with_capacity(batches.len());
        let mut out_base = 0usize;
        for (bi, b) in batches.iter().enumerate() {
            let idx = b.sub.indices_in(set);
            let t = out_stride(idx.len());
            let mut rec = [0u32; BATCH_STRIDE];
            rec[0] = batch_region[bi] as u32;
            rec[1] = idx.len() as u32;
            rec[2] = t as u32;
            rec[3] = out_base as u32;
            for (a, &i) in idx.iter().enumerate() {
                rec[4 + a] = i as u32;
            }
            (rec[20], rec[21]) = offsets[bi];
            batch_recs.extend_from_slice(&rec);
            // window positions in the region the sums are built over
            let r = regions[batch_region[bi]];
            for (li, w) in b.windows.iter().enumerate() {
                window_recs.extend_from_slice(&[
                    (w.x - r.x) as u32,
                    (w.y - r.y) as u32,
                    w.w as u32,
                    w.h as u32,
                    bi as u32,
                    li as u32,
                    0,
                    0,
                ]);
            }
            outs.push((idx.len(), out_base, b.windows.len()));
            out_base += t * b.windows.len();
        }
        Ok(Plan {
            s,
            nreg: regions.len() as u32,
            regions,
            info,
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

    /// Makes `slot` hold at least `bytes`; true when it was (re)allocated.
    fn ensure(&self, slot: &mut Option<Buf>, bytes: u64, usage: wgpu::BufferUsages, label: &str) -> bool {
        let need = bytes.max(16).next_multiple_of(16);
        if slot.as_ref().is_some_and(|b| b.cap >= need) {
            return false;
        }
        // grow geometrically, within the device limit
        let cap = need.next_power_of_two().min(self.ctx.limits.max_buffer_size.max(need)).max(need);
        let cap =
            if usage.contains(wgpu::BufferUsages::STORAGE) { cap.min(self.ctx.max_binding().max(need)) } else { cap };
        let buf = self.ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: cap,
            usage,
            mapped_at_creation: false,
        });
        *slot = Some(Buf { buf, cap });
        true
    }

    /// Runs the kernels for `plan` and returns the words read back (`what`).
    fn execute(&mut self, plan: &Plan, what: Readback) -> Result<Vec<u32>> {
        if let Some(e) = self.ctx.take_async_error() {
            return Err(Error::Gpu(e));
        }
        let ctx = self.ctx.clone();
        let dev = &ctx.device;
        let oom = dev.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let res = self.record_and_run(plan, what);
        let ve = pollster::block_on(val.pop());
        let oe = pollster::block_on(oom.pop());
        if let Some(e) = oe {
            return Err(Error::Gpu(format!("out of device memory on '{}': {e}", ctx.info.name)));
        }
        if let Some(e) = ve {
            return Err(Error::Gpu(format!("validation error on '{}': {e}", ctx.info.name)));
        }
        if let Some(e) = ctx.take_async_error() {
            return Err(Error::Gpu(e));
        }
        res
    }

    fn record_and_run(&mut self, plan: &Plan, what: Readback) -> Result<Vec<u32>> {
        use wgpu::BufferUsages as U;
        let ctx = self.ctx.clone();
        let (dev, queue) = (&ctx.device, &ctx.queue);
        let mut bufs = std::mem::take(&mut self.bufs);
        let st = U::STORAGE | U::COPY_DST;
        let mut grown = false;
        grown |= self.ensure(&mut bufs.info, bytes_of(&plan.info), st, "info");
        grown |= self.ensure(&mut bufs.regions, bytes_of(&plan.region_recs), st, "regions");
        grown |= self.ensure(&mut bufs.batches, bytes_of(&plan.batch_recs), st, "batches");
        grown |= self.ensure(&mut bufs.windows, bytes_of(&plan.window_recs), st, "windows");
        grown |= self.ensure(&mut bufs.rgb, bytes_of(&plan.rgb), st, "rgb");
        grown |= self.ensure(&mut bufs.feats, plan.feat_words * 4, U::STORAGE | U::COPY_SRC, "features");
        grown |= self.ensure(&mut bufs.integ, plan.integ_words * 8, U::STORAGE | U::COPY_SRC, "integral");
        grown |= self.ensure(&mut bufs.out, plan.out_words * 4, U::STORAGE | U::COPY_SRC, "covariances");
        let read_bytes = match what {
            Readback::Covs => plan.out_words * 4,
            Readback::Features => plan.feat_words * 4,
            Readback::Integral => plan.integ_words * 8,
        };
        self.ensure(&mut bufs.staging, read_bytes, U::MAP_READ | U::COPY_DST, "staging");
        let b = |o: &Option<Buf>| o.as_ref().unwrap().buf.clone();
        let (info, regions, batches, windows, rgb, feats, integ, out, staging) = (
            b(&bufs.info),
            b(&bufs.regions),
            b(&bufs.batches),
            b(&bufs.windows),
            b(&bufs.rgb),
            b(&bufs.feats),
            b(&bufs.integ),
            b(&bufs.out),
            b(&bufs.staging),
        );
        self.bufs = bufs;
        let mut times = StageTimes::default();
        let t0 = Instant::now();
        for (buf, data) in [
            (&info, &plan.info),
            (&regions, &plan.region_recs),
            (&batches, &plan.batch_recs),
            (&windows, &plan.window_recs),
            (&rgb, &plan.rgb),
        ] {
            if !data.is_empty() {
                queue.write_buffer(buf, 0, bytemuck::cast_slice(data));
            }
        }
        let wait = |what: &str| -> Result<()> {
            dev.poll(wgpu::PollType::wait_indefinitely())
                .map(|_| ())
                .map_err(|e| Error::Gpu(format!("waiting for {what}: {e}")))
        };
        if self.profile {
            queue.submit([]);
            wait("upload")?;
            times.upload = t0.elapsed();
        }
        let bg = |pi: usize, bufs: &[&wgpu::Buffer]| -> wgpu::BindGroup {
            let layout = ctx.pipelines[pi].get_bind_group_layout(0);
            let entries: Vec<wgpu::BindGroupEntry> = bufs
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry { binding: i as u32, resource: b.as_entire_binding() })
                .collect();
            dev.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &layout, entries: &entries })
        };
        // bind groups live as long as the buffers they name
        if grown || self.bind_groups.is_none() {
            self.bind_groups = Some([
                bg(0, &[&info, &regions, &rgb, &feats]),
                bg(1, &[&info, &regions, &feats, &integ]),
                bg(2, &[&info, &regions, &integ]),
                bg(3, &[&info, &regions, &batches, &windows, &integ, &out]),
            ]);
        }
        let [bg_feat, bg_cols, bg_rows, bg_win] = self.bind_groups.clone().unwrap();
        let groups = (plan.nwin as u64).div_ceil(64);
        let (gx, gy) = if groups <= WG_LIMIT as u64 {
            (groups as u32, 1)
        } else {
            (WG_LIMIT, groups.div_ceil(WG_LIMIT as u64) as u32)
        };
        let s = plan.s as u32;
        // stages: (pipeline, bind group, workgroups)
        let stages: [(usize, &wgpu::BindGroup, (u32, u32, u32)); 4] = [
            (0, &bg_feat, (plan.max_w.div_ceil(16), plan.max_h.div_ceil(16), plan.nreg)),
            (1, &bg_cols, ((plan.max_w + 1).div_ceil(64), s, plan.nreg)),
            (2, &bg_rows, ((plan.max_h + 1).div_ceil(64), s, plan.nreg)),
            (3, &bg_win, (gx, gy, 1)),
        ];
        let last = if what == Readback::Covs && plan.nwin > 0 {
            4
        } else if what == Readback::Features {
            1
        } else {
            3
        };
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("covtrack frame") });
        for (si, (pi, group, (x, y, z))) in stages.iter().enumerate().take(last) {
            if x * y * z > 0 {
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
                pass.set_pipeline(&ctx.pipelines[*pi]);
                pass.set_bind_group(0, Some(*group), &[]);
                pass.dispatch_workgroups(*x, *y, *z);
            }
            if self.profile {
                let t = Instant::now();
                queue.submit([enc.finish()]);
                wait("kernel")?;
                let dt = t.elapsed();
                match si {
                    0 => times.features = dt,
                    1 | 2 => times.integral += dt,
                    _ => times.windows = dt,
                }
                enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            }
        }
        let t_read = Instant::now();
        if read_bytes > 0 {
            let src = match what {
                Readback::Covs => &out,
                Readback::Features => &feats,
                Readback::Integral => &integ,
            };
            enc.copy_buffer_to_buffer(src, 0, &staging, 0, read_bytes.next_multiple_of(4));
        }
        queue.submit([enc.finish()]);
        if read_bytes == 0 {
            wait("kernels")?;
            return Ok(Vec::new());
        }
        let slice = staging.slice(..read_bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        wait("readback")?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback callback never ran".into()))?
            .map_err(|e| Error::Gpu(format!("mapping the readback buffer: {e}")))?;
        let words = {
            let view = slice.get_mapped_range().map_err(|e| Error::Gpu(format!("reading back: {e}")))?;
            bytemuck::cast_slice::<u8, u32>(&view).to_vec()
        };
        staging.unmap();
        if self.profile {
            times.readback = t_read.elapsed();
            self.last_times = times;
        }
        Ok(words)
    }

    /// The regions a call with `batches` builds sums over (distinct regions, or their
    /// bounding box; see `mod.rs`). For tests.
    pub fn planned_regions(&self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<IRect>> {
        let plan = self.plan(frame, set, batches)?;
        Ok(plan.regions)
    }

    /// The union feature images of `region` as the kernel computes them: `d` planes of
    /// fixed-point integers (`q = S f`, [`feature_scale`]), row-major. For tests.
    pub fn features_q(&mut self, frame: &Frame, region: IRect, set: FeatureSet) -> Result<Vec<i32>> {
        let b = WindowBatch { region, windows: vec![], sub: set };
        let plan = self.plan(frame, set, std::slice::from_ref(&b))?;
        let w = self.execute(&plan, Readback::Features)?;
        Ok(w[..plan.feat_words as usize].iter().map(|&v| v as i32).collect())
    }

    /// The exact integral tensors of `region`: `d + d(d+1)/2` planes of `(w+1)(h+1)`
    /// i64 sums (P of each feature, then Q's upper triangle row by row). For tests.
    pub fn integral_q(&mut self, frame: &Frame, region: IRect, set: FeatureSet) -> Result<Vec<i64>> {
        let b = WindowBatch { region, windows: vec![], sub: set };
        let plan = self.plan(frame, set, std::slice::from_ref(&b))?;
        let w = self.execute(&plan, Readback::Integral)?;
        Ok(w[..2 * plan.integ_words as usize]
            .chunks_exact(2)
            .map(|p| (p[0] as u64 | (p[1] as u64) << 32) as i64)
            .collect())
    }

    /// Bytes the integral pass must move at least (features read once, sums written by
    /// the column pass, read and written by the row pass) for one region.
    pub fn integral_pass_bytes(region: IRect, d: usize) -> u64 {
        let s = (d + d * (d + 1) / 2) as u64;
        let (w, h) = (region.w as u64, region.h as u64);
        4 * d as u64 * w * h + 3 * 8 * s * (w + 1) * (h + 1)
    }

    /// Time of a plain device-side buffer copy of `bytes` (best of `reps`), the
    /// bandwidth reference of the integral pass.
    pub fn copy_time(&self, bytes: u64, reps: usize) -> Result<Duration> {
        use wgpu::BufferUsages as U;
        let bytes = bytes.max(4).next_multiple_of(4);
        if bytes > self.ctx.limits.max_buffer_size {
            return Err(Error::Gpu(format!("copy of {bytes} bytes exceeds the device's max buffer size")));
        }
        let dev = &self.ctx.device;
        let mk = |u| {
            dev.create_buffer(&wgpu::BufferDescriptor {
                label: Some("copy bench"),
                size: bytes,
                usage: u,
                mapped_at_creation: false,
            })
        };
        let a = mk(U::COPY_SRC | U::COPY_DST);
        let b = mk(U::COPY_SRC | U::COPY_DST);
        let mut best = Duration::MAX;
        for _ in 0..reps.max(1) + 1 {
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
            enc.copy_buffer_to_buffer(&a, 0, &b, 0, bytes);
            let t = Instant::now();
            self.ctx.queue.submit([enc.finish()]);
            dev.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| Error::Gpu(format!("copy: {e}")))?;
            best = best.min(t.elapsed());
        }
        Ok(best)
    }
}

fn tri(d: usize) -> usize {
    d * (d + 1) / 2
}

/// Output values per window: the packed covariance, then the `d` means.
fn out_stride(d: usize) -> usize {
    tri(d) + d
}

fn bytes_of(v: &[u32]) -> u64 {
    v.len() as u64 * 4
}

impl CovEngine for GpuEngine {
    fn backend(&self) -> &'static str {
        "gpu"
    }

    fn device(&self) -> String {
        format!("{}, exact fixed-point sums", self.ctx.describe())
    }

    fn covariances(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<PackedCovs>> {
        Ok(self.covariances_raw(frame, set, batches)?.into_iter().map(RawCovs::unpack).collect())
    }

    /// The call's f32 results, shared by its batches (each window's `out_stride(d)`
    /// words: the covariance's upper triangle, then the means).
    fn covariances_raw(&mut self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Vec<RawCovs>> {
        let plan = self.plan(frame, set, batches)?;
        let words = Arc::new(if plan.nwin == 0 { Vec::new() } else { self.execute(&plan, Readback::Covs)? });
        Ok(plan.outs.iter().map(|&(d, base, n)| RawCovs::F32 { words: words.clone(), d, base, n }).collect())
    }
}

/// Dequantised feature value of plane `k` (feature `f`) for comparisons with the CPU.
pub fn dequantise(f: crate::features::Feature, q: i32) -> f64 {
    q as f64 / feature_scale(f)
}
