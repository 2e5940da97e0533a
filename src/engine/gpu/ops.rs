//! The wgpu backend's [`Backend`] implementation: its buffers, and for every op the shape
//! checks, the uniform and the dispatches of its kernels.

use super::kernels::Kernel;
use super::uniforms::{self, Uniform};
use super::{GpuBackend, GpuBuf, GpuIdx, USAGE};
use crate::engine::checks;
use crate::engine::error::{EngineError, Result};
use crate::engine::shapes::{
    Act, AdamStep, CrossSpec, GatherDims, LinearDims, PairwiseSpec, ParamAt, PolicyDims,
    PolicyDraw, LOG_VAR_CLAMP,
};
use crate::engine::Backend;

fn u(x: usize, what: &'static str) -> Result<u32> {
    u32::try_from(x).map_err(|_| EngineError::Invalid {
        kernel: "wgpu",
        message: format!("{what} = {x} does not fit the kernels' 32-bit indices"),
    })
}

/// Strided GEMM description (see `shaders/linear.wgsl`).
struct Gemm {
    models: usize,
    rows: usize,
    cols: usize,
    depth: usize,
    act: Act,
    a: (usize, usize, usize, usize), // off, si, sp, sm
    b: (usize, usize, usize, usize), // off, sp, sj, sm
    c_off: usize,
    bias_off: Option<usize>,
}

fn gemm(
    g: &GpuBackend,
    p: Gemm,
    a: &wgpu::Buffer,
    b: &wgpu::Buffer,
    bias: &wgpu::Buffer,
    c: &wgpu::Buffer,
) -> Result<()> {
    let params = uniforms::Gemm {
        rows: u(p.rows, "rows")?,
        cols: u(p.cols, "cols")?,
        depth: u(p.depth, "depth")?,
        act: p.act.code(),
        a_off: u(p.a.0, "offset")?,
        a_si: u(p.a.1, "stride")?,
        a_sp: u(p.a.2, "stride")?,
        a_sm: u(p.a.3, "stride")?,
        b_off: u(p.b.0, "offset")?,
        b_sp: u(p.b.1, "stride")?,
        b_sj: u(p.b.2, "stride")?,
        b_sm: u(p.b.3, "stride")?,
        c_off: u(p.c_off, "offset")?,
        bias_off: u(p.bias_off.unwrap_or(0), "offset")?,
        has_bias: p.bias_off.is_some() as u32,
        accumulate: 0,
    };
    let groups = [
        u(p.cols.div_ceil(64), "groups")?,
        u(p.rows.div_ceil(64), "groups")?,
        u(p.models, "models")?,
    ];
    g.dispatch(Kernel::Gemm, &params, &[a, b, bias, c], groups)
}

/// db (M, out) and dW (M, out, in) of [`Backend::linear_backward`] from dz in `dy`.
fn weight_grads(
    g: &GpuBackend,
    d: LinearDims,
    at: ParamAt,
    x: &GpuBuf,
    dy: &GpuBuf,
    grads: &mut GpuBuf,
    ro: &wgpu::Buffer,
) -> Result<()> {
    let (nb, ni, no, m) = (d.batch, d.inp, d.out, d.models);
    // db[m, o] = sum_b dz[m, b, o]
    let params_bg = uniforms::Elem {
        n: u(d.y_len(), "n")?,
        rows: u(nb, "batch")?,
        cols: u(no, "out")?,
        models: u(m, "models")?,
        dst_off: u(at.b, "offset")?,
        ..Default::default()
    };
    g.dispatch(
        Kernel::BiasGrad,
        &params_bg,
        &[&dy.buffer, &grads.buffer],
        g.grid(m * no, 256),
    )?;
    // dW (out, in) = dz^T (out, B) x (B, in)
    gemm(
        g,
        Gemm {
            models: m,
            rows: no,
            cols: ni,
            depth: nb,
            act: Act::Identity,
            a: (0, 1, no, nb * no),
            b: (0, ni, 1, nb * ni),
            c_off: at.w,
            bias_off: None,
        },
        &dy.buffer,
        &x.buffer,
        ro,
        &grads.buffer,
    )?;
    Ok(())
}

/// `dy ← dy · act'(y)` in place.
fn act_backward(g: &GpuBackend, act: Act, y: &GpuBuf, dy: &mut GpuBuf) -> Result<()> {
    let p = uniforms::Elem {
        n: u(y.len, "n")?,
        act: act.code(),
        ..Default::default()
    };
    g.dispatch(
        Kernel::ActBackward,
        &p,
        &[&y.buffer, &dy.buffer],
        g.grid(y.len, 256),
    )
}

fn gather_params(d: &GatherDims, act: Act) -> Result<uniforms::Gather> {
    Ok(uniforms::Gather {
        n: u(d.batch, "N")?,
        inp: u(d.inp, "in")?,
        outp: u(d.out, "out")?,
        groups: u(d.groups, "groups")?,
        act: act.code(),
        ..Default::default()
    })
}

/// `dst[at + m] = scale · Σ src[m n..(m + 1) n]` for each of `models` blocks.
#[allow(clippy::too_many_arguments)]
fn reduce(
    g: &GpuBackend,
    models: usize,
    n: usize,
    src: &wgpu::Buffer,
    scale: f64,
    dst: &wgpu::Buffer,
    at: usize,
) -> Result<()> {
    let p = uniforms::Red {
        n: u(n, "n")?,
        out_at: u(at, "index")?,
        scale: scale as f32,
        ..Default::default()
    };
    g.dispatch(
        Kernel::ReduceFinal,
        &p,
        &[src, dst],
        [1, u(models, "models")?, 1],
    )
}

