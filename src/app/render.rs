//! The 3D viewport's wgpu renderer, run from an egui paint callback: the scene (lines and shaded
//! triangles, depth-tested) is drawn into an offscreen colour + depth target during `prepare`,
//! then `paint` blits that target into egui's render pass. Drawing offscreen keeps the viewport
//! independent of whether egui's own pass has a depth buffer.

use eframe::egui_wgpu::{self, CallbackResources, CallbackTrait, ScreenDescriptor, wgpu};
use glam::Mat4;
use std::sync::Arc;

/// A frame drawn offscreen that could not be read back from the graphics device.
#[derive(Debug, thiserror::Error)]
#[error("reading a frame back: {0}")]
pub struct ReadbackError(String);

/// One vertex: position and linear RGBA colour.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    pub pos: [f32; 3],
    pub color: [f32; 4],
}

/// Everything the viewport draws this frame.
#[derive(Clone, Debug, Default)]
pub struct Geometry {
    pub lines: Vec<Vertex>,
    pub triangles: Vec<Vertex>,
}

const SCENE_SHADER: &str = r#"
struct Uniforms { view_proj: mat4x4<f32> };
@group(0) @binding(0) var<uniform> u: Uniforms;
struct VIn { @location(0) pos: vec3<f32>, @location(1) color: vec4<f32> };
struct VOut { @builtin(position) pos: vec4<f32>, @location(0) color: vec4<f32> };
@vertex fn vs(v: VIn) -> VOut {
    var o: VOut;
    o.pos = u.view_proj * vec4<f32>(v.pos, 1.0);
    o.color = v.color;
    return o;
}
@fragment fn fs(i: VOut) -> @location(0) vec4<f32> { return i.color; }
"#;

const BLIT_SHADER: &str = r#"
@group(0) @binding(0) var tex: texture_2d<f32>;
@group(0) @binding(1) var samp: sampler;
struct VOut { @builtin(position) pos: vec4<f32>, @location(0) uv: vec2<f32> };
@vertex fn vs(@builtin(vertex_index) i: u32) -> VOut {
    // one triangle covering the viewport
    let xy = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var o: VOut;
    o.pos = vec4<f32>(xy * 2.0 - 1.0, 0.0, 1.0);
    o.uv = vec2<f32>(xy.x, 1.0 - xy.y);
    return o;
}
@fragment fn fs(i: VOut) -> @location(0) vec4<f32> { return textureSample(tex, samp, i.uv); }
"#;

