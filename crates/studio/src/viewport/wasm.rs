//! The viewport as the page sees it (wasm32 only): `await create_viewport(canvas, wanted)`
//! opens WebGPU or WebGL2 on the canvas, then the page sets the motions, the conditions and
//! the camera, and calls `render(frame)` when something changed.

use std::cell::RefCell;
use std::future::Future;
use std::pin::Pin;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::task::{Context, Poll, Waker};

use wasm_bindgen::prelude::*;
use wgpu::util::DeviceExt;

use super::render::{limits, pick_sample_count, Renderer, ViewportError};
use super::scene::{poses_from_flat, Camera, Scene};

/// A canvas with a wgpu device on it.
#[wasm_bindgen]
pub struct Viewport {
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    renderer: Renderer,
    scene: Scene,
    camera: Camera,
    backend: String,
    adapter: String,
    lost: Arc<AtomicBool>,
}

/// Resolves when a buffer mapping finishes (the browser settles it; no polling loop on the web).
struct Mapped(Rc<RefCell<(Option<Result<(), wgpu::BufferAsyncError>>, Option<Waker>)>>);

impl Future for Mapped {
    type Output = Result<(), wgpu::BufferAsyncError>;
    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Self::Output> {
        let mut s = self.0.borrow_mut();
        match s.0.take() {
            Some(r) => Poll::Ready(r),
            None => {
                s.1 = Some(cx.waker().clone());
                Poll::Pending
            }
        }
    }
}

/// Draws one frame to the canvas, then reads a buffer back: some browsers (headless Chromium
/// on a software adapter) lose the WebGPU device as soon as a canvas is drawn to, and that
/// only shows up here, not as an error at configuration.
async fn probe(
    renderer: &mut Renderer,
    surface: &wgpu::Surface<'static>,
    config: &wgpu::SurfaceConfiguration,
) -> Result<(), ViewportError> {
    if let wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) =
        surface.get_current_texture()
    {
        let view = t.texture.create_view(&Default::default());
        renderer.draw(&view, config.width, config.height, &Camera::default(), &Default::default());
        renderer.queue().present(t);
    }
    let dev = renderer.device();
    let src = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some("probe"),
        contents: &[7, 1, 2, 3],
        usage: wgpu::BufferUsages::COPY_SRC,
    });
    let dst = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe read-back"),
        size: 4,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    enc.copy_buffer_to_buffer(&src, 0, &dst, 0, 4);
    renderer.queue().submit([enc.finish()]);
    let state: Rc<RefCell<(Option<Result<(), wgpu::BufferAsyncError>>, Option<Waker>)>> =
        Rc::new(RefCell::new((None, None)));
    let s2 = state.clone();
    dst.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let mut s = s2.borrow_mut();
        s.0 = Some(r);
        if let Some(w) = s.1.take() {
            w.wake();
        }
    });
    let _ = dev.poll(wgpu::PollType::Poll);
    Mapped(state)
        .await
        .map_err(|e| ViewportError::Device(format!("the device was lost after drawing to the canvas ({e})")))?;
    let ok = dst.slice(..).get_mapped_range().map(|b| b[..] == [7, 1, 2, 3]).unwrap_or(false);
    if !ok {
        return Err(ViewportError::Device("a read-back after drawing to the canvas gave wrong bytes".into()));
    }
    Ok(())
}

fn js(e: impl std::fmt::Display) -> JsError {
    JsError::new(&e.to_string())
}

async fn open(canvas: &web_sys::HtmlCanvasElement, webgpu: bool) -> Result<Viewport, ViewportError> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = if webgpu { wgpu::Backends::BROWSER_WEBGPU } else { wgpu::Backends::GL };
    let instance = wgpu::Instance::new(desc);
    let name = if webgpu { "WebGPU" } else { "WebGL2" };
    // WebGPU: ask for an adapter before touching the canvas, so a canvas that WebGPU refuses
    // can still get a WebGL2 context. WebGL2: the adapter comes from the canvas's context.
    let (surface, adapter) = if webgpu {
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions::default())
            .await
            .map_err(|e| ViewportError::NoAdapter { tried: format!("{name}: {e}") })?;
        let surface = instance
            .create_surface(wgpu::SurfaceTarget::Canvas(canvas.clone()))
            .map_err(|e| ViewportError::Surface(e.to_string()))?;
        (surface, adapter)
    } else {
        let surface = instance
            .create_surface(wgpu::SurfaceTarget::Canvas(canvas.clone()))
            .map_err(|e| ViewportError::Surface(format!("{name}: {e}")))?;
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions { compatible_surface: Some(&surface), ..Default::default() })
            .await
            .map_err(|e| ViewportError::NoAdapter { tried: format!("{name}: {e}") })?;
        (surface, adapter)
    };
    let info = adapter.get_info();
    let (device, queue) = adapter
        .request_device(&wgpu::DeviceDescriptor {
            label: Some("viewport"),
            required_limits: limits(&adapter),
            ..Default::default()
        })
        .await
        .map_err(|e| ViewportError::Device(e.to_string()))?;
    let (w, h) = (canvas.width().max(1), canvas.height().max(1));
    let caps = surface.get_capabilities(&adapter);
    let format = caps
        .formats
        .iter()
        .copied()
        .find(|f| !f.is_srgb())
        .or(caps.formats.first().copied())
        .ok_or_else(|| ViewportError::Surface(format!("{name}: no surface format")))?;
    let mut config = surface
        .get_default_config(&adapter, w, h)
        .ok_or_else(|| ViewportError::Surface(format!("{name}: the adapter cannot present to this canvas")))?;
    config.format = format;
    if caps.alpha_modes.contains(&wgpu::CompositeAlphaMode::Opaque) {
        config.alpha_mode = wgpu::CompositeAlphaMode::Opaque;
    }
    surface.configure(&device, &config);
    let lost = Arc::new(AtomicBool::new(false));
    let l2 = lost.clone();
    device.set_device_lost_callback(move |_, _| l2.store(true, Ordering::Relaxed));
    let samples = pick_sample_count(&adapter, format);
    let mut renderer = Renderer::new(device, queue, format, samples);
    if webgpu {
        probe(&mut renderer, &surface, &config).await.map_err(|e| ViewportError::Device(format!("{name}: {e}")))?;
    }
    if lost.load(Ordering::Relaxed) {
        return Err(ViewportError::Device(format!("{name}: the device was lost")));
    }
    let adapter_name = if info.name.is_empty() { format!("{:?}", info.device_type) } else { info.name.clone() };
    Ok(Viewport {
        surface,
        config,
        renderer,
        scene: Scene::default(),
        camera: Camera::default(),
        backend: name.into(),
        adapter: adapter_name,
        lost,
    })
}

