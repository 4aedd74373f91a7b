//! The AVX2 + FMA f32 kernels, in the BLIS split: `A` and `B` packed per
//! pass over `k` into row blocks of [`MR`] and panels of [`NR`], a 6 × 16
//! broadcast micro-kernel (twelve 8-lane accumulators), and the dot kernel
//! for narrow outputs with its 16 lanes held as two 8-lane halves. Both
//! keep the summation orders of the parent module (the portable kernels'),
//! so they give the same bits as every other path.

use super::{Raw, SCRATCH, balanced, lines};
use std::arch::x86_64::*;

/// Rows of the broadcast micro-kernel.
const MR: usize = 6;
/// Columns of the broadcast micro-kernel (two 8-lane vectors).
const NR: usize = 16;
/// Depth of one pass over `k`: a packed `MR × KC` block of `A` (6 KiB) and a
/// `KC × NR` panel of `B` (16 KiB) stay in L1 together.
const KC: usize = 256;
/// Columns of `B` packed at once (`KC × NC` floats, 256 KiB, stay in L2).
const NC: usize = 256;
/// Floats in a 512 KiB L2 (Zen 3's; Intel's since Ice Lake are larger).
const L2_FLOATS: usize = 1 << 17;

/// `c (+)= a · b` (`c` row-major with row stride `ldc`, any `a` and `b`
/// strides), then `fused` (bias, ReLU) on the last pass: each element the
/// FMA chain over `p = 0, 1, …` in order (passes store and reload it, which
/// changes no bit).
///
/// # Safety
/// AVX2 and FMA; `a`, `b` readable and `c` writable (and self-disjoint) at
/// every element of their `m × k`, `k × n`, `m × n` shapes; the bias has
/// `n` elements.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bcast_gemm(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    ldc: usize,
    accumulate: bool,
    fused: Option<(*const f32, bool)>,
) {
    SCRATCH.with_borrow_mut(|s| {
        let kpasses = k.div_ceil(KC);
        let kcmax = k.div_ceil(kpasses);
        let nchunks = n.div_ceil(NC);
        let chunk = n.div_ceil(nchunks).next_multiple_of(NR);
        let blocks = m.div_ceil(MR);
        // An `A` larger than L2 with one chunk of `B` (CQL's 7 936-row
        // products) is packed block by block just before the block's tiles,
        // so the packed block stays in L1, and the next block's lines are
        // asked for while these tiles run (CQL 77 → 83 % of the sgemm peak,
        // measured); otherwise all of `A` once per pass.
        let whole_a = nchunks > 1 || m * k <= L2_FLOATS;
        let pa = lines(&mut s.a, if whole_a { blocks } else { 1 } * MR * kcmax);
        let pb = lines(&mut s.b, kcmax * chunk);
        for (p0, kc) in balanced(k, kpasses) {
            let load_c = accumulate || p0 > 0;
            let last = p0 + kc == k;
            // A `C` larger than L2 has left the caches since it was last
            // written: each tile asks for its lines before its `kc` steps,
            // so the stores at the end do not wait for them (4–7 % on
            // CQL's 7 936-row forward products, 0–4 % on their input
            // gradients, measured; 10 % slower at `k` = 14, too short to
            // hide the fetch).
            let prefetch_c = !load_c && m * n > L2_FLOATS && kc >= 64;
            // SAFETY: inside the scratch, which holds `blocks` or one block.
            let block = |ib: usize| unsafe { pa.add(if whole_a { ib * MR * kc } else { 0 }) };
            if whole_a {
                for ib in 0..blocks {
                    let i = ib * MR;
                    // SAFETY: inside `a` (caller) and the scratch.
                    unsafe { pack_a(a, i, (m - i).min(MR), p0, kc, block(ib)) };
                }
            }
            for j0 in (0..n).step_by(chunk) {
                let nc = (n - j0).min(chunk);
                for (q, jj) in (0..nc).step_by(NR).enumerate() {
                    // SAFETY: inside `b` (caller) and the scratch.
                    unsafe { pack_b(b, p0, kc, j0 + jj, (nc - jj).min(NR), pb.add(q * kc * NR)) };
                }
                for ib in 0..blocks {
                    let i = ib * MR;
                    if !whole_a {
                        // SAFETY: inside `a` (caller) and the scratch.
                        unsafe { pack_a(a, i, (m - i).min(MR), p0, kc, block(ib)) };
                    }
                    let panels = nc.div_ceil(NR);
                    for (q, jj) in (0..nc).step_by(NR).enumerate() {
                        let j = j0 + jj;
                        if !whole_a && i + MR < m {
                            // SAFETY: a hint inside `a` (caller).
                            unsafe {
                                prefetch_a(a, i + MR, (m - i - MR).min(MR), p0, kc, q, panels)
                            };
                        }
                        // SAFETY: the tile is inside `c`, the packed block and
                        // panel hold `kc × MR` and `kc × NR` floats, the bias
                        // `n` from `j`.
                        unsafe {
                            kernel(
                                kc,
                                block(ib),
                                pb.add(q * kc * NR),
                                c.add(i * ldc + j),
                                ldc,
                                (m - i).min(MR),
                                (nc - jj).min(NR),
                                load_c,
                                prefetch_c,
                                fused.filter(|_| last).map(|(bias, r)| (bias.add(j), r)),
                            )
                        };
                    }
                }
            }
        }
    });
}

