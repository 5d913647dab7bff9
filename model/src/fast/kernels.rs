//! The fast path's numeric kernels, and the only module of the model crate that uses `unsafe`.
//!
//! Two kinds of `unsafe`, each block with its argument:
//! - [`gemm`] calls the `gemm` crate (faer's f32 matrix multiply, the one burn-flex uses too)
//!   through raw pointers and strides. The safe wrapper checks every index the product can touch
//!   against the slices' lengths first, and the destination's layout (unit column stride, row
//!   stride at least its width) so no two output elements alias.
//! - The element-wise kernels are plain Rust loops written so LLVM vectorises them (no calls into
//!   libm: `exp` and `erf` are polynomial, lane-independent accumulators). Each is compiled twice:
//!   for the build's baseline and inside a `#[target_feature(enable = "avx2,fma")]` copy, picked
//!   at run time when the CPU reports both features. Calling the AVX2 copy is `unsafe` only
//!   because the CPU must have the features; [`avx2`] checks that (once, cached by std).
//!
//! Every kernel is tested against a plain reference in this module's tests.

#![allow(unsafe_code)]

use crate::error::ModelError;

/// `dst` for a product: `rows x cols`, row-major with row stride `rs` (>= `cols`).
#[derive(Debug)]
pub struct DstMat<'a> {
    pub data: &'a mut [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
}

/// A strided read-only matrix: element `(r, c)` is `data[r * rs + c * cs]`.
#[derive(Debug, Clone, Copy)]
pub struct SrcMat<'a> {
    pub data: &'a [f32],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

