//! The fast inference path: the trained Inter-M network run outside burn, for the CPU.
//!
//! [`FastInterM::from_burn`] reads a trained [`InterM`]'s weights once and lays them out for
//! inference:
//! - the code embedding and its projection folded into one `(|C| + 2, W)` lookup table;
//! - every block's AdaLN modulation and the head's in one matrix (one product a forward);
//! - q, k, v of each attention in one `(W, 3W)` matrix; spatial and temporal attention's six
//!   projections in one `(W, 6W)` and their two output projections stacked into one `(2W, W)`
//!   (their results are summed, so one product over `[spatial | temporal]` does both);
//! - biases written into the output before the product accumulates onto them.
//!
//! The forward keeps tokens in one `(B, L, W)` row-major buffer and never permutes it: the
//! spatial (5 tokens), temporal (n tokens) and cross attention read their rows through strides.
//! LayerNorm + modulation, GELU, SiLU, softmax and the gated residuals are single passes
//! ([`kernels`], AVX2 + FMA where the CPU has them). Matrix products are the `gemm` crate's
//! (what burn-flex uses), threaded on rayon's current pool for the large ones; attention runs
//! one task per (example, head) on the same pool.
//!
//! It computes exactly what [`InterM::forward`] computes (same order of sub-layers, f32
//! throughout); results differ by float rounding only. The parity tests in `tests/fast.rs`
//! hold the tolerance.

pub mod kernels;

use burn::nn::Linear;
use burn::nn::attention::MultiHeadAttention;
use burn::tensor::Tensor;
use rayon::prelude::*;

use crate::backend::f32_values;
use crate::error::ModelError;
use crate::flow::{LogitsModel, StepLogits};
use crate::net::{BLOCK_MODULATIONS, FeedForward, InterM, InterMBlock, LN_EPS, TokenGrid};
use kernels::{DstMat, SrcMat};

/// A dense layer `y = x W + b`, `W` row-major `(d_in, d_out)`.
#[derive(Debug, Clone)]
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    d_in: usize,
    d_out: usize,
}

/// A trained parameter's values; NaN or infinite weights are refused.
fn values<const D: usize>(t: Tensor<D>, what: &'static str) -> Result<Vec<f32>, ModelError> {
    let v = f32_values(t, what)?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(ModelError::NonFiniteInput { what });
    }
    Ok(v)
}

impl Dense {
    fn from_linear(l: &Linear, what: &'static str) -> Result<Self, ModelError> {
        let w = l.weight.val();
        let [d_in, d_out] = w.dims();
        let b = match &l.bias {
            Some(b) => values(b.val(), what)?,
            None => vec![0.0; d_out],
        };
        Ok(Self {
            w: values(w, what)?,
            b,
            d_in,
            d_out,
        })
    }

    /// Side by side along the outputs: `x [W1 | W2 | ..]`.
    fn concat_outputs(parts: &[Dense]) -> Result<Self, ModelError> {
        let d_in = parts.first().map_or(0, |p| p.d_in);
        if parts.iter().any(|p| p.d_in != d_in) {
            return Err(ModelError::TensorShape {
                what: "fast path fused layer inputs",
                expected: format!("{d_in} each"),
                got: format!("{:?}", parts.iter().map(|p| p.d_in).collect::<Vec<_>>()),
            });
        }
        let d_out: usize = parts.iter().map(|p| p.d_out).sum();
        let mut w = Vec::with_capacity(d_in * d_out);
        for r in 0..d_in {
            for p in parts {
                w.extend_from_slice(&p.w[r * p.d_out..(r + 1) * p.d_out]);
            }
        }
        let b = parts.iter().flat_map(|p| p.b.iter().copied()).collect();
        Ok(Self { w, b, d_in, d_out })
    }

