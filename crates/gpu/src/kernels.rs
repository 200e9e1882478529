//! The WGSL kernels (one op per file under `shaders/kernels/`) and typed builders for their
//! dispatches. A [`Dispatch`] owns its parameter buffer and bind group, so a whole sampling loop
//! is built once and encoded many times without touching the host.

use crate::{Gpu, GpuError, GpuTensor, Result};

macro_rules! shader {
    ($name:literal) => {
        include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shaders/kernels/", $name, ".wgsl"))
    };
}

/// Identifies a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Op {
    Matmul,
    LayerNormMod,
    RmsNorm,
    Rope,
    PosAdd,
    Attention,
    Gelu,
    Silu,
    GatedResidual,
    CfgEuler,
    Normalize,
    DataVelocity,
}

impl Op {
    pub const ALL: [Op; 12] = [
        Op::Matmul,
        Op::LayerNormMod,
        Op::RmsNorm,
        Op::Rope,
        Op::PosAdd,
        Op::Attention,
        Op::Gelu,
        Op::Silu,
        Op::GatedResidual,
        Op::CfgEuler,
        Op::Normalize,
        Op::DataVelocity,
    ];
    fn source(self) -> &'static str {
        match self {
            Op::Matmul => shader!("matmul"),
            Op::LayerNormMod => shader!("layernorm_mod"),
            Op::RmsNorm => shader!("rmsnorm"),
            Op::Rope => shader!("rope"),
            Op::PosAdd => shader!("pos_add"),
            Op::Attention => shader!("attention"),
            Op::Gelu => shader!("gelu"),
            Op::Silu => shader!("silu"),
            Op::GatedResidual => shader!("gated_residual"),
            Op::CfgEuler => shader!("cfg_euler"),
            Op::Normalize => shader!("normalize"),
            Op::DataVelocity => shader!("data_velocity"),
        }
    }
    fn name(self) -> &'static str {
        match self {
            Op::Matmul => "matmul",
            Op::LayerNormMod => "layernorm_mod",
            Op::RmsNorm => "rmsnorm",
            Op::Rope => "rope",
            Op::PosAdd => "pos_add",
            Op::Attention => "attention",
            Op::Gelu => "gelu",
            Op::Silu => "silu",
            Op::GatedResidual => "gated_residual",
            Op::CfgEuler => "cfg_euler",
            Op::Normalize => "normalize",
            Op::DataVelocity => "data_velocity",
        }
    }
}

/// Compiled pipelines, one per [`Op`].
pub struct Kernels {
    pipelines: Vec<wgpu::ComputePipeline>,
}

impl Kernels {
    pub(crate) fn new(device: &wgpu::Device) -> Kernels {
        let pipelines = Op::ALL
            .iter()
            .map(|op| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(op.name()),
                    source: wgpu::ShaderSource::Wgsl(op.source().into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(op.name()),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        Kernels { pipelines }
    }
    fn get(&self, op: Op) -> &wgpu::ComputePipeline {
        &self.pipelines[Op::ALL.iter().position(|o| *o == op).unwrap()]
    }
}

/// One recorded kernel launch.
#[derive(Debug)]
pub struct Dispatch {
    op: Op,
    bind_group: wgpu::BindGroup,
    groups: [u32; 3],
}

impl Dispatch {
    /// The kernel.
    pub fn op(&self) -> Op {
        self.op
    }
    /// Records the launch into a compute pass.
    pub fn encode(&self, gpu: &Gpu, pass: &mut wgpu::ComputePass<'_>) {
        if self.groups.contains(&0) {
            return;
        }
        pass.set_pipeline(gpu.kernels.get(self.op));
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(self.groups[0], self.groups[1], self.groups[2]);
    }
}

/// Fused activation of a matmul epilogue.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    None,
    GeluTanh,
    Silu,
}

/// Maps row `r` of an operand to row `(r / group) * stride + off + r % group` of its buffer,
/// so a stream's rows can live inside a joint buffer of several streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowMap {
    pub group: u32,
    pub stride: u32,
    pub off: u32,
}

