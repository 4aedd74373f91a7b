//! The AVX-512F f32 kernels: a 12 × 32 broadcast micro-kernel over packed
//! panels of `B`, and the dot-product kernel for narrow outputs (see the
//! parent module for the summation orders every path shares).

use super::{MR, NC, NC_T, NR, Raw, SCRATCH, a_whole_in_l2, balanced, lines, packed_panel};
use std::arch::x86_64::*;

/// `prefetchw`: fetch the cache line of `p` into L1 in the exclusive
/// state, ready to be written. A hint only: it never faults (any
/// address will do) and changes no value.
#[inline(always)]
fn prefetch_for_write(p: *const f32) {
    // SAFETY: `prefetchw` reads and writes no memory or register
    // visibly and cannot fault; every x86-64 CPU with AVX-512 has it.
    unsafe {
        std::arch::asm!(
            "prefetchw [{0}]",
            in(reg) p,
            options(nostack, preserves_flags, readonly)
        )
    };
}

/// Lane mask of the first `n` (≤ 16) lanes.
#[inline(always)]
fn lanes(n: usize) -> __mmask16 {
    if n >= 16 { 0xFFFF } else { (1u16 << n) - 1 }
}

/// `c[0..rows, 0..nr] (+)= Σ_p a[p] ⊗ b[p]` over `kc` steps: `rows`
/// (= `M`) scalars of `A` at `a + p * lda + r` (packed, or columns
/// contiguous), or with `AR` at `a + r * lda + p` (rows contiguous, read
/// in place); `NV` vectors of `B` at `b + p * ldb`, `C` rows at
/// `c + r * ldc`, `mask` the valid lanes of each column vector.
///
/// # Safety
/// AVX-512F; every address above must be readable (`B` only in its
/// masked lanes) and the `C` tile writable.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn bcast_kernel<const M: usize, const NV: usize, const AR: bool>(
    kc: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    mask: [__mmask16; 8],
    load_c: bool,
    fused: Option<Fused>,
) {
    let mut acc = [[_mm512_setzero_ps(); NV]; M];
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        // The tile of `C` is written at the end, mostly to lines that
        // left the caches since the last use of the buffer (an
        // iteration ago): ask for them now, so the stores do not wait
        // for them one by one (3–6 % on a BCQ iteration, measured).
        // (Masked lanes may lie past the end of `C`: hence `wrapping_add`.)
        for r in 0..M {
            let row = c.wrapping_add(r * ldc);
            for v in 0..NV {
                prefetch_for_write(row.wrapping_add(16 * v));
            }
            prefetch_for_write(row.wrapping_add(16 * NV - 1));
        }
        if load_c {
            for (r, row) in acc.iter_mut().enumerate() {
                for (v, x) in row.iter_mut().enumerate() {
                    *x = _mm512_maskz_loadu_ps(mask[v], c.add(r * ldc + 16 * v));
                }
            }
        }
        // One step of `k`: the rank-1 update by `A[:, p]` and `B[p, :]`.
        let step = |acc: &mut [[__m512; NV]; M], ap: *const f32, bp: *const f32| {
            let mut bv = [_mm512_setzero_ps(); NV];
            for (v, x) in bv.iter_mut().enumerate() {
                *x = _mm512_loadu_ps(bp.add(16 * v));
            }
            for (r, row) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.add(r));
                for (x, &bb) in row.iter_mut().zip(&bv) {
                    *x = _mm512_fmadd_ps(av, bb, *x);
                }
            }
        };
        // Two steps per trip of the loop: the kernel alone runs ~10 %
        // faster in L1 than with one (measured). Each accumulator still
        // sees `p = 0, 1, 2, …` in order, so the sums are the same, and
        // they do not depend on where `A` is read from.
        if AR {
            steps_on_rows_in_place::<M, NV>(&mut acc, kc, a, lda, b, ldb);
        } else {
            let (mut ap, mut bp) = (a, b);
            for _ in 0..kc / 2 {
                step(&mut acc, ap, bp);
                step(&mut acc, ap.add(lda), bp.add(ldb));
                ap = ap.add(2 * lda);
                bp = bp.add(2 * ldb);
            }
            if kc % 2 == 1 {
                step(&mut acc, ap, bp);
            }
        }
        if let Some(f) = fused {
            // The separate pass's operations: `x + bias`, then
            // `max(x, 0)` with zero as the second operand (what the
            // compiled `f32::max(x, 0.0)` is: zero for NaN and −0).
            let bias: [__m512; NV] =
                std::array::from_fn(|v| _mm512_maskz_loadu_ps(mask[v], f.bias.add(16 * v)));
            for row in acc.iter_mut() {
                for (x, &b) in row.iter_mut().zip(&bias) {
                    *x = _mm512_add_ps(*x, b);
                    if f.relu {
                        *x = _mm512_max_ps(*x, _mm512_setzero_ps());
                    }
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &x) in row.iter().enumerate() {
                _mm512_mask_storeu_ps(c.add(r * ldc + 16 * v), mask[v], x);
            }
        }
    }
}