/// Columns per workgroup row of the pairwise grid (grid y = column chunks).
const COL_CHUNK: usize = 512;

/// Most column chunks of one pass.
const MAX_CHUNKS: usize = 64;

/// The buffers of one pairwise pass: rows, columns (and their labels), the gradient output.
struct PairBufs<'a> {
    rows_u: &'a wgpu::Buffer,
    cols_u: &'a wgpu::Buffer,
    rows_f: &'a wgpu::Buffer,
    cols_f: &'a wgpu::Buffer,
    rows_p: &'a wgpu::Buffer,
    cols_p: &'a wgpu::Buffer,
    du: &'a wgpu::Buffer,
}

/// One pass of `pairwise.wgsl` (rows against all columns), then the chunk sums into
/// `du = inv_pairs · Σ_chunks` and, if `loss` is given, `dst[at] = scale · Σ partial losses`.
#[allow(clippy::too_many_arguments)]
fn pair_pass(
    g: &GpuBackend,
    mode_cross: bool,
    n_rows: usize,
    n_cols: usize,
    dim: usize,
    spec: Option<&PairwiseSpec>,
    margin: f32,
    inv_pairs: f64,
    bufs: PairBufs<'_>,
    loss: Option<(&wgpu::Buffer, usize, f64)>,
) -> Result<()> {
    let groups = n_rows.div_ceil(64);
    if groups > g.max_groups as usize {
        return Err(EngineError::Invalid {
            kernel: "pairwise_margin",
            message: format!(
                "{n_rows} rows need {groups} workgroups, the device allows {}",
                g.max_groups
            ),
        });
    }
    let chunks = n_cols.div_ceil(COL_CHUNK).clamp(1, MAX_CHUNKS);
    let col_chunk = n_cols.div_ceil(chunks);
    let (delta, diff, hi, drop) = spec.map_or((0.0, 0.0, 0.0, 0.0), |s| {
        (
            s.delta,
            s.diff_margin,
            s.margin_hi,
            s.margin_hi - s.margin_lo,
        )
    });
    let p = uniforms::Pair {
        n_rows: u(n_rows, "rows")?,
        n_cols: u(n_cols, "cols")?,
        dim: u(dim, "dim")?,
        mode: mode_cross as u32,
        delta,
        diff,
        hi,
        drop,
        col_chunk: u(col_chunk, "chunk")?,
        write_loss: loss.is_some() as u32,
        margin,
        ..Default::default()
    };
    let partials = g.scratch(0, groups * chunks);
    let du_part = g.scratch(1, chunks * n_rows * dim);
    g.dispatch(
        Kernel::PairwiseRows,
        &p,
        &[
            bufs.rows_u,
            bufs.cols_u,
            bufs.rows_f,
            bufs.cols_f,
            bufs.rows_p,
            bufs.cols_p,
            &du_part,
            &partials,
        ],
        [groups as u32, chunks as u32, 1],
    )?;
    let n = n_rows * dim;
    let sum = uniforms::Elem {
        n: u(n, "n")?,
        rows: u(chunks, "chunks")?,
        tau: inv_pairs as f32,
        ..Default::default()
    };
    g.dispatch(
        Kernel::SumBlocks,
        &sum,
        &[&du_part, bufs.du],
        g.grid(n, 256),
    )?;
    if let Some((dst, at, scale)) = loss {
        reduce(g, 1, groups * chunks, &partials, scale, dst, at)?;
    }
    Ok(())
}

/// Per-model mean losses: one row of workgroups per model (grid y), partial sums per
/// workgroup, then one reduction workgroup per model.
#[allow(clippy::too_many_arguments)]
fn loss_kernel(
    g: &GpuBackend,
    kernel: Kernel,
    models: usize,
    n: usize,
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    grad: &wgpu::Buffer,
    out: &wgpu::Buffer,
    at: usize,
) -> Result<()> {
    let per_model = n.div_ceil(256);
    if per_model > g.max_groups as usize || models > g.max_groups as usize {
        return Err(EngineError::Invalid {
            kernel: kernel.entry(),
            message: format!(
                "{models} models of {n} elements exceed {} workgroups per dimension",
                g.max_groups
            ),
        });
    }
    let partials = g.scratch(0, models * per_model);
    g.dispatch(
        kernel,
        &uniforms::Loss {
            n: u(n, "n")?,
            ..Default::default()
        },
        &[x, y, grad, &partials],
        [per_model as u32, models as u32, 1],
    )?;
    reduce(g, models, per_model, &partials, 1.0 / n as f64, out, at)
}

/// One dispatch of a kernel with `N` buffer bindings, the first `n_in` read-only and the
/// rest read-write: `ins` and `outs` bound in order at the start of each, the rest to dummies.
fn padded<P: Uniform, const N: usize>(
    g: &GpuBackend,
    kernel: Kernel,
    p: &P,
    n_in: usize,
    ins: &[&wgpu::Buffer],
    outs: &[&wgpu::Buffer],
    groups: [u32; 3],
) -> Result<()> {
    debug_assert!(ins.len() <= n_in && !outs.is_empty() && outs.len() <= N - n_in);
    let (ro, rw) = g.dummies();
    let mut bufs = [rw; N];
    bufs[..n_in].fill(ro);
    bufs[..ins.len()].copy_from_slice(ins);
    bufs[n_in..n_in + outs.len()].copy_from_slice(outs);
    g.dispatch(kernel, p, &bufs, groups)
}