    /// Stacked along the inputs, biases summed: `[x1 | x2] [W1; W2] = x1 W1 + x2 W2`.
    fn stack_inputs(a: &Dense, b: &Dense) -> Result<Self, ModelError> {
        if a.d_out != b.d_out {
            return Err(ModelError::ShapeMismatch {
                what: "fast path stacked layer outputs",
                expected: a.d_out,
                got: b.d_out,
            });
        }
        let mut w = a.w.clone();
        w.extend_from_slice(&b.w);
        Ok(Self {
            w,
            b: a.b.iter().zip(&b.b).map(|(x, y)| x + y).collect(),
            d_in: a.d_in + b.d_in,
            d_out: a.d_out,
        })
    }

    /// `out (rows, d_out) = x (rows, d_in) W + b`.
    fn apply(&self, x: &[f32], rows: usize, out: &mut Vec<f32>) -> Result<(), ModelError> {
        out.clear();
        out.reserve(rows * self.d_out);
        for _ in 0..rows {
            out.extend_from_slice(&self.b);
        }
        kernels::gemm(
            DstMat {
                data: out,
                rows,
                cols: self.d_out,
                rs: self.d_out,
            },
            SrcMat::rows(x, rows, self.d_in, self.d_in),
            SrcMat::rows(&self.w, self.d_in, self.d_out, self.d_out),
            1.0,
            true,
            true,
        )
    }
}

fn attention_layers(a: &MultiHeadAttention, what: &'static str) -> Result<[Dense; 4], ModelError> {
    Ok([
        Dense::from_linear(&a.query, what)?,
        Dense::from_linear(&a.key, what)?,
        Dense::from_linear(&a.value, what)?,
        Dense::from_linear(&a.output, what)?,
    ])
}

#[derive(Debug, Clone)]
struct Ffn {
    up: Dense,
    down: Dense,
}

impl Ffn {
    fn from_burn(f: &FeedForward) -> Result<Self, ModelError> {
        Ok(Self {
            up: Dense::from_linear(&f.up, "fast path FFN")?,
            down: Dense::from_linear(&f.down, "fast path FFN")?,
        })
    }
}

#[derive(Debug, Clone)]
struct FastBlock {
    global_qkv: Dense,
    global_out: Dense,
    ffn_global: Ffn,
    /// `[q k v]` of spatial then of temporal attention: `(W, 6W)`.
    st_qkv: Dense,
    /// Spatial's output projection stacked on temporal's: `(2W, W)`.
    st_out: Dense,
    cross_q: Dense,
    cross_kv: Dense,
    cross_out: Dense,
    ffn_out: Ffn,
}

impl FastBlock {
    fn from_burn(b: &InterMBlock) -> Result<Self, ModelError> {
        let [gq, gk, gv, go] = attention_layers(&b.global_attn, "fast path global attention")?;
        let [sq, sk, sv, so] = attention_layers(&b.spatial_attn, "fast path spatial attention")?;
        let [tq, tk, tv, to] = attention_layers(&b.temporal_attn, "fast path temporal attention")?;
        let [cq, ck, cv, co] = attention_layers(&b.cross_attn, "fast path cross attention")?;
        Ok(Self {
            global_qkv: Dense::concat_outputs(&[gq, gk, gv])?,
            global_out: go,
            ffn_global: Ffn::from_burn(&b.ffn_global)?,
            st_qkv: Dense::concat_outputs(&[sq, sk, sv, tq, tk, tv])?,
            st_out: Dense::stack_inputs(&so, &to)?,
            cross_q: cq,
            cross_kv: Dense::concat_outputs(&[ck, cv])?,
            cross_out: co,
            ffn_out: Ffn::from_burn(&b.ffn_out)?,
        })
    }
}

/// The trained Inter-M network laid out for CPU inference (see the module docs).
#[derive(Debug, Clone)]
pub struct FastInterM {
    width: usize,
    heads: usize,
    codebook: usize,
    latent_joints: usize,
    text_dim: usize,
    max_latent_steps: usize,
    /// `(|C| + 2, W)`: code embedding times its projection, plus the projection's bias.
    embed_table: Vec<f32>,
    /// `(2, max_latent_steps x j, W)`: the 2D grid encoding plus the role embedding of each
    /// role (condition, generated), for the longest grid; a shorter grid's is its prefix
    /// (time-major), so no forward recomputes it.
    positions: Vec<f32>,
    text_proj: Dense,
    null_text: Vec<f32>,
    time_in: Dense,
    time_out: Dense,
    /// Every block's `(shift, scale, gate) x 5` then the head's `(shift, scale)`.
    modulation: Dense,
    blocks: Vec<FastBlock>,
    head_in: Dense,
    head_out: Dense,
}