impl RowMap {
    /// Row r is row r.
    pub const IDENTITY: RowMap = RowMap { group: u32::MAX, stride: 0, off: 0 };
    /// Rows of a stream of `n` tokens per batch item at token offset `off` of a joint buffer
    /// of `t_total` tokens per batch item.
    pub fn joint(n: usize, t_total: usize, off: usize) -> RowMap {
        RowMap { group: n.max(1) as u32, stride: t_total as u32, off: off as u32 }
    }
    /// Every row reads the same row `row` (a broadcast).
    pub fn broadcast(row: usize) -> RowMap {
        RowMap { group: 1, stride: 0, off: row as u32 }
    }
    fn apply(&self, r: usize) -> usize {
        let g = self.group as usize;
        (r / g) * self.stride as usize + self.off as usize + r % g
    }
}

/// `C[map_c(r), c_col_off + j] (+)= act(A[map_a(r), :] · W[j, :] + bias[j])`.
#[derive(Clone, Copy, Debug)]
pub struct MatmulArgs<'a> {
    pub a: &'a GpuTensor,
    /// (n, k): a Linear's weight (out × in).
    pub w: &'a GpuTensor,
    pub bias: Option<&'a GpuTensor>,
    pub c: &'a GpuTensor,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub act: Activation,
    pub accumulate: bool,
    /// Row length of A's buffer (≥ k).
    pub lda: usize,
    /// Row length of C's buffer (≥ c_col_off + n).
    pub ldc: usize,
    pub c_col_off: usize,
    pub a_rows: RowMap,
    pub c_rows: RowMap,
}

impl<'a> MatmulArgs<'a> {
    /// Plain `C = A Wᵀ + b` on contiguous (m, k) and (m, n) buffers.
    pub fn linear(
        a: &'a GpuTensor,
        w: &'a GpuTensor,
        bias: Option<&'a GpuTensor>,
        c: &'a GpuTensor,
        m: usize,
        n: usize,
        k: usize,
    ) -> Self {
        MatmulArgs {
            a,
            w,
            bias,
            c,
            m,
            n,
            k,
            act: Activation::None,
            accumulate: false,
            lda: k,
            ldc: n,
            c_col_off: 0,
            a_rows: RowMap::IDENTITY,
            c_rows: RowMap::IDENTITY,
        }
    }
}

fn shape(op: &'static str, message: String) -> GpuError {
    GpuError::Shape { op, message }
}

fn need(op: &'static str, what: &str, t: &GpuTensor, len: usize) -> Result<()> {
    if t.len() < len {
        return Err(shape(op, format!("{what} holds {} values, needs at least {len}", t.len())));
    }
    Ok(())
}

fn u(v: usize) -> Result<u32> {
    u32::try_from(v).map_err(|_| shape("dispatch", format!("size {v} does not fit in u32")))
}

/// Splits `n` workgroups into a 2-D grid within the per-dimension limit.
fn grid(n: usize) -> [u32; 3] {
    const MAX: usize = 65535;
    if n == 0 {
        return [0, 1, 1];
    }
    if n <= MAX {
        [n as u32, 1, 1]
    } else {
        let y = n.div_ceil(MAX);
        [MAX as u32, y as u32, 1]
    }
}