/// One dispatch of `baselines.wgsl` with `threads` threads: `ins` at the read-only bindings
/// 1–4 and `outs` at the read-write bindings 5–6, in order; the rest bound to dummies.
fn baseline(
    g: &GpuBackend,
    kernel: Kernel,
    p: uniforms::Base,
    ins: &[&wgpu::Buffer],
    outs: &[&wgpu::Buffer],
    threads: usize,
) -> Result<()> {
    padded::<_, 6>(g, kernel, &p, 4, ins, outs, g.grid(threads, 256))
}

/// One `sac.wgsl` dispatch: up to five inputs and three outputs (the rest bound to dummies),
/// over `groups` workgroups.
fn sac_pass(
    g: &GpuBackend,
    kernel: Kernel,
    p: uniforms::Sac,
    ins: &[&wgpu::Buffer],
    outs: &[&wgpu::Buffer],
    groups: [u32; 3],
) -> Result<()> {
    padded::<_, 8>(g, kernel, &p, 5, ins, outs, groups)
}

/// One dispatch of `norm_backward.wgsl` (the uniform of `rows × dim`), a thread per row.
fn norm_backward_pass(
    g: &GpuBackend,
    kernel: Kernel,
    rows: usize,
    dim: usize,
    bufs: [&wgpu::Buffer; 4],
) -> Result<()> {
    let p = uniforms::NormB {
        rows: u(rows, "rows")?,
        dim: u(dim, "dim")?,
        ..Default::default()
    };
    g.dispatch(kernel, &p, &bufs, g.grid(rows, 256))
}

/// One dispatch of `layout.wgsl` over `rows × (da + db)`, a thread per joined element.
fn layout_pass(
    g: &GpuBackend,
    kernel: Kernel,
    (rows, da, db): (usize, usize, usize),
    bufs: [&wgpu::Buffer; 4],
) -> Result<()> {
    let p = uniforms::Layout {
        rows: u(rows, "rows")?,
        da: u(da, "da")?,
        db: u(db, "db")?,
        ..Default::default()
    };
    g.dispatch(kernel, &p, &bufs, g.grid(rows * (da + db), 256))
}

/// One dispatch of an `elementwise.wgsl` entry with scalar `tau` over `n` elements.
fn scaled_pass(
    g: &GpuBackend,
    kernel: Kernel,
    n: usize,
    tau: f32,
    bufs: [&wgpu::Buffer; 2],
) -> Result<()> {
    let p = uniforms::Elem {
        n: u(n, "n")?,
        tau,
        ..Default::default()
    };
    g.dispatch(kernel, &p, &bufs, g.grid(n, 256))
}

/// A `sac.wgsl` elementwise entry over `n` outputs: one thread each, input `x`.
fn sac_elementwise(
    g: &GpuBackend,
    kernel: Kernel,
    n: usize,
    x: &GpuBuf,
    out: &mut GpuBuf,
) -> Result<()> {
    let p = uniforms::Sac {
        n: u(n, "n")?,
        ..Default::default()
    };
    sac_pass(g, kernel, p, &[&x.buffer], &[&out.buffer], g.grid(n, 256))
}

/// The `sac.wgsl` uniform of M agents × B transitions.
fn sac_dims(d: &PolicyDims) -> Result<uniforms::Sac> {
    Ok(uniforms::Sac {
        models: u(d.models, "M")?,
        batch: u(d.batch, "B")?,
        n: u(d.models * d.batch, "M · B")?,
        ..Default::default()
    })
}

/// The uniform of an elementwise pass over `n` elements with scalar `scale`, bound `bound`.
fn base_n(n: usize, scale: f32, bound: f32) -> Result<uniforms::Base> {
    Ok(uniforms::Base {
        n: u(n, "n")?,
        scale,
        bound,
        ..Default::default()
    })
}

/// The uniform of a pass over `rows × dim` (`n = rows · dim`).
fn base_rows(rows: usize, dim: usize, scale: f32, bound: f32) -> Result<uniforms::Base> {
    Ok(uniforms::Base {
        n: u(rows * dim, "rows · dim")?,
        rows: u(rows, "rows")?,
        dim: u(dim, "dim")?,
        scale,
        bound,
        ..Default::default()
    })
}

impl Backend for GpuBackend {
    type Buf = GpuBuf;
    type Idx = GpuIdx;

