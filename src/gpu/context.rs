//! The process-wide GPU context: instance, adapter, device, queue and the four compiled
//! compute pipelines (each kernel assembled by [`super::prelude`] with the catalogue
//! rendered from `src/features.rs`), created once (on first use) and shared by every
//! [`GpuEngine`] (one device per process, hence per test binary). Device loss and uncaptured errors
//! are recorded here and turned into [`Error::Gpu`] by the next call, never a panic.
//!
//! [`GpuEngine`]: super::GpuEngine

use super::layout::render_catalogue;
use super::prelude::{assemble, KERNELS};
use crate::error::{Error, Result};
use std::sync::{Arc, Mutex, OnceLock};

pub struct GpuContext {
    pub instance: wgpu::Instance,
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// pipelines in the order of [`KERNELS`](super::prelude::KERNELS)
    pub pipelines: Vec<wgpu::ComputePipeline>,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Option<String>>>,
}

static SHARED: OnceLock<std::result::Result<Arc<GpuContext>, String>> = OnceLock::new();

/// Whether `info` is a real GPU (not a software/CPU adapter such as lavapipe).
pub fn is_real_gpu(info: &wgpu::AdapterInfo) -> bool {
    !matches!(info.device_type, wgpu::DeviceType::Cpu)
}

/// One line describing an adapter: name, backend, device type (and the GL fallback).
pub fn describe(info: &wgpu::AdapterInfo) -> String {
    let mut s = format!("{} ({:?}, {:?}", info.name, info.backend, info.device_type);
    if !info.driver.is_empty() {
        s.push_str(&format!(", driver {}", info.driver));
    }
    s.push(')');
    if info.backend == wgpu::Backend::Gl {
        s.push_str(if gl_requested() {
            " [GL, as WGPU_BACKEND asks]"
        } else {
            " [GL fallback: no Vulkan adapter found]"
        });
    }
    s
}

/// How a start-up error that found no adapter at all begins (after `GPU: `); any other
/// start-up error (a refused device, a rejected shader, no adapter of the name asked for)
/// is a failure, not a machine without a GPU. See [`is_no_adapter`].
pub const NO_ADAPTER: &str = "no GPU adapter found";

/// Whether `e` says that no GPU adapter exists (tests skip on this, and only this).
pub fn is_no_adapter(e: &Error) -> bool {
    matches!(e, Error::Gpu(m) if m.starts_with(NO_ADAPTER))
}

/// The adapter the GPU engine would use, if any (creates the shared context).
pub fn adapter_available() -> Option<wgpu::AdapterInfo> {
    GpuContext::shared().ok().map(|c| c.info.clone())
}

/// Whether `WGPU_BACKEND` names the GL backend (then GL is no silent fallback).
fn gl_requested() -> bool {
    std::env::var("WGPU_BACKEND").is_ok_and(|v| v.to_lowercase().contains("gl"))
}

fn gpu_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Gpu(format!("{what}: {e}"))
}

impl GpuContext {
    /// The shared context, created on first call. An error (no adapter, device request
    /// refused, shader rejected) is remembered and returned to every later caller.
    pub fn shared() -> Result<Arc<GpuContext>> {
        SHARED
            .get_or_init(|| GpuContext::create().map(Arc::new).map_err(|e| e.to_string()))
            .clone()
            .map_err(|e| Error::Gpu(e.trim_start_matches("GPU: ").to_string()))
    }

    fn create() -> Result<GpuContext> {
        // the backends and flags come from the environment (WGPU_BACKEND, ...), read
        // here, never written: the process may have other threads by now
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let backends = desc.backends;
        let instance = wgpu::Instance::new(desc);
        let adapter = pollster::block_on(pick_adapter(&instance, backends))?;
        let info = adapter.get_info();
        if info.backend == wgpu::Backend::Gl && !gl_requested() {
            eprintln!(
                "note: wgpu chose the GL backend for '{}' (no Vulkan adapter found; install a Vulkan driver, e.g. mesa-vulkan-drivers, or set WGPU_BACKEND)",
                info.name
            );
        }
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("covtrack"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| gpu_err(&format!("device request on '{}' failed", info.name), e))?;
        let lost = Arc::new(Mutex::new(None));
        let l2 = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            if let Ok(mut g) = l2.lock() {
                *g = Some(format!("device lost ({reason:?}): {msg}"));
            }
        });
        let uncaptured = Arc::new(Mutex::new(None));
        let u2 = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut g) = u2.lock() {
                g.get_or_insert_with(|| e.to_string());
            }
        }));
        let catalogue = render_catalogue();
        let mut pipelines = Vec::new();
        for (name, src) in KERNELS {
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(assemble(&catalogue, name, src).source.into()),
            });
            let p = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(gpu_err(&format!("shaders/{name} rejected by '{}'", info.name), e));
            }
            pipelines.push(p);
        }
        Ok(GpuContext { instance, adapter, device, queue, info, limits, pipelines, lost, uncaptured })
    }

    /// Adapter description for reports.
    pub fn describe(&self) -> String {
        describe(&self.info)
    }

    /// An error recorded since the last call (device lost, uncaptured error), if any.
    pub fn take_async_error(&self) -> Option<String> {
        if let Some(m) = self.lost.lock().ok().and_then(|g| g.clone()) {
            return Some(m);
        }
        self.uncaptured.lock().ok().and_then(|mut g| g.take())
    }

    /// Largest buffer a single storage binding may hold on this device.
    pub fn max_binding(&self) -> u64 {
        self.limits.max_storage_buffer_binding_size.min(self.limits.max_buffer_size)
    }
}

async fn pick_adapter(instance: &wgpu::Instance, backends: wgpu::Backends) -> Result<wgpu::Adapter> {
    if let Ok(want) = std::env::var("WGPU_ADAPTER_NAME") {
        let want_l = want.to_lowercase();
        let all = instance.enumerate_adapters(backends).await;
        let names: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
        return all.into_iter().find(|a| a.get_info().name.to_lowercase().contains(&want_l)).ok_or_else(|| {
            Error::Gpu(format!(
                "WGPU_ADAPTER_NAME='{want}' matches no adapter (found: {})",
                if names.is_empty() { "none".into() } else { names.join(", ") }
            ))
        });
    }
    instance
        .request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or(wgpu::PowerPreference::HighPerformance),
            force_fallback_adapter: false,
            compatible_surface: None,
            ..Default::default()
        })
        .await
        .map_err(|e| {
            Error::Gpu(format!(
                "{NO_ADAPTER} for backends {backends:?} ({e}); install a Vulkan driver (e.g. mesa-vulkan-drivers) or use --backend cpu"
            ))
        })
}