/// One forward's input; token grids `(B, n, j)` flat, text `(B, text_dim)`, `keep` and `t`
/// `(B)`.
#[derive(Debug, Clone, Copy)]
pub struct FastInput<'a> {
    pub x_t: &'a [u32],
    pub z_cond: &'a [u32],
    pub text: &'a [f32],
    /// 1 keeps the text, 0 replaces it with the learned null text (CFG's unconditional half).
    pub keep: &'a [f32],
    pub t: &'a [f32],
    pub batch: usize,
    pub steps: usize,
}

/// Scratch buffers of one forward, reused between sub-layers.
#[derive(Debug, Default)]
struct Scratch {
    x: Vec<f32>,
    wide: Vec<f32>,
    proj: Vec<f32>,
    ctx: Vec<f32>,
    rows: Vec<f32>,
}

impl FastInterM {
    /// Read `net`'s weights (any backend) into the fast layout.
    pub fn from_burn(net: &InterM) -> Result<Self, ModelError> {
        let w = net.width;
        let heads = net
            .blocks
            .first()
            .map_or(1, |b| b.global_attn.n_heads)
            .max(1);
        let code = values(net.code_embedding.weight.val(), "fast path code embedding")?;
        let proj = Dense::from_linear(&net.code_proj, "fast path code projection")?;
        let n_codes = net.codebook_size + 2;
        let mut embed_table = Vec::new();
        proj.apply(&code, n_codes, &mut embed_table)?;
        let mut mods: Vec<Dense> = net
            .blocks
            .iter()
            .map(|b| Dense::from_linear(&b.modulation, "fast path modulation"))
            .collect::<Result<_, _>>()?;
        mods.push(Dense::from_linear(
            &net.head_modulation,
            "fast path head modulation",
        )?);
        let roles = values(net.role_embedding.val(), "fast path role embedding")?;
        let grid = crate::net::grid_encoding(net.max_latent_steps, net.latent_joints, w);
        let positions = roles
            .chunks_exact(w)
            .flat_map(|role| {
                grid.chunks_exact(w)
                    .flat_map(move |g| g.iter().zip(role).map(|(g, r)| g + r))
            })
            .collect();
        Ok(Self {
            width: w,
            heads,
            codebook: net.codebook_size,
            latent_joints: net.latent_joints,
            text_dim: net.text_dim,
            max_latent_steps: net.max_latent_steps,
            embed_table,
            positions,
            text_proj: Dense::from_linear(&net.text_proj, "fast path text projection")?,
            null_text: values(net.null_text.val(), "fast path null text")?,
            time_in: Dense::from_linear(&net.time_in, "fast path time embedding")?,
            time_out: Dense::from_linear(&net.time_out, "fast path time embedding")?,
            modulation: Dense::concat_outputs(&mods)?,
            blocks: net
                .blocks
                .iter()
                .map(FastBlock::from_burn)
                .collect::<Result<_, _>>()?,
            head_in: Dense::from_linear(&net.head_in, "fast path head")?,
            head_out: Dense::from_linear(&net.head_out, "fast path head")?,
        })
    }

    pub fn codebook_size(&self) -> usize {
        self.codebook
    }

    pub fn latent_joints(&self) -> usize {
        self.latent_joints
    }

    pub fn text_dim(&self) -> usize {
        self.text_dim
    }

