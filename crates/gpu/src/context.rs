//! Adapter and device creation, buffers, submission and read-back.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll, Waker};

use crate::kernels::Kernels;
use crate::{GpuError, Result};

/// Which backends to try, in order.
#[derive(Clone, Debug, Default)]
pub enum BackendChoice {
    /// Native: Vulkan, then GL. Browser: WebGPU. `WGPU_BACKEND` (vulkan, gl, …) overrides.
    #[default]
    Auto,
    /// Exactly these backends.
    Only(wgpu::Backends),
}

/// What an adapter must provide for every kernel of the runtime.
pub const NEEDED_STORAGE_BUFFERS: u32 = 6;
/// Workgroup memory of the largest kernel (matmul, attention: 8 KiB + a little).
pub const NEEDED_WORKGROUP_STORAGE: u32 = 9 * 1024;
/// Invocations of the largest workgroup (16×16).
pub const NEEDED_INVOCATIONS: u32 = 256;

/// Description of the adapter in use.
#[derive(Clone, Debug)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
}

impl std::fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({}, {}, {})", self.name, self.backend, self.device_type, self.driver)
    }
}

/// A storage buffer of `len` f32 values on the device.
#[derive(Debug)]
pub struct GpuTensor {
    pub(crate) buffer: wgpu::Buffer,
    len: usize,
}

impl GpuTensor {
    /// Number of f32 values.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True for a zero-length placeholder.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The wgpu buffer.
    pub fn buffer(&self) -> &wgpu::Buffer {
        &self.buffer
    }
}

/// One device with its queue, compiled kernels and bookkeeping.
pub struct Gpu {
    pub(crate) device: wgpu::Device,
    pub(crate) queue: wgpu::Queue,
    pub(crate) kernels: Kernels,
    summary: AdapterSummary,
    max_binding: u64,
    bytes: AtomicU64,
    lost: Arc<Mutex<Option<String>>>,
    uncaptured: Arc<Mutex<Option<String>>>,
}

impl std::fmt::Debug for Gpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gpu").field("adapter", &self.summary).finish()
    }
}

fn check_limit(adapter: &str, limit: &'static str, needed: u64, available: u64) -> Result<()> {
    if available < needed {
        Err(GpuError::MissingLimit { adapter: adapter.to_string(), limit, needed, available })
    } else {
        Ok(())
    }
}