    fn name(&self) -> String {
        format!("wgpu {}", self.summary.short())
    }
    fn upload(&self, data: &[f32]) -> Result<GpuBuf> {
        Ok(GpuBuf {
            buffer: self.buffer(bytemuck::cast_slice(data)),
            len: data.len(),
        })
    }
    fn upload_u32(&self, data: &[u32]) -> Result<GpuIdx> {
        Ok(GpuIdx {
            buffer: self.buffer(bytemuck::cast_slice(data)),
            len: data.len(),
        })
    }
    fn zeros(&self, len: usize) -> Result<GpuBuf> {
        Ok(GpuBuf {
            buffer: self.device.create_buffer(&wgpu::BufferDescriptor {
                label: None,
                size: 4 * len.max(4) as u64,
                usage: USAGE,
                mapped_at_creation: false,
            }),
            len,
        })
    }
    fn write(&self, buf: &mut GpuBuf, data: &[f32]) -> Result<()> {
        checks::write(buf.len, data.len())?;
        // Work recorded so far must see the old contents: submit it before the write.
        self.submit()?;
        self.count(|t| {
            t.writes += 1;
            t.bytes_written += 4 * data.len() as u64;
        });
        self.queue
            .write_buffer(&buf.buffer, 0, bytemuck::cast_slice(data));
        Ok(())
    }
    fn read(&self, buf: &GpuBuf) -> Result<Vec<f32>> {
        if buf.len == 0 {
            return Ok(Vec::new());
        }
        let bytes = self.read_bytes(&buf.buffer, 4 * buf.len as u64)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }
    fn len(&self, buf: &GpuBuf) -> usize {
        buf.len
    }
    fn idx_len(&self, idx: &GpuIdx) -> usize {
        idx.len
    }
    fn sync(&self) -> Result<()> {
        let index = self.submit()?;
        self.wait(index)
    }
    fn flush(&self) -> Result<()> {
        self.submit().map(|_| ())
    }
    fn transfers(&self) -> crate::engine::Transfers {
        self.transfers.get()
    }
    fn copy(
        &self,
        src: &GpuBuf,
        src_at: usize,
        dst: &mut GpuBuf,
        dst_at: usize,
        len: usize,
    ) -> Result<()> {
        checks::copy(src.len, src_at, dst.len, dst_at, len)?;
        if len > 0 {
            self.with_encoder(|e| {
                e.copy_buffer_to_buffer(
                    &src.buffer,
                    4 * src_at as u64,
                    &dst.buffer,
                    4 * dst_at as u64,
                    4 * len as u64,
                )
            });
        }
        Ok(())
    }
    fn fill_zero(&self, buf: &mut GpuBuf) -> Result<()> {
        self.with_encoder(|e| e.clear_buffer(&buf.buffer, 0, None));
        Ok(())
    }

    fn linear_forward(
        &self,
        d: LinearDims,
        act: Act,
        x: &GpuBuf,
        params: &GpuBuf,
        at: ParamAt,
        y: &mut GpuBuf,
    ) -> Result<()> {
        checks::linear_forward(&d, x.len, params.len, at, y.len)?;
        let (nb, ni, no) = (d.batch, d.inp, d.out);
        gemm(
            self,
            Gemm {
                models: d.models,
                rows: nb,
                cols: no,
                depth: ni,
                act,
                a: (0, ni, 1, nb * ni),
                b: (at.w, 1, ni, no * ni),
                c_off: 0,
                bias_off: Some(at.b),
            },
            &x.buffer,
            &params.buffer,
            &params.buffer,
            &y.buffer,
        )
    }

    fn linear_backward(
        &self,
        d: LinearDims,
        act: Act,
        x: &GpuBuf,
        params: &GpuBuf,
        at: ParamAt,
        y: &GpuBuf,
        dy: &mut GpuBuf,
        grads: Option<&mut GpuBuf>,
        dx: Option<&mut GpuBuf>,
    ) -> Result<()> {
        checks::linear_backward(
            &d,
            x.len,
            params.len,
            at,
            y.len,
            dy.len,
            grads.as_ref().map(|b| b.len),
            dx.as_ref().map(|b| b.len),
        )?;
        let (nb, ni, no, m) = (d.batch, d.inp, d.out, d.models);
        if act != Act::Identity {
            act_backward(self, act, y, dy)?;
        }
        let (ro, _) = self.dummies();
        if let Some(grads) = grads {
            weight_grads(self, d, at, x, dy, grads, ro)?;
        }
        if let Some(dx) = dx {
            // dx (B, in) = dz (B, out) W (out, in)
            gemm(
                self,
                Gemm {
                    models: m,
                    rows: nb,
                    cols: ni,
                    depth: no,
                    act: Act::Identity,
                    a: (0, no, 1, nb * no),
                    b: (at.w, ni, 1, no * ni),
                    c_off: 0,
                    bias_off: None,
                },
                &dy.buffer,
                &params.buffer,
                ro,
                &dx.buffer,
            )?;
        }
        Ok(())
    }

    fn gather_linear_forward(
        &self,
        d: GatherDims,
        act: Act,
        x: &GpuBuf,
        groups: &GpuIdx,
        table: &GpuBuf,
        y: &mut GpuBuf,
    ) -> Result<()> {
        checks::gather_linear_forward(&d, x.len, groups.len, table.len, y.len, None)?;
        let p = gather_params(&d, act)?;
        self.dispatch(
            Kernel::GatherForward,
            &p,
            &[&x.buffer, &groups.buffer, &table.buffer, &y.buffer],
            self.grid(d.batch * d.out, 256),
        )
    }

    fn gather_linear_backward(
        &self,
        d: GatherDims,
        act: Act,
        x: &GpuBuf,
        groups: &GpuIdx,
        table: &GpuBuf,
        y: &GpuBuf,
        dy: &mut GpuBuf,
        dtable: &mut GpuBuf,
        dx: Option<&mut GpuBuf>,
    ) -> Result<()> {
        checks::gather_linear_backward(
            &d,
            x.len,
            groups.len,
            table.len,
            y.len,
            dy.len,
            dtable.len,
            dx.as_ref().map(|b| b.len),
            None,
        )?;
        if act != Act::Identity {
            act_backward(self, act, y, dy)?;
        }
        let p = gather_params(&d, act)?;
        self.dispatch(
            Kernel::GatherDtable,
            &p,
            &[&dy.buffer, &groups.buffer, &x.buffer, &dtable.buffer],
            self.grid(d.groups * d.row_len(), 256),
        )?;
        if let Some(dx) = dx {
            self.dispatch(
                Kernel::GatherDx,
                &p,
                &[&dy.buffer, &groups.buffer, &table.buffer, &dx.buffer],
                self.grid(d.batch * d.inp, 256),
            )?;
        }
        Ok(())
    }