    fn check(&self, input: &FastInput<'_>) -> Result<(), ModelError> {
        let (b, n, j) = (input.batch, input.steps, self.latent_joints);
        if b == 0 || n == 0 || n > self.max_latent_steps {
            return Err(ModelError::TensorShape {
                what: "fast Inter-M token grid",
                expected: format!("(B > 0, 1..={}, {j})", self.max_latent_steps),
                got: format!("{:?}", [b, n, j]),
            });
        }
        let lens = [
            ("fast Inter-M x_t", input.x_t.len(), b * n * j),
            ("fast Inter-M z_cond", input.z_cond.len(), b * n * j),
            ("fast Inter-M text", input.text.len(), b * self.text_dim),
            ("fast Inter-M text keep", input.keep.len(), b),
            ("fast Inter-M time", input.t.len(), b),
        ];
        for (what, got, expected) in lens {
            if got != expected {
                return Err(ModelError::ShapeMismatch {
                    what,
                    expected,
                    got,
                });
            }
        }
        for (what, tokens) in [
            ("fast Inter-M x_t", input.x_t),
            ("fast Inter-M z_cond", input.z_cond),
        ] {
            if let Some((index, &token)) = tokens
                .iter()
                .enumerate()
                .find(|&(_, &t)| t as usize >= self.codebook)
            {
                return Err(ModelError::TokenOutOfRange {
                    what,
                    index,
                    token,
                    vocab: self.codebook,
                });
            }
        }
        for (what, v) in [
            ("fast Inter-M text", input.text),
            ("fast Inter-M text keep", input.keep),
            ("fast Inter-M time", input.t),
        ] {
            if v.iter().any(|x| !x.is_finite()) {
                return Err(ModelError::NonFiniteInput { what });
            }
        }
        Ok(())
    }

    /// Text + time conditioning `(B, W)`, as [`InterM`]'s.
    fn conditioning(&self, input: &FastInput<'_>) -> Result<Vec<f32>, ModelError> {
        let (b, w, td) = (input.batch, self.width, self.text_dim);
        let mut text = vec![0.0f32; b * td];
        for e in 0..b {
            let keep = input.keep[e];
            for i in 0..td {
                text[e * td + i] =
                    input.text[e * td + i] * keep + self.null_text[i] * (-keep + 1.0);
            }
        }
        let half = w / 2;
        let freqs: Vec<f32> = (0..half)
            .map(|i| (-(10_000f32.ln()) * i as f32 / half as f32).exp())
            .collect();
        let mut temb = vec![0.0f32; b * w];
        for e in 0..b {
            let t = input.t[e] * 1000.0;
            for (i, f) in freqs.iter().enumerate() {
                let arg = t * f;
                temb[e * w + i] = arg.sin();
                temb[e * w + half + i] = arg.cos();
            }
        }
        let mut hidden = Vec::new();
        self.time_in.apply(&temb, b, &mut hidden)?;
        let mut act = vec![0.0; hidden.len()];
        kernels::silu_into(&hidden, &mut act);
        let mut tproj = Vec::new();
        self.time_out.apply(&act, b, &mut tproj)?;
        let mut c = Vec::new();
        self.text_proj.apply(&text, b, &mut c)?;
        for (c, t) in c.iter_mut().zip(&tproj) {
            *c += t;
        }
        Ok(c)
    }

    /// Logits of `z1` for the generated person, `(B, n, j, |C|)` flat.
    pub fn forward(&self, input: FastInput<'_>) -> Result<Vec<f32>, ModelError> {
        // On a worker of rayon's current pool, so the ~150 parallel sections of a forward fork
        // from inside the pool (cheap) instead of each being injected from outside (measured
        // 2-3 % of the paper forward).
        rayon::scope(|_| self.forward_on_pool(input))
    }