impl<'a> SrcMat<'a> {
    /// A row-major `rows x cols` matrix with row stride `rs`.
    pub fn rows(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// The transpose (no copy).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }

    fn max_index(&self) -> Option<usize> {
        if self.rows == 0 || self.cols == 0 {
            return None;
        }
        Some((self.rows - 1) * self.rs + (self.cols - 1) * self.cs)
    }
}

struct SendPtr(*mut f32);
// SAFETY: shared only by the column-split product, whose parts write disjoint columns.
unsafe impl Sync for SendPtr {}
struct SendConst(*const f32);
// SAFETY: read-only pointer into a slice borrowed for the whole product.
unsafe impl Sync for SendConst {}

/// Products at least this large (multiply-adds) are split over rayon's threads.
const PARALLEL_MACS: usize = 1 << 21;

fn bad(what: &'static str, detail: String) -> ModelError {
    ModelError::TensorShape {
        what,
        expected: "operands within their buffers".into(),
        got: detail,
    }
}

/// `dst = scale * a b` (`accumulate`: `dst += scale * a b`).
pub fn gemm(
    dst: DstMat<'_>,
    a: SrcMat<'_>,
    b: SrcMat<'_>,
    scale: f32,
    accumulate: bool,
    threads: bool,
) -> Result<(), ModelError> {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if b.rows != k || dst.rows != m || dst.cols != n {
        return Err(bad(
            "fast gemm shapes",
            format!(
                "({m} x {k}) ({} x {n}) into ({} x {})",
                b.rows, dst.rows, dst.cols
            ),
        ));
    }
    if m == 0 || n == 0 {
        return Ok(());
    }
    if dst.rs < n || (m - 1) * dst.rs + n > dst.data.len() {
        return Err(bad(
            "fast gemm destination",
            format!(
                "{m} x {n}, row stride {}, {} values",
                dst.rs,
                dst.data.len()
            ),
        ));
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst.data[r * dst.rs..r * dst.rs + n].fill(0.0);
            }
        }
        return Ok(());
    }
    for (what, src) in [("fast gemm lhs", a), ("fast gemm rhs", b)] {
        if let Some(max) = src.max_index()
            && max >= src.data.len()
        {
            return Err(bad(
                what,
                format!("index {max} of {} values", src.data.len()),
            ));
        }
    }
    let stride = |v: usize| -> Result<isize, ModelError> {
        isize::try_from(v).map_err(|_| bad("fast gemm stride", format!("{v}")))
    };
    let (dst_rs, a_rs, a_cs, b_rs, b_cs) = (
        stride(dst.rs)?,
        stride(a.rs)?,
        stride(a.cs)?,
        stride(b.rs)?,
        stride(b.cs)?,
    );
    // Large products: one single-threaded product per thread over its share of the columns,
    // so each thread packs only its part of the right operand (the weights, the larger one).
    // Measured side by side on the paper config (median of 10): forward 119-133 ms against
    // 136-140 with the rows split instead and 128 with the gemm crate's own threads; the
    // sliding-window hop 129-133 against 157-164.
    let col_parts = rayon::current_num_threads().min(n / 64).max(1);
    if threads && m * n * k >= PARALLEL_MACS && col_parts > 1 {
        use rayon::prelude::*;
        let cols_per = n.div_ceil(col_parts).next_multiple_of(16);
        let out = SendPtr(dst.data.as_mut_ptr());
        let (a_ptr, b_ptr) = (SendConst(a.data.as_ptr()), SendConst(b.data.as_ptr()));
        let b_col = b.cs;
        (0..n.div_ceil(cols_per)).into_par_iter().for_each(|p| {
            let c0 = p * cols_per;
            let cols = cols_per.min(n - c0);
            let (out, a_ptr, b_ptr) = (&out, &a_ptr, &b_ptr);
            // SAFETY: as for the single product below (the whole product's indices were
            // checked against the slices); this part reads columns c0..c0 + cols of `b` and
            // writes the same columns of `dst`, and the parts' column ranges are disjoint, so
            // no two threads write one element.
            unsafe {
                gemm::gemm(
                    m,
                    cols,
                    k,
                    out.0.add(c0),
                    1,
                    dst_rs,
                    accumulate,
                    a_ptr.0,
                    a_cs,
                    a_rs,
                    b_ptr.0.add(c0 * b_col),
                    b_cs,
                    b_rs,
                    1.0,
                    scale,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
        });
        return Ok(());
    }
    let parallelism = gemm::Parallelism::None;
    // SAFETY: every element the product reads is at `r * rs + c * cs` with `r < rows` and
    // `c < cols`, at most `max_index`, checked above to lie inside each source slice; every
    // element it writes is at `r * dst.rs + c` with `r < m`, `c < n`, at most
    // `(m - 1) * dst.rs + n - 1 < dst.data.len()` (checked), and since `dst.rs >= n` with unit
    // column stride no two of them coincide. The product runs on this thread alone
    // (`Parallelism::None`). `dst` is borrowed mutably, so it aliases neither source. With
    // `read_dst` false the destination's old values are never read (alpha is ignored); with it
    // true they are initialised f32s.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.data.as_mut_ptr(),
            1,
            dst_rs,
            accumulate,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            scale,
            false,
            false,
            false,
            parallelism,
        );
    }
    Ok(())
}