/// The 6 × 16 micro-kernel: `c[0..rows, 0..cols] (+)= Σ_p a[p] ⊗ b[p]` over
/// `kc` steps, `A` packed as `a[p * MR + r]` and `B` as `b[p * NR + j]`
/// (both zero past `rows` and `cols`), then the epilogue. A partial tile
/// goes through a full one on the stack. With `prefetch_c` the tile's
/// lines of `c` are requested first (a hint: no value changes).
///
/// # Safety
/// AVX2 and FMA; the packed block and panel readable for `kc` steps, the
/// `rows × cols` tile of `c` writable, the bias (if any) `cols` long.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn kernel(
    kc: usize,
    a: *const f32,
    b: *const f32,
    c: *mut f32,
    ldc: usize,
    rows: usize,
    cols: usize,
    load_c: bool,
    prefetch_c: bool,
    fused: Option<(*const f32, bool)>,
) {
    let full = rows == MR && cols == NR;
    let mut tile = [0.0f32; MR * NR];
    let (dst, ld) = if full {
        (c, ldc)
    } else {
        (tile.as_mut_ptr(), NR)
    };
    // SAFETY (whole body): addresses as promised by the caller, or inside
    // the stack tile.
    unsafe {
        if prefetch_c {
            for r in 0..rows {
                let row = c.add(r * ldc);
                _mm_prefetch::<_MM_HINT_T0>(row.cast());
                _mm_prefetch::<_MM_HINT_T0>(row.add(cols - 1).cast());
            }
        }
        if !full && load_c {
            for r in 0..rows {
                std::ptr::copy_nonoverlapping(c.add(r * ldc), dst.add(r * NR), cols);
            }
        }
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        if load_c {
            for (r, row) in acc.iter_mut().enumerate() {
                row[0] = _mm256_loadu_ps(dst.add(r * ld));
                row[1] = _mm256_loadu_ps(dst.add(r * ld + 8));
            }
        }
        let step = |acc: &mut [[__m256; 2]; MR], ap: *const f32, bp: *const f32| {
            let b0 = _mm256_load_ps(bp);
            let b1 = _mm256_load_ps(bp.add(8));
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm256_broadcast_ss(&*ap.add(r));
                row[0] = _mm256_fmadd_ps(av, b0, row[0]);
                row[1] = _mm256_fmadd_ps(av, b1, row[1]);
            }
        };
        let (mut ap, mut bp) = (a, b);
        for _ in 0..kc / 2 {
            step(&mut acc, ap, bp);
            step(&mut acc, ap.add(MR), bp.add(NR));
            ap = ap.add(2 * MR);
            bp = bp.add(2 * NR);
        }
        if kc % 2 == 1 {
            step(&mut acc, ap, bp);
        }
        if let Some((bias, with_relu)) = fused {
            let mut padded = [0.0f32; NR];
            std::ptr::copy_nonoverlapping(bias, padded.as_mut_ptr(), cols);
            let bv = [
                _mm256_loadu_ps(padded.as_ptr()),
                _mm256_loadu_ps(padded.as_ptr().add(8)),
            ];
            for row in acc.iter_mut() {
                for (x, &y) in row.iter_mut().zip(&bv) {
                    *x = _mm256_add_ps(*x, y);
                    if with_relu {
                        // `maxps(x, 0)`: zero for NaN and −0
                        // (`super::portable::relu`).
                        *x = _mm256_max_ps(*x, _mm256_setzero_ps());
                    }
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            _mm256_storeu_ps(dst.add(r * ld), row[0]);
            _mm256_storeu_ps(dst.add(r * ld + 8), row[1]);
        }
        if !full {
            for r in 0..rows {
                std::ptr::copy_nonoverlapping(dst.add(r * NR), c.add(r * ldc), cols);
            }
        }
    }
}

/// Asks for part `part` of `parts` of the cache lines that [`pack_a`] will
/// read for rows `i0 .. i0 + rows` (a hint: no value changes), so the next
/// block's `A` arrives while this one's tiles run.
///
/// # Safety
/// The source elements inside `a`'s allocation.
#[target_feature(enable = "avx2,fma")]
unsafe fn prefetch_a(
    a: Raw,
    i0: usize,
    rows: usize,
    p0: usize,
    kc: usize,
    part: usize,
    parts: usize,
) {
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let src = a.ptr.add(i0 * a.rs + p0 * a.cs);
        let fetch = |x: *const f32| _mm_prefetch::<_MM_HINT_T0>(x.cast());
        if a.cs == 1 {
            let per_row = kc.div_ceil(16);
            let total = rows * per_row;
            let (from, to) = (total * part / parts, total * (part + 1) / parts);
            let (mut r, mut l) = (from / per_row, from % per_row);
            for _ in from..to {
                fetch(src.add(r * a.rs + (l * 16).min(kc - 1)));
                l += 1;
                if l == per_row {
                    (r, l) = (r + 1, 0);
                }
            }
        } else if a.rs == 1 {
            for p in kc * part / parts..kc * (part + 1) / parts {
                fetch(src.add(p * a.cs));
                fetch(src.add(p * a.cs + rows - 1));
            }
        }
    }
}

