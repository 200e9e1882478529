//! The wgpu side of the viewport: pipelines of `shaders/viewport.wgsl`, the capsule mesh, and
//! one frame's draw (floor with shadow, opaque capsules, translucent capsules back to front)
//! into any colour view: a browser canvas surface (WebGPU or WebGL2) or, natively, an
//! offscreen texture ([`render_offscreen`], used by the tests).

use wgpu::util::DeviceExt;

use super::scene::{Camera, Capsule, FrameContent, Globals, Scene, MAX_CAPSULES};

pub const SHADER: &str = include_str!("../../../../shaders/viewport.wgsl");
const DEPTH: wgpu::TextureFormat = wgpu::TextureFormat::Depth24Plus;
const CLEAR: wgpu::Color = wgpu::Color { r: 0.874, g: 0.890, b: 0.902, a: 1.0 };

/// Why the viewport could not start or draw.
#[derive(Debug, thiserror::Error)]
pub enum ViewportError {
    #[error("no graphics adapter ({tried})")]
    NoAdapter { tried: String },
    #[error("could not open the graphics device: {0}")]
    Device(String),
    #[error("the canvas cannot be drawn on: {0}")]
    Surface(String),
}

/// The unit capsule: rings over two hemispheres; the `w` of each vertex says which end it
/// follows (0: `a`, 1: `b`), so the equator rings stretch into the cylinder.
/// Returns (vertices `[dir.xyz, end]`, triangle indices, counter-clockwise from outside).
pub fn capsule_mesh(segments: usize, rings: usize) -> (Vec<[f32; 4]>, Vec<u16>) {
    let mut v = Vec::new();
    for end in 0..2 {
        for k in 0..=rings {
            let phi = if end == 0 {
                -std::f32::consts::FRAC_PI_2 + k as f32 * std::f32::consts::FRAC_PI_2 / rings as f32
            } else {
                k as f32 * std::f32::consts::FRAC_PI_2 / rings as f32
            };
            for s in 0..segments {
                let a = s as f32 * std::f32::consts::TAU / segments as f32;
                v.push([phi.cos() * a.cos(), phi.cos() * a.sin(), phi.sin(), end as f32]);
            }
        }
    }
    let rows = 2 * (rings + 1);
    let mut idx = Vec::new();
    for r in 0..rows - 1 {
        for s in 0..segments {
            let (s1, r1) = ((s + 1) % segments, r + 1);
            let at = |r: usize, s: usize| (r * segments + s) as u16;
            idx.extend_from_slice(&[at(r, s), at(r, s1), at(r1, s1), at(r, s), at(r1, s1), at(r1, s)]);
        }
    }
    (v, idx)
}

struct Targets {
    width: u32,
    height: u32,
    depth: wgpu::TextureView,
    msaa: Option<wgpu::TextureView>,
}

/// Pipelines and buffers for one colour format.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    format: wgpu::TextureFormat,
    sample_count: u32,
    floor: wgpu::RenderPipeline,
    opaque: wgpu::RenderPipeline,
    blended: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    mesh: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    /// Opaque instances from offset 0, translucent ones from the middle.
    instances: wgpu::Buffer,
    targets: Option<Targets>,
}