    fn l2_normalize(
        &self,
        rows: usize,
        dim: usize,
        z: &GpuBuf,
        un: &mut GpuBuf,
        norms: &mut GpuBuf,
    ) -> Result<()> {
        checks::l2_normalize(rows, dim, z.len, un.len, norms.len)?;
        let p = uniforms::Norm {
            rows: u(rows, "rows")?,
            dim: u(dim, "dim")?,
            ..Default::default()
        };
        self.dispatch(
            Kernel::L2Normalize,
            &p,
            &[&z.buffer, &un.buffer, &norms.buffer],
            self.grid(rows, 256),
        )
    }

    fn l2_normalize_backward(
        &self,
        rows: usize,
        dim: usize,
        un: &GpuBuf,
        norms: &GpuBuf,
        du: &GpuBuf,
        dz: &mut GpuBuf,
    ) -> Result<()> {
        checks::l2_normalize_backward(rows, dim, un.len, norms.len, du.len, dz.len)?;
        let bufs = [&un.buffer, &norms.buffer, &du.buffer, &dz.buffer];
        norm_backward_pass(self, Kernel::L2NormalizeBackward, rows, dim, bufs)
    }

    fn rowwise_dot(
        &self,
        rows: usize,
        dim: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        checks::rowwise_dot(rows, dim, a.len, b.len, out.len)?;
        let (ro, _) = self.dummies();
        let bufs = [&a.buffer, &b.buffer, ro, &out.buffer];
        norm_backward_pass(self, Kernel::RowwiseDot, rows, dim, bufs)
    }

    fn pairwise_margin(
        &self,
        spec: &PairwiseSpec,
        un: &GpuBuf,
        factor: &GpuIdx,
        phase: &GpuBuf,
        du: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        checks::pairwise_margin(
            spec, un.len, factor.len, phase.len, du.len, loss.len, loss_at,
        )?;
        let pairs = spec.pairs() as f64;
        let bufs = PairBufs {
            rows_u: &un.buffer,
            cols_u: &un.buffer,
            rows_f: &factor.buffer,
            cols_f: &factor.buffer,
            rows_p: &phase.buffer,
            cols_p: &phase.buffer,
            du: &du.buffer,
        };
        // every pair is summed from both ends: the loss scale is 1 / 2P
        let l = Some((&loss.buffer, loss_at, 0.5 / pairs));
        pair_pass(
            self,
            false,
            spec.n,
            spec.n,
            spec.dim,
            Some(spec),
            0.0,
            1.0 / pairs,
            bufs,
            l,
        )
    }