/// Packs rows `i0 .. i0 + rows` (≤ 6) and depths `p0 .. p0 + kc` of `a` as
/// `dst[p * MR + r] = a[i0 + r, p0 + p]`, zero for `r ≥ rows`.
///
/// # Safety
/// The source elements readable, `dst` writable for `kc * MR` floats.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_a(a: Raw, i0: usize, rows: usize, p0: usize, kc: usize, dst: *mut f32) {
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let src = a.ptr.add(i0 * a.rs + p0 * a.cs);
        if rows == MR && a.cs == 1 {
            // Rows contiguous: eight depths of the six rows at a time, as
            // an 8 × 8 transpose (two rows of it unused).
            let mut p = 0;
            while p + 8 <= kc {
                let r: [__m256; 8] = std::array::from_fn(|r| {
                    if r < MR {
                        _mm256_loadu_ps(src.add(r * a.rs + p))
                    } else {
                        _mm256_setzero_ps()
                    }
                });
                let t = transpose8(r);
                let mut col = [0.0f32; 8];
                for (q, &x) in t.iter().enumerate() {
                    _mm256_storeu_ps(col.as_mut_ptr(), x);
                    std::ptr::copy_nonoverlapping(col.as_ptr(), dst.add((p + q) * MR), MR);
                }
                p += 8;
            }
            for p in p..kc {
                for r in 0..MR {
                    *dst.add(p * MR + r) = *src.add(r * a.rs + p);
                }
            }
            return;
        }
        if rows == MR && a.rs == 1 {
            // Columns contiguous (a weight gradient's `dyᵀ`): each depth's
            // six rows are one run of six floats.
            for p in 0..kc {
                let (from, to) = (src.add(p * a.cs), dst.add(p * MR));
                _mm_storeu_ps(to, _mm_loadu_ps(from));
                _mm_store_sd(to.add(4).cast(), _mm_load_sd(from.add(4).cast()));
            }
            return;
        }
        for p in 0..kc {
            for r in 0..MR {
                *dst.add(p * MR + r) = if r < rows {
                    *src.add(r * a.rs + p * a.cs)
                } else {
                    0.0
                };
            }
        }
    }
}