    fn forward_on_pool(&self, input: FastInput<'_>) -> Result<Vec<f32>, ModelError> {
        self.check(&input)?;
        let (b, n, j, w) = (input.batch, input.steps, self.latent_joints, self.width);
        let per = n * j;
        let len = 2 * per + 1;
        let role_len = self.max_latent_steps * j * w;
        let mut h = vec![0.0f32; b * len * w];
        for e in 0..b {
            for i in 0..len {
                let (id, pos) = if i < per {
                    (input.z_cond[e * per + i] as usize, Some((i, 0)))
                } else if i == per {
                    (self.codebook, None)
                } else {
                    (
                        input.x_t[e * per + i - per - 1] as usize,
                        Some((i - per - 1, 1)),
                    )
                };
                let row = &mut h[(e * len + i) * w..(e * len + i + 1) * w];
                row.copy_from_slice(&self.embed_table[id * w..(id + 1) * w]);
                if let Some((p, role)) = pos {
                    let at = role * role_len + p * w;
                    for (v, q) in row.iter_mut().zip(&self.positions[at..at + w]) {
                        *v += q;
                    }
                }
            }
        }
        let c = self.conditioning(&input)?;
        let mut silu_c = vec![0.0; c.len()];
        kernels::silu_into(&c, &mut silu_c);
        let mut mods = Vec::new();
        self.modulation.apply(&silu_c, b, &mut mods)?;
        let stride = self.modulation.d_out;
        let mut s = Scratch::default();
        for (k, block) in self.blocks.iter().enumerate() {
            let at = |e: usize, sub: usize, part: usize| {
                let o = e * stride + (k * 3 * BLOCK_MODULATIONS + 3 * sub + part) * w;
                &mods[o..o + w]
            };
            self.block(block, &mut h, &at, (b, n, j), &mut s)?;
        }
        // Head on the generated person's tokens.
        let mut gen_rows = Vec::with_capacity(b * per * w);
        for e in 0..b {
            gen_rows.extend_from_slice(&h[(e * len + per + 1) * w..(e + 1) * len * w]);
        }
        self.head_in.apply(&gen_rows, b * per, &mut s.proj)?;
        kernels::gelu_inplace(&mut s.proj);
        s.x.resize(b * per * w, 0.0);
        let head_at = self.blocks.len() * 3 * BLOCK_MODULATIONS * w;
        for e in 0..b {
            let o = e * stride + head_at;
            let rows = e * per * w..(e + 1) * per * w;
            kernels::layer_norm_rows(
                &s.proj[rows.clone()],
                &mut s.x[rows],
                w,
                LN_EPS as f32,
                Some((&mods[o..o + w], &mods[o + w..o + 2 * w])),
            );
        }
        let mut logits = Vec::new();
        self.head_out.apply(&s.x, b * per, &mut logits)?;
        Ok(logits)
    }

    /// Conditional and unconditional (text dropped) logits for CFG, batched in one forward.
    pub fn forward_guided(
        &self,
        x_t: &[u32],
        z_cond: &[u32],
        text: &[f32],
        t: &[f32],
        grid: TokenGrid,
    ) -> Result<(Vec<f32>, Vec<f32>), ModelError> {
        let b = grid.batch;
        let keep: Vec<f32> = (0..2 * b).map(|i| if i < b { 1.0 } else { 0.0 }).collect();
        let mut logits = self.forward(FastInput {
            x_t: &[x_t, x_t].concat(),
            z_cond: &[z_cond, z_cond].concat(),
            text: &[text, text].concat(),
            keep: &keep,
            t: &[t, t].concat(),
            batch: 2 * b,
            steps: grid.steps,
        })?;
        let uncond = logits.split_off(logits.len() / 2);
        Ok((logits, uncond))
    }

