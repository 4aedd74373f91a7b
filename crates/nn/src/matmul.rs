//! The one matrix product everything else is built on: `C (+)= A · B` over
//! strided views, single-threaded.
//!
//! # The same bits on every CPU
//!
//! Every f32 product computes each output element in one of two orders,
//! chosen from the shapes and layouts alone ([`choose`]), never from the
//! CPU:
//!
//! - **broadcast** (every product but the narrow heads): the FMA chain
//!   `c = fma(a[i,p], b[p,j], c)` over `p = 0, 1, …, k−1` in order, from the
//!   old value when accumulating and `+0` otherwise, then the fused bias
//!   (`c + bias[j]`) and ReLU (`maxps(c, 0)`) if given;
//! - **dot** (outputs narrower than 16 with `A`'s rows and `B`'s columns
//!   contiguous): 16 lane sums, lane `l` the FMA chain over
//!   `p = l, l + 16, …` (the last step adds `0 · 0` past `k`), reduced
//!   16 → 8 → 4 → 2 → 1 by adding halves, then added to the old value when
//!   accumulating.
//!
//! Three implementations, one file each, compute those orders: `avx512`
//! (a 12 × 32 broadcast micro-kernel with BLIS-style packing of `B`, `A`
//! read in place when its rows or columns are contiguous, thread-local
//! buffers reused across calls, a visiting order that follows `B`'s memory
//! layout, the dot kernel for the 3- and 1-wide heads), `avx2` (AVX2 + FMA:
//! a 6 × 16 micro-kernel over packed `A` and `B`, the dot kernel's 16 lanes
//! as two 8-lane halves) and `portable` (plain `mul_add` loops: the
//! reference the tests compare every other path with, and the path for any
//! layout the vector kernels do not take). [`crate::kernels`] picks one per
//! thread: the fastest the CPU has, or the one `BATCHRL_KERNELS` names. A
//! layer's bias and ReLU can ride on the product's last store
//! ([`matmul_fused`]) instead of a second pass over the output. Weights stay
//! in PyTorch's `[out, in]` layout.
//!
//! `f64` products (the gradient checks) go through the `gemm` crate 0.19,
//! which is also the reference the bench's sgemm peak is measured with; no
//! `f32` result depends on it. How the kernels were chosen and what they
//! reach is in `docs/PERFORMANCE.md`.

use std::any::TypeId;
use std::cell::RefCell;

use crate::Float;
use crate::kernels::{KernelPath, kernel_path};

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