/// Packs columns `j0 .. j0 + nr` (≤ 16) and depths `p0 .. p0 + kc` of `b`
/// as `dst[p * NR + j] = b[p0 + p, j0 + j]`, zero for `j ≥ nr`.
///
/// # Safety
/// The source elements readable, `dst` writable for `kc * NR` floats and
/// 32-byte aligned.
#[target_feature(enable = "avx2,fma")]
unsafe fn pack_b(b: Raw, p0: usize, kc: usize, j0: usize, nr: usize, dst: *mut f32) {
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let src = b.ptr.add(p0 * b.rs + j0 * b.cs);
        if b.cs == 1 && nr == NR {
            for p in 0..kc {
                let row = src.add(p * b.rs);
                _mm256_store_ps(dst.add(p * NR), _mm256_loadu_ps(row));
                _mm256_store_ps(dst.add(p * NR + 8), _mm256_loadu_ps(row.add(8)));
            }
            return;
        }
        if b.rs == 1 && b.cs != 1 {
            // Columns contiguous in `p` (`B = Wᵀ`): 8 × 8 transposes of whole
            // 8-column halves, the rest element by element.
            for h in 0..2 {
                let cols = nr.saturating_sub(8 * h).min(8);
                let base = src.add(8 * h * b.cs);
                let out = dst.add(8 * h);
                let mut p = 0;
                if cols == 8 {
                    while p + 8 <= kc {
                        let t = transpose8(std::array::from_fn(|j| {
                            _mm256_loadu_ps(base.add(j * b.cs + p))
                        }));
                        for (q, &x) in t.iter().enumerate() {
                            _mm256_store_ps(out.add((p + q) * NR), x);
                        }
                        p += 8;
                    }
                }
                for p in p..kc {
                    for j in 0..8 {
                        *out.add(p * NR + j) = if j < cols {
                            *base.add(j * b.cs + p)
                        } else {
                            0.0
                        };
                    }
                }
            }
            return;
        }
        for p in 0..kc {
            for j in 0..NR {
                *dst.add(p * NR + j) = if j < nr {
                    *src.add(p * b.rs + j * b.cs)
                } else {
                    0.0
                };
            }
        }
    }
}

/// Transpose of an 8 × 8 block held as 8 row vectors.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let t: [__m256; 8] = std::array::from_fn(|i| {
        let (x, y) = (r[2 * (i / 2)], r[2 * (i / 2) + 1]);
        if i % 2 == 0 {
            _mm256_unpacklo_ps(x, y)
        } else {
            _mm256_unpackhi_ps(x, y)
        }
    });
    // t[2g + h]: rows 2g, 2g + 1 interleaved, low (h = 0) or high pairs.
    let u: [__m256; 8] = std::array::from_fn(|i| {
        let (q, s) = (i / 4, i % 4);
        let (x, y) = (t[4 * q + s / 2], t[4 * q + 2 + s / 2]);
        if s % 2 == 0 {
            _mm256_shuffle_ps::<0x44>(x, y)
        } else {
            _mm256_shuffle_ps::<0xEE>(x, y)
        }
    });
    // u[4q + s]: columns s, s + 4 (per 128-bit half) of rows 4q .. 4q + 4.
    std::array::from_fn(|j| {
        let (x, y) = (u[j % 4], u[4 + j % 4]);
        if j < 4 {
            _mm256_permute2f128_ps::<0x20>(x, y)
        } else {
            _mm256_permute2f128_ps::<0x31>(x, y)
        }
    })
}

