//! The portable f32 kernels: plain Rust over `f32::mul_add`, for every CPU.
//! They define the two summation orders (the parent module's docs) by the
//! most direct code that has them, and are the reference the vector paths
//! are tested against; on x86-64 with FMA the same code is also compiled
//! with AVX2 and FMA enabled (the bits are those of the scalar operations
//! either way: vectorising an element-wise `mul_add` reorders nothing).

use super::{Raw, SCRATCH, lines};

/// Lanes of the dot kernel's partial sums (`p ≡ l (mod 16)` in lane `l`).
pub(super) const DOT_LANES: usize = 16;

/// The dot kernel's reduction of its 16 lane sums: halves added lane by
/// lane, 16 → 8 → 4 → 2 → 1 (what `_mm512_reduce_add_ps` computes, and the
/// AVX2 kernel with its two 8-lane halves).
#[inline(always)]
pub(super) fn reduce16(x: [f32; DOT_LANES]) -> f32 {
    let s8: [f32; 8] = std::array::from_fn(|i| x[i] + x[i + 8]);
    let s4: [f32; 4] = std::array::from_fn(|i| s8[i] + s8[i + 4]);
    let s2: [f32; 2] = std::array::from_fn(|i| s4[i] + s4[i + 2]);
    s2[0] + s2[1]
}

/// The fused epilogue's ReLU: `max(x, 0)` with zero as the second operand
/// (`maxps`: zero for NaN and for −0), as the vector kernels compute it.
#[inline(always)]
pub(super) fn relu(x: f32) -> f32 {
    if x > 0.0 { x } else { 0.0 }
}

/// The broadcast order: `c[i, j] = act(((c₀ + a[i,0]·b[0,j]) + a[i,1]·b[1,j])
/// + … + bias[j])`, one FMA per term in the order `p = 0, 1, …`, `c₀` the
/// old value when `accumulate` else `+0`, then the fused bias and ReLU if
/// given. Any strides of `A`, `B` and `C`.
///
/// # Safety
/// `a`, `b` readable and `c` writable (and self-disjoint) at every element
/// of their `m × k`, `k × n`, `m × n` shapes; the bias has `n` elements;
/// `pb` writable for `k × n + 4 × n` floats, disjoint from the operands.
#[inline(always)]
unsafe fn bcast_body(p: Product, fused: Option<(*const f32, bool)>, pb: *mut f32) {
    let Product {
        m,
        k,
        n,
        a,
        b,
        c,
        cs: (crs, ccs),
        accumulate,
    } = p;
    {
        // `B` packed row-major and four rows of accumulators, so that the
        // inner loop runs over contiguous memory and each element of `B`
        // read serves four rows (every element still its own chain in `p`).
        // SAFETY (whole body): the caller's bounds; the scratch `pb` holds
        // `k × n + ROWS × n` floats.
        unsafe {
            for p in 0..k {
                for j in 0..n {
                    *pb.add(p * n + j) = *b.ptr.add(p * b.rs + j * b.cs);
                }
            }
            let bp = std::slice::from_raw_parts(pb, k * n);
            let acc = std::slice::from_raw_parts_mut(pb.add(k * n), ROWS * n);
            for i0 in (0..m).step_by(ROWS) {
                let rows = (m - i0).min(ROWS);
                for (r, row) in acc.chunks_mut(n).enumerate().take(rows) {
                    for (j, x) in row.iter_mut().enumerate() {
                        *x = if accumulate {
                            *c.add((i0 + r) * crs + j * ccs)
                        } else {
                            0.0
                        };
                    }
                }
                let (r0, rest) = acc.split_at_mut(n);
                let (r1, rest) = rest.split_at_mut(n);
                let (r2, r3) = rest.split_at_mut(n);
                // Rows past `m` multiply zeros and are never stored.
                let at = |r: usize, p: usize| {
                    if r < rows {
                        *a.ptr.add((i0 + r) * a.rs + p * a.cs)
                    } else {
                        0.0
                    }
                };
                for p in 0..k {
                    let (x0, x1, x2, x3) = (at(0, p), at(1, p), at(2, p), at(3, p));
                    let brow = &bp[p * n..(p + 1) * n];
                    for ((((s0, s1), s2), s3), &y) in r0
                        .iter_mut()
                        .zip(r1.iter_mut())
                        .zip(r2.iter_mut())
                        .zip(r3.iter_mut())
                        .zip(brow)
                    {
                        *s0 = x0.mul_add(y, *s0);
                        *s1 = x1.mul_add(y, *s1);
                        *s2 = x2.mul_add(y, *s2);
                        *s3 = x3.mul_add(y, *s3);
                    }
                }
                for (r, row) in acc.chunks_mut(n).enumerate().take(rows) {
                    if let Some((bias, with_relu)) = fused {
                        for (j, x) in row.iter_mut().enumerate() {
                            *x += *bias.add(j);
                            if with_relu {
                                *x = relu(*x);
                            }
                        }
                    }
                    for (j, &x) in row.iter().enumerate() {
                        *c.add((i0 + r) * crs + j * ccs) = x;
                    }
                }
            }
        }
    }
}