/// The `kc` steps of [`bcast_kernel`] with `A`'s rows read in place
/// (`A[r, p]` at `a + r * lda + p`), two steps per trip as there. Rows
/// `3j + t` are addressed as `base[j] + t · lda` (`t` = 0, 1, 2, a scale
/// of the addressing mode), and each scalar is broadcast straight from
/// memory by inline assembly: written with intrinsics, the compiler
/// hoisted the twelve broadcasts into registers it does not have
/// (spilling accumulators) and rebuilt the addresses every step, which
/// ran slower than packing `A` first.
///
/// # Safety
/// AVX-512F; as [`bcast_kernel`].
#[inline]
#[target_feature(enable = "avx512f")]
unsafe fn steps_on_rows_in_place<const M: usize, const NV: usize>(
    acc: &mut [[__m512; NV]; M],
    kc: usize,
    a: *const f32,
    lda: usize,
    b: *const f32,
    ldb: usize,
) {
    // `vbroadcastss` from `[base]`, or from `[base + stride · scale]`,
    // plus a displacement; it only reads the addressed float (not
    // `pure`, so the compiler keeps the broadcasts where they are).
    macro_rules! broadcast {
        ($base:expr, $d:literal) => {{
            let r: __m512;
            // SAFETY: the address is inside `A` (caller).
            unsafe {
                std::arch::asm!(
                    concat!("vbroadcastss {r}, dword ptr [{b}", $d, "]"),
                    r = out(zmm_reg) r,
                    b = in(reg) $base,
                    options(nostack, readonly, preserves_flags)
                )
            };
            r
        }};
        ($base:expr, $stride:expr, $scale:literal, $d:literal) => {{
            let r: __m512;
            // SAFETY: as above.
            unsafe {
                std::arch::asm!(
                    concat!("vbroadcastss {r}, dword ptr [{b}+{l}*", $scale, $d, "]"),
                    r = out(zmm_reg) r,
                    b = in(reg) $base,
                    l = in(reg) $stride,
                    options(nostack, readonly, preserves_flags)
                )
            };
            r
        }};
    }
    let stride = lda * 4;
    // One step: `B[p, :]` at `bp`, `A[:, p]` at `base[..] + d` bytes.
    macro_rules! step {
        ($base:expr, $bp:expr, $d:literal) => {{
            // SAFETY: `NV` vectors of `B` at `bp` (caller).
            let bv: [__m512; NV] =
                std::array::from_fn(|v| unsafe { _mm512_loadu_ps($bp.add(16 * v)) });
            macro_rules! row {
                ($r:literal, $av:expr) => {
                    if $r < M {
                        let av = $av;
                        for (x, &y) in acc[$r].iter_mut().zip(&bv) {
                            *x = _mm512_fmadd_ps(av, y, *x);
                        }
                    }
                };
            }
            row!(0, broadcast!($base[0], $d));
            row!(1, broadcast!($base[0], stride, "1", $d));
            row!(2, broadcast!($base[0], stride, "2", $d));
            row!(3, broadcast!($base[1], $d));
            row!(4, broadcast!($base[1], stride, "1", $d));
            row!(5, broadcast!($base[1], stride, "2", $d));
            row!(6, broadcast!($base[2], $d));
            row!(7, broadcast!($base[2], stride, "1", $d));
            row!(8, broadcast!($base[2], stride, "2", $d));
            row!(9, broadcast!($base[3], $d));
            row!(10, broadcast!($base[3], stride, "1", $d));
            row!(11, broadcast!($base[3], stride, "2", $d));
        }};
    }
    const { assert!(M <= 12, "rows 0..12 are spelled out above") };
    // Rows past `M` are never read: their bases are never dereferenced.
    let mut base: [*const f32; 4] = std::array::from_fn(|j| a.wrapping_add(3 * j * lda));
    let mut bp = b;
    for _ in 0..kc / 2 {
        // SAFETY: step `p + 1` of `B` is inside it (caller).
        let next = unsafe { bp.add(ldb) };
        step!(base, bp, "");
        step!(base, next, "+4");
        for x in &mut base {
            *x = x.wrapping_add(2);
        }
        // SAFETY: as above.
        bp = unsafe { bp.add(2 * ldb) };
    }
    if kc % 2 == 1 {
        step!(base, bp, "");
    }
}