impl Renderer {
    /// `sample_count` 4 or 1 (see [`pick_sample_count`]).
    pub fn new(device: wgpu::Device, queue: wgpu::Queue, format: wgpu::TextureFormat, sample_count: u32) -> Renderer {
        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("viewport.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SHADER.into()),
        });
        let bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("viewport globals"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("viewport"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let globals = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("viewport globals"),
            size: std::mem::size_of::<Globals>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("viewport globals"),
            layout: &bgl,
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: globals.as_entire_binding() }],
        });
        let (verts, idx) = capsule_mesh(16, 6);
        let mesh = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("capsule mesh"),
            contents: bytemuck::cast_slice(&verts),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let indices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("capsule indices"),
            contents: bytemuck::cast_slice(&idx),
            usage: wgpu::BufferUsages::INDEX,
        });
        let instances = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("capsules"),
            size: (MAX_CAPSULES * std::mem::size_of::<Capsule>()) as u64,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let multisample = wgpu::MultisampleState { count: sample_count, mask: !0, alpha_to_coverage_enabled: false };
        let depth = |write: bool| {
            Some(wgpu::DepthStencilState {
                format: DEPTH,
                depth_write_enabled: Some(write),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            })
        };
        let floor = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("floor"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_floor"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth(true),
            multisample,
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_floor"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState { format, blend: None, write_mask: wgpu::ColorWrites::ALL })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let mesh_layout = wgpu::VertexBufferLayout {
            array_stride: 16,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x4],
        };
        let inst_layout = wgpu::VertexBufferLayout {
            array_stride: 48,
            step_mode: wgpu::VertexStepMode::Instance,
            attributes: &wgpu::vertex_attr_array![1 => Float32x4, 2 => Float32x4, 3 => Float32x4],
        };
        let capsule = |label, blend: Option<wgpu::BlendState>, write| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&layout),
                vertex: wgpu::VertexState {
                    module: &module,
                    entry_point: Some("vs_capsule"),
                    compilation_options: Default::default(),
                    buffers: &[Some(mesh_layout.clone()), Some(inst_layout.clone())],
                },
                primitive: wgpu::PrimitiveState { cull_mode: Some(wgpu::Face::Back), ..Default::default() },
                depth_stencil: depth(write),
                multisample,
                fragment: Some(wgpu::FragmentState {
                    module: &module,
                    entry_point: Some("fs_capsule"),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState { format, blend, write_mask: wgpu::ColorWrites::ALL })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let opaque = capsule("capsules", None, true);
        let blended = capsule("translucent capsules", Some(wgpu::BlendState::ALPHA_BLENDING), false);
        Renderer {
            device,
            queue,
            format,
            sample_count,
            floor,
            opaque,
            blended,
            globals,
            bind_group,
            mesh,
            indices,
            index_count: idx.len() as u32,
            instances,
            targets: None,
        }
    }

    pub fn format(&self) -> wgpu::TextureFormat {
        self.format
    }

    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    pub fn sample_count(&self) -> u32 {
        self.sample_count
    }

    fn ensure_targets(&mut self, width: u32, height: u32) {
        if self.targets.as_ref().is_some_and(|t| t.width == width && t.height == height) {
            return;
        }
        let device = &self.device;
        let tex = |label, format, samples| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let depth = tex("viewport depth", DEPTH, self.sample_count);
        let msaa = (self.sample_count > 1).then(|| tex("viewport msaa", self.format, self.sample_count));
        self.targets = Some(Targets { width, height, depth, msaa });
    }

    /// Draws one frame into `view` (a `width × height` texture of [`Self::format`]).
    pub fn draw(&mut self, view: &wgpu::TextureView, width: u32, height: u32, camera: &Camera, content: &FrameContent) {
        let (width, height) = (width.max(1), height.max(1));
        let globals = Scene::globals(camera, content, width, height, self.format.is_srgb());
        self.queue.write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));
        // Translucent capsules back to front (farthest midpoint first).
        let eye = camera.eye();
        let dist = |c: &Capsule| {
            (0..3)
                .map(|k| {
                    let m = 0.5 * (c.a[k] + c.b[k]) - eye[k];
                    m * m
                })
                .sum::<f32>()
        };
        let mut translucent = content.translucent.clone();
        translucent.sort_by(|a, b| dist(b).total_cmp(&dist(a)));
        let n_opaque = content.opaque.len().min(MAX_CAPSULES);
        let n_blend = translucent.len().min(MAX_CAPSULES - n_opaque);
        let blend_offset = (n_opaque * std::mem::size_of::<Capsule>()) as u64;
        if n_opaque > 0 {
            self.queue.write_buffer(&self.instances, 0, bytemuck::cast_slice(&content.opaque[..n_opaque]));
        }
        if n_blend > 0 {
            self.queue.write_buffer(&self.instances, blend_offset, bytemuck::cast_slice(&translucent[..n_blend]));
        }
        self.ensure_targets(width, height);
        let targets = self.targets.as_ref().expect("ensured above");
        let (attach, resolve) = match &targets.msaa {
            Some(m) => (m, Some(view)),
            None => (view, None),
        };
        let mut enc =
            self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("viewport frame") });
        {
            let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("viewport"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: attach,
                    depth_slice: None,
                    resolve_target: resolve,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(srgb_clear(self.format)),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &targets.depth,
                    depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_pipeline(&self.floor);
            pass.draw(0..6, 0..1);
            pass.set_vertex_buffer(0, self.mesh.slice(..));
            pass.set_index_buffer(self.indices.slice(..), wgpu::IndexFormat::Uint16);
            if n_opaque > 0 {
                pass.set_pipeline(&self.opaque);
                pass.set_vertex_buffer(1, self.instances.slice(..blend_offset));
                pass.draw_indexed(0..self.index_count, 0, 0..n_opaque as u32);
            }
            if n_blend > 0 {
                // Instances from offset 0 of their own slice: WebGL2 has no first-instance draws.
                pass.set_pipeline(&self.blended);
                pass.set_vertex_buffer(
                    1,
                    self.instances
                        .slice(blend_offset..blend_offset + (n_blend * std::mem::size_of::<Capsule>()) as u64),
                );
                pass.draw_indexed(0..self.index_count, 0, 0..n_blend as u32);
            }
        }
        self.queue.submit([enc.finish()]);
    }
}