impl Gpu {
    fn bind(&self, op: Op, params: &[u32], buffers: &[&wgpu::Buffer], groups: [u32; 3]) -> Dispatch {
        let uniform = self.uniform(params);
        let layout = self.kernels.get(op).get_bind_group_layout(0);
        let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: uniform.as_entire_binding() }];
        for (i, b) in buffers.iter().enumerate() {
            entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: b.as_entire_binding() });
        }
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(op.name()),
            layout: &layout,
            entries: &entries,
        });
        Dispatch { op, bind_group, groups }
    }

    /// Tiled matmul with bias and activation epilogue (64×64 tiles, 16×16 threads).
    pub fn matmul(&self, x: &MatmulArgs<'_>) -> Result<Dispatch> {
        const OP: &str = "matmul";
        if x.lda < x.k || x.ldc < x.c_col_off + x.n {
            return Err(shape(
                OP,
                format!("lda {} < k {} or ldc {} < col_off {} + n {}", x.lda, x.k, x.ldc, x.c_col_off, x.n),
            ));
        }
        if x.m > 0 {
            let last_a = (0..x.m).map(|r| x.a_rows.apply(r)).max().unwrap();
            let last_c = (0..x.m).map(|r| x.c_rows.apply(r)).max().unwrap();
            need(OP, "A", x.a, (last_a + 1) * x.lda)?;
            need(OP, "C", x.c, (last_c + 1) * x.ldc)?;
        }
        need(OP, "W", x.w, x.n * x.k)?;
        if let Some(b) = x.bias {
            need(OP, "bias", b, x.n)?;
        }
        let act = match x.act {
            Activation::None => 0,
            Activation::GeluTanh => 1,
            Activation::Silu => 2,
        };
        let params = [
            u(x.m)?,
            u(x.n)?,
            u(x.k)?,
            act,
            x.bias.is_some() as u32,
            x.accumulate as u32,
            u(x.lda)?,
            u(x.ldc)?,
            x.a_rows.group,
            x.a_rows.stride,
            x.a_rows.off,
            u(x.c_col_off)?,
            x.c_rows.group,
            x.c_rows.stride,
            x.c_rows.off,
            0,
        ];
        let bias = x.bias.unwrap_or(x.w);
        let groups = if x.m == 0 || x.n == 0 { [0, 0, 0] } else { [u(x.n.div_ceil(64))?, u(x.m.div_ceil(64))?, 1] };
        Ok(self.bind(Op::Matmul, &params, &[&x.a.buffer, &x.w.buffer, &bias.buffer, &x.c.buffer], groups))
    }

    /// `y = LN(x)(1 + scale[b]) + shift[b]` over rows of `cols`, `b = row / tokens`; shift and
    /// scale are columns `shift_off..+cols`, `scale_off..+cols` of `modulation` rows of `mod_stride`.
    #[allow(clippy::too_many_arguments)]
    pub fn layer_norm_mod(
        &self,
        x: &GpuTensor,
        modulation: &GpuTensor,
        y: &GpuTensor,
        rows: usize,
        cols: usize,
        tokens: usize,
        mod_stride: usize,
        shift_off: usize,
        scale_off: usize,
        eps: f32,
    ) -> Result<Dispatch> {
        const OP: &str = "layer_norm_mod";
        need(OP, "x", x, rows * cols)?;
        need(OP, "y", y, rows * cols)?;
        if tokens == 0 && rows > 0 {
            return Err(shape(OP, "tokens per batch item is 0".into()));
        }
        if rows > 0 {
            let batches = rows.div_ceil(tokens);
            need(OP, "modulation", modulation, (batches - 1) * mod_stride + shift_off.max(scale_off) + cols)?;
        }
        let g = grid(rows);
        let params =
            [u(rows)?, u(cols)?, u(tokens.max(1))?, u(mod_stride)?, u(shift_off)?, u(scale_off)?, eps.to_bits(), g[0]];
        Ok(self.bind(Op::LayerNormMod, &params, &[&x.buffer, &modulation.buffer, &y.buffer], g))
    }

    /// In-place RMSNorm of every 64-channel head of one stream's rows in a joint (B, T, heads·64)
    /// buffer: `batch·n` rows at token offset `t_off`.
    #[allow(clippy::too_many_arguments)]
    pub fn rms_norm_heads(
        &self,
        q: &GpuTensor,
        weight: &GpuTensor,
        batch: usize,
        n: usize,
        t_total: usize,
        t_off: usize,
        heads: usize,
        eps: f32,
    ) -> Result<Dispatch> {
        const OP: &str = "rms_norm_heads";
        check_joint(OP, q, batch, n, t_total, t_off, heads)?;
        need(OP, "weight", weight, 64)?;
        let rows = batch * n;
        let g = grid((rows * heads).div_ceil(4));
        let params = [u(rows)?, u(n.max(1))?, u(t_total)?, u(t_off)?, u(heads)?, eps.to_bits(), g[0], 0];
        Ok(self.bind(Op::RmsNorm, &params, &[&weight.buffer, &q.buffer], g))
    }

    /// In-place rotary + xPos on one stream's rows of a joint buffer; `table` from
    /// [`rope_table`] with at least `n` positions.
    #[allow(clippy::too_many_arguments)]
    pub fn rope(
        &self,
        q: &GpuTensor,
        table: &GpuTensor,
        batch: usize,
        n: usize,
        t_total: usize,
        t_off: usize,
        heads: usize,
        is_key: bool,
    ) -> Result<Dispatch> {
        const OP: &str = "rope";
        check_joint(OP, q, batch, n, t_total, t_off, heads)?;
        need(OP, "table", table, n * 32 * 4)?;
        let rows = batch * n;
        let g = grid((rows * heads * 32).div_ceil(256));
        let params = [u(rows)?, u(n.max(1))?, u(t_total)?, u(t_off)?, u(heads)?, is_key as u32, g[0], 0];
        Ok(self.bind(Op::Rope, &params, &[&table.buffer, &q.buffer], g))
    }

    /// In-place learned positions: `q[token i, head h, :] += table[i, :]` (table: (P, 64), P ≥ n).
    #[allow(clippy::too_many_arguments)]
    pub fn pos_add(
        &self,
        q: &GpuTensor,
        table: &GpuTensor,
        batch: usize,
        n: usize,
        t_total: usize,
        t_off: usize,
        heads: usize,
    ) -> Result<Dispatch> {
        const OP: &str = "pos_add";
        check_joint(OP, q, batch, n, t_total, t_off, heads)?;
        need(OP, "table", table, n * 64)?;
        let rows = batch * n;
        let g = grid((rows * heads * 64).div_ceil(256));
        let params = [u(rows)?, u(n.max(1))?, u(t_total)?, u(t_off)?, u(heads)?, g[0], 0, 0];
        Ok(self.bind(Op::PosAdd, &params, &[&table.buffer, &q.buffer], g))
    }

    /// Masked joint attention for queries `q_off..q_off + q_count` of every batch item.
    /// q, k, v, o: (batch, t_total, heads·64); valid: (batch, t_total), 1.0 = valid token.
    #[allow(clippy::too_many_arguments)]
    pub fn attention(
        &self,
        q: &GpuTensor,
        k: &GpuTensor,
        v: &GpuTensor,
        valid: &GpuTensor,
        o: &GpuTensor,
        batch: usize,
        t_total: usize,
        heads: usize,
        q_off: usize,
        q_count: usize,
        scale: f32,
    ) -> Result<Dispatch> {
        const OP: &str = "attention";
        let len = batch * t_total * heads * 64;
        for (nm, t) in [("q", q), ("k", k), ("v", v), ("o", o)] {
            need(OP, nm, t, len)?;
        }
        need(OP, "valid", valid, batch * t_total)?;
        if q_off + q_count > t_total {
            return Err(shape(OP, format!("queries {q_off}..{} beyond {t_total} tokens", q_off + q_count)));
        }
        if heads > 65535 || batch > 65535 {
            return Err(shape(OP, format!("heads {heads} or batch {batch} above 65535")));
        }
        let groups =
            if batch == 0 || q_count == 0 { [0, 0, 0] } else { [u(q_count.div_ceil(64))?, u(heads)?, u(batch)?] };
        let params = [u(t_total)?, u(heads)?, u(q_off)?, u(q_count)?, scale.to_bits(), 0, 0, 0];
        Ok(self.bind(Op::Attention, &params, &[&q.buffer, &k.buffer, &v.buffer, &valid.buffer, &o.buffer], groups))
    }

    fn unary(&self, op: Op, x: &GpuTensor, y: &GpuTensor, len: usize) -> Result<Dispatch> {
        need(op.name(), "x", x, len)?;
        need(op.name(), "y", y, len)?;
        let g = grid(len.div_ceil(256));
        Ok(self.bind(op, &[u(len)?, g[0], 0, 0], &[&x.buffer, &y.buffer], g))
    }

    /// `y = GELU_tanh(x)` on the first `len` values.
    pub fn gelu(&self, x: &GpuTensor, y: &GpuTensor, len: usize) -> Result<Dispatch> {
        self.unary(Op::Gelu, x, y, len)
    }

    /// `y = SiLU(x)` on the first `len` values.
    pub fn silu(&self, x: &GpuTensor, y: &GpuTensor, len: usize) -> Result<Dispatch> {
        self.unary(Op::Silu, x, y, len)
    }

    /// In place `x[r] += g[r / tokens] ⊙ y[r]` over (rows, cols); `gate` = (modulation,
    /// mod_stride, gate_off), or `None` for `x += y`.
    pub fn gated_residual(
        &self,
        x: &GpuTensor,
        y: &GpuTensor,
        gate: Option<(&GpuTensor, usize, usize)>,
        rows: usize,
        cols: usize,
        tokens: usize,
    ) -> Result<Dispatch> {
        const OP: &str = "gated_residual";
        need(OP, "x", x, rows * cols)?;
        need(OP, "y", y, rows * cols)?;
        let (mbuf, stride, off) = match gate {
            Some((m, stride, off)) => {
                if rows > 0 {
                    if tokens == 0 {
                        return Err(shape(OP, "tokens per batch item is 0".into()));
                    }
                    need(OP, "gate", m, (rows.div_ceil(tokens) - 1) * stride + off + cols)?;
                }
                (m, stride, off)
            }
            None => (y, 0, 0),
        };
        let g = grid((rows * cols).div_ceil(256));
        let params = [u(rows)?, u(cols)?, u(tokens.max(1))?, u(stride)?, u(off)?, gate.is_some() as u32, g[0], 0];
        Ok(self.bind(Op::GatedResidual, &params, &[&y.buffer, &mbuf.buffer, &x.buffer], g))
    }

    /// CFG combine (eq. 7 / eq. 8 by the number of passes) and Euler update `x ← x − dt·v_cfg`;
    /// writes the new state times the frame mask into every pass of `x_in`.
    /// v, x_in: (passes, len); x: (len); frame_mask: (len / cols). `lambda_s` is used by 3 passes only.
    #[allow(clippy::too_many_arguments)]
    pub fn cfg_euler(
        &self,
        v: &GpuTensor,
        frame_mask: &GpuTensor,
        x: &GpuTensor,
        x_in: &GpuTensor,
        len: usize,
        cols: usize,
        passes: usize,
        lambda_s: f32,
        lambda_c: f32,
        dt: f32,
    ) -> Result<Dispatch> {
        const OP: &str = "cfg_euler";
        let mode = match passes {
            1 => 0,
            2 => 1,
            3 => 2,
            p => return Err(shape(OP, format!("{p} CFG passes (1, 2 or 3 supported)"))),
        };
        if cols == 0 || !len.is_multiple_of(cols) {
            return Err(shape(OP, format!("len {len} is not a multiple of cols {cols}")));
        }
        need(OP, "v", v, passes * len)?;
        need(OP, "frame_mask", frame_mask, len / cols)?;
        need(OP, "x", x, len)?;
        need(OP, "x_in", x_in, passes * len)?;
        let g = grid(len.div_ceil(256));
        let params =
            [u(len)?, passes as u32, mode, g[0], lambda_s.to_bits(), lambda_c.to_bits(), dt.to_bits(), u(cols)?];
        Ok(self.bind(Op::CfgEuler, &params, &[&v.buffer, &frame_mask.buffer, &x.buffer, &x_in.buffer], g))
    }

    /// Velocity of a data head, in place over `len` values of `y`:
    /// `y[i] = (x[i mod x_len] − y[i]) / max(sigma[(i / item)·s_stride], s_min)`.
    #[allow(clippy::too_many_arguments)]
    pub fn data_velocity(
        &self,
        x: &GpuTensor,
        sigma: &GpuTensor,
        y: &GpuTensor,
        len: usize,
        x_len: usize,
        item: usize,
        per_row_sigma: bool,
        s_min: f32,
    ) -> Result<Dispatch> {
        const OP: &str = "data_velocity";
        if x_len == 0 || item == 0 || !len.is_multiple_of(x_len) || !len.is_multiple_of(item) {
            return Err(shape(OP, format!("len {len} must be a multiple of x_len {x_len} and item {item}")));
        }
        need(OP, "x", x, x_len)?;
        need(OP, "y", y, len)?;
        need(OP, "sigma", sigma, if per_row_sigma { len / item } else { 1 })?;
        let g = grid(len.div_ceil(256));
        let params = [u(len)?, u(x_len)?, u(item)?, per_row_sigma as u32, s_min.to_bits(), g[0], 0, 0];
        Ok(self.bind(Op::DataVelocity, &params, &[&x.buffer, &sigma.buffer, &y.buffer], g))
    }

    /// In place per-column `x = x·std + mean` (`denormalise`) or `(x − mean)/std`.
    pub fn normalize(
        &self,
        x: &GpuTensor,
        mean: &GpuTensor,
        std: &GpuTensor,
        rows: usize,
        cols: usize,
        denormalise: bool,
    ) -> Result<Dispatch> {
        const OP: &str = "normalize";
        need(OP, "x", x, rows * cols)?;
        need(OP, "mean", mean, cols)?;
        need(OP, "std", std, cols)?;
        let g = grid((rows * cols).div_ceil(256));
        let params = [u(rows * cols)?, u(cols.max(1))?, (!denormalise) as u32, g[0]];
        Ok(self.bind(Op::Normalize, &params, &[&mean.buffer, &std.buffer, &x.buffer], g))
    }
}