/// Opens the viewport on `canvas`. `wanted`: "webgpu", "webgl2" or "auto" (WebGPU, else
/// WebGL2 on the same canvas). Fails with a message naming what each backend said. A canvas
/// that gave out a context keeps it, so after a failure the page tries the next backend, or
/// its Canvas-2D drawing, on a fresh canvas.
#[wasm_bindgen]
pub async fn create_viewport(canvas: web_sys::HtmlCanvasElement, wanted: String) -> Result<Viewport, JsError> {
    let order: &[bool] = match wanted.as_str() {
        "webgpu" => &[true],
        "webgl2" => &[false],
        _ => &[true, false],
    };
    let mut said = Vec::new();
    for &webgpu in order {
        match open(&canvas, webgpu).await {
            Ok(v) => return Ok(v),
            Err(e) => said.push(e.to_string()),
        }
    }
    Err(js(format!("neither WebGPU nor WebGL2 could draw here ({})", said.join("; "))))
}

#[wasm_bindgen]
impl Viewport {
    /// "WebGPU" or "WebGL2".
    pub fn backend(&self) -> String {
        self.backend.clone()
    }

    /// The adapter's name (or its device type when the browser hides the name).
    pub fn adapter(&self) -> String {
        self.adapter.clone()
    }

    /// True once the browser has taken the device away (the page then opens another viewport).
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::Relaxed)
    }

    /// 4 with multisampling, else 1.
    pub fn samples(&self) -> u32 {
        self.renderer.sample_count()
    }

    /// The motion shown opaque (flat `frames × 22 × 3`; empty for none).
    pub fn set_target(&mut self, flat: &[f32]) {
        self.scene.target = poses_from_flat(flat);
    }

    /// The motion shown translucent (empty for none).
    pub fn set_source(&mut self, flat: &[f32]) {
        self.scene.source = poses_from_flat(flat);
    }

    /// The sketched pelvis path: flat `(x, z)` pairs on the floor.
    pub fn set_path(&mut self, xz: &[f32]) {
        self.scene.path = xz
            .chunks_exact(2)
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            .take(4096)
            .map(|p| [p[0], p[1]])
            .collect();
    }

    /// Frames of the target pinned as keyframe conditions.
    pub fn set_keyframes(&mut self, frames: &[u32]) {
        self.scene.keyframes = frames.iter().take(64).map(|&f| f as usize).collect();
    }

    /// The orbit camera (clamped to what the controls allow).
    pub fn set_camera(&mut self, yaw: f32, pitch: f32, dist: f32, tx: f32, ty: f32, tz: f32) {
        self.camera = Camera { yaw, pitch, dist, target: [tx, ty, tz] }.clamped();
    }

    /// Follows the canvas's drawing-buffer size.
    pub fn resize(&mut self, width: u32, height: u32) {
        let (w, h) = (width.clamp(1, 8192), height.clamp(1, 8192));
        if (w, h) != (self.config.width, self.config.height) {
            self.config.width = w;
            self.config.height = h;
            self.surface.configure(self.renderer.device(), &self.config);
        }
    }

    /// Draws `frame` of the target (clamped). False when the canvas had no texture this time.
    pub fn render(&mut self, frame: u32) -> bool {
        if self.is_lost() {
            return false;
        }
        let tex = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t) | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                self.surface.configure(self.renderer.device(), &self.config);
                return false;
            }
            _ => return false,
        };
        let view = tex.texture.create_view(&Default::default());
        let content = self.scene.frame(frame as usize);
        self.renderer.draw(&view, self.config.width, self.config.height, &self.camera, &content);
        self.renderer.queue().present(tex);
        true
    }
}