impl Gpu {
    /// Opens a device (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new(choice: BackendChoice) -> Result<Gpu> {
        pollster::block_on(Self::new_async(choice))
    }

    /// Opens a device: the first adapter of the chosen backends that has compute shaders and
    /// the limits the kernels need.
    pub async fn new_async(choice: BackendChoice) -> Result<Gpu> {
        Self::new_async_with(choice, true).await
    }

    /// [`Gpu::new_async`], refusing a software adapter (SwiftShader, lavapipe) before any device
    /// is requested or kernel compiled where `accept_software` is false: a caller with a faster
    /// CPU path (the page) then loses no time on one.
    pub async fn new_async_with(choice: BackendChoice, accept_software: bool) -> Result<Gpu> {
        let order: Vec<wgpu::Backends> = match choice {
            BackendChoice::Only(b) => vec![b],
            BackendChoice::Auto => match wgpu::Backends::from_env() {
                Some(b) => vec![b],
                None if cfg!(target_arch = "wasm32") => vec![wgpu::Backends::BROWSER_WEBGPU],
                None => vec![wgpu::Backends::VULKAN, wgpu::Backends::GL, wgpu::Backends::METAL | wgpu::Backends::DX12],
            },
        };
        let mut tried = Vec::new();
        let mut last_err: Option<GpuError> = None;
        for backends in order {
            tried.push(format!("{backends:?}"));
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            let adapter = match instance
                .request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                })
                .await
            {
                Ok(a) => a,
                Err(_) => continue,
            };
            match Self::open(adapter, accept_software).await {
                Ok(g) => return Ok(g),
                Err(e) => last_err = Some(e),
            }
        }
        Err(last_err.unwrap_or(GpuError::NoAdapter { tried: tried.join(", ") }))
    }

    async fn open(adapter: wgpu::Adapter, accept_software: bool) -> Result<Gpu> {
        let info = adapter.get_info();
        let name = info.name.clone();
        let summary = AdapterSummary {
            // Browsers hide the adapter's description unless asked for developer features.
            name: match (info.name.is_empty(), info.backend, info.device_type) {
                (false, ..) => info.name.clone(),
                (true, wgpu::Backend::BrowserWebGpu, wgpu::DeviceType::Cpu) => {
                    "WebGPU adapter (software fallback)".into()
                }
                (true, wgpu::Backend::BrowserWebGpu, _) => "WebGPU adapter".into(),
                (true, b, _) => format!("{b:?} adapter"),
            },
            backend: format!("{:?}", info.backend),
            device_type: format!("{:?}", info.device_type),
            driver: format!("{} {}", info.driver, info.driver_info).trim().to_string(),
        };
        if !accept_software && info.device_type == wgpu::DeviceType::Cpu {
            return Err(GpuError::SoftwareAdapter { adapter: summary.name });
        }
        let caps = adapter.get_downlevel_capabilities();
        if !caps.flags.contains(wgpu::DownlevelFlags::COMPUTE_SHADERS) {
            return Err(GpuError::MissingFeature { adapter: name, feature: "compute shaders".into() });
        }
        let al = adapter.limits();
        check_limit(
            &name,
            "max_storage_buffers_per_shader_stage",
            NEEDED_STORAGE_BUFFERS as u64,
            al.max_storage_buffers_per_shader_stage as u64,
        )?;
        check_limit(
            &name,
            "max_compute_workgroup_storage_size",
            NEEDED_WORKGROUP_STORAGE as u64,
            al.max_compute_workgroup_storage_size as u64,
        )?;
        check_limit(
            &name,
            "max_compute_invocations_per_workgroup",
            NEEDED_INVOCATIONS as u64,
            al.max_compute_invocations_per_workgroup as u64,
        )?;
        check_limit(&name, "max_compute_workgroup_size_x", 256, al.max_compute_workgroup_size_x as u64)?;
        check_limit(&name, "max_compute_workgroup_size_y", 16, al.max_compute_workgroup_size_y as u64)?;
        let mut limits = wgpu::Limits::downlevel_defaults();
        limits.max_storage_buffers_per_shader_stage =
            NEEDED_STORAGE_BUFFERS.max(8).min(al.max_storage_buffers_per_shader_stage);
        limits.max_compute_workgroup_storage_size = al.max_compute_workgroup_storage_size.min(32768);
        limits.max_compute_invocations_per_workgroup = NEEDED_INVOCATIONS;
        limits.max_compute_workgroup_size_x = 256;
        limits.max_compute_workgroup_size_y = 256.min(al.max_compute_workgroup_size_y);
        limits.max_storage_buffer_binding_size = al.max_storage_buffer_binding_size;
        limits.max_buffer_size = al.max_buffer_size;
        limits.max_compute_workgroups_per_dimension = al.max_compute_workgroups_per_dimension;
        limits.max_bind_groups = al.max_bind_groups.min(4);
        limits.max_uniform_buffers_per_shader_stage = al.max_uniform_buffers_per_shader_stage.min(12);
        limits = limits.using_resolution(al.clone());
        let max_binding = limits.max_storage_buffer_binding_size;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("motionlab-gpu"),
                required_features: wgpu::Features::empty(),
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| GpuError::RequestDevice { adapter: name.clone(), message: e.to_string() })?;
        let lost = Arc::new(Mutex::new(None::<String>));
        let lost2 = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            *lost2.lock().unwrap() = Some(format!("{reason:?}: {msg}"));
        });
        let uncaptured = Arc::new(Mutex::new(None::<String>));
        let unc2 = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut g = unc2.lock().unwrap();
            if g.is_none() {
                *g = Some(e.to_string());
            }
        }));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let kernels = Kernels::new(&device);
        if let Some(e) = scope.pop().await {
            return Err(GpuError::Device { context: "compiling the kernels".into(), message: e.to_string() });
        }
        Ok(Gpu { device, queue, kernels, summary, max_binding, bytes: AtomicU64::new(0), lost, uncaptured })
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &AdapterSummary {
        &self.summary
    }

    /// Total bytes of all storage buffers created through this runtime (weights, activations).
    pub fn allocated_bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
    }

    /// Fails if the device was lost or wgpu reported an error outside an error scope.
    pub fn check(&self, context: &str) -> Result<()> {
        if let Some(m) = self.lost.lock().unwrap().clone() {
            return Err(GpuError::DeviceLost(m));
        }
        if let Some(m) = self.uncaptured.lock().unwrap().take() {
            return Err(GpuError::Device { context: context.to_string(), message: m });
        }
        Ok(())
    }

    fn storage(&self, len: usize, label: &str) -> Result<wgpu::Buffer> {
        // Zero-length streams still need a bindable buffer: one padding element.
        let bytes = (len.max(1) * 4) as u64;
        if bytes > self.max_binding {
            return Err(GpuError::TooLarge { label: label.to_string(), bytes, limit: self.max_binding });
        }
        self.bytes.fetch_add(bytes, Ordering::Relaxed);
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// A zero-initialised tensor of `len` values.
    pub fn zeros(&self, len: usize, label: &str) -> Result<GpuTensor> {
        Ok(GpuTensor { buffer: self.storage(len, label)?, len })
    }

    /// Uploads `data` into a new tensor.
    pub fn upload(&self, data: &[f32], label: &str) -> Result<GpuTensor> {
        let t = self.zeros(data.len(), label)?;
        if !data.is_empty() {
            self.queue.write_buffer(&t.buffer, 0, bytemuck::cast_slice(data));
        }
        Ok(t)
    }

    /// Overwrites a tensor's contents (`data.len()` must equal its length).
    pub fn write(&self, t: &GpuTensor, data: &[f32]) -> Result<()> {
        if data.len() != t.len {
            return Err(GpuError::Shape {
                op: "write",
                message: format!("{} values into a tensor of {}", data.len(), t.len),
            });
        }
        if !data.is_empty() {
            self.queue.write_buffer(&t.buffer, 0, bytemuck::cast_slice(data));
        }
        Ok(())
    }

    /// Creates a small uniform buffer from 32-bit words (padded to 16 bytes).
    pub(crate) fn uniform(&self, words: &[u32]) -> wgpu::Buffer {
        let mut w = words.to_vec();
        while !w.len().is_multiple_of(4) || w.is_empty() {
            w.push(0);
        }
        let buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: (w.len() * 4) as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        self.queue.write_buffer(&buf, 0, bytemuck::cast_slice(&w));
        buf
    }

    /// Submits a command buffer; `on_done` (if any) runs once the GPU has finished it, which
    /// lets a caller report progress without waiting.
    pub fn submit(&self, cmd: wgpu::CommandBuffer, on_done: Option<Box<dyn FnOnce() + Send + 'static>>) {
        self.queue.submit(Some(cmd));
        if let Some(f) = on_done {
            self.queue.on_submitted_work_done(f);
        }
        #[cfg(not(target_arch = "wasm32"))]
        {
            let _ = self.device.poll(wgpu::PollType::Poll);
        }
    }

    /// Runs one list of dispatches and waits for them (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn run(&self, dispatches: &[&crate::Dispatch]) -> Result<()> {
        pollster::block_on(self.run_async(dispatches))
    }

    /// Runs one list of dispatches and waits until the device has finished them (tests,
    /// one-off work). Natively this polls the device; in the browser it awaits the queue's
    /// `onSubmittedWorkDone`, so the page's event loop keeps running.
    pub async fn run_async(&self, dispatches: &[&crate::Dispatch]) -> Result<()> {
        self.check("before running kernels")?;
        let mut enc = self.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            for d in dispatches {
                d.encode(self, &mut pass);
            }
        }
        let done = self.submit_tracked(enc.finish());
        self.wait(done, "running kernels").await?;
        self.check("running kernels")
    }

    /// Submits a command buffer and returns a handle that [`Gpu::wait`] resolves once the
    /// device has finished it.
    pub(crate) fn submit_tracked(&self, cmd: wgpu::CommandBuffer) -> Submitted {
        let slot = Oneshot::new();
        let tx = slot.clone();
        let index = self.queue.submit(Some(cmd));
        self.queue.on_submitted_work_done(move || tx.set(()));
        #[cfg(not(target_arch = "wasm32"))]
        {
            let _ = self.device.poll(wgpu::PollType::Poll);
        }
        Submitted { index, done: slot }
    }

    /// Waits for a tracked submission: natively by polling the device for it, in the browser
    /// by awaiting its completion callback.
    pub(crate) async fn wait(&self, s: Submitted, context: &str) -> Result<()> {
        #[cfg(not(target_arch = "wasm32"))]
        {
            self.device
                .poll(wgpu::PollType::Wait { submission_index: Some(s.index), timeout: None })
                .map_err(|e| GpuError::Device { context: context.to_string(), message: e.to_string() })?;
        }
        #[cfg(target_arch = "wasm32")]
        let _ = s.index;
        s.done.await;
        self.check(context)
    }

    /// Reads a tensor back (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn read(&self, t: &GpuTensor) -> Result<Vec<f32>> {
        pollster::block_on(self.read_async(t))
    }

    /// Reads a tensor back. The copy is queued behind all submitted work.
    pub async fn read_async(&self, t: &GpuTensor) -> Result<Vec<f32>> {
        self.check("before read-back")?;
        if t.len == 0 {
            return Ok(Vec::new());
        }
        let bytes = (t.len * 4) as u64;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&t.buffer, 0, &staging, 0, bytes);
        self.queue.submit(Some(enc.finish()));
        let slot = Oneshot::new();
        let tx = slot.clone();
        staging.slice(..).map_async(wgpu::MapMode::Read, move |r| tx.set(r.map_err(|e| e.to_string())));
        #[cfg(not(target_arch = "wasm32"))]
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Device { context: "waiting for read-back".into(), message: e.to_string() })?;
        slot.await.map_err(GpuError::Map)?;
        self.check("read-back")?;
        let view = staging.slice(..).get_mapped_range().map_err(|e| GpuError::Map(e.to_string()))?;
        let out: Vec<f32> = bytemuck::cast_slice(&view).to_vec();
        drop(view);
        staging.unmap();
        Ok(out)
    }
}

/// A submission whose completion can be awaited.
pub(crate) struct Submitted {
    index: wgpu::SubmissionIndex,
    done: Oneshot<()>,
}

/// A one-value channel that can be awaited (map callbacks on native and on the web).
pub(crate) struct Oneshot<T>(Arc<Mutex<(Option<T>, Option<Waker>)>>);

impl<T> Clone for Oneshot<T> {
    fn clone(&self) -> Self {
        Oneshot(self.0.clone())
    }
}

impl<T> Oneshot<T> {
    fn new() -> Self {
        Oneshot(Arc::new(Mutex::new((None, None))))
    }
    fn set(&self, v: T) {
        let mut g = self.0.lock().unwrap();
        g.0 = Some(v);
        if let Some(w) = g.1.take() {
            w.wake();
        }
    }
}

impl<T> Future for Oneshot<T> {
    type Output = T;
    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<T> {
        let mut g = self.0.lock().unwrap();
        match g.0.take() {
            Some(v) => Poll::Ready(v),
            None => {
                g.1 = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}