    /// LayerNorm (+ modulation of example `e`) of `rows` rows of `src` picked by `row_of`
    /// into `out`, `(rows, W)`.
    #[allow(clippy::type_complexity)] // a type alias would fix the closure's lifetime to 'static
    fn gather_norm<'m>(
        &self,
        src: &[f32],
        rows: usize,
        row_of: &(dyn Fn(usize) -> (usize, usize) + Sync),
        modulation: Option<&(dyn Fn(usize) -> (&'m [f32], &'m [f32]) + Sync)>,
        gathered: &mut Vec<f32>,
        out: &mut Vec<f32>,
    ) {
        let w = self.width;
        gathered.clear();
        for r in 0..rows {
            let (row, _) = row_of(r);
            gathered.extend_from_slice(&src[row * w..(row + 1) * w]);
        }
        out.resize(rows * w, 0.0);
        let chunk = 16;
        out.par_chunks_mut(chunk * w)
            .zip(gathered.par_chunks(chunk * w))
            .enumerate()
            .for_each(|(ci, (o, x))| {
                for (ri, (o, x)) in o.chunks_mut(w).zip(x.chunks(w)).enumerate() {
                    let (_, e) = row_of(ci * chunk + ri);
                    let m = modulation.map(|f| f(e));
                    kernels::layer_norm_rows(x, o, w, LN_EPS as f32, m);
                }
            });
    }

    /// `dst[row_of(r)] += gate(e) * src[r]`.
    fn scatter_gated<'m>(
        &self,
        dst: &mut [f32],
        src: &[f32],
        rows: usize,
        row_of: &(dyn Fn(usize) -> (usize, usize) + Sync),
        gate: &dyn Fn(usize) -> &'m [f32],
    ) {
        let w = self.width;
        for r in 0..rows {
            let (row, e) = row_of(r);
            kernels::gated_add_rows(
                &mut dst[row * w..(row + 1) * w],
                &src[r * w..(r + 1) * w],
                gate(e),
                w,
            );
        }
    }

    #[allow(clippy::too_many_arguments)] // the block's state, passed down
    fn ffn<'m>(
        &self,
        f: &Ffn,
        h: &mut [f32],
        rows: usize,
        at: &(dyn Fn(usize, usize, usize) -> &'m [f32] + Sync),
        sub: usize,
        len: usize,
        s: &mut Scratch,
    ) -> Result<(), ModelError> {
        let all = |r: usize| (r, r / len);
        let m = |e: usize| (at(e, sub, 0), at(e, sub, 1));
        self.gather_norm(h, rows, &all, Some(&m), &mut s.rows, &mut s.x);
        f.up.apply(&s.x, rows, &mut s.wide)?;
        s.wide
            .par_chunks_mut(16 * f.up.d_out)
            .for_each(kernels::gelu_inplace);
        f.down.apply(&s.wide, rows, &mut s.proj)?;
        self.scatter_gated(h, &s.proj, rows, &all, &|e| at(e, sub, 2));
        Ok(())
    }

    fn block<'m>(
        &self,
        blk: &FastBlock,
        h: &mut [f32],
        at: &(dyn Fn(usize, usize, usize) -> &'m [f32] + Sync),
        (b, n, j): (usize, usize, usize),
        s: &mut Scratch,
    ) -> Result<(), ModelError> {
        let w = self.width;
        let per = n * j;
        let len = 2 * per + 1;
        let heads = self.heads;
        let dk = w / heads;
        let scale = 1.0 / (dk as f32).sqrt();
        let all = |r: usize| (r, r / len);

        // 1. Global self-attention over all tokens.
        let m0 = |e: usize| (at(e, 0, 0), at(e, 0, 1));
        self.gather_norm(h, b * len, &all, Some(&m0), &mut s.rows, &mut s.x);
        blk.global_qkv.apply(&s.x, b * len, &mut s.wide)?;
        s.ctx.resize(b * len * w, 0.0);
        attention(
            Qkv::fused(&s.wide, w, 3 * w),
            &Group::consecutive(b, len),
            (len, len, heads, dk, scale),
            &mut s.ctx,
            w,
        )?;
        blk.global_out.apply(&s.ctx, b * len, &mut s.proj)?;
        self.scatter_gated(h, &s.proj, b * len, &all, &|e| at(e, 0, 2));
        self.ffn(&blk.ffn_global, h, b * len, at, 1, len, s)?;

        // 2. Spatial + temporal attention of each person (rows: example, person, token).
        let person_row = |r: usize| {
            let (pe, i) = (r / per, r % per);
            let (e, person) = (pe / 2, pe % 2);
            (e * len + if person == 0 { i } else { per + 1 + i }, e)
        };
        let m2 = |e: usize| (at(e, 2, 0), at(e, 2, 1));
        let prow = 2 * b * per;
        self.gather_norm(h, prow, &person_row, Some(&m2), &mut s.rows, &mut s.x);
        blk.st_qkv.apply(&s.x, prow, &mut s.wide)?;
        s.ctx.resize(prow * 2 * w, 0.0);
        attention(
            Qkv::fused(&s.wide, w, 6 * w),
            &Group::consecutive(2 * b * n, j),
            (j, j, heads, dk, scale),
            &mut s.ctx,
            2 * w,
        )?;
        let temporal: Vec<Group> = (0..2 * b * j)
            .map(|g| Group {
                q_row: (g / j) * per + g % j,
                kv_row: (g / j) * per + g % j,
                step: j,
            })
            .collect();
        attention(
            Qkv::fused(&s.wide[3 * w..], w, 6 * w),
            &temporal,
            (n, n, heads, dk, scale),
            &mut s.ctx[w..],
            2 * w,
        )?;
        blk.st_out.apply(&s.ctx, prow, &mut s.proj)?;
        self.scatter_gated(h, &s.proj, prow, &person_row, &|e| at(e, 2, 2));

        // 3. Cross-attention: the generated person queries the condition person.
        let gen_row = |r: usize| (r / per * len + per + 1 + r % per, r / per);
        let cond_row = |r: usize| (r / per * len + r % per, r / per);
        let m3 = |e: usize| (at(e, 3, 0), at(e, 3, 1));
        let grow = b * per;
        self.gather_norm(h, grow, &gen_row, Some(&m3), &mut s.rows, &mut s.x);
        blk.cross_q.apply(&s.x, grow, &mut s.proj)?;
        self.gather_norm(h, grow, &cond_row, None, &mut s.rows, &mut s.x);
        blk.cross_kv.apply(&s.x, grow, &mut s.wide)?;
        s.ctx.resize(grow * w, 0.0);
        attention(
            Qkv {
                q: &s.proj,
                k: &s.wide,
                v: &s.wide[w..],
                q_rs: w,
                kv_rs: 2 * w,
            },
            &Group::consecutive(b, per),
            (per, per, heads, dk, scale),
            &mut s.ctx,
            w,
        )?;
        blk.cross_out.apply(&s.ctx, grow, &mut s.proj)?;
        self.scatter_gated(h, &s.proj, grow, &gen_row, &|e| at(e, 3, 2));

        // 4. FFN over all tokens.
        self.ffn(&blk.ffn_out, h, b * len, at, 4, len, s)
    }
}

