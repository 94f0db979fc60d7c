//! [`GpuEngine`]: the [`CovEngine`] of the GPU. Plans a frame's batches ([`Plan`]),
//! uploads the plan's records, records the four kernels in one submission and reads the
//! packed upper triangles back. Buffers persist across frames and only grow.

use super::context::GpuContext;
use super::layout::{feature_scale, WG_1D, WG_2D};
use super::plan::{Plan, WG_LIMIT};
use crate::engine::{CovEngine, PackedCovs, RawCovs, WindowBatch};
use crate::error::{Error, Result};
use crate::features::FeatureSet;
use crate::geometry::IRect;
use crate::image::Frame;
use std::sync::Arc;
use std::time::{Duration, Instant};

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

/// The last kernel a call runs; its output buffer is what comes back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stage {
    /// `features.wgsl`: the feature images (i32 words)
    Features,
    /// `scan_cols.wgsl`: the column sums (i64 as two words, low first)
    ScanCols,
    /// `scan_rows.wgsl`: the integral tensors (i64 as two words)
    ScanRows,
    /// `window_cov.wgsl`: the packed covariances and means (f32 words)
    WindowCov,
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

    /// The plan of a call (every input checked; see [`Plan`]).
    pub fn plan(&self, frame: &Frame, set: FeatureSet, batches: &[WindowBatch]) -> Result<Plan> {
        Plan::new(frame, set, batches, self.max_buffer(), &self.ctx.info.name)
    }

    /// Makes `slot` hold at least `bytes`; true when it was (re)allocated.
    fn ensure(&self, slot: &mut Option<Buf>, bytes: u64, usage: wgpu::BufferUsages, label: &str) -> bool {
        // at least one of the largest record, the smallest binding a kernel accepts
        let need = bytes.max(256).next_multiple_of(16);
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

    /// Runs the kernels of `plan` up to `what` and returns the words of its output.
    pub fn execute(&mut self, plan: &Plan, what: Stage) -> Result<Vec<u32>> {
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

    fn record_and_run(&mut self, plan: &Plan, what: Stage) -> Result<Vec<u32>> {
        use wgpu::BufferUsages as U;
        let ctx = self.ctx.clone();
        let (dev, queue) = (&ctx.device, &ctx.queue);
        let mut bufs = std::mem::take(&mut self.bufs);
        let st = U::STORAGE | U::COPY_DST;
        let mut grown = false;
        let info_bytes = plan.info_bytes();
        let uploads: [&[u8]; 5] = [
            &info_bytes,
            bytemuck::cast_slice(&plan.region_recs),
            bytemuck::cast_slice(&plan.batch_recs),
            bytemuck::cast_slice(&plan.window_recs),
            bytemuck::cast_slice(&plan.rgb),
        ];
        grown |= self.ensure(&mut bufs.info, uploads[0].len() as u64, st, "info");
        grown |= self.ensure(&mut bufs.regions, uploads[1].len() as u64, st, "regions");
        grown |= self.ensure(&mut bufs.batches, uploads[2].len() as u64, st, "batches");
        grown |= self.ensure(&mut bufs.windows, uploads[3].len() as u64, st, "windows");
        grown |= self.ensure(&mut bufs.rgb, uploads[4].len() as u64, st, "rgb");
        grown |= self.ensure(&mut bufs.feats, plan.feat_words * 4, U::STORAGE | U::COPY_SRC, "features");
        grown |= self.ensure(&mut bufs.integ, plan.integ_words * 8, U::STORAGE | U::COPY_SRC, "integral");
        grown |= self.ensure(&mut bufs.out, plan.out_words * 4, U::STORAGE | U::COPY_SRC, "covariances");
        let read_bytes = match what {
            Stage::WindowCov => plan.out_words * 4,
            Stage::Features => plan.feat_words * 4,
            Stage::ScanCols | Stage::ScanRows => plan.integ_words * 8,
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
        for (buf, data) in [&info, &regions, &batches, &windows, &rgb].into_iter().zip(uploads) {
            if !data.is_empty() {
                queue.write_buffer(buf, 0, data);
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
        let groups = (plan.nwin as u64).div_ceil(WG_1D as u64);
        let (gx, gy) = if groups <= WG_LIMIT as u64 {
            (groups as u32, 1)
        } else {
            (WG_LIMIT, groups.div_ceil(WG_LIMIT as u64) as u32)
        };
        let s = plan.s as u32;
        // stages: (pipeline, bind group, workgroups)
        let stages: [(usize, &wgpu::BindGroup, (u32, u32, u32)); 4] = [
            (0, &bg_feat, (plan.max_w.div_ceil(WG_2D), plan.max_h.div_ceil(WG_2D), plan.nreg)),
            (1, &bg_cols, ((plan.max_w + 1).div_ceil(WG_1D), s, plan.nreg)),
            (2, &bg_rows, ((plan.max_h + 1).div_ceil(WG_1D), s, plan.nreg)),
            (3, &bg_win, (gx, gy, 1)),
        ];
        let last = match what {
            Stage::WindowCov if plan.nwin > 0 => 4,
            Stage::WindowCov => 3,
            Stage::Features => 1,
            Stage::ScanCols => 2,
            Stage::ScanRows => 3,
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
                Stage::WindowCov => &out,
                Stage::Features => &feats,
                Stage::ScanCols | Stage::ScanRows => &integ,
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
        let w = self.execute(&plan, Stage::Features)?;
        Ok(w[..plan.feat_words as usize].iter().map(|&v| v as i32).collect())
    }

    /// The exact integral tensors of `region`: `d + d(d+1)/2` planes of `(w+1)(h+1)`
    /// i64 sums (P of each feature, then Q's upper triangle row by row). For tests.
    pub fn integral_q(&mut self, frame: &Frame, region: IRect, set: FeatureSet) -> Result<Vec<i64>> {
        let b = WindowBatch { region, windows: vec![], sub: set };
        let plan = self.plan(frame, set, std::slice::from_ref(&b))?;
        let w = self.execute(&plan, Stage::ScanRows)?;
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
        let words = Arc::new(if plan.nwin == 0 { Vec::new() } else { self.execute(&plan, Stage::WindowCov)? });
        Ok(plan.outs.iter().map(|&(d, base, n)| RawCovs::F32 { words: words.clone(), d, base, n }).collect())
    }
}

/// Dequantised feature value of plane `k` (feature `f`) for comparisons with the CPU.
pub fn dequantise(f: crate::features::Feature, q: i32) -> f64 {
    q as f64 / feature_scale(f)
}
