//! The one matrix product everything else is built on: `C (+)= A · B` over
//! strided views, single-threaded.
//!
//! Backend chosen by measurement on the project machine (2-core Sapphire
//! Rapids Xeon with AVX-512, one thread, f32, GFLOP/s, median of repeats,
//! `A`/`B` row-major unless marked ᵀ):
//!
//! | shape `m×k×n`                      | matrixmultiply 0.3.11 (avx512) | gemm 0.19 (x86-v4) |
//! |------------------------------------|------:|------:|
//! | 2048×2048×2048 (peak)              | 180 | 217 |
//! | 100×750×750, `Bᵀ` (forward)        | 141 | 161 |
//! | 100×750×750 (backward `dx`)        | 152 | 178 |
//! | 750×100×750, `Aᵀ` (backward `dW`)  | 187 | 202 |
//! | 100×14×750, `Bᵀ` (first layer)     | 119 | 130 |
//! | 1000×750×750, `Bᵀ` (1000-row pass) | 188 | 213 |
//! | 1000×750×3, `Bᵀ` (output head)     |  18 |  21 |
//!
//! `gemm` (pure Rust, runtime-dispatched AVX-512 kernels, its `rayon`
//! feature off) won those by 8–20 % and remains the portable path (`f64`,
//! CPUs without AVX-512F, outputs without a unit stride). For `f32` on
//! AVX-512F this module has its own kernels (below), measured against `gemm`
//! in the same process (`cargo test -p nn --release perf -- --ignored
//! --nocapture`): a 12 × 32 broadcast micro-kernel with BLIS-style packing
//! of `B` (`A` is read in place when its rows or columns are contiguous)
//! into thread-local buffers that are reused (no allocation per call once a
//! shape has been seen), a visiting order that follows `B`'s memory layout
//! (`W` is bigger than L2 and is streamed from L3 on every pass), and a
//! dot-product kernel for outputs narrower than a vector (the 3- and
//! 1-wide heads, ~2.5× `gemm`). A layer's bias and ReLU can ride on the
//! product's last store ([`matmul_fused`]) instead of a second pass over the
//! output. Weights stay in PyTorch's `[out, in]` layout. Every summation
//! order depends only on the shapes, so results are bit-reproducible.

use std::any::TypeId;
use std::cell::RefCell;

use crate::Float;

/// A read-only strided view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

/// A writable strided view: element `(i, j)` is `data[i * rs + j * cs]`.
pub(crate) struct ViewMut<'a, T> {
    pub data: &'a mut [T],
    pub rows: usize,
    pub cols: usize,
    pub rs: usize,
    pub cs: usize,
}

fn in_bounds(len: usize, rows: usize, cols: usize, rs: usize, cs: usize) -> bool {
    rows == 0 || cols == 0 || (rows - 1) * rs + (cols - 1) * cs < len
}