/// Queries, keys and values as column offsets into row-major buffers.
#[derive(Debug, Clone, Copy)]
struct Qkv<'a> {
    q: &'a [f32],
    k: &'a [f32],
    v: &'a [f32],
    q_rs: usize,
    kv_rs: usize,
}

impl<'a> Qkv<'a> {
    /// q, k, v side by side in each row of `buf` (row stride `rs`), each `w` wide.
    fn fused(buf: &'a [f32], w: usize, rs: usize) -> Self {
        Self {
            q: buf,
            k: &buf[w..],
            v: &buf[2 * w..],
            q_rs: rs,
            kv_rs: rs,
        }
    }
}

/// One attention group: its `i`-th query is row `q_row + i * step`, its keys likewise.
#[derive(Debug, Clone, Copy)]
struct Group {
    q_row: usize,
    kv_row: usize,
    step: usize,
}

impl Group {
    /// `count` groups of `len` consecutive rows.
    fn consecutive(count: usize, len: usize) -> Vec<Self> {
        (0..count)
            .map(|g| Self {
                q_row: g * len,
                kv_row: g * len,
                step: 1,
            })
            .collect()
    }
}

/// Groups at least this long (query x key pairs) go through gemm, shorter ones a direct loop.
const GEMM_ATTENTION: usize = 32 * 32;