/// `c[0..M, 0..N] (+)= a · b` as dot products along `k`: `A` rows at
/// `a + r * lda`, `B` columns at `b + j * ldb`, both contiguous in `k`;
/// each output's 16 lane sums as two 8-lane halves (lanes 0–7, 8–15),
/// reduced as [`super::portable::reduce16`].
///
/// # Safety
/// AVX2 and FMA; those `M` rows and `N` columns readable for `k` floats,
/// the `C` elements writable.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn dot_kernel<const M: usize, const N: usize>(
    k: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    rsc: usize,
    csc: usize,
    accumulate: bool,
) {
    // `acc[j][r]`: the two halves of output `(r, j)`.
    let mut acc = [[[_mm256_setzero_ps(); 2]; M]; N];
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let full = k / 16 * 16;
        let mut p = 0;
        while p < full {
            let av: [[__m256; 2]; M] = std::array::from_fn(|r| {
                let x = a.add(r * lda + p);
                [_mm256_loadu_ps(x), _mm256_loadu_ps(x.add(8))]
            });
            for (j, col) in acc.iter_mut().enumerate() {
                let y = b.add(j * ldb + p);
                let bv = [_mm256_loadu_ps(y), _mm256_loadu_ps(y.add(8))];
                fma_tile(col, &av, &bv);
            }
            p += 16;
        }
        if full < k {
            // The last, partial step: zero in the lanes past `k` (which add
            // `0 · 0`, as the masked vector step of the other paths does).
            let left = k - full;
            let mask = |h: usize| {
                let idx = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
                let lim = _mm256_set1_epi32((left as i32) - 8 * h as i32);
                _mm256_cmpgt_epi32(lim, idx)
            };
            let masks = [mask(0), mask(1)];
            let av: [[__m256; 2]; M] = std::array::from_fn(|r| {
                let x = a.add(r * lda + full);
                [
                    _mm256_maskload_ps(x, masks[0]),
                    _mm256_maskload_ps(x.add(8), masks[1]),
                ]
            });
            for (j, col) in acc.iter_mut().enumerate() {
                let y = b.add(j * ldb + full);
                let bv = [
                    _mm256_maskload_ps(y, masks[0]),
                    _mm256_maskload_ps(y.add(8), masks[1]),
                ];
                fma_tile(col, &av, &bv);
            }
        }
        for (j, col) in acc.iter().enumerate() {
            for (r, &[lo, hi]) in col.iter().enumerate() {
                // 16 → 8 → 4 → 2 → 1, as `reduce16`.
                let s8 = _mm256_add_ps(lo, hi);
                let s4 = _mm_add_ps(_mm256_castps256_ps128(s8), _mm256_extractf128_ps::<1>(s8));
                let s2 = _mm_add_ps(s4, _mm_movehl_ps(s4, s4));
                let s = _mm_cvtss_f32(s2) + _mm_cvtss_f32(_mm_movehdup_ps(s2));
                let dst = c.add(r * rsc + j * csc);
                *dst = if accumulate { *dst + s } else { s };
            }
        }
    }
}

/// One step of the dot kernel for one column of `B`: `acc[r] += av[r] · bv`
/// per half.
#[inline]
#[target_feature(enable = "avx2,fma")]
fn fma_tile<const M: usize>(acc: &mut [[__m256; 2]; M], av: &[[__m256; 2]; M], bv: &[__m256; 2]) {
    for (x, a) in acc.iter_mut().zip(av) {
        for h in 0..2 {
            x[h] = _mm256_fmadd_ps(a[h], bv[h], x[h]);
        }
    }
}

/// `c (+)= a · b` by [`dot_kernel`] tiles; `a.cs == 1`, `b.rs == 1`.
///
/// # Safety
/// AVX2 and FMA; `a`, `b` readable and `c` writable at every element of
/// their shapes, `c` strided by `(rsc, csc)`.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn dot_gemm(
    m: usize,
    k: usize,
    n: usize,
    a: Raw,
    b: Raw,
    c: *mut f32,
    rsc: usize,
    csc: usize,
    accumulate: bool,
) {
    macro_rules! tile {
        ($i:expr, $rows:expr, $j:expr, $cols:expr; $($mm:literal)*) => {{
            let (i, j) = ($i, $j);
            // SAFETY: the tile is inside the operands (caller).
            let (ap, bp, cp) = unsafe {
                (a.ptr.add(i * a.rs), b.ptr.add(j * b.cs), c.add(i * rsc + j * csc))
            };
            match ($rows, $cols) {
                $(
                    // SAFETY: a `rows × cols` tile inside the operands.
                    ($mm, 1) => unsafe { dot_kernel::<$mm, 1>(k, ap, a.rs, bp, b.cs, cp, rsc, csc, accumulate) },
                    ($mm, 2) => unsafe { dot_kernel::<$mm, 2>(k, ap, a.rs, bp, b.cs, cp, rsc, csc, accumulate) },
                )*
                _ => unreachable!(),
            }
        }};
    }
    for (j, cols) in balanced(n, n.div_ceil(2)) {
        // Register budget: 2·M·N accumulators + the loads ≤ 16.
        let mmax = [3, 2][cols - 1];
        for (i, rows) in balanced(m, m.div_ceil(mmax)) {
            tile!(i, rows, j, cols; 1 2 3);
        }
    }
}