impl<'a, T> View<'a, T> {
    /// A view of `data` starting at `offset`.
    ///
    /// # Panics
    /// If the view reaches past the end of `data`.
    pub fn new(
        data: &'a [T],
        offset: usize,
        rows: usize,
        cols: usize,
        rs: usize,
        cs: usize,
    ) -> Self {
        let data = &data[offset.min(data.len())..];
        assert!(
            in_bounds(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }

    /// The transposed view.
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

impl<'a, T> ViewMut<'a, T> {
    /// A writable view of `data` starting at `offset`.
    ///
    /// # Panics
    /// If the view reaches past the end of `data`, or rows overlap.
    pub fn new(
        data: &'a mut [T],
        offset: usize,
        rows: usize,
        cols: usize,
        rs: usize,
        cs: usize,
    ) -> Self {
        let start = offset.min(data.len());
        let data = &mut data[start..];
        assert!(
            in_bounds(data.len(), rows, cols, rs, cs),
            "matrix view out of bounds"
        );
        assert!(
            rows <= 1 || cols <= 1 || rs >= cols * cs || cs >= rows * rs,
            "writable matrix view aliases itself"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs,
        }
    }
}

/// Name of the GEMM implementation, for reports.
pub(crate) const BACKEND: &str =
    "own AVX-512 f32 kernels (gemm 0.19 for f64 / fallback), no threads";

/// What happens to each output element after its last product term, in a
/// fused pass: `c[i, j] = act(c[i, j] + bias[j])` with the same IEEE
/// operations as [`crate::Linear`]'s separate bias-and-activation pass
/// (an `f32` add, then ReLU as `max(x, 0)`), so the bits are the same; the
/// output is then written once instead of written, re-read and rewritten.
#[derive(Clone, Copy)]
pub(crate) struct Epilogue<'a, T> {
    /// One bias per output column.
    pub bias: &'a [T],
    /// Whether ReLU follows the bias.
    pub relu: bool,
}

/// `c (+)= a · b` followed by `epilogue` when that can be fused into the
/// product's last pass over `c` (the f32 broadcast kernels); `false` when
/// it was not applied, and the caller must apply it.
///
/// # Panics
/// If the shapes do not agree or the bias is not `c.cols` long.
pub(crate) fn matmul_fused<T: Float>(
    c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    accumulate: bool,
    epilogue: Epilogue<'_, T>,
) -> bool {
    assert_eq!(epilogue.bias.len(), c.cols, "bias length differs");
    matmul_with(c, a, b, accumulate, None, Some(epilogue))
}

/// `c = a · b`, or `c += a · b` when `accumulate`.
///
/// # Panics
/// If the shapes do not agree.
pub(crate) fn matmul<T: Float>(
    c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    accumulate: bool,
) {
    matmul_with(c, a, b, accumulate, None, None);
}

/// [`matmul`] on the `gemm` crate alone: the reference the bench's peak is
/// also measured with.
pub(crate) fn matmul_gemm_crate<T: Float>(
    c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    accumulate: bool,
) {
    matmul_with(c, a, b, accumulate, Some(None), None);
}

/// The `B` operand of several products packed once, in the panels the
/// f32 broadcast kernel reads, so that the products (the row blocks of one
/// batch in [`crate::Mlp::predict`]) do not each pack it again. The panels
/// are what [`matmul`] would pack itself, so the results are the same bits.
#[derive(Default)]
pub(crate) struct PackedB {
    data: Vec<Line>,
    /// Shape of the packed `B` (`k × n`); `None` when nothing is packed
    /// (no AVX-512, not `f32`), and the products fall back to [`matmul`].
    shape: Option<(usize, usize)>,
    /// Passes over `k` the panels were packed in ([`passes`]).
    kpasses: usize,
}

impl PackedB {
    /// Packs `b` (reusing this buffer) for [`matmul_packed`]; whether it did.
    pub(crate) fn pack<T: Float>(&mut self, b: View<'_, T>) -> bool {
        self.shape = None;
        if TypeId::of::<T>() != TypeId::of::<f32>() || !have_avx512() || b.rows == 0 {
            return false;
        }
        // SAFETY: `T` is `f32` (checked just above).
        let b = unsafe { &*(&raw const b).cast::<View<'_, f32>>() };
        let (k, n) = (b.rows, b.cols);
        let width = n.next_multiple_of(NR);
        let dst = lines(&mut self.data, k * width);
        let raw = Raw {
            ptr: b.data.as_ptr(),
            rs: b.rs,
            cs: b.cs,
        };
        self.kpasses = passes(k, true, raw.transposed());
        for (p0, kc) in balanced(k, self.kpasses) {
            for j0 in (0..n).step_by(NR) {
                // SAFETY: AVX-512F is present; the view was bounds-checked and
                // the scratch holds `k × width` floats.
                unsafe {
                    avx512::pack_b(
                        raw,
                        p0,
                        kc,
                        j0,
                        (n - j0).min(NR),
                        dst.add(packed_panel(p0, kc, j0, width)),
                    )
                };
            }
        }
        self.shape = Some((k, n));
        true
    }
}

/// Offset in a [`PackedB`] of the panel of columns `j0 .. j0 + 32` in the
/// pass over depths `p0 .. p0 + kc` (passes one after another, each
/// `kc × width` floats in 32-column panels).
fn packed_panel(p0: usize, kc: usize, j0: usize, width: usize) -> usize {
    p0 * width + (j0 / NR) * kc * NR
}

/// [`matmul_fused`] (or [`matmul`] without an epilogue) with `b` also
/// given packed: the packed panels are used when the broadcast kernel runs
/// the product with `A` packed whole, else `b` is packed as usual. Whether
/// the epilogue was applied.
///
/// # Panics
/// If the shapes do not agree, or `packed` holds another shape of `B`.
pub(crate) fn matmul_packed<T: Float>(
    c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    packed: &PackedB,
    accumulate: bool,
    epilogue: Option<Epilogue<'_, T>>,
) -> bool {
    if let Some(shape) = packed.shape {
        assert_eq!(shape, (b.rows, b.cols), "packed B has another shape");
        assert_eq!(a.cols, b.rows, "inner dimensions differ");
        assert_eq!((c.rows, c.cols), (a.rows, b.cols), "output shape differs");
        if let Some(e) = &epilogue {
            assert_eq!(e.bias.len(), c.cols, "bias length differs");
        }
        let (m, k, n) = (a.rows, a.cols, b.cols);
        let ra = Raw {
            ptr: a.data.as_ptr().cast(),
            rs: a.rs,
            cs: a.cs,
        };
        let rb = Raw {
            ptr: b.data.as_ptr().cast(),
            rs: b.rs,
            cs: b.cs,
        };
        if m > 0
            && c.cs == 1
            && a_whole_in_l2(m, k, &ra)
            && packed.kpasses == passes(k, true, rb.transposed())
            && choose(m, k, n, &ra, &rb, c.rs, c.cs) == Kernel::Bcast
        {
            // `T` is `f32`: only then is `packed.shape` set.
            let fused = epilogue.map(|e| avx512::Fused {
                bias: e.bias.as_ptr().cast(),
                relu: e.relu,
            });
            // SAFETY: AVX-512F is present (`PackedB::pack`); the views were
            // bounds-checked for these shapes and strides, `c` is a unique,
            // self-disjoint borrow, the bias has `n` elements, and `packed`
            // holds `b`'s panels for `A` packed whole.
            unsafe {
                avx512::bcast_gemm(
                    m,
                    k,
                    n,
                    ra,
                    rb,
                    c.data.as_mut_ptr().cast(),
                    c.rs,
                    accumulate,
                    fused,
                    packed.data.as_ptr().cast(),
                )
            };
            return true;
        }
    }
    matmul_with(c, a, b, accumulate, None, epilogue)
}

/// [`matmul`], optionally forcing one f32 kernel (tests) or the `gemm`
/// crate (`Some(None)`), with an epilogue to fuse if possible; whether it
/// was applied.
fn matmul_with<T: Float>(
    mut c: ViewMut<'_, T>,
    a: View<'_, T>,
    b: View<'_, T>,
    accumulate: bool,
    force: Option<Option<Kernel>>,
    epilogue: Option<Epilogue<'_, T>>,
) -> bool {
    assert_eq!(a.cols, b.rows, "inner dimensions differ");
    assert_eq!((c.rows, c.cols), (a.rows, b.cols), "output shape differs");
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return epilogue.is_none();
    }
    if k == 0 {
        if !accumulate {
            for i in 0..m {
                for j in 0..n {
                    c.data[i * c.rs + j * c.cs] = T::ZERO;
                }
            }
        }
        return epilogue.is_none();
    }
    if TypeId::of::<T>() == TypeId::of::<f32>() && force != Some(None) {
        // SAFETY: `T` is `f32` (checked just above), so `ViewMut<T>`,
        // `View<T>` and `Epilogue<T>` are exactly their `f32` versions.
        let (c32, a32, b32, e32) = unsafe {
            (
                &mut *(&raw mut c).cast::<ViewMut<'_, f32>>(),
                &*(&raw const a).cast::<View<'_, f32>>(),
                &*(&raw const b).cast::<View<'_, f32>>(),
                *(&raw const epilogue).cast::<Option<Epilogue<'_, f32>>>(),
            )
        };
        if let Some(fused) = matmul_f32(c32, a32, b32, accumulate, force.flatten(), e32) {
            return fused;
        }
    }
    gemm_crate(c, a, b, accumulate);
    epilogue.is_none()
}

/// The portable path: the `gemm` crate (allocates its packing buffers).
fn gemm_crate<T: Float>(c: ViewMut<'_, T>, a: View<'_, T>, b: View<'_, T>, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // SAFETY: the three views were bounds-checked on construction for these
    // dimensions and strides, and `c` is a unique borrow that does not alias
    // itself (checked in `ViewMut::new`), so it cannot alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.data.as_mut_ptr(),
            c.cs as isize,
            c.rs as isize,
            accumulate,
            a.data.as_ptr(),
            a.cs as isize,
            a.rs as isize,
            b.data.as_ptr(),
            b.cs as isize,
            b.rs as isize,
            T::ONE,
            T::ONE,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

// ---------------------------------------------------------------------------
// The AVX-512 f32 path.
// ---------------------------------------------------------------------------

/// Depth of one pass over `k` (a packed `MR × KC` block of `A` is 12 KiB and
/// stays in L1).
const KC: usize = 256;

/// Passes over `k` of a product (each `C` tile is stored after every pass,
/// and reloaded by the next, which changes no sum: each element's
/// accumulator still sees `p = 0, 1, …` in order).
///
/// With `A` whole in L2 each panel of `B` is packed just before it is used
/// (or all of `B` in advance, by [`PackedB`]): then `k` of at most `3 · KC`
/// goes in one pass when `B` is a transposed weight (`Wᵀ`, whose pack then
/// reads whole rows of `W` in one stream each instead of `KC`-long pieces,
/// and whose tiles of `C` are stored once), or when it is deeper than
/// `2 · KC`. Measured against passes of ≤ `KC`, the same bits: the
/// 1100-row decoder's `predict` 3.5–4 % faster, the 100-row 750² forward
/// and `dx` 2–3 %, the 400 → 300 forward 2 %, BCQ 1–4 %; a copied `B` of
/// depth 300 (BC's `dx`) ran 3 % slower in one pass, hence the depth test.
fn passes(k: usize, a_whole: bool, b_transposed: bool) -> usize {
    if a_whole && k <= 3 * KC && (b_transposed || k > 2 * KC) {
        1
    } else {
        k.div_ceil(KC)
    }
}

/// Columns of `B` packed at once (`KC × NC` floats, 768 KiB, stay in L2).
const NC: usize = 768;
/// The same when `B`'s columns are contiguous (`B = Wᵀ`): a chunk is then
/// `NC_T` whole rows of `W`.
const NC_T: usize = 256;
/// Rows of the broadcast micro-kernel (12 × 32 accumulators = 24 zmm).
const MR: usize = 12;
/// Columns of the broadcast micro-kernel (two zmm vectors).
const NR: usize = 32;

/// One cache line of scratch floats, so packed panels start 64-byte aligned.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct Line([f32; 16]);

/// Packing buffers reused by every call on this thread: after the first call
/// at a given shape the f32 path allocates nothing.
struct Scratch {
    a: Vec<Line>,
    b: Vec<Line>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = const {
        RefCell::new(Scratch { a: Vec::new(), b: Vec::new() })
    };
}

fn lines(buf: &mut Vec<Line>, floats: usize) -> *mut f32 {
    let want = floats.div_ceil(16);
    if buf.len() < want {
        buf.resize(want, Line([0.0; 16]));
    }
    buf.as_mut_ptr().cast()
}

/// Whether products of `T` run on this module's own f32 kernels, whose
/// every summation order depends only on `k` (not on the row count).
pub(crate) fn own_f32_kernels<T: Float>() -> bool {
    TypeId::of::<T>() == TypeId::of::<f32>() && have_avx512()
}

/// Whether the AVX-512 kernels can run here (`std` caches the CPUID probe).
fn have_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// A raw strided f32 operand: element `(i, j)` at `ptr + i * rs + j * cs`.
#[derive(Clone, Copy)]
struct Raw {
    ptr: *const f32,
    rs: usize,
    cs: usize,
}

impl Raw {
    /// Columns contiguous and rows not: a transposed row-major matrix
    /// (`B = Wᵀ`).
    fn transposed(&self) -> bool {
        self.rs == 1 && self.cs != 1
    }

    fn t(self) -> Self {
        Self {
            ptr: self.ptr,
            rs: self.cs,
            cs: self.rs,
        }
    }
}

/// `c (+)= a · b` for f32 on the AVX-512 kernels, with `epilogue` fused
/// when the kernel can; `None` (nothing written) when the CPU or the layout
/// is not supported, else whether the epilogue was applied.
fn matmul_f32(
    c: &mut ViewMut<'_, f32>,
    a: &View<'_, f32>,
    b: &View<'_, f32>,
    accumulate: bool,
    force: Option<Kernel>,
    epilogue: Option<Epilogue<'_, f32>>,
) -> Option<bool> {
    if !have_avx512() {
        return None;
    }
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let (mut ra, mut rb) = (
        Raw {
            ptr: a.data.as_ptr(),
            rs: a.rs,
            cs: a.cs,
        },
        Raw {
            ptr: b.data.as_ptr(),
            rs: b.rs,
            cs: b.cs,
        },
    );
    let cptr = c.data.as_mut_ptr();
    let (mut m, mut n, mut crs, mut ccs) = (m, n, c.rs, c.cs);
    let kernel = force.unwrap_or_else(|| choose(m, k, n, &ra, &rb, crs, ccs));
    match kernel {
        Kernel::Dot | Kernel::DotT => {
            if kernel == Kernel::DotT {
                (ra, rb) = (rb.t(), ra.t());
                (m, n, crs, ccs) = (n, m, ccs, crs);
            }
            if ra.cs != 1 || rb.rs != 1 {
                return None;
            }
            // SAFETY: AVX-512F is present; the views were bounds-checked for
            // these shapes and strides, and `c` is a unique, self-disjoint
            // borrow (see `matmul`).
            unsafe { avx512::dot_gemm(m, k, n, ra, rb, cptr, crs, ccs, accumulate) };
            Some(epilogue.is_none())
        }
        Kernel::Bcast | Kernel::BcastT => {
            if kernel == Kernel::BcastT {
                (ra, rb) = (rb.t(), ra.t());
                (m, n, crs, ccs) = (n, m, ccs, crs);
            }
            if ccs != 1 && n > 1 {
                return None;
            }
            // The bias runs along the columns of `c`, so only the
            // untransposed product can fuse it.
            let fuse = epilogue
                .filter(|_| kernel == Kernel::Bcast)
                .map(|e| avx512::Fused {
                    bias: e.bias.as_ptr(),
                    relu: e.relu,
                });
            // SAFETY: as above; the bias has `n` elements (`matmul_fused`).
            unsafe {
                avx512::bcast_gemm(
                    m,
                    k,
                    n,
                    ra,
                    rb,
                    cptr,
                    crs,
                    accumulate,
                    fuse,
                    std::ptr::null(),
                )
            };
            Some(epilogue.is_none() || fuse.is_some())
        }
    }
}

/// Which f32 kernel runs a product.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kernel {
    /// Dot products along `k` (`A` rows and `B` columns contiguous), for
    /// outputs too narrow to vectorise across.
    Dot,
    /// [`Kernel::Dot`] on the transposed product `cᵀ = bᵀ · aᵀ`.
    DotT,
    /// Broadcast `A`, vectorise across the columns of `C`.
    Bcast,
    /// [`Kernel::Bcast`] on the transposed product.
    BcastT,
}

fn choose(m: usize, _k: usize, n: usize, a: &Raw, b: &Raw, crs: usize, ccs: usize) -> Kernel {
    let nt = a.cs == 1 && b.rs == 1;
    if nt && n < 16 && n <= m {
        Kernel::Dot
    } else if nt && m < 16 {
        Kernel::DotT
    } else if ccs == 1 || n == 1 {
        Kernel::Bcast
    } else if crs == 1 || m == 1 {
        Kernel::BcastT
    } else {
        Kernel::Bcast
    }
}

/// Whether the broadcast kernel takes all of `A` (`m × k`) as one block
/// (packed at once if it is packed at all): it is small enough to stay in
/// L2 and its columns are not contiguous.
fn a_whole_in_l2(m: usize, k: usize, a: &Raw) -> bool {
    !(a.rs == 1 && m > 1) && m * k <= 1 << 17
}

/// Splits `0..len` into `parts` contiguous ranges whose sizes differ by at
/// most one, larger first; yields `(start, size)`.
pub(crate) fn balanced(len: usize, parts: usize) -> impl Iterator<Item = (usize, usize)> {
    let (base, extra) = (len / parts, len % parts);
    (0..parts).map(move |i| (i * base + i.min(extra), base + usize::from(i < extra)))
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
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
}

#[cfg(not(target_arch = "x86_64"))]
mod avx512 {
    use super::Raw;

    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn bcast_gemm(
        _: usize,
        _: usize,
        _: usize,
        _: Raw,
        _: Raw,
        _: *mut f32,
        _: usize,
        _: bool,
        _: Option<Fused>,
        _: *const f32,
    ) {
        unreachable!("AVX-512 is x86-64 only")
    }

    pub(super) unsafe fn pack_b(_: Raw, _: usize, _: usize, _: usize, _: usize, _: *mut f32) {
        unreachable!("AVX-512 is x86-64 only")
    }

    #[derive(Clone, Copy)]
    pub(super) struct Fused {
        pub bias: *const f32,
        pub relu: bool,
    }

    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn dot_gemm(
        _: usize,
        _: usize,
        _: usize,
        _: Raw,
        _: Raw,
        _: *mut f32,
        _: usize,
        _: usize,
        _: bool,
    ) {
        unreachable!("AVX-512 is x86-64 only")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, n: usize, a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut c = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                for p in 0..k {
                    c[i * n + j] += a[i * k + p] * b[p * n + j];
                }
            }
        }
        c
    }