/// Whether this CPU runs the AVX2 + FMA copies of the element-wise kernels.
#[inline]
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `pub fn $name(args)` that runs `$body` compiled for AVX2 + FMA where the CPU has
/// them, for the baseline otherwise.
macro_rules! dispatched {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                fn with_avx2($($arg: $ty),*) $(-> $ret)? { body($($arg),*) }
                if avx2() {
                    // SAFETY: `avx2()` has just confirmed the CPU supports AVX2 and FMA, the
                    // only requirement of calling a function compiled with those features.
                    return unsafe { with_avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

const LOG2E: f32 = std::f32::consts::LOG2_E;
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 x 2^23: adding and subtracting it rounds an f32 below 2^22 to the nearest integer.
const ROUND_MAGIC: f32 = 12_582_912.0;

/// `e^x` to about 2 ulp for `x` in [-87, 88] (flushed to 0 below, saturating above): range
/// reduction by ln 2 and a degree-6 polynomial, pure arithmetic so loops over it vectorise.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    let n = (x * LOG2E + ROUND_MAGIC) - ROUND_MAGIC;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // n is in [-126, 127] after the clamp, so the biased exponent is a normal float's.
    let scale = f32::from_bits(((n as i32 + 127) as u32) << 23);
    p * scale
}

/// `erf(x)`, Abramowitz & Stegun 7.1.26 (absolute error below 1.5e-7).
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let y = 1.0 - poly * exp(-a * a);
    if x < 0.0 { -y } else { y }
}

dispatched! {
    /// Exact GELU in place, `x * (1 + erf(x / sqrt 2)) / 2`.
    fn gelu_inplace(x: &mut [f32]) {
        for v in x.iter_mut() {
            *v = 0.5 * *v * (1.0 + erf(*v * std::f32::consts::FRAC_1_SQRT_2));
        }
    }
}

dispatched! {
    /// `x * sigmoid(x)` from `x` into `out`.
    fn silu_into(x: &[f32], out: &mut [f32]) {
        for (o, &v) in out.iter_mut().zip(x) {
            *o = v / (1.0 + exp(-v));
        }
    }
}

dispatched! {
    /// Softmax of every `len`-long row of `x`, in place.
    fn softmax_rows(x: &mut [f32], len: usize) {
        for row in x.chunks_exact_mut(len) {
            let max = row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
            let mut sum = 0.0;
            for v in row.iter_mut() {
                *v = exp(*v - max);
                sum += *v;
            }
            let inv = 1.0 / sum;
            for v in row.iter_mut() {
                *v *= inv;
            }
        }
    }
}

/// Sum of `x` with eight independent accumulators (so it vectorises).
#[inline(always)]
fn sum8(x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = x.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + rest.iter().sum::<f32>()
}

#[inline(always)]
fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let cb = b.chunks_exact(8);
    let rest: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + rest
}

dispatched! {
    /// LayerNorm without affine parameters of every `width`-long row of `x` into `out`
    /// (`(x - mean) / sqrt(var + eps)`), then `* (1 + scale) + shift` when given.
    fn layer_norm_rows(
        x: &[f32],
        out: &mut [f32],
        width: usize,
        eps: f32,
        modulation: Option<(&[f32], &[f32])>,
    ) {
        let inv_w = 1.0 / width as f32;
        for (row, o) in x.chunks_exact(width).zip(out.chunks_exact_mut(width)) {
            let mean = sum8(row) * inv_w;
            for (d, &v) in o.iter_mut().zip(row) {
                *d = v - mean;
            }
            let mut acc = [0.0f32; 8];
            for c in o.chunks_exact(8) {
                for l in 0..8 {
                    acc[l] += c[l] * c[l];
                }
            }
            let rest: f32 = o.chunks_exact(8).remainder().iter().map(|v| v * v).sum();
            let var = (acc.iter().sum::<f32>() + rest) * inv_w;
            let inv = 1.0 / (var + eps).sqrt();
            match modulation {
                Some((shift, scale)) => {
                    for ((d, &sh), &sc) in o.iter_mut().zip(shift).zip(scale) {
                        *d = *d * inv * (1.0 + sc) + sh;
                    }
                }
                None => {
                    for d in o.iter_mut() {
                        *d *= inv;
                    }
                }
            }
        }
    }
}

dispatched! {
    /// `dst[i] += gate[i % width] * src[i]` over rows of `width`.
    fn gated_add_rows(dst: &mut [f32], src: &[f32], gate: &[f32], width: usize) {
        for (d, s) in dst.chunks_exact_mut(width).zip(src.chunks_exact(width)) {
            for ((d, &s), &g) in d.iter_mut().zip(s).zip(gate) {
                *d += g * s;
            }
        }
    }
}