fn check_joint(
    op: &'static str,
    q: &GpuTensor,
    batch: usize,
    n: usize,
    t_total: usize,
    t_off: usize,
    heads: usize,
) -> Result<()> {
    if t_off + n > t_total {
        return Err(shape(op, format!("stream tokens {t_off}..{} beyond {t_total}", t_off + n)));
    }
    need(op, "q", q, batch * t_total * heads * 64)
}

/// Rotary + xPos table for positions `0..n`: per position and pair i < 32,
/// `[cos(pθ_i)·s, sin(pθ_i)·s, cos(pθ_i)/s, sin(pθ_i)/s]` with `θ_i = 10000^(−2i/64)`,
/// `s = ζ_i^((p − centre)/512)`, `ζ_i = (2i + 25.6)/89.6`. Computed in f64. Length n·128.
pub fn rope_table(n: usize, centre: f64) -> Vec<f32> {
    let mut t = Vec::with_capacity(n * 128);
    for p in 0..n {
        let pos = p as f64;
        for i in 0..32 {
            let theta = 10000f64.powf(-2.0 * i as f64 / 64.0);
            let zeta = (2.0 * i as f64 + 0.4 * 64.0) / (1.4 * 64.0);
            let s = zeta.powf((pos - centre) / 512.0);
            let (sn, cs) = (pos * theta).sin_cos();
            t.extend_from_slice(&[(cs * s) as f32, (sn * s) as f32, (cs / s) as f32, (sn / s) as f32]);
        }
    }
    t
}