    #[test]
    fn matches_naive_product_for_every_layout() {
        for &(m, k, n) in &[(1, 1, 1), (7, 5, 3), (33, 17, 65), (100, 14, 75)] {
            let a: Vec<f64> = (0..m * k).map(|i| ((i * 7) % 11) as f64 - 5.0).collect();
            let b: Vec<f64> = (0..k * n).map(|i| ((i * 5) % 13) as f64 - 6.0).collect();
            let at: Vec<f64> = (0..m * k).map(|i| a[(i % m) * k + i / m]).collect();
            let bt: Vec<f64> = (0..k * n).map(|i| b[(i % k) * n + i / k]).collect();
            let want = naive(m, k, n, &a, &b);
            for (a_view, b_view) in [
                (View::new(&a, 0, m, k, k, 1), View::new(&b, 0, k, n, n, 1)),
                (
                    View::new(&at, 0, k, m, m, 1).t(),
                    View::new(&bt, 0, n, k, k, 1).t(),
                ),
            ] {
                let mut c = vec![1.0; m * n];
                matmul(ViewMut::new(&mut c, 0, m, n, n, 1), a_view, b_view, false);
                assert_eq!(c, want);
                matmul(ViewMut::new(&mut c, 0, m, n, n, 1), a_view, b_view, true);
                let twice: Vec<f64> = want.iter().map(|x| 2.0 * x).collect();
                assert_eq!(c, twice);
            }
        }
    }