/// Rows of `A` the portable broadcast kernel takes at once.
const ROWS: usize = 4;

/// The dot order: `c[i, j] = (c₀ +) reduce16(lane sums)`, lane `l` the FMA
/// chain over `p = l, l + 16, …` from `+0` (the last, partial step adds
/// `0 · 0` in the lanes past `k`, as a masked vector step does), `c₀` the
/// old value added once at the end when `accumulate`. Any strides.
///
/// # Safety
/// As [`bcast_body`].
#[inline(always)]
unsafe fn dot_body(p: Product) {
    let Product {
        m,
        k,
        n,
        a,
        b,
        c,
        cs: (crs, ccs),
        accumulate,
    } = p;
    // SAFETY (whole body): the caller's bounds.
    unsafe {
        for i in 0..m {
            for j in 0..n {
                let mut lanes = [0.0f32; DOT_LANES];
                for p0 in (0..k).step_by(DOT_LANES) {
                    for (l, s) in lanes.iter_mut().enumerate() {
                        let p = p0 + l;
                        let (x, y) = if p < k {
                            (
                                *a.ptr.add(i * a.rs + p * a.cs),
                                *b.ptr.add(p * b.rs + j * b.cs),
                            )
                        } else {
                            (0.0, 0.0)
                        };
                        *s = x.mul_add(y, *s);
                    }
                }
                let dst = c.add(i * crs + j * ccs);
                let sum = reduce16(lanes);
                *dst = if accumulate { *dst + sum } else { sum };
            }
        }
    }
}

/// The operands of one product, as the portable kernels take them.
#[derive(Clone, Copy)]
pub(super) struct Product {
    pub m: usize,
    pub k: usize,
    pub n: usize,
    pub a: Raw,
    pub b: Raw,
    pub c: *mut f32,
    /// Row and column strides of `c`.
    pub cs: (usize, usize),
    pub accumulate: bool,
}

/// The broadcast order ([`bcast_body`]) on `p`, with FMA as an instruction
/// (`fma`: the CPU has AVX2 and FMA) or as `mul_add`'s call.
///
/// # Safety
/// As [`bcast_body`]; with `fma`, the CPU has AVX2 and FMA.
pub(super) unsafe fn bcast_gemm(p: Product, fused: Option<(*const f32, bool)>, fma: bool) {
    SCRATCH.with_borrow_mut(|s| {
        let pb = lines(&mut s.b, (p.k + ROWS) * p.n);
        // SAFETY: the caller's contract; the scratch is large enough. With
        // FMA the body runs in a function of its own with the features on
        // (inside this closure `mul_add` would stay a call).
        unsafe {
            #[cfg(target_arch = "x86_64")]
            if fma {
                return bcast_fma(p, fused, pb);
            }
            let _ = fma;
            bcast_body(p, fused, pb)
        }
    });
}

/// The dot order ([`dot_body`]) on `p`, as [`bcast_gemm`].
///
/// # Safety
/// As [`dot_body`]; with `fma`, the CPU has AVX2 and FMA.
pub(super) unsafe fn dot_gemm(p: Product, fma: bool) {
    // SAFETY: the caller's contract.
    unsafe {
        #[cfg(target_arch = "x86_64")]
        if fma {
            return dot_fma(p);
        }
        let _ = fma;
        dot_body(p)
    }
}

/// [`bcast_body`] compiled with AVX2 and FMA (the inner loop eight lanes
/// wide).
///
/// # Safety
/// As [`bcast_body`]; the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn bcast_fma(p: Product, fused: Option<(*const f32, bool)>, pb: *mut f32) {
    // SAFETY: the caller's contract.
    unsafe { bcast_body(p, fused, pb) }
}

/// [`dot_body`] compiled with AVX2 and FMA.
///
/// # Safety
/// As [`dot_body`]; the CPU has AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_fma(p: Product) {
    // SAFETY: the caller's contract.
    unsafe { dot_body(p) }
}