/// The window's backdrop: one triangle over the callback's rectangle whose colour is the pass's
/// blend constant (source factor `Constant`, destination `Zero`), so no buffer is needed.
const BACKDROP_SHADER: &str = r#"
@vertex fn vs(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {
    let xy = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(xy * 2.0 - 1.0, 0.0, 1.0);
}
@fragment fn fs() -> @location(0) vec4<f32> { return vec4<f32>(1.0); }
"#;

const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// The viewport's clear colour (the app's and a rendered video's).
pub const VIEWPORT_BACKGROUND: [f64; 4] = [0.09, 0.10, 0.12, 1.0];
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

struct Target {
    size: [u32; 2],
    color_texture: wgpu::Texture,
    color: wgpu::TextureView,
    depth: wgpu::TextureView,
    blit_bind: wgpu::BindGroup,
}

/// GPU state kept in egui's callback resources.
pub struct SceneRenderer {
    lines: wgpu::RenderPipeline,
    triangles: wgpu::RenderPipeline,
    blit: wgpu::RenderPipeline,
    backdrop: wgpu::RenderPipeline,
    /// egui's target stores linear values (an sRGB format) rather than gamma-encoded ones.
    srgb_target: bool,
    uniforms: wgpu::Buffer,
    scene_bind: wgpu::BindGroup,
    sampler: wgpu::Sampler,
    target: Option<Target>,
    line_buf: Option<(wgpu::Buffer, u32)>,
    tri_buf: Option<(wgpu::Buffer, u32)>,
    /// Where `read_frame` copies a frame to, kept for the next frame of the same size.
    readback: Option<(wgpu::Buffer, [u32; 2])>,
}

/// The 3D scene's pipeline for one primitive topology: coloured vertices, depth-tested, drawn
/// into the offscreen target.
fn scene_pipeline(
    device: &wgpu::Device,
    layout: &wgpu::PipelineLayout,
    shader: &wgpu::ShaderModule,
    topology: wgpu::PrimitiveTopology,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("scene"),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4],
            })],
        },
        primitive: wgpu::PrimitiveState {
            topology,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: DEPTH_FORMAT,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::LessEqual),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: COLOR_FORMAT,
                blend: Some(wgpu::BlendState::ALPHA_BLENDING),
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// One triangle over the callback's rectangle, straight into egui's target.
fn covering_pipeline(
    device: &wgpu::Device,
    label: &str,
    shader: &wgpu::ShaderModule,
    target_format: wgpu::TextureFormat,
    blend: Option<wgpu::BlendState>,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout: None,
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some("fs"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format: target_format,
                blend,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

impl SceneRenderer {
    /// Registers the renderer with an eframe/kittest wgpu render state.
    pub fn install(rs: &egui_wgpu::RenderState) {
        let r = SceneRenderer::new(&rs.device, rs.target_format);
        rs.renderer.write().callback_resources.insert(r);
    }

    fn new(device: &wgpu::Device, target_format: wgpu::TextureFormat) -> Self {
        let scene = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("scene"),
            source: wgpu::ShaderSource::Wgsl(SCENE_SHADER.into()),
        });
        let blit = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("blit"),
            source: wgpu::ShaderSource::Wgsl(BLIT_SHADER.into()),
        });
        // one explicit layout, so the line and triangle pipelines share the uniform bind group
        let scene_bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("scene"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let scene_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&scene_bgl)],
            immediate_size: 0,
        });
        let pipeline = |topology| scene_pipeline(device, &scene_layout, &scene, topology);
        let lines = pipeline(wgpu::PrimitiveTopology::LineList);
        let triangles = pipeline(wgpu::PrimitiveTopology::TriangleList);
        let covering = |label, shader: &wgpu::ShaderModule, blend| {
            covering_pipeline(device, label, shader, target_format, blend)
        };
        let blit_pipeline = covering("blit", &blit, None);
        let backdrop = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("backdrop"),
            source: wgpu::ShaderSource::Wgsl(BACKDROP_SHADER.into()),
        });
        let constant = wgpu::BlendComponent {
            src_factor: wgpu::BlendFactor::Constant,
            dst_factor: wgpu::BlendFactor::Zero,
            operation: wgpu::BlendOperation::Add,
        };
        let backdrop_pipeline = covering(
            "backdrop",
            &backdrop,
            Some(wgpu::BlendState {
                color: constant,
                alpha: constant,
            }),
        );
        let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("view_proj"),
            size: 64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let scene_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("scene"),
            layout: &scene_bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniforms.as_entire_binding(),
            }],
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor::default());
        SceneRenderer {
            lines,
            triangles,
            blit: blit_pipeline,
            backdrop: backdrop_pipeline,
            srgb_target: target_format.is_srgb(),
            uniforms,
            scene_bind,
            sampler,
            target: None,
            line_buf: None,
            tri_buf: None,
            readback: None,
        }
    }

    fn ensure_target(&mut self, device: &wgpu::Device, size: [u32; 2]) {
        if self.target.as_ref().is_some_and(|t| t.size == size) {
            return;
        }
        let tex = |format, usage| {
            let t = device.create_texture(&wgpu::TextureDescriptor {
                label: Some("viewport"),
                size: wgpu::Extent3d {
                    width: size[0],
                    height: size[1],
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            });
            let view = t.create_view(&Default::default());
            (t, view)
        };
        // copied out for a video frame (`read_frame`)
        let (color_texture, color) = tex(
            COLOR_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::TEXTURE_BINDING
                | wgpu::TextureUsages::COPY_SRC,
        );
        let (_, depth) = tex(DEPTH_FORMAT, wgpu::TextureUsages::RENDER_ATTACHMENT);
        let blit_bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("blit"),
            layout: &self.blit.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&color),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        self.target = Some(Target {
            size,
            color_texture,
            color,
            depth,
            blit_bind,
        });
    }

    /// Draws `scene` into the offscreen target (sized to it).
    fn draw(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        scene: &SceneCallback,
    ) {
        let size = [scene.size_px[0].max(1), scene.size_px[1].max(1)];
        self.ensure_target(device, size);
        queue.write_buffer(
            &self.uniforms,
            0,
            bytemuck::cast_slice(&scene.view_proj.to_cols_array()),
        );
        SceneRenderer::upload(device, queue, &mut self.line_buf, &scene.geometry.lines);
        SceneRenderer::upload(device, queue, &mut self.tri_buf, &scene.geometry.triangles);
        let t = self.target.as_ref().expect("made above");
        let [cr, cg, cb, ca] = scene.background;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("viewport"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &t.color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: cr,
                        g: cg,
                        b: cb,
                        a: ca,
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &t.depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.scene_bind, &[]);
        if let Some((buf, n)) = self.tri_buf.as_ref().filter(|(_, n)| *n > 0) {
            pass.set_pipeline(&self.triangles);
            pass.set_vertex_buffer(0, buf.slice(..));
            pass.draw(0..*n, 0..1);
        }
        if let Some((buf, n)) = self.line_buf.as_ref().filter(|(_, n)| *n > 0) {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, buf.slice(..));
            pass.draw(0..*n, 0..1);
        }
    }

    /// A renderer for frames without a window (`ultrapose render`): the scene drawn into the
    /// same offscreen target as the app's viewport and read back.
    pub fn headless(device: &wgpu::Device) -> Self {
        SceneRenderer::new(device, COLOR_FORMAT)
    }

    /// Draws `scene` and returns its pixels, RGBA rows top to bottom.
    pub fn read_frame(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        scene: &SceneCallback,
    ) -> Result<Vec<u8>, ReadbackError> {
        let failed = |e: &dyn std::fmt::Display| ReadbackError(e.to_string());
        let mut encoder = device.create_command_encoder(&Default::default());
        self.draw(device, queue, &mut encoder, scene);
        let t = self.target.as_ref().expect("drawn");
        let [w, h] = t.size;
        // rows of a texture copy are aligned to 256 bytes
        let row = (4 * w).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        if self.readback.as_ref().is_none_or(|b| b.1 != t.size) {
            let buf = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("frame"),
                size: (row * h) as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            self.readback = Some((buf, t.size));
        }
        let buf = &self.readback.as_ref().expect("made above").0;
        encoder.copy_texture_to_buffer(
            t.color_texture.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: buf,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(row),
                    rows_per_image: Some(h),
                },
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        queue.submit([encoder.finish()]);
        let (tx, rx) = std::sync::mpsc::channel();
        buf.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| failed(&e))?;
        rx.recv().map_err(|e| failed(&e))?.map_err(|e| failed(&e))?;
        let mut out = Vec::with_capacity((4 * w * h) as usize);
        {
            let data = buf.slice(..).get_mapped_range().map_err(|e| failed(&e))?;
            for y in 0..h as usize {
                let start = y * row as usize;
                out.extend_from_slice(&data[start..start + 4 * w as usize]);
            }
        }
        // mapped for reading: unmapped before the next frame's copy into it
        buf.unmap();
        Ok(out)
    }

    fn upload(
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        slot: &mut Option<(wgpu::Buffer, u32)>,
        verts: &[Vertex],
    ) {
        let bytes: &[u8] = bytemuck::cast_slice(verts);
        let need = (bytes.len() as u64).max(64);
        if slot.as_ref().is_none_or(|(b, _)| b.size() < need) {
            let buf = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("vertices"),
                size: need.next_power_of_two(),
                usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            *slot = Some((buf, 0));
        }
        let (buf, n) = slot.as_mut().unwrap();
        if !bytes.is_empty() {
            queue.write_buffer(buf, 0, bytes);
        }
        *n = verts.len() as u32;
    }
}

