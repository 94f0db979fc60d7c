//! GPU engine (wgpu 30, WGSL kernels in `shaders/`): feature images, integral tensors
//! and every candidate window's covariance of a frame, on the device; the distances stay
//! on the CPU (the trait's default `score`). Owns `src/gpu/`, `shaders/*.wgsl`.
//!
//! * [`context`]: one process-wide [`GpuContext`] (instance, adapter, device, queue,
//!   compiled pipelines), created once on first use and shared by every engine.
//!   Backends come from `WGPU_BACKEND` (`Backends::from_env`), the adapter from
//!   `WGPU_ADAPTER_NAME` / `WGPU_POWER_PREF`; a GL adapter (wgpu's silent fallback when
//!   Vulkan is missing) is reported as such.
//! * [`layout`]: the host/device contract: `#[repr(C)]` records mirrored by
//!   `shaders/layout.wgsl`, fixed-point scales, catalogue constants rendered for WGSL.
//! * [`prelude`]: the one assembly of a kernel's source (catalogue, layout, `lib_i64`,
//!   kernel), shared by `build.rs` and [`context`].
//! * [`plan`]: [`Plan`], a call's checked inputs, records and buffer sizes.
//! * [`engine`]: [`GpuEngine`], the [`crate::engine::CovEngine`] implementation.
//! * [`twin`]: an exact CPU twin of each kernel (same integer arithmetic, same f32
//!   steps), compared with the kernels bit for bit and with the f64 CPU engine.
//! * [`bench`]: `covtrack gpu-bench`, per-stage timings and bandwidth figures.
//!
//! ## Per frame (one submission, one readback)
//! 1. Upload every distinct region of the frame's batches with a one-pixel border
//!    (clamped to the frame on the CPU), RGB packed in a u32. Overlapping regions (the
//!    optimiser's population pass sends many trackers' at once) become one, their
//!    bounding box, where it has no more pixels than they have together; each batch
//!    carries its region's offset in it, and the window kernel takes X, Y back to the
//!    batch's own region exactly, so merging changes no value (tested).
//! 2. `features.wgsl`: the union feature set's images, one invocation per pixel.
//! 3. `scan_cols.wgsl`, `scan_rows.wgsl`: integral tensors P (d planes) and Q
//!    (d(d+1)/2 planes), plane-major (`plane k, row y, column x`) so neighbouring
//!    invocations touch neighbouring words; no workgroup barriers.
//! 4. `window_cov.wgsl`: one invocation per window of every batch (any region, any
//!    sub-descriptor: a principal sub-matrix gathered from the union's sums), writes the
//!    regularised upper triangle (f32) into one compact output buffer.
//!
//! Buffers persist in the engine and grow on demand, so a run allocates only while the
//! region size grows.
//!
//! ## Precision: exact fixed-point integer sums
//! f32 prefix sums of raw features lose digits to cancellation (the four-corner
//! difference of large sums and `Q - P P^T / n`), and f64 is optional on GPUs and slow.
//! This engine avoids floating point until the very end:
//! * every feature is a fixed-point integer `q = S f`, *exact* for R, G, B, X, Y (S = 1),
//!   Ix, Iy (S = 8000: `1000 I = 299 R + 587 G + 114 B` is an integer and Sobel /8 of it
//!   is too), Ixx, Iyy (S = 4000); Mag (S = 16000) and Dir (S = 2^21) are rounded, an
//!   absolute error below 4e-5 and 3e-7 rad (+ the f32 sqrt/atan2 error);
//! * P and Q are exact 64-bit integer sums (emulated as u32 pairs, `shaders/lib_i64.wgsl`,
//!   wrapping mod 2^64), so corner differences are exact;
//! * each window's sums are shifted exactly by the rounded window mean `m` (integers),
//!   which removes the `Q - P P^T / n` cancellation; only the small centred sums are
//!   converted to f32 for the final division.
//!
//! Exactness holds while a window's centred sums fit in 63 bits: any window of up to
//! 554 000 pixels (more than a whole 640x480 frame). The result differs from the CPU f64
//! reference by the f32 rounding of the last steps and the Mag/Dir rounding: relative
//! Frobenius error below [`REL_FROBENIUS_BOUND`] for every window size (tested on 3x3 to
//! full-region windows in `tests/gpu.rs` and, without a device, for the twins in
//! [`twin`]), with no growth with region or window size.
//!
//! Targets (cannot be measured in this project, which has no real GPU; figures below are
//! lavapipe): 640x480, 11 features, step 1, 3 scales at >= 2000 frames/s end to end; the
//! integral pass at >= 70% of copy bandwidth. The design aims at them with one dispatch
//! per stage, coalesced plane-major layouts, a single submission and readback per frame
//! and persistent buffers.

pub mod bench;
pub mod context;
pub mod engine;
pub mod layout;
pub mod plan;
pub mod prelude;
pub mod twin;

pub use context::{adapter_available, is_no_adapter, GpuContext, NO_ADAPTER};
pub use engine::{GpuEngine, Stage};
pub use layout::feature_scale;
pub use plan::{Plan, MAX_WINDOW_PIXELS};
pub use twin::{MEAN_BOUND, REL_FROBENIUS_BOUND};