    fn cross_margin(
        &self,
        spec: &CrossSpec,
        ua: &GpuBuf,
        ub: &GpuBuf,
        dua: &mut GpuBuf,
        dub: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        checks::cross_margin(spec, ua.len, ub.len, dua.len, dub.len, loss.len, loss_at)?;
        let inv = 1.0 / spec.pairs() as f64;
        let (ro, _) = self.dummies();
        fn side<'a>(
            ro: &'a wgpu::Buffer,
            rows: &'a GpuBuf,
            cols: &'a GpuBuf,
            du: &'a GpuBuf,
        ) -> PairBufs<'a> {
            PairBufs {
                rows_u: &rows.buffer,
                cols_u: &cols.buffer,
                rows_f: ro,
                cols_f: ro,
                rows_p: ro,
                cols_p: ro,
                du: &du.buffer,
            }
        }
        let (na, nb, d, m) = (spec.na, spec.nb, spec.dim, spec.margin);
        let l = Some((&loss.buffer, loss_at, inv));
        pair_pass(
            self,
            true,
            na,
            nb,
            d,
            None,
            m,
            inv,
            side(ro, ua, ub, dua),
            l,
        )?;
        pair_pass(
            self,
            true,
            nb,
            na,
            d,
            None,
            m,
            inv,
            side(ro, ub, ua, dub),
            None,
        )
    }

    fn mse(
        &self,
        models: usize,
        n: usize,
        pred: &GpuBuf,
        target: &GpuBuf,
        dpred: &mut GpuBuf,
        loss: &mut GpuBuf,
        at: usize,
    ) -> Result<()> {
        checks::mse(models, n, pred.len, target.len, dpred.len, loss.len, at)?;
        loss_kernel(
            self,
            Kernel::MsePartial,
            models,
            n,
            &pred.buffer,
            &target.buffer,
            &dpred.buffer,
            &loss.buffer,
            at,
        )
    }

    fn bce_logits(
        &self,
        models: usize,
        n: usize,
        logits: &GpuBuf,
        labels: &GpuBuf,
        dlogits: &mut GpuBuf,
        loss: &mut GpuBuf,
        at: usize,
    ) -> Result<()> {
        checks::bce_logits(models, n, logits.len, labels.len, dlogits.len, loss.len, at)?;
        loss_kernel(
            self,
            Kernel::BcePartial,
            models,
            n,
            &logits.buffer,
            &labels.buffer,
            &dlogits.buffer,
            &loss.buffer,
            at,
        )
    }

    fn mean(&self, models: usize, n: usize, x: &GpuBuf, out: &mut GpuBuf, at: usize) -> Result<()> {
        checks::mean(models, n, x.len, out.len, at)?;
        let (ro, rw) = self.dummies();
        loss_kernel(
            self,
            Kernel::MeanPartial,
            models,
            n,
            &x.buffer,
            ro,
            rw,
            &out.buffer,
            at,
        )
    }

    fn adam(
        &self,
        s: &AdamStep,
        params: &mut GpuBuf,
        grads: &GpuBuf,
        m: &mut GpuBuf,
        v: &mut GpuBuf,
    ) -> Result<()> {
        checks::adam(params.len, grads.len, m.len, v.len)?;
        let (c1, c2) = s.corrections();
        let p = uniforms::Adam {
            n: u(params.len, "n")?,
            lr: s.lr,
            beta1: s.beta1,
            beta2: s.beta2,
            eps: s.eps,
            weight_decay: s.weight_decay,
            c1,
            c2,
            ..Default::default()
        };
        self.dispatch(
            Kernel::Adam,
            &p,
            &[&params.buffer, &grads.buffer, &m.buffer, &v.buffer],
            self.grid(params.len, 256),
        )
    }

    fn polyak(&self, tau: f32, source: &GpuBuf, target: &mut GpuBuf) -> Result<()> {
        checks::polyak(source.len, target.len)?;
        let bufs = [&source.buffer, &target.buffer];
        scaled_pass(self, Kernel::Polyak, target.len, tau, bufs)
    }

    fn axpy(&self, n: usize, alpha: f32, x: &GpuBuf, y: &mut GpuBuf) -> Result<()> {
        checks::axpy(n, x.len, y.len)?;
        scaled_pass(self, Kernel::Axpy, n, alpha, [&x.buffer, &y.buffer])
    }

    fn policy_sample(
        &self,
        d: PolicyDims,
        draw: PolicyDraw,
        seeds: &GpuIdx,
        head: &GpuBuf,
        actions: &mut GpuBuf,
        noise: &mut GpuBuf,
        log_prob: &mut GpuBuf,
    ) -> Result<()> {
        checks::policy_sample(
            &d,
            seeds.len,
            head.len,
            actions.len,
            noise.len,
            log_prob.len,
        )?;
        let p = uniforms::Policy {
            rows: u(d.rows(), "rows")?,
            act_dim: u(d.act_dim, "A")?,
            batch: u(d.batch, "B")?,
            counter: draw.counter,
            deterministic: draw.deterministic as u32,
            ..Default::default()
        };
        self.dispatch(
            Kernel::PolicySample,
            &p,
            &[
                &head.buffer,
                &actions.buffer,
                &noise.buffer,
                &log_prob.buffer,
                &seeds.buffer,
            ],
            self.grid(d.rows(), 256),
        )
    }

    fn policy_backward(
        &self,
        d: PolicyDims,
        head: &GpuBuf,
        actions: &GpuBuf,
        noise: &GpuBuf,
        dactions: &GpuBuf,
        dlog_prob: &GpuBuf,
        dhead: &mut GpuBuf,
    ) -> Result<()> {
        checks::policy_backward(
            &d,
            head.len,
            actions.len,
            noise.len,
            dactions.len,
            dlog_prob.len,
            dhead.len,
        )?;
        let p = uniforms::PolicyB {
            rows: u(d.rows(), "rows")?,
            act_dim: u(d.act_dim, "A")?,
            ..Default::default()
        };
        self.dispatch(
            Kernel::PolicyBackward,
            &p,
            &[
                &head.buffer,
                &actions.buffer,
                &noise.buffer,
                &dactions.buffer,
                &dlog_prob.buffer,
                &dhead.buffer,
            ],
            self.grid(d.rows() * d.act_dim, 256),
        )
    }

    fn concat_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        checks::concat_cols(rows, da, db, a.len, b.len, out.len)?;
        let (_, rw) = self.dummies();
        let bufs = [&a.buffer, &b.buffer, &out.buffer, rw];
        layout_pass(self, Kernel::ConcatCols, (rows, da, db), bufs)
    }

    fn split_cols(
        &self,
        rows: usize,
        da: usize,
        db: usize,
        dout: &GpuBuf,
        grad_a: &mut GpuBuf,
        grad_b: &mut GpuBuf,
    ) -> Result<()> {
        checks::split_cols(rows, da, db, dout.len, grad_a.len, grad_b.len)?;
        let (ro, _) = self.dummies();
        let bufs = [&dout.buffer, ro, &grad_a.buffer, &grad_b.buffer];
        layout_pass(self, Kernel::SplitCols, (rows, da, db), bufs)
    }

    fn rowwise_dot_backward(
        &self,
        rows: usize,
        dim: usize,
        a: &GpuBuf,
        b: &GpuBuf,
        dout: &GpuBuf,
        da: &mut GpuBuf,
        db: &mut GpuBuf,
    ) -> Result<()> {
        checks::rowwise_dot_backward(rows, dim, a.len, b.len, dout.len, da.len, db.len)?;
        let (ro, _) = self.dummies();
        // da = dout · b, then db = dout · a
        for (other, grad) in [(b, da), (a, db)] {
            let bufs = [&other.buffer, &dout.buffer, ro, &grad.buffer];
            norm_backward_pass(self, Kernel::RowwiseScale, rows, dim, bufs)?;
        }
        Ok(())
    }

    fn vae_sample_kl(
        &self,
        rows: usize,
        dim: usize,
        mu: &GpuBuf,
        log_var: &GpuBuf,
        eps: &GpuBuf,
        z: &mut GpuBuf,
        kl: &mut GpuBuf,
    ) -> Result<()> {
        checks::vae_sample_kl(rows, dim, mu.len, log_var.len, eps.len, z.len, kl.len)?;
        baseline(
            self,
            Kernel::VaeSampleKl,
            base_rows(rows, dim, 0.0, LOG_VAR_CLAMP)?,
            &[&mu.buffer, &log_var.buffer, &eps.buffer],
            &[&z.buffer, &kl.buffer],
            rows,
        )
    }

    fn vae_sample_kl_backward(
        &self,
        rows: usize,
        dim: usize,
        w_kl: f32,
        mu: &GpuBuf,
        log_var: &GpuBuf,
        eps: &GpuBuf,
        dz: &GpuBuf,
        dmu: &mut GpuBuf,
        dlog_var: &mut GpuBuf,
    ) -> Result<()> {
        checks::vae_sample_kl_backward(
            rows,
            dim,
            mu.len,
            log_var.len,
            eps.len,
            dz.len,
            dmu.len,
            dlog_var.len,
        )?;
        baseline(
            self,
            Kernel::VaeSampleKlBackward,
            base_rows(rows, dim, w_kl, LOG_VAR_CLAMP)?,
            &[&mu.buffer, &log_var.buffer, &eps.buffer, &dz.buffer],
            &[&dmu.buffer, &dlog_var.buffer],
            rows * dim,
        )
    }

    fn clamp_with_mask(
        &self,
        n: usize,
        bound: f32,
        x: &mut GpuBuf,
        mask: &mut GpuBuf,
    ) -> Result<()> {
        checks::clamp_with_mask(n, x.len, mask.len)?;
        baseline(
            self,
            Kernel::ClampWithMask,
            base_n(n, 0.0, bound)?,
            &[],
            &[&x.buffer, &mask.buffer],
            n,
        )
    }

    fn tanh_slope(&self, n: usize, h: &GpuBuf, s: &mut GpuBuf) -> Result<()> {
        checks::tanh_slope(n, h.len, s.len)?;
        baseline(
            self,
            Kernel::TanhSlope,
            base_n(n, 0.0, 0.0)?,
            &[&h.buffer],
            &[&s.buffer],
            n,
        )
    }

    fn tanh_slope_backward(
        &self,
        n: usize,
        h: &GpuBuf,
        s_bar: &GpuBuf,
        a_bar: &mut GpuBuf,
    ) -> Result<()> {
        checks::tanh_slope_backward(n, h.len, s_bar.len, a_bar.len)?;
        baseline(
            self,
            Kernel::TanhSlopeBackward,
            base_n(n, 0.0, 0.0)?,
            &[&h.buffer, &s_bar.buffer],
            &[&a_bar.buffer],
            n,
        )
    }

    fn mul(&self, n: usize, a: &GpuBuf, b: &GpuBuf, out: &mut GpuBuf) -> Result<()> {
        checks::mul(n, a.len, b.len, out.len)?;
        baseline(
            self,
            Kernel::Mul,
            base_n(n, 0.0, 0.0)?,
            &[&a.buffer, &b.buffer],
            &[&out.buffer],
            n,
        )
    }

    fn add_mul(&self, n: usize, alpha: f32, a: &GpuBuf, b: &GpuBuf, y: &mut GpuBuf) -> Result<()> {
        checks::add_mul(n, a.len, b.len, y.len)?;
        baseline(
            self,
            Kernel::AddMul,
            base_n(n, alpha, 0.0)?,
            &[&a.buffer, &b.buffer],
            &[&y.buffer],
            n,
        )
    }

    fn scale(&self, n: usize, alpha: f32, x: &mut GpuBuf) -> Result<()> {
        checks::scale(n, x.len)?;
        baseline(
            self,
            Kernel::Scale,
            base_n(n, alpha, 0.0)?,
            &[],
            &[&x.buffer],
            n,
        )
    }

    fn penalty_outer(
        &self,
        rows: usize,
        dim: usize,
        weight: f32,
        g: &GpuBuf,
        gbar: &mut GpuBuf,
        loss: &mut GpuBuf,
        loss_at: usize,
    ) -> Result<()> {
        checks::penalty_outer(rows, dim, g.len, gbar.len, loss.len, loss_at)?;
        // (‖g_i‖ − 1)² per row into the partials, then their mean into the loss slot
        let partials = self.scratch(0, rows);
        baseline(
            self,
            Kernel::PenaltyOuter,
            base_rows(rows, dim, weight, 0.0)?,
            &[&g.buffer],
            &[&gbar.buffer, &partials],
            rows,
        )?;
        reduce(
            self,
            1,
            rows,
            &partials,
            1.0 / rows as f64,
            &loss.buffer,
            loss_at,
        )
    }

    fn lerp_rows(
        &self,
        rows: usize,
        dim: usize,
        alpha: &GpuBuf,
        a: &GpuBuf,
        b: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        checks::lerp_rows(rows, dim, alpha.len, a.len, b.len, out.len)?;
        baseline(
            self,
            Kernel::LerpRows,
            base_rows(rows, dim, 0.0, 0.0)?,
            &[&alpha.buffer, &a.buffer, &b.buffer],
            &[&out.buffer],
            rows * dim,
        )
    }

    fn smooth_target_actions(
        &self,
        n: usize,
        sigma: f32,
        clip: f32,
        actions: &GpuBuf,
        noise: &GpuBuf,
        out: &mut GpuBuf,
    ) -> Result<()> {
        checks::smooth_target_actions(n, actions.len, noise.len, out.len)?;
        baseline(
            self,
            Kernel::SmoothTargetActions,
            base_n(n, sigma, clip)?,
            &[&actions.buffer, &noise.buffer],
            &[&out.buffer],
            n,
        )
    }

    fn sf_td_target(
        &self,
        rows: usize,
        dim: usize,
        phi: &GpuBuf,
        next1: &GpuBuf,
        next2: &GpuBuf,
        discount: &GpuBuf,
        y: &mut GpuBuf,
    ) -> Result<()> {
        checks::sf_td_target(
            rows,
            dim,
            phi.len,
            next1.len,
            next2.len,
            discount.len,
            y.len,
        )?;
        baseline(
            self,
            Kernel::SfTdTarget,
            base_rows(rows, dim, 0.0, 0.0)?,
            &[&phi.buffer, &next1.buffer, &next2.buffer, &discount.buffer],
            &[&y.buffer],
            rows * dim,
        )
    }

    fn exp(&self, n: usize, x: &GpuBuf, out: &mut GpuBuf) -> Result<()> {
        checks::exp(n, x.len, out.len)?;
        sac_elementwise(self, Kernel::ExpElems, n, x, out)
    }

    fn sac_td_target(
        &self,
        d: PolicyDims,
        gamma: f32,
        q_next: &GpuBuf,
        logp_next: &GpuBuf,
        alpha: &GpuBuf,
        rewards: &GpuBuf,
        not_done: &GpuBuf,
        y: &mut GpuBuf,
    ) -> Result<()> {
        let bs = d.batch;
        checks::sac_td_target(
            &d,
            [
                q_next.len,
                logp_next.len,
                alpha.len,
                rewards.len,
                not_done.len,
                y.len,
            ],
        )?;
        let p = uniforms::Sac {
            gamma,
            ..sac_dims(&d)?
        };
        sac_pass(
            self,
            Kernel::SacTdTarget,
            p,
            &[
                &q_next.buffer,
                &logp_next.buffer,
                &alpha.buffer,
                &rewards.buffer,
                &not_done.buffer,
            ],
            &[&y.buffer],
            self.grid(d.models * bs, 256),
        )
    }

    fn sac_critic_grad(
        &self,
        d: PolicyDims,
        q: &GpuBuf,
        y: &GpuBuf,
        dq: &mut GpuBuf,
        critic_loss: &mut GpuBuf,
        q_mean: &mut GpuBuf,
    ) -> Result<()> {
        checks::sac_critic_grad(&d, [q.len, y.len, dq.len, critic_loss.len, q_mean.len])?;
        sac_pass(
            self,
            Kernel::SacCriticGrad,
            sac_dims(&d)?,
            &[&q.buffer, &y.buffer],
            &[&dq.buffer, &critic_loss.buffer, &q_mean.buffer],
            [u(d.models, "M")?, 1, 1],
        )
    }

    fn sac_actor_grad(
        &self,
        d: PolicyDims,
        q_pi: &GpuBuf,
        logp_pi: &GpuBuf,
        alpha: &GpuBuf,
        dq: &mut GpuBuf,
        dlogp: &mut GpuBuf,
        actor_loss: &mut GpuBuf,
    ) -> Result<()> {
        checks::sac_actor_grad(
            &d,
            [
                q_pi.len,
                logp_pi.len,
                alpha.len,
                dq.len,
                dlogp.len,
                actor_loss.len,
            ],
        )?;
        sac_pass(
            self,
            Kernel::SacActorGrad,
            sac_dims(&d)?,
            &[&q_pi.buffer, &logp_pi.buffer, &alpha.buffer],
            &[&dq.buffer, &dlogp.buffer, &actor_loss.buffer],
            [u(d.models, "M")?, 1, 1],
        )
    }

    fn entropy_coef_step(
        &self,
        d: PolicyDims,
        step: u32,
        lr: f32,
        target_entropy: f32,
        logp_pi: &GpuBuf,
        log_alpha: &mut GpuBuf,
        adam: &mut GpuBuf,
        alpha_loss: &mut GpuBuf,
    ) -> Result<()> {
        checks::entropy_coef_step(&d, [logp_pi.len, log_alpha.len, adam.len, alpha_loss.len])?;
        let p = uniforms::Sac {
            step,
            lr,
            target_entropy,
            ..sac_dims(&d)?
        };
        sac_pass(
            self,
            Kernel::EntropyCoefStep,
            p,
            &[&logp_pi.buffer],
            &[&log_alpha.buffer, &adam.buffer, &alpha_loss.buffer],
            [u(d.models, "M")?, 1, 1],
        )
    }

    fn add_halves(&self, n: usize, x: &GpuBuf, out: &mut GpuBuf) -> Result<()> {
        checks::add_halves(n, x.len, out.len)?;
        sac_elementwise(self, Kernel::AddHalves, n, x, out)
    }
}