/// The paint callback of one viewport frame.
pub struct SceneCallback {
    pub geometry: Arc<Geometry>,
    pub view_proj: Mat4,
    pub background: [f64; 4],
    /// Size of the viewport rectangle in physical pixels.
    pub size_px: [u32; 2],
}

impl CallbackTrait for SceneCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &ScreenDescriptor,
        encoder: &mut wgpu::CommandEncoder,
        resources: &mut CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        if let Some(r) = resources.get_mut::<SceneRenderer>() {
            r.draw(device, queue, encoder, self);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        let Some(r) = resources.get::<SceneRenderer>() else {
            return;
        };
        let Some(t) = r.target.as_ref() else { return };
        pass.set_pipeline(&r.blit);
        pass.set_bind_group(0, &t.blit_bind, &[]);
        pass.draw(0..3, 0..1);
    }
}

/// Fills its rectangle with one colour through the cheap backdrop pipeline. Panels drawn over it
/// can then leave their own fill transparent: on a software rasterizer every pixel egui shades
/// costs about ten times one of this pipeline's, and the panel fills are most of the window.
pub struct BackdropCallback {
    pub color: egui::Color32,
}

impl CallbackTrait for BackdropCallback {
    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        resources: &CallbackResources,
    ) {
        let Some(r) = resources.get::<SceneRenderer>() else {
            return;
        };
        let [cr, cg, cb, ca] = if r.srgb_target {
            egui::Rgba::from(self.color).to_array()
        } else {
            self.color.to_normalized_gamma_f32()
        };
        pass.set_pipeline(&r.backdrop);
        pass.set_blend_constant(wgpu::Color {
            r: cr as f64,
            g: cg as f64,
            b: cb as f64,
            a: ca as f64,
        });
        pass.draw(0..3, 0..1);
    }
}