    /// A stored operand: its buffer and the view of it the test multiplies.
    struct Operand {
        data: Vec<f32>,
        offset: usize,
        rs: usize,
        cs: usize,
    }

    /// `rows × cols` values in a buffer laid out row- or column-major, with
    /// a leading offset and padded leading dimension, like the weight blocks
    /// of a multi-input layer.
    fn operand(rows: usize, cols: usize, transposed: bool, seed: u64) -> Operand {
        let (offset, pad) = (3, 5);
        let (rs, cs) = if transposed {
            (1, rows + pad)
        } else {
            (cols + pad, 1)
        };
        let len = offset + rows.max(1) * cols.max(1) + (rows + cols) * pad + 1;
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let data = (0..len)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                (state >> 40) as f32 / (1u64 << 24) as f32 - 0.5
            })
            .collect();
        Operand {
            data,
            offset,
            rs,
            cs,
        }
    }

    impl Operand {
        fn view(&self, rows: usize, cols: usize) -> View<'_, f32> {
            View::new(&self.data, self.offset, rows, cols, self.rs, self.cs)
        }
        fn at(&self, i: usize, j: usize) -> f32 {
            self.data[self.offset + i * self.rs + j * self.cs]
        }
    }

    /// Every f32 kernel (and the automatic choice) against an f64 triple
    /// loop, on shapes that are not multiples of any tile, for every
    /// operand and output layout, overwriting and accumulating.
    #[test]
    fn f32_kernels_match_naive_product() {
        let shapes = [
            (1, 1, 1),
            (1, 750, 1),
            (7, 5, 3),
            (1, 7, 100),
            (100, 7, 1),
            (13, 17, 33),
            (12, 256, 32),
            (17, 300, 16),
            (100, 750, 3),
            (100, 14, 750),
            (100, 750, 750),
            (750, 100, 750),
            (1000, 17, 100),
            (11, 1000, 47),
            (1000, 750, 3),
            (400, 400, 50),
        ];
        let kernels = [
            None,
            Some(Kernel::Dot),
            Some(Kernel::DotT),
            Some(Kernel::Bcast),
            Some(Kernel::BcastT),
        ];
        let mut seed = 0;
        let mut ran_fast = 0;
        for &(m, k, n) in &shapes {
            for layout in 0..8 {
                let (at, bt, ct) = (layout & 1 != 0, layout & 2 != 0, layout & 4 != 0);
                seed += 1;
                let a = operand(m, k, at, seed);
                let b = operand(k, n, bt, seed + 1000);
                let c0 = operand(m, n, ct, seed + 2000);
                for &kernel in &kernels {
                    // The dot kernels need contiguous `A` rows and `B` columns.
                    if matches!(kernel, Some(Kernel::Dot | Kernel::DotT))
                        && !(a.cs == 1 && b.rs == 1)
                    {
                        continue;
                    }
                    for accumulate in [false, true] {
                        let mut c = c0.data.clone();
                        let mut cv = ViewMut::new(&mut c, c0.offset, m, n, c0.rs, c0.cs);
                        let ran = matmul_f32(
                            &mut cv,
                            &a.view(m, k),
                            &b.view(k, n),
                            accumulate,
                            kernel,
                            None,
                        )
                        .is_some();
                        // Every layout here has a unit-stride output, which the
                        // broadcast kernels (and the automatic choice) accept.
                        assert!(
                            ran || !have_avx512()
                                || matches!(kernel, Some(Kernel::Bcast | Kernel::BcastT))
                        );
                        if !ran {
                            continue;
                        }
                        ran_fast += 1;
                        for i in 0..m {
                            for j in 0..n {
                                let (mut want, mut size) = (0.0f64, 0.0f64);
                                for p in 0..k {
                                    let t = f64::from(a.at(i, p)) * f64::from(b.at(p, j));
                                    want += t;
                                    size += t.abs();
                                }
                                let before = f64::from(c0.at(i, j));
                                if accumulate {
                                    want += before;
                                    size += before.abs();
                                }
                                let got = f64::from(c[c0.offset + i * c0.rs + j * c0.cs]);
                                let tol =
                                    4.0 * (k as f64 + 1.0).sqrt() * f64::from(f32::EPSILON) * size
                                        + 1e-30;
                                assert!(
                                    (got - want).abs() <= tol,
                                    "{m}×{k}×{n} layout {layout} {kernel:?} acc {accumulate}: \
                                     c[{i},{j}] = {got}, want {want} ± {tol}"
                                );
                            }
                        }
                        // Elements outside the view are untouched.
                        let inside = |idx: usize| {
                            idx >= c0.offset && {
                                let r = idx - c0.offset;
                                let (i, j) = if c0.cs == 1 {
                                    (r / c0.rs, r % c0.rs)
                                } else {
                                    (r % c0.cs, r / c0.cs)
                                };
                                i < m && j < n
                            }
                        };
                        for (idx, (&x, &y)) in c.iter().zip(&c0.data).enumerate() {
                            assert!(
                                inside(idx) || x.to_bits() == y.to_bits(),
                                "wrote outside the view"
                            );
                        }
                    }
                }
            }
        }
        assert!(
            ran_fast > 0 || !have_avx512(),
            "the AVX-512 kernels never ran"
        );
    }

    /// The fused bias and ReLU give the bits of the separate pass they
    /// replace (`matmul`, then `+= bias` and `Activation::forward`), also
    /// on zeros of either sign, infinities, subnormals and NaNs, with and
    /// without subnormals flushed, overwriting and accumulating.
    #[test]
    fn fused_epilogue_matches_the_separate_pass() {
        let specials = [
            -0.0,
            0.0,
            f32::NAN,
            -f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            1e-40,
            -1e-40,
            f32::MIN_POSITIVE,
        ];
        let (mut seed, mut fused_runs) = (50, 0);
        for &(m, k, n) in &[
            (13, 17, 40),
            (40, 17, 40),
            (100, 300, 50),
            (30, 600, 33),
            (400, 400, 50),
            (1, 5, 20),
        ] {
            for flush in [false, true] {
                for relu in [false, true] {
                    for accumulate in [false, true] {
                        seed += 1;
                        let mut a = operand(m, k, false, seed);
                        let b = operand(k, n, true, seed + 100);
                        let mut c0 = operand(m, n, false, seed + 200);
                        let mut bias = operand(1, n, false, seed + 300).data[3..3 + n].to_vec();
                        // Specials where they reach whole outputs: a zero or
                        // special row of `A`, special starting values and biases.
                        for (q, &x) in specials.iter().enumerate() {
                            let i = q % m;
                            let j = (7 * q) % n;
                            let row = a.offset + i * a.rs;
                            if q % 3 == 0 {
                                a.data[row..row + k].fill(0.0);
                            } else {
                                a.data[row + q % k] = x;
                            }
                            c0.data[c0.offset + i * c0.rs + j] = x;
                            bias[j] = x;
                            bias[(j + 1) % n] = -0.0;
                            c0.data[c0.offset + ((i + 1) % m) * c0.rs + j] = -0.0;
                        }
                        let _flush = flush.then(crate::denormal::FlushSubnormals::new);
                        let mut want = c0.data.clone();
                        matmul(
                            ViewMut::new(&mut want, c0.offset, m, n, c0.rs, 1),
                            a.view(m, k),
                            b.view(k, n),
                            accumulate,
                        );
                        let act = if relu {
                            crate::Activation::Relu
                        } else {
                            crate::Activation::Identity
                        };
                        for i in 0..m {
                            let row = &mut want[c0.offset + i * c0.rs..][..n];
                            row.iter_mut().zip(&bias).for_each(|(v, &b)| *v += b);
                            act.forward(row);
                        }
                        let mut got = c0.data.clone();
                        let fused = matmul_fused(
                            ViewMut::new(&mut got, c0.offset, m, n, c0.rs, 1),
                            a.view(m, k),
                            b.view(k, n),
                            accumulate,
                            Epilogue { bias: &bias, relu },
                        );
                        if !fused {
                            assert!(!have_avx512() || m < 16, "{m}×{k}×{n}: not fused");
                            continue;
                        }
                        fused_runs += 1;
                        // Where two NaNs meet, which one's sign and payload
                        // survives depends on the operand order the compiler
                        // picks (it may commute an add or a multiply-add),
                        // in the separate pass as in the kernels; NaN-ness
                        // itself, and every other bit, must agree.
                        let same =
                            |x: f32, y: f32| x.to_bits() == y.to_bits() || x.is_nan() && y.is_nan();
                        let bad = (0..got.len()).find(|&x| !same(got[x], want[x]));
                        assert!(
                            bad.is_none(),
                            "{m}×{k}×{n} relu {relu} acc {accumulate} flush {flush}: at {bad:?} \
                             {:?} vs {:?}",
                            bad.map(|x| (got[x], got[x].to_bits(), c0.data[x])),
                            bad.map(|x| (want[x], want[x].to_bits())),
                        );
                    }
                }
            }
        }
        assert!(
            fused_runs >= 32 || !have_avx512(),
            "fused {fused_runs} times"
        );
    }

    /// The broadcast kernel sums every output in the order `p = 0, 1, …`
    /// with one FMA per term (the bits of a scalar `mul_add` chain), however
    /// `A` is laid out: rows contiguous (broadcast in place), columns
    /// contiguous (in place) or neither (packed); for every row-block size
    /// 1 ..= 12, odd and even depths, one or several passes over `k`, and
    /// overwriting or accumulating. So where `A` is read from never changes
    /// a bit.
    #[test]
    fn broadcast_kernel_sums_in_order_whatever_the_layout_of_a() {
        if !have_avx512() {
            return;
        }
        let value =
            |i: usize, salt: usize| ((i * 2_654_435_761 + salt) % 1999) as f32 / 997.0 - 1.0;
        for m in (1..=12).chain([13, 25]) {
            for &k in &[1, 2, 7, 256, 513, 1000] {
                let n = 40 + m;
                let b: Vec<f32> = (0..k * n).map(|i| value(i, 7)).collect();
                let base: Vec<f32> = (0..m * k).map(|i| value(i, 3)).collect();
                let c0: Vec<f32> = (0..m * n).map(|i| value(i, 11)).collect();
                // (rows, then columns (read in place, then packed block by
                // block), then neither contiguous): A(i, p) at i * rs + p * cs.
                for (rs, cs) in [(k + 3, 1), (1, m + 2), (1, m + 21), (2 * k + 1, 2)] {
                    let mut data = vec![f32::NAN; (m - 1) * rs + (k - 1) * cs + 1];
                    for i in 0..m {
                        for p in 0..k {
                            data[i * rs + p * cs] = base[i * k + p];
                        }
                    }
                    let a = View::new(&data, 0, m, k, rs, cs);
                    for accumulate in [false, true] {
                        let mut c = c0.clone();
                        let ran = matmul_f32(
                            &mut ViewMut::new(&mut c, 0, m, n, n, 1),
                            &a,
                            &View::new(&b, 0, k, n, n, 1),
                            accumulate,
                            Some(Kernel::Bcast),
                            None,
                        );
                        assert!(ran.is_some());
                        for i in 0..m {
                            for j in 0..n {
                                let mut want = if accumulate { c0[i * n + j] } else { 0.0 };
                                for p in 0..k {
                                    want = base[i * k + p].mul_add(b[p * n + j], want);
                                }
                                assert_eq!(
                                    c[i * n + j].to_bits(),
                                    want.to_bits(),
                                    "m {m} k {k} (rs, cs) {:?} accumulate {accumulate} at ({i}, {j})",
                                    (rs, cs)
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    /// The f32 path is deterministic: same inputs, bit-identical outputs,
    /// whatever ran before on the thread (scratch contents) or how often.
    #[test]
    fn f32_product_is_bit_reproducible() {
        let (m, k, n) = (100, 750, 750);
        let a = operand(m, k, false, 1);
        let b = operand(k, n, true, 2);
        let run = || {
            let mut c = vec![0.0f32; m * n];
            matmul(
                ViewMut::new(&mut c, 0, m, n, n, 1),
                a.view(m, k),
                b.view(k, n),
                false,
            );
            c
        };
        let first = run();
        let other = operand(37, 29, true, 3);
        let mut junk = vec![0.0f32; 37 * 37];
        matmul(
            ViewMut::new(&mut junk, 0, 37, 37, 37, 1),
            other.view(37, 29),
            operand(29, 37, false, 4).view(29, 37),
            false,
        );
        for _ in 0..3 {
            let again = run();
            assert!(
                first
                    .iter()
                    .zip(&again)
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            );
        }
    }
}

#[cfg(test)]
mod perf {
    use super::*;
    use std::time::Instant;

    fn filled(len: usize, seed: usize) -> Vec<f32> {
        (0..len)
            .map(|i| ((i * 31 + seed * 17) % 23) as f32 / 23.0 - 0.5)
            .collect()
    }

    /// `cargo test -p nn --release perf -- --ignored --nocapture`
    #[test]
    #[ignore = "timing, not a test"]
    fn shapes() {
        // (name, m, k, n, a transposed, b transposed)
        let cases: &[(&str, usize, usize, usize, bool, bool)] = &[
            ("l1 12x256x32 NN", 12, 256, 32, false, false),
            ("l1 96x256x32 NN", 96, 256, 32, false, false),
            ("l2 96x256x256 NN", 96, 256, 256, false, false),
            ("peak 2048 NN", 2048, 2048, 2048, false, false),
            ("fwd 100x750x750 NT", 100, 750, 750, false, true),
            ("dx 100x750x750 NN", 100, 750, 750, false, false),
            ("dW 750x100x750 TN", 750, 100, 750, true, false),
            ("fwd1 100x14x750 NT", 100, 14, 750, false, true),
            ("dec 1000x750x750 NT", 1000, 750, 750, false, true),
            ("head 1000x750x3 NT", 1000, 750, 3, false, true),
            ("crit 100x400x300 NT", 100, 400, 300, false, true),
            ("crit 1000x400x300 NT", 1000, 400, 300, false, true),
            ("crit 1000x14x400 NT", 1000, 14, 400, false, true),
            ("bc dx 100x300x400 NN", 100, 300, 400, false, false),
            ("bc dW 300x100x400 TN", 300, 100, 400, true, false),
            ("bc fwd 100x400x300 NT", 100, 400, 300, false, true),
            ("l1 143x14x400 NT", 143, 14, 400, false, true),
            ("l1 100x14x750 NT", 100, 14, 750, false, true),
            ("l1 143x17x750 NT", 143, 17, 750, false, true),
        ];
        let reps: usize = std::env::var("REPS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(15);
        let only = std::env::var("ONLY").unwrap_or_default();
        for &(name, m, k, n, at, bt) in cases {
            if !name.contains(&only) {
                continue;
            }
            let a = filled(m * k, 1);
            let b = filled(k * n, 2);
            let mut c = vec![0.0f32; m * n];
            let av = if at {
                View::new(&a, 0, k, m, m, 1).t()
            } else {
                View::new(&a, 0, m, k, k, 1)
            };
            let bv = if bt {
                View::new(&b, 0, n, k, k, 1).t()
            } else {
                View::new(&b, 0, k, n, n, 1)
            };
            let flops = 2.0 * (m * k * n) as f64;
            let inner = ((2e7 / flops) as usize).max(1);
            let mut best = [f64::INFINITY; 3];
            for _ in 0..reps {
                #[cfg(target_arch = "x86_64")]
                {
                    let iters = (flops / (2.0 * 24.0 * 16.0)) as usize;
                    let t = Instant::now();
                    // SAFETY: AVX-512F on the test machine.
                    std::hint::black_box(unsafe { super::perf_kernel::probe(iters) });
                    best[2] = best[2].min(t.elapsed().as_secs_f64());
                }
                for (which, force) in [None, Some(None)].into_iter().enumerate() {
                    let t = Instant::now();
                    for _ in 0..inner {
                        matmul_with(
                            ViewMut::new(&mut c, 0, m, n, n, 1),
                            av,
                            bv,
                            false,
                            force,
                            None,
                        );
                    }
                    let s = t.elapsed().as_secs_f64() / inner as f64;
                    best[which] = best[which].min(s);
                }
            }
            println!(
                "{name:<24} ours {:6.1} GFLOP/s {:5.1}%  gemm {:6.1} GFLOP/s {:5.1}%  (FMA probe {:6.1})",
                flops / best[0] / 1e9,
                100.0 * best[2] / best[0],
                flops / best[1] / 1e9,
                100.0 * best[2] / best[1],
                flops / best[2] / 1e9,
            );
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod perf_kernel {
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn probe(iters: usize) -> f32 {
        let mut acc = [_mm512_set1_ps(1.0); 24];
        let (b0, b1) = (_mm512_set1_ps(0.999), _mm512_set1_ps(1e-7));
        for _ in 0..iters {
            for x in acc.iter_mut() {
                *x = _mm512_fmadd_ps(*x, b0, b1);
            }
            std::hint::black_box(());
        }
        let mut s = _mm512_setzero_ps();
        for x in acc {
            s = _mm512_add_ps(s, x);
        }
        _mm512_reduce_add_ps(s)
    }
}