/// The GEMM implementation and the CPU, for reports.
pub(crate) fn backend() -> String {
    format!(
        "f32 kernels: {} on {} (gemm 0.19 for f64), no threads",
        kernel_path(),
        crate::kernels::cpu_model()
    )
}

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
        if TypeId::of::<T>() != TypeId::of::<f32>()
            || kernel_path() != KernelPath::Avx512
            || b.rows == 0
        {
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
    if let Some(shape) = packed.shape.filter(|_| kernel_path() == KernelPath::Avx512) {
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
        return matmul_f32(c32, a32, b32, accumulate, force.flatten(), e32);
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
    TypeId::of::<T>() == TypeId::of::<f32>()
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

/// `c (+)= a · b` for f32 on the current thread's kernel path
/// ([`crate::kernels::kernel_path`]), by the kernel [`choose`] picks (or
/// `force`), with `epilogue` fused when the kernel can; whether the
/// epilogue was applied. Every path gives the same bits: the kernel's order
/// (broadcast or dot, see the module docs) is chosen from the shapes and
/// layouts alone, and a layout a vector path does not take runs on the
/// portable kernels, which have the same orders.
fn matmul_f32(
    c: &mut ViewMut<'_, f32>,
    a: &View<'_, f32>,
    b: &View<'_, f32>,
    accumulate: bool,
    force: Option<Kernel>,
    epilogue: Option<Epilogue<'_, f32>>,
) -> bool {
    let path = kernel_path();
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
    // Only the portable arms ask (the vector paths never reach them).
    let fma = || KernelPath::Avx2.available() && !plain_portable();
    // The product (possibly transposed below) as the portable kernels take it.
    let product = |a, b, m, n, crs, ccs| portable::Product {
        m,
        k,
        n,
        a,
        b,
        c: cptr,
        cs: (crs, ccs),
        accumulate,
    };
    match kernel {
        Kernel::Dot | Kernel::DotT => {
            if kernel == Kernel::DotT {
                (ra, rb) = (rb.t(), ra.t());
                (m, n, crs, ccs) = (n, m, ccs, crs);
            }
            let contiguous = ra.cs == 1 && rb.rs == 1;
            // SAFETY (every arm): the path's CPU features are present
            // (`kernel_path` only returns available paths); the views were
            // bounds-checked for these shapes and strides, and `c` is a
            // unique, self-disjoint borrow (see `matmul`).
            unsafe {
                match path {
                    KernelPath::Avx512 if contiguous => {
                        avx512::dot_gemm(m, k, n, ra, rb, cptr, crs, ccs, accumulate)
                    }
                    KernelPath::Avx2 if contiguous => {
                        avx2::dot_gemm(m, k, n, ra, rb, cptr, crs, ccs, accumulate)
                    }
                    _ => portable::dot_gemm(product(ra, rb, m, n, crs, ccs), fma()),
                }
            }
            epilogue.is_none()
        }
        Kernel::Bcast | Kernel::BcastT => {
            if kernel == Kernel::BcastT {
                (ra, rb) = (rb.t(), ra.t());
                (m, n, crs, ccs) = (n, m, ccs, crs);
            }
            // The bias runs along the columns of `c`, so only the
            // untransposed product can fuse it.
            let fuse = epilogue.filter(|_| kernel == Kernel::Bcast);
            let rows_of_c = ccs == 1 || n == 1;
            // SAFETY (every arm): as above; the bias has `n` elements
            // (`matmul_fused`).
            unsafe {
                match path {
                    KernelPath::Avx512 if rows_of_c => avx512::bcast_gemm(
                        m,
                        k,
                        n,
                        ra,
                        rb,
                        cptr,
                        crs,
                        accumulate,
                        fuse.map(|e| avx512::Fused {
                            bias: e.bias.as_ptr(),
                            relu: e.relu,
                        }),
                        std::ptr::null(),
                    ),
                    KernelPath::Avx2 if rows_of_c => avx2::bcast_gemm(
                        m,
                        k,
                        n,
                        ra,
                        rb,
                        cptr,
                        crs,
                        accumulate,
                        fuse.map(|e| (e.bias.as_ptr(), e.relu)),
                    ),
                    _ => portable::bcast_gemm(
                        product(ra, rb, m, n, crs, ccs),
                        fuse.map(|e| (e.bias.as_ptr(), e.relu)),
                        fma(),
                    ),
                }
            }
            epilogue.is_none() || fuse.is_some()
        }
    }
}

#[cfg(test)]
use tests::plain_portable;
/// Whether the portable kernels run as compiled for any CPU even where the
/// CPU has FMA (only tests ask).
#[cfg(not(test))]
fn plain_portable() -> bool {
    false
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

/// The kernel for a product: the dot order for an output narrower than a
/// vector whose `A` rows and `B` columns are contiguous (the heads), the
/// broadcast order otherwise. The order never depends on `m`, so a row's
/// result is the same however many rows the product has (one state or a
/// batch); `m` only picks between a kernel and its transpose, which sum in
/// the same order.
fn choose(m: usize, _k: usize, n: usize, a: &Raw, b: &Raw, crs: usize, ccs: usize) -> Kernel {
    let nt = a.cs == 1 && b.rs == 1;
    if nt && n < 16 {
        if n <= m { Kernel::Dot } else { Kernel::DotT }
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
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod portable;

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

#[cfg(not(target_arch = "x86_64"))]
mod avx2 {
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
        _: Option<(*const f32, bool)>,
    ) {
        unreachable!("AVX2 is x86-64 only")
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
        unreachable!("AVX2 is x86-64 only")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::{available_paths, with_kernel_path};
    use std::cell::Cell;

    thread_local! {
        static PLAIN: Cell<bool> = const { Cell::new(false) };
    }

    /// Whether the portable kernels run as compiled for any CPU (calling
    /// `fmaf`) even where the CPU has FMA (tests of that build).
    pub(super) fn plain_portable() -> bool {
        PLAIN.get()
    }

    /// `f()` on every kernel path this CPU has (and, if `plain`, on the
    /// portable kernels compiled for any CPU): asserts that all give the
    /// bits of the portable path, and returns them.
    pub(crate) fn every_path_same_bits(plain: bool, f: impl Fn() -> Vec<f32>) -> Vec<f32> {
        let want = with_kernel_path(KernelPath::Portable, &f);
        let mut runs: Vec<(String, Vec<f32>)> = available_paths()
            .into_iter()
            .filter(|&p| p != KernelPath::Portable)
            .map(|p| (p.name().to_string(), with_kernel_path(p, &f)))
            .collect();
        if plain {
            PLAIN.set(true);
            runs.push((
                "portable without FMA".into(),
                with_kernel_path(KernelPath::Portable, &f),
            ));
            PLAIN.set(false);
        }
        for (name, got) in runs {
            assert_eq!(got.len(), want.len());
            let bad = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits());
            assert!(
                bad.is_none(),
                "{name} differs from portable at {bad:?}: {:?} vs {:?}",
                bad.map(|i| got[i]),
                bad.map(|i| want[i])
            );
        }
        want
    }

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
        for &(m, k, n) in &shapes {
            for layout in 0..8 {
                let (at, bt, ct) = (layout & 1 != 0, layout & 2 != 0, layout & 4 != 0);
                seed += 1;
                let a = operand(m, k, at, seed);
                let b = operand(k, n, bt, seed + 1000);
                let c0 = operand(m, n, ct, seed + 2000);
                // Every kernel forced on the smaller shapes; the automatic
                // choice on all (the large ones take it in production).
                let big = m * k * n > 1 << 22;
                for &kernel in kernels.iter().filter(|k| !big || k.is_none()) {
                    for accumulate in [false, true] {
                        let c = every_path_same_bits(m * k * n <= 1 << 20, || {
                            let mut c = c0.data.clone();
                            let mut cv = ViewMut::new(&mut c, c0.offset, m, n, c0.rs, c0.cs);
                            matmul_f32(
                                &mut cv,
                                &a.view(m, k),
                                &b.view(k, n),
                                accumulate,
                                kernel,
                                None,
                            );
                            c
                        });
                        // Every row of the small shapes, every 7th of the large.
                        for i in (0..m).step_by(if big { 7 } else { 1 }) {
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
    }

    /// The fused bias and ReLU give the bits of the separate pass they
    /// replace (`matmul`, then `+= bias` and `Activation::forward`), also
    /// on zeros of either sign, infinities, subnormals and NaNs, with and
    /// without subnormals flushed, overwriting and accumulating.
    #[test]
    fn fused_epilogue_matches_the_separate_pass() {
        for path in available_paths() {
            with_kernel_path(path, fused_epilogue_on_the_current_path);
        }
    }

    fn fused_epilogue_on_the_current_path() {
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
                        assert!(fused, "{m}×{k}×{n}: not fused");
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
        assert!(fused_runs >= 32, "fused {fused_runs} times");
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
        for path in available_paths() {
            with_kernel_path(path, broadcast_order_on_the_current_path);
        }
    }

    fn broadcast_order_on_the_current_path() {
        let value =
            |i: usize, salt: usize| ((i * 2_654_435_761 + salt) % 1999) as f32 / 997.0 - 1.0;
        // Small products, then two whose `A` passes L2 while `B` is one
        // chunk (each block of `A` packed just before its tiles), in one
        // pass over `k` and in three.
        let small = (1..=12)
            .chain([13, 25])
            .flat_map(|m| [1, 2, 7, 256, 513, 1000].map(|k| (m, k, 40 + m)));
        for (m, k, n) in small.chain([(601, 230, 200), (400, 513, 100)]) {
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
                    matmul_f32(
                        &mut ViewMut::new(&mut c, 0, m, n, n, 1),
                        &a,
                        &View::new(&b, 0, k, n, n, 1),
                        accumulate,
                        Some(Kernel::Bcast),
                        None,
                    );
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

    /// A row's result does not depend on the rows around it: the products
    /// of the networks' layouts (forward `x · Wᵀ`, with and without the
    /// fused epilogue, for wide and narrow outputs; backward `dy · W`) give
    /// each row of a 100-row product the bits of the same row multiplied
    /// alone or in a block of 13, on every path.
    #[test]
    fn a_row_gives_the_same_bits_whatever_the_row_count() {
        for &(k, n) in &[(750, 750), (14, 400), (300, 3), (750, 1), (400, 20)] {
            let a = operand(100, k, false, 71);
            let w = operand(n, k, false, 72);
            let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.01 - 0.2).collect();
            for (transposed, fuse) in [(true, false), (true, true), (false, false)] {
                // `B = Wᵀ` (k × n), or a row-major `k × n` matrix.
                let b = if transposed {
                    View::new(&w.data, w.offset, n, k, w.rs, 1).t()
                } else {
                    View::new(&w.data, w.offset, k, n, n, 1)
                };
                let rows = |i0: usize, m: usize| {
                    every_path_same_bits(false, || {
                        let mut c = vec![0.0f32; m * n];
                        let av = View::new(&a.data, a.offset + i0 * a.rs, m, k, a.rs, 1);
                        let cv = ViewMut::new(&mut c, 0, m, n, n, 1);
                        if fuse {
                            let e = Epilogue {
                                bias: &bias,
                                relu: true,
                            };
                            if !matmul_fused(cv, av, b, false, e) {
                                for row in c.chunks_mut(n) {
                                    row.iter_mut().zip(&bias).for_each(|(v, &b)| *v += b);
                                    crate::Activation::Relu.forward(row);
                                }
                            }
                        } else {
                            matmul(cv, av, b, false);
                        }
                        c
                    })
                };
                let all = rows(0, 100);
                for (i0, m) in [(0, 1), (37, 1), (99, 1), (13, 13), (87, 13)] {
                    let part = rows(i0, m);
                    let same = part
                        .iter()
                        .zip(&all[i0 * n..(i0 + m) * n])
                        .all(|(x, y)| x.to_bits() == y.to_bits());
                    assert!(
                        same,
                        "k {k} n {n} Wᵀ {transposed} fused {fuse}: rows {i0}..+{m}"
                    );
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
            ("cql fwd 7936x256x256 NT", 7936, 256, 256, false, true),
            ("cql dx 7936x256x256 NN", 7936, 256, 256, false, false),
            ("cql dW 256x7936x256 TN", 256, 7936, 256, true, false),
            ("cql l1 7936x23x256 NT", 7936, 23, 256, false, true),
            ("cql l1 7936x14x256 NT", 7936, 14, 256, false, true),
            ("cql l1dW 23x7936x256 TN", 23, 7936, 256, true, false),
            ("td3 fwd 256x256x256 NT", 256, 256, 256, false, true),
            ("td3 dx 256x256x256 NN", 256, 256, 256, false, false),
            ("td3 dW 256x256x256 TN", 256, 256, 256, true, false),
            ("td3 l1 256x14x256 NT", 256, 14, 256, false, true),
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
                // The FMA probe of the fastest vector path the CPU has.
                let fastest = [KernelPath::Avx512, KernelPath::Avx2]
                    .into_iter()
                    .find(|p| p.available());
                if let Some(s) = fastest.and_then(|p| crate::bench::fma_probe_seconds(p, flops)) {
                    best[2] = best[2].min(s);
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