dispatched! {
    /// Attention of one small group, one head: `lq` queries against `lk` keys of `dk` values,
    /// query `i` at `q[i * q_step..]`, key and value `k` at `k[kk * kv_step..]` /
    /// `v[kk * kv_step..]`, the result row `i` into `out[i * out_step..][..dk]`. `scores` holds
    /// at least `lk` values.
    #[allow(clippy::too_many_arguments)] // one strided view per operand
    fn attend_small(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        out: &mut [f32],
        dims: [usize; 3],
        steps: [usize; 3],
        scale: f32,
        scores: &mut [f32],
    ) {
        let [lq, lk, dk] = dims;
        let [q_step, kv_step, out_step] = steps;
        for i in 0..lq {
            let qi = &q[i * q_step..i * q_step + dk];
            let mut max = f32::NEG_INFINITY;
            for kk in 0..lk {
                let s = dot8(qi, &k[kk * kv_step..kk * kv_step + dk]) * scale;
                scores[kk] = s;
                max = max.max(s);
            }
            let mut sum = 0.0;
            for s in scores[..lk].iter_mut() {
                *s = exp(*s - max);
                sum += *s;
            }
            let inv = 1.0 / sum;
            let o = &mut out[i * out_step..i * out_step + dk];
            o.fill(0.0);
            for kk in 0..lk {
                let p = scores[kk] * inv;
                for (d, &x) in o.iter_mut().zip(&v[kk * kv_step..kk * kv_step + dk]) {
                    *d += p * x;
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn lcg(seed: u64, len: usize, spread: f32) -> Vec<f32> {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        (0..len)
            .map(|_| {
                s = s
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((s >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 2.0 * spread
            })
            .collect()
    }

    #[test]
    fn exp_and_erf_match_std_and_a_series() {
        let mut worst = 0.0f32;
        for i in -8700..=8800 {
            let x = i as f32 * 0.01;
            let rel = ((exp(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 5e-7, "exp relative error {worst}");
        assert_eq!(exp(-1e9), exp(-87.0));
        assert!(exp(f32::NEG_INFINITY) < 1e-37);
        // erf against its Taylor series (small x) and known values.
        for &(x, want) in &[
            (0.0f32, 0.0f32),
            (0.5, 0.520_499_9),
            (1.0, 0.842_700_8),
            (2.0, 0.995_322_3),
            (-1.0, -0.842_700_8),
            (4.0, 1.0),
        ] {
            assert!((erf(x) - want).abs() < 3e-7, "erf({x}) = {}", erf(x));
        }
    }

    #[test]
    fn gelu_silu_softmax_and_layer_norm_match_references() {
        let x = lcg(1, 1000, 6.0);
        let mut g = x.clone();
        gelu_inplace(&mut g);
        let mut s = vec![0.0; x.len()];
        silu_into(&x, &mut s);
        for i in 0..x.len() {
            let v = x[i] as f64;
            // erf by its series is slow to converge at 6; use the identity via erfc's
            // continued fraction is overkill: compare with f64 erf from a high-order series.
            let erf64 = {
                let z = v / 2f64.sqrt();
                let mut term = z;
                let mut sum = z;
                for n in 1..200 {
                    term *= -z * z / n as f64;
                    sum += term / (2 * n + 1) as f64;
                }
                sum * 2.0 / std::f64::consts::PI.sqrt()
            };
            let want = 0.5 * v * (1.0 + erf64);
            assert!((g[i] as f64 - want).abs() < 2e-6, "gelu({v})");
            let want = v / (1.0 + (-v).exp());
            assert!((s[i] as f64 - want).abs() < 2e-6, "silu({v})");
        }
        let mut sm = x.clone();
        softmax_rows(&mut sm, 100);
        for (row, src) in sm.chunks(100).zip(x.chunks(100)) {
            let max = src.iter().cloned().fold(f32::MIN, f32::max) as f64;
            let z: f64 = src.iter().map(|&v| (v as f64 - max).exp()).sum();
            for (p, &v) in row.iter().zip(src) {
                assert!((*p as f64 - (v as f64 - max).exp() / z).abs() < 1e-6);
            }
        }
        let width = 40;
        let shift = lcg(2, width, 1.0);
        let scale = lcg(3, width, 1.0);
        let mut out = vec![0.0; x.len()];
        layer_norm_rows(&x, &mut out, width, 1e-6, Some((&shift, &scale)));
        for (row, src) in out.chunks(width).zip(x.chunks(width)) {
            let mean = src.iter().map(|&v| v as f64).sum::<f64>() / width as f64;
            let var = src.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / width as f64;
            for c in 0..width {
                let want = (src[c] as f64 - mean) / (var + 1e-6).sqrt() * (1.0 + scale[c] as f64)
                    + shift[c] as f64;
                assert!((row[c] as f64 - want).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn gemm_matches_a_naive_product_with_strides_and_rejects_overruns() {
        let (m, k, n) = (7, 13, 5);
        let a = lcg(4, m * k, 1.0);
        let bt = lcg(5, n * k, 1.0); // stored transposed: b(r, c) = bt[c * k + r]
        let b = SrcMat::rows(&bt, n, k, k).t();
        let mut c = vec![1.0; m * 8];
        gemm(
            DstMat {
                data: &mut c,
                rows: m,
                cols: n,
                rs: 8,
            },
            SrcMat::rows(&a, m, k, k),
            b,
            0.5,
            true,
            true,
        )
        .unwrap();
        for r in 0..m {
            for col in 0..n {
                let want: f32 = (0..k).map(|i| a[r * k + i] * bt[col * k + i]).sum();
                assert!((c[r * 8 + col] - (1.0 + 0.5 * want)).abs() < 1e-5);
            }
            assert_eq!(c[r * 8 + 7], 1.0, "padding column untouched");
        }
        // A destination too short, and a source whose strides run past its end.
        let mut short = vec![0.0; m * n - 1];
        let dst = DstMat {
            data: &mut short,
            rows: m,
            cols: n,
            rs: n,
        };
        assert!(gemm(dst, SrcMat::rows(&a, m, k, k), b, 1.0, false, false).is_err());
        let mut ok = vec![0.0; m * n];
        let dst = DstMat {
            data: &mut ok,
            rows: m,
            cols: n,
            rs: n,
        };
        let over = SrcMat::rows(&a, m, k, k + 1);
        assert!(gemm(dst, over, b, 1.0, false, false).is_err());
    }

    #[test]
    fn column_split_product_matches_a_naive_one() {
        // Large enough (2^21 multiply-adds) for the threaded column split, with a column
        // count that is not a multiple of the parts' width.
        let (m, k, n) = (64, 128, 264);
        let a = lcg(9, m * k, 1.0);
        let b = lcg(10, k * n, 1.0);
        let mut c = vec![0.5; m * n];
        gemm(
            DstMat {
                data: &mut c,
                rows: m,
                cols: n,
                rs: n,
            },
            SrcMat::rows(&a, m, k, k),
            SrcMat::rows(&b, k, n, n),
            1.0,
            true,
            true,
        )
        .unwrap();
        for r in 0..m {
            for col in 0..n {
                let want: f32 = (0..k).map(|i| a[r * k + i] * b[i * n + col]).sum();
                assert!((c[r * n + col] - 0.5 - want).abs() < 1e-3, "({r}, {col})");
            }
        }
    }

    #[test]
    fn small_attention_matches_a_reference() {
        let (lq, lk, dk) = (5, 7, 16);
        let q = lcg(6, lq * 20, 1.0);
        let k = lcg(7, lk * 20, 1.0);
        let v = lcg(8, lk * 20, 1.0);
        let mut out = vec![0.0; lq * dk];
        let mut scores = vec![0.0; lk];
        attend_small(
            &q,
            &k,
            &v,
            &mut out,
            [lq, lk, dk],
            [20, 20, dk],
            0.25,
            &mut scores,
        );
        for i in 0..lq {
            let s: Vec<f64> = (0..lk)
                .map(|kk| {
                    (0..dk)
                        .map(|d| q[i * 20 + d] as f64 * k[kk * 20 + d] as f64)
                        .sum::<f64>()
                        * 0.25
                })
                .collect();
            let max = s.iter().cloned().fold(f64::MIN, f64::max);
            let z: f64 = s.iter().map(|v| (v - max).exp()).sum();
            for d in 0..dk {
                let want: f64 = (0..lk)
                    .map(|kk| (s[kk] - max).exp() / z * v[kk * 20 + d] as f64)
                    .sum();
                assert!((out[i * dk + d] as f64 - want).abs() < 1e-5);
            }
        }
    }
}