/// A fused epilogue as the kernels take it: the bias of the tile's
/// first column, and whether ReLU follows.
#[derive(Clone, Copy)]
pub(super) struct Fused {
    pub bias: *const f32,
    pub relu: bool,
}

/// Dispatches [`bcast_kernel`] on a runtime row count `1..=MR`.
///
/// # Safety
/// As [`bcast_kernel`] with `M = rows`.
#[target_feature(enable = "avx512f")]
#[allow(clippy::too_many_arguments)]
unsafe fn bcast_tile(
    rows: usize,
    nr: usize,
    kc: usize,
    a: *const f32,
    a_rows: bool,
    lda: usize,
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
    load_c: bool,
    fused: Option<Fused>,
) {
    let mask = [lanes(nr), lanes(nr.saturating_sub(16)), 0, 0, 0, 0, 0, 0];
    macro_rules! go {
        ($($m:literal)*) => {
            match (rows, nr > 16, a_rows) {
                $(
                    // SAFETY: `rows == $m` and the caller's contract.
                    ($m, true, false) => unsafe {
                        bcast_kernel::<$m, 2, false>(kc, a, lda, b, ldb, c, ldc, mask, load_c, fused)
                    },
                    // SAFETY: as above.
                    ($m, false, false) => unsafe {
                        bcast_kernel::<$m, 1, false>(kc, a, lda, b, ldb, c, ldc, mask, load_c, fused)
                    },
                    // SAFETY: as above.
                    ($m, true, true) => unsafe {
                        bcast_kernel::<$m, 2, true>(kc, a, lda, b, ldb, c, ldc, mask, load_c, fused)
                    },
                    // SAFETY: as above.
                    ($m, false, true) => unsafe {
                        bcast_kernel::<$m, 1, true>(kc, a, lda, b, ldb, c, ldc, mask, load_c, fused)
                    },
                )*
                _ => unreachable!("row block of {rows}"),
            }
        };
    }
    go!(1 2 3 4 5 6 7 8 9 10 11 12);
}

/// Packs rows `i0 .. i0 + rows` and depths `p0 .. p0 + kc` of `a` as
/// `dst[p * rows + r] = a[i0 + r, p0 + p]`: for an `A` whose rows and
/// columns are both strided, or whose columns are contiguous but far
/// apart (see `a_gathered` in [`bcast_gemm`]); one column of at most 16
/// rows is then one masked vector.
///
/// # Safety
/// AVX-512F; the source elements readable, `dst` writable for
/// `kc * rows` floats.
#[target_feature(enable = "avx512f")]
unsafe fn pack_a(a: Raw, i0: usize, rows: usize, p0: usize, kc: usize, dst: *mut f32) {
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let src = a.ptr.add(i0 * a.rs + p0 * a.cs);
        if a.rs == 1 && rows <= 16 {
            let mask = lanes(rows);
            for p in 0..kc {
                let x = _mm512_maskz_loadu_ps(mask, src.add(p * a.cs));
                _mm512_mask_storeu_ps(dst.add(p * rows), mask, x);
            }
            return;
        }
        for p in 0..kc {
            for r in 0..rows {
                *dst.add(p * rows + r) = *src.add(r * a.rs + p * a.cs);
            }
        }
    }
}