/// Multi-head attention of each group; head `hd` reads columns `hd * dk..` of q, k, v and writes
/// the same columns of row `q_row + i * step` of `out` (row stride `out_rs`).
fn attention(
    qkv: Qkv<'_>,
    groups: &[Group],
    (lq, lk, heads, dk, scale): (usize, usize, usize, usize, f32),
    out: &mut [f32],
    out_rs: usize,
) -> Result<(), ModelError> {
    let tasks: Vec<(usize, usize)> = (0..groups.len())
        .flat_map(|g| (0..heads).map(move |hd| (g, hd)))
        .collect();
    let results: Vec<Result<Vec<f32>, ModelError>> = tasks
        .par_iter()
        .with_min_len(if lq * lk >= GEMM_ATTENTION { 1 } else { 8 })
        .map(|&(g, hd)| {
            let grp = groups[g];
            let col = hd * dk;
            let q = &qkv.q[grp.q_row * qkv.q_rs + col..];
            let k = &qkv.k[grp.kv_row * qkv.kv_rs + col..];
            let v = &qkv.v[grp.kv_row * qkv.kv_rs + col..];
            let (q_step, kv_step) = (grp.step * qkv.q_rs, grp.step * qkv.kv_rs);
            let mut o = vec![0.0f32; lq * dk];
            if lq * lk >= GEMM_ATTENTION {
                let mut scores = vec![0.0f32; lq * lk];
                kernels::gemm(
                    DstMat {
                        data: &mut scores,
                        rows: lq,
                        cols: lk,
                        rs: lk,
                    },
                    SrcMat::rows(q, lq, dk, q_step),
                    SrcMat::rows(k, lk, dk, kv_step).t(),
                    scale,
                    false,
                    false,
                )?;
                kernels::softmax_rows(&mut scores, lk);
                kernels::gemm(
                    DstMat {
                        data: &mut o,
                        rows: lq,
                        cols: dk,
                        rs: dk,
                    },
                    SrcMat::rows(&scores, lq, lk, lk),
                    SrcMat::rows(v, lk, dk, kv_step),
                    1.0,
                    false,
                    false,
                )?;
            } else {
                let need = |l: usize, step: usize| (l - 1) * step + dk;
                if q.len() < need(lq, q_step)
                    || k.len() < need(lk, kv_step)
                    || v.len() < need(lk, kv_step)
                {
                    return Err(ModelError::TensorShape {
                        what: "fast attention group",
                        expected: format!("{lq} queries, {lk} keys"),
                        got: "rows past the buffer".into(),
                    });
                }
                let mut scores = vec![0.0f32; lk];
                kernels::attend_small(
                    q,
                    k,
                    v,
                    &mut o,
                    [lq, lk, dk],
                    [q_step, kv_step, dk],
                    scale,
                    &mut scores,
                );
            }
            Ok(o)
        })
        .collect();
    for (&(g, hd), res) in tasks.iter().zip(results) {
        let o = res?;
        let grp = groups[g];
        for i in 0..lq {
            let at = (grp.q_row + i * grp.step) * out_rs + hd * dk;
            out[at..at + dk].copy_from_slice(&o[i * dk..(i + 1) * dk]);
        }
    }
    Ok(())
}

/// Largest `|ours - reference|` over the largest `|reference|` (floored at 1e-6): the parity
/// measure of the fast path against burn's forward (`bench model`, the tests).
pub fn relative_gap(ours: &[f32], reference: &[f32]) -> f32 {
    let scale = reference
        .iter()
        .fold(0.0f32, |m, v| m.max(v.abs()))
        .max(1e-6);
    let gap = ours
        .iter()
        .zip(reference)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    gap / scale
}

/// [`FastInterM`] with a fixed condition person and text, as a [`LogitsModel`].
#[derive(Debug)]
pub struct FastDenoiser<'a> {
    pub model: &'a FastInterM,
    pub grid: TokenGrid,
    pub z_cond: Vec<u32>,
    /// `(B, text_dim)`.
    pub text: Vec<f32>,
}

impl LogitsModel for FastDenoiser<'_> {
    fn logits(&mut self, x_t: &[u32], t: f32, want_uncond: bool) -> Result<StepLogits, ModelError> {
        let b = self.grid.batch;
        let times = vec![t; b];
        if want_uncond {
            let (cond, uncond) =
                self.model
                    .forward_guided(x_t, &self.z_cond, &self.text, &times, self.grid)?;
            Ok(StepLogits {
                cond,
                uncond: Some(uncond),
            })
        } else {
            let cond = self.model.forward(FastInput {
                x_t,
                z_cond: &self.z_cond,
                text: &self.text,
                keep: &vec![1.0; b],
                t: &times,
                batch: b,
                steps: self.grid.steps,
            })?;
            Ok(StepLogits { cond, uncond: None })
        }
    }
}