/// The clear colour for the target format (the background is written in display space).
fn srgb_clear(format: wgpu::TextureFormat) -> wgpu::Color {
    if format.is_srgb() {
        let l = |c: f64| c.powf(2.2);
        wgpu::Color { r: l(CLEAR.r), g: l(CLEAR.g), b: l(CLEAR.b), a: 1.0 }
    } else {
        CLEAR
    }
}

/// 4× multisampling where the format allows it, else 1.
pub fn pick_sample_count(adapter: &wgpu::Adapter, format: wgpu::TextureFormat) -> u32 {
    let ok = |f| adapter.get_texture_format_features(f).flags.sample_count_supported(4);
    if ok(format) && ok(DEPTH) {
        4
    } else {
        1
    }
}

/// Limits the viewport asks for: WebGL2's, raised to what the adapter has.
pub fn limits(adapter: &wgpu::Adapter) -> wgpu::Limits {
    wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits())
}

/// Renders `scene` at `frame` offscreen (native only: Vulkan, then GL) and returns
/// `width × height` RGBA8 pixels, row by row, and the adapter's name.
#[cfg(not(target_arch = "wasm32"))]
pub fn render_offscreen(
    scene: &Scene,
    camera: &Camera,
    frame: usize,
    width: u32,
    height: u32,
) -> Result<(Vec<u8>, String), ViewportError> {
    pollster::block_on(async {
        let mut tried = Vec::new();
        let mut found = None;
        for backends in [wgpu::Backends::VULKAN, wgpu::Backends::GL] {
            tried.push(format!("{backends:?}"));
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            if let Ok(a) = instance.request_adapter(&wgpu::RequestAdapterOptions::default()).await {
                found = Some(a);
                break;
            }
        }
        let adapter = found.ok_or_else(|| ViewportError::NoAdapter { tried: tried.join(", ") })?;
        let name = adapter.get_info().name;
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("viewport"),
                required_limits: limits(&adapter),
                ..Default::default()
            })
            .await
            .map_err(|e| ViewportError::Device(e.to_string()))?;
        let format = wgpu::TextureFormat::Rgba8Unorm;
        let samples = pick_sample_count(&adapter, format);
        let mut r = Renderer::new(device, queue, format, samples);
        let tex = r.device.create_texture(&wgpu::TextureDescriptor {
            label: Some("offscreen"),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        });
        r.draw(&tex.create_view(&Default::default()), width, height, camera, &scene.frame(frame));
        let row = (width * 4).div_ceil(256) * 256;
        let buf = r.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: (row * height) as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        let mut enc = r.device.create_command_encoder(&Default::default());
        enc.copy_texture_to_buffer(
            tex.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &buf,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(height),
                },
            },
            wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
        );
        r.queue.submit([enc.finish()]);
        let slice = buf.slice(..);
        slice.map_async(wgpu::MapMode::Read, |_| {});
        r.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| ViewportError::Device(e.to_string()))?;
        let data = slice.get_mapped_range().map_err(|e| ViewportError::Device(e.to_string()))?;
        let mut out = Vec::with_capacity((width * height * 4) as usize);
        for y in 0..height as usize {
            out.extend_from_slice(&data[y * row as usize..y * row as usize + width as usize * 4]);
        }
        Ok((out, name))
    })
}

#[cfg(all(test, not(target_arch = "wasm32")))]
mod tests {
    use super::*;
    use crate::viewport::scene::Scene;