/// Packs columns `j0 .. j0 + nr` (≤ 32) and depths `p0 .. p0 + kc` of
/// `b` as `dst[p * 32 + j] = b[p0 + p, j0 + j]`, zero beyond `nr`.
///
/// # Safety
/// AVX-512F; the source elements readable, `dst` writable for `kc * 32`
/// floats.
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn pack_b(b: Raw, p0: usize, kc: usize, j0: usize, nr: usize, dst: *mut f32) {
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let src = b.ptr.add(p0 * b.rs + j0 * b.cs);
        if b.cs == 1 {
            let mask = [lanes(nr), lanes(nr.saturating_sub(16))];
            for p in 0..kc {
                for (v, &mk) in mask.iter().enumerate() {
                    let x = _mm512_maskz_loadu_ps(mk, src.add(p * b.rs + 16 * v));
                    _mm512_store_ps(dst.add(p * NR + 16 * v), x);
                }
            }
        } else if b.rs == 1 {
            // Columns contiguous in `p` (`B = Wᵀ`): transpose 16 × 16.
            for h in 0..2 {
                let cols = nr.saturating_sub(16 * h).min(16);
                let base = src.add(16 * h * b.cs);
                let out = dst.add(16 * h);
                let mut p = 0;
                if cols == 16 {
                    while p + 16 <= kc {
                        let t = transpose16(std::array::from_fn(|j| {
                            _mm512_loadu_ps(base.add(j * b.cs + p))
                        }));
                        for (q, &x) in t.iter().enumerate() {
                            _mm512_store_ps(out.add((p + q) * NR), x);
                        }
                        p += 16;
                    }
                }
                while p < kc {
                    let w = (kc - p).min(16);
                    let mut t = [_mm512_setzero_ps(); 16];
                    for (j, x) in t.iter_mut().enumerate().take(cols) {
                        *x = _mm512_maskz_loadu_ps(lanes(w), base.add(j * b.cs + p));
                    }
                    let t = transpose16(t);
                    for (q, &x) in t.iter().enumerate().take(w) {
                        _mm512_store_ps(out.add((p + q) * NR), x);
                    }
                    p += w;
                }
            }
        } else {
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
}

/// Transpose of a 16 × 16 block held as 16 row vectors.
#[inline]
#[target_feature(enable = "avx512f")]
fn transpose16(r: [__m512; 16]) -> [__m512; 16] {
    let t: [__m512d; 16] = std::array::from_fn(|i| {
        let (x, y) = (r[i & !1], r[i | 1]);
        _mm512_castps_pd(if i & 1 == 0 {
            _mm512_unpacklo_ps(x, y)
        } else {
            _mm512_unpackhi_ps(x, y)
        })
    });
    // t[4i + q] (q = 0..4) = lo(r0, r1), hi(r0, r1), lo(r2, r3), hi(r2, r3).
    let r: [__m512; 16] = std::array::from_fn(|i| {
        let (g, q) = (i & !3, i & 3);
        let (x, y) = (t[g + (q >> 1)], t[g + 2 + (q >> 1)]);
        _mm512_castpd_ps(if q & 1 == 0 {
            _mm512_unpacklo_pd(x, y)
        } else {
            _mm512_unpackhi_pd(x, y)
        })
    });
    // Lane `l` of `r[4i + q]` now holds column `4l + q` of rows 4i..4i+4.
    let u: [__m512; 16] = std::array::from_fn(|i| {
        let (q, s) = (i & 3, i >> 2);
        let (x, y) = (r[q + 8 * (s >> 1)], r[q + 4 + 8 * (s >> 1)]);
        if s & 1 == 0 {
            _mm512_shuffle_f32x4::<0x44>(x, y)
        } else {
            _mm512_shuffle_f32x4::<0xEE>(x, y)
        }
    });
    // u[q + 4s]: s = 0: lanes 0,1 of rows-groups 0,1; s = 1: lanes 2,3 of
    // groups 0,1; s = 2, 3: the same for groups 2,3.
    std::array::from_fn(|c| {
        let (l, q) = (c >> 2, c & 3);
        let (x, y) = (u[q + 4 * (l >> 1)], u[q + 4 * (2 + (l >> 1))]);
        if l & 1 == 0 {
            _mm512_shuffle_f32x4::<0x88>(x, y)
        } else {
            _mm512_shuffle_f32x4::<0xDD>(x, y)
        }
    })
}

/// `c (+)= a · b` with `c` row-major (`c[i * ldc + j]`, any `a`, `b`
/// strides), then `fused` on the last pass, BLIS-style: `A` is read in
/// place when its rows or its columns are contiguous (else packed, and
/// a weight gradient's far-apart columns packed block by block);
/// `k` runs in passes (of ≤ `KC`, or one, see [`super::passes`]) and
/// `n` in chunks, each (pass, chunk) block of `B` packed into 32-column
/// panels. When `A` is small and stays in L2 whole (and its columns are
/// not contiguous), each panel is packed just before use into one
/// buffer (in L1 when the pass is at most `KC` deep) and every row
/// block of `A` streams past it; else,
/// the block's panels stay in L2 and for every row block of ≤ `MR` rows
/// (sized evenly) the `A` block stays in L1 while the micro-kernel
/// streams the panels past it (all passes of one row block in a row
/// when the whole packed `B` fits in L2). Blocks are visited in the order `B` lies
/// in memory (chunks outer when `B`'s columns are contiguous, passes
/// outer otherwise). Every output element is `Σ_p` in order `p = 0, 1, …`
/// whatever the order of the tiles, so results depend only on the data.
///
/// # Safety
/// AVX-512F; `a`, `b` readable and `c` writable (and self-disjoint) at
/// every element of their `m × k`, `k × n`, `m × n` shapes.
#[target_feature(enable = "avx512f")]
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
    fused: Option<Fused>,
    prepacked: *const f32,
) {
    SCRATCH.with_borrow_mut(|s| {
        // A small `A` stays in L2 whole (packed once if it must be); a
        // large strided one is packed block by block.
        let a_whole = a_whole_in_l2(m, k, &a);
        let kpasses = super::passes(k, a_whole, b.transposed());
        let kmax = k.div_ceil(kpasses);
        // Columns of `A` contiguous: the kernel broadcasts from them in
        // place ...
        let a_direct = a.rs == 1 && m > 1;
        // ... but when its columns lie a cache line or more apart (a
        // weight gradient's `dyᵀ`) and each row block serves several
        // panels, a step read in place touches a line of its own: the
        // block is packed once and reused instead (the 750² `dW` 6 %
        // faster, the same bits).
        let a_gathered = a_direct && a.cs >= 16 && n > NR;
        // Rows of `A` contiguous: the kernel broadcasts from them in place.
        let a_rows = !a_direct && a.cs == 1;
        // Chunks outer only while the whole of `A` stays in L2.
        let nt = b.transposed() && k > 1 && (a_direct || m * k <= 1 << 17);
        let ncmax = if nt { NC_T } else { NC };
        let nchunks = n.div_ceil(ncmax);
        let chunk = n.div_ceil(nchunks).next_multiple_of(NR);
        let blocks = m.div_ceil(MR);
        debug_assert!(
            prepacked.is_null() || a_whole,
            "B prepacked but A not whole in L2"
        );
        // A large `A` against a `B` whose every pass fits in L2 at once
        // (1000 × 400 × 300): `B` is packed whole and each row block
        // runs all its passes, so its stripe of `C` is reloaded from L1
        // between passes instead of from L3 (`C` is 1.2 MB).
        let rows_outer =
            !a_direct && !a_whole && kpasses > 1 && nchunks == 1 && k * chunk <= 1 << 18;
        let pb = lines(&mut s.b, if rows_outer { k } else { kmax } * chunk);
        let pa = if a_gathered {
            lines(&mut s.a, MR * kmax)
        } else if a_direct || a_rows {
            std::ptr::null_mut()
        } else if a_whole {
            let pa = lines(&mut s.a, m * k);
            for (p0, kc) in balanced(k, kpasses) {
                for (i, rows) in balanced(m, blocks) {
                    // SAFETY: in bounds of `a` (caller) and of the
                    // scratch sized above.
                    unsafe { pack_a(a, i, rows, p0, kc, pa.add(p0 * m + i * kc)) };
                }
            }
            pa
        } else {
            lines(&mut s.a, MR * kmax)
        };
        // The kernel's view of `A`'s row block `i .. i + rows`, depths
        // `p0 .. p0 + kc`: its start and stride, read in place, from the
        // whole packed `A`, or packed now into the block scratch.
        let a_block = |i: usize, rows: usize, p0: usize, kc: usize| -> (*const f32, usize) {
            // SAFETY: in bounds of `a` (caller) and of the scratch.
            unsafe {
                if a_gathered {
                    pack_a(a, i, rows, p0, kc, pa);
                    (pa.cast_const(), rows)
                } else if a_direct {
                    (a.ptr.add(i + p0 * a.cs), a.cs)
                } else if a_rows {
                    (a.ptr.add(i * a.rs + p0), a.rs)
                } else if a_whole {
                    (pa.add(p0 * m + i * kc).cast_const(), rows)
                } else {
                    pack_a(a, i, rows, p0, kc, pa);
                    (pa.cast_const(), rows)
                }
            }
        };
        // One (pass, chunk) block.
        let block = |p0: usize, kc: usize, j0: usize, nc: usize| {
            let load_c = accumulate || p0 > 0;
            // The epilogue goes with the last pass over `k`.
            let fused_at = |j: usize| {
                fused.filter(|_| p0 + kc == k).map(|f| Fused {
                    // SAFETY: `j < n`, inside the bias.
                    bias: unsafe { f.bias.add(j) },
                    relu: f.relu,
                })
            };
            if a_whole {
                // Panel outer, rows inner: the panel stays in L1 (or
                // close, in L2) and `A` streams past it, which moves 12 floats per step
                // from L2 instead of 32: 2–6 % faster at the 100-row
                // shapes (measured, `A` packed), a few % slower when `A`'s
                // columns are contiguous (so not then).
                for jj in (0..nc).step_by(NR) {
                    let nr = (nc - jj).min(NR);
                    let pb = if prepacked.is_null() {
                        // SAFETY: in bounds of `b` (caller) and of the
                        // scratch (one panel of `kmax × 32`).
                        unsafe { pack_b(b, p0, kc, j0 + jj, nr, pb) };
                        pb.cast_const()
                    } else {
                        let width = n.next_multiple_of(NR);
                        // SAFETY: the caller's packed `B` holds this panel.
                        unsafe { prepacked.add(packed_panel(p0, kc, j0 + jj, width)) }
                    };
                    for (i, rows) in balanced(m, blocks) {
                        let (ap, lda) = a_block(i, rows, p0, kc);
                        // SAFETY: the tile is inside `c`, the `A` block
                        // inside `a` or the packed scratch, the panel
                        // holds `kc × 32` floats.
                        unsafe {
                            bcast_tile(
                                rows,
                                nr,
                                kc,
                                ap,
                                a_rows,
                                lda,
                                pb,
                                NR,
                                c.add(i * ldc + j0 + jj),
                                ldc,
                                load_c,
                                fused_at(j0 + jj),
                            )
                        };
                    }
                }
                return;
            }
            for (q, jj) in (0..nc).step_by(NR).enumerate() {
                // SAFETY: in bounds of `b` (caller) and of the scratch.
                unsafe { pack_b(b, p0, kc, j0 + jj, (nc - jj).min(NR), pb.add(q * kc * NR)) };
            }
            for (i, rows) in balanced(m, blocks) {
                let (ap, lda) = a_block(i, rows, p0, kc);
                for (q, jj) in (0..nc).step_by(NR).enumerate() {
                    // SAFETY: the tile is inside `c`; the packed panel
                    // holds `kc × 32` floats.
                    unsafe {
                        bcast_tile(
                            rows,
                            (nc - jj).min(NR),
                            kc,
                            ap,
                            a_rows,
                            lda,
                            pb.add(q * kc * NR),
                            NR,
                            c.add(i * ldc + j0 + jj),
                            ldc,
                            load_c,
                            fused_at(j0 + jj),
                        )
                    };
                }
            }
        };
        let chunks = || (0..n).step_by(chunk).map(|j0| (j0, (n - j0).min(chunk)));
        if rows_outer {
            // Pass `p0` of `B` at `pb + p0 * chunk`, in 32-column panels.
            for (p0, kc) in balanced(k, kpasses) {
                for (q, jj) in (0..n).step_by(NR).enumerate() {
                    // SAFETY: in bounds of `b` (caller) and of the
                    // scratch (`k × chunk` floats).
                    unsafe {
                        pack_b(
                            b,
                            p0,
                            kc,
                            jj,
                            (n - jj).min(NR),
                            pb.add(p0 * chunk + q * kc * NR),
                        )
                    };
                }
            }
            for (i, rows) in balanced(m, blocks) {
                for (p0, kc) in balanced(k, kpasses) {
                    let (ap, lda) = a_block(i, rows, p0, kc);
                    let last = p0 + kc == k;
                    for (q, jj) in (0..n).step_by(NR).enumerate() {
                        let fused = fused.filter(|_| last).map(|f| Fused {
                            // SAFETY: `jj < n`, inside the bias.
                            bias: unsafe { f.bias.add(jj) },
                            relu: f.relu,
                        });
                        // SAFETY: the tile is inside `c`; the panel holds
                        // `kc × 32` floats.
                        unsafe {
                            bcast_tile(
                                rows,
                                (n - jj).min(NR),
                                kc,
                                ap,
                                a_rows,
                                lda,
                                pb.add(p0 * chunk + q * kc * NR),
                                NR,
                                c.add(i * ldc + jj),
                                ldc,
                                accumulate || p0 > 0,
                                fused,
                            )
                        };
                    }
                }
            }
        } else if nt {
            // `B = Wᵀ`: a chunk of columns is a run of rows of `W`.
            for (j0, nc) in chunks() {
                for (p0, kc) in balanced(k, kpasses) {
                    block(p0, kc, j0, nc);
                }
            }
        } else {
            for (p0, kc) in balanced(k, kpasses) {
                for (j0, nc) in chunks() {
                    block(p0, kc, j0, nc);
                }
            }
        }
    });
}

/// `c[0..M, 0..N] (+)= a · b` as dot products along `k`: `A` rows at
/// `a + r * lda`, `B` columns at `b + j * ldb`, both contiguous in `k`.
///
/// # Safety
/// AVX-512F; those `M` rows and `N` columns readable for `k` floats, the
/// `C` elements writable.
#[target_feature(enable = "avx512f")]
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
    let mut acc = [[_mm512_setzero_ps(); N]; M];
    // SAFETY (whole body): addresses as promised by the caller.
    unsafe {
        let step = |p: usize, mk: __mmask16, acc: &mut [[__m512; N]; M]| {
            let av: [__m512; M] =
                std::array::from_fn(|r| _mm512_maskz_loadu_ps(mk, a.add(r * lda + p)));
            let bv: [__m512; N] =
                std::array::from_fn(|j| _mm512_maskz_loadu_ps(mk, b.add(j * ldb + p)));
            for (row, &x) in acc.iter_mut().zip(&av) {
                for (s, &y) in row.iter_mut().zip(&bv) {
                    *s = _mm512_fmadd_ps(x, y, *s);
                }
            }
        };
        let full = k / 16 * 16;
        let mut p = 0;
        while p < full {
            step(p, 0xFFFF, &mut acc);
            p += 16;
        }
        if full < k {
            step(full, lanes(k - full), &mut acc);
        }
        for (r, row) in acc.iter().enumerate() {
            for (j, &x) in row.iter().enumerate() {
                let dst = c.add(r * rsc + j * csc);
                let s = _mm512_reduce_add_ps(x);
                *dst = if accumulate { *dst + s } else { s };
            }
        }
    }
}

/// `c (+)= a · b` by [`dot_kernel`] tiles; `a.cs == 1`, `b.rs == 1`.
///
/// # Safety
/// As [`bcast_gemm`], with `c` strided by `(rsc, csc)`.
#[target_feature(enable = "avx512f")]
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
                    ($mm, 3) => unsafe { dot_kernel::<$mm, 3>(k, ap, a.rs, bp, b.cs, cp, rsc, csc, accumulate) },
                    ($mm, 4) => unsafe { dot_kernel::<$mm, 4>(k, ap, a.rs, bp, b.cs, cp, rsc, csc, accumulate) },
                )*
                _ => unreachable!(),
            }
        }};
    }
    for (j, cols) in balanced(n, n.div_ceil(4)) {
        // Register budget: M·N accumulators + M rows + 1 column ≤ 32.
        let mmax = [12, 9, 7, 5][cols - 1];
        for (i, rows) in balanced(m, m.div_ceil(mmax)) {
            tile!(i, rows, j, cols; 1 2 3 4 5 6 7 8 9 10 11 12);
        }
    }
}