    #[test]
    fn capsule_mesh_is_closed_and_outward() {
        let (v, idx) = capsule_mesh(16, 6);
        assert_eq!(v.len(), 2 * 7 * 16);
        assert_eq!(idx.len(), (2 * 7 - 1) * 16 * 6);
        assert!(idx.iter().all(|&i| (i as usize) < v.len()));
        // Every non-degenerate triangle faces outwards: its normal agrees with the vertex directions
        // (placed as a capsule along z with a = (0,0,0), b = (0,0,1), radius 0.5).
        let place = |p: [f32; 4]| [0.5 * p[0], 0.5 * p[1], 0.5 * p[2] + p[3]];
        let mut checked = 0;
        for t in idx.chunks_exact(3) {
            let [a, b, c] = [place(v[t[0] as usize]), place(v[t[1] as usize]), place(v[t[2] as usize])];
            let (u, w) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
            let n = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
            if n.iter().map(|x| x * x).sum::<f32>() < 1e-10 {
                continue;
            }
            let d = v[t[0] as usize];
            assert!(n[0] * d[0] + n[1] * d[1] + n[2] * d[2] > 0.0, "inward triangle {t:?}");
            checked += 1;
        }
        assert!(checked > 300);
    }

    /// Renders a standing figure offscreen and looks at the pixels: the figure's red where it
    /// stands, a shadow on the floor under it darker than the open floor, the background above.
    /// Needs a Vulkan or GL adapter (lavapipe / llvmpipe on CI); fails without one.
    #[test]
    fn offscreen_frame_shows_figure_shadow_and_floor() {
        let file = testdata::shared_path("data/bandai-namco/dataset-1/data/dataset-1_walk_active_001.bvh");
        let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let poses = motion::io::bvh::import_bvh(&text).expect("the shared walk imports").poses;
        let pelvis = poses[0][0];
        let scene = Scene {
            target: poses.clone(),
            source: vec![],
            path: vec![[pelvis[0], pelvis[2]], [pelvis[0] + 1.0, pelvis[2] + 1.0]],
            keyframes: vec![],
        };
        let cam = Camera { target: [pelvis[0], 0.9, pelvis[2]], ..Camera::default() };
        let (w, h) = (320u32, 200u32);
        let (px, adapter) = render_offscreen(&scene, &cam, 0, w, h).expect("an offscreen adapter");
        assert_eq!(px.len(), (w * h * 4) as usize);
        // To look at the frame: MOTIONLAB_VIEWPORT_DUMP=frame.ppm (binary PPM).
        if let Some(p) = std::env::var_os("MOTIONLAB_VIEWPORT_DUMP") {
            let mut ppm = format!("P6 {w} {h} 255\n").into_bytes();
            ppm.extend(px.chunks_exact(4).flat_map(|c| [c[0], c[1], c[2]]));
            std::fs::write(p, ppm).expect("writing the dump");
        }
        let at = |x: u32, y: u32| {
            let o = ((y * w + x) * 4) as usize;
            [px[o] as f32, px[o + 1] as f32, px[o + 2] as f32]
        };
        let red = (0..w * h)
            .filter(|i| {
                let c = at(i % w, i / w);
                c[0] > 90.0 && c[0] > 1.6 * c[1] && c[0] > 1.6 * c[2]
            })
            .count();
        assert!(red > 300, "{red} red pixels ({adapter})");
        // The pelvis projects to the centre column; its floor point (the shadow) below it.
        let floor_px = cam.to_pixels([pelvis[0], 0.0, pelvis[2]], w, h).unwrap();
        let far_px = cam.to_pixels([pelvis[0] + 1.5, 0.0, pelvis[2] - 1.5], w, h).unwrap();
        let lum = |p: [f32; 2]| {
            let c = at(p[0] as u32, (p[1] as u32).min(h - 1));
            0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]
        };
        // The foot may cover the exact floor point; sample a little beside the feet.
        let shadow = lum([floor_px[0] - 12.0, floor_px[1] + 2.0]).min(lum([floor_px[0] + 12.0, floor_px[1] + 2.0]));
        let open = lum(far_px);
        assert!(shadow < open - 15.0, "shadow {shadow} vs open floor {open} ({adapter})");
        // The top row is background (sky colour, no floor and no figure there).
        let top = at(w / 2, 0);
        assert!((top[0] - 223.0).abs() < 6.0 && (top[2] - 230.0).abs() < 6.0, "background {top:?}");
        // The path marker is orange somewhere.
        let orange = (0..w * h)
            .filter(|i| {
                let c = at(i % w, i / w);
                c[0] > 180.0 && c[1] > 70.0 && c[1] < 160.0 && c[2] < 60.0
            })
            .count();
        assert!(orange > 20, "{orange} orange pixels");
    }
}
