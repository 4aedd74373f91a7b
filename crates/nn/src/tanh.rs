//! `tanh` for `f32`: [`tanhf`], fdlibm's `tanhf` (and the `expm1f` it
//! calls) ported to Rust, and a replica of it sixteen lanes at a time on
//! AVX-512.
//!
//! fdlibm's `tanhf` is a few exact-argument branches around one rational
//! approximation, all in plain `float` operations (no fused multiply-add),
//! so [`tanhf`] gives the same bits on every CPU and under any MXCSR mode;
//! it is also glibc's `tanhf` from 1995 through glibc 2.36, whose bits it
//! has on every one of the 2³² inputs (`tanhf_every_input`, an ignored
//! test; a sample runs in `make test` where the C library is glibc 2.36).
//! Later glibc versions (2.41's correctly rounded `tanhf`) and other
//! libraries (musl's, `libm`'s) round differently, which is why the
//! networks do not call the C library's. [`tanh16`] performs the same
//! sequence of IEEE operations on every lane, computing each branch and
//! selecting per lane, so each lane gets [`tanhf`]'s bits (checked at first
//! use on a spread of inputs covering every branch, [`replica_agrees`]).
//! A policy head calls `tanh` once per action coordinate: 600 values per BC
//! iteration at HalfCheetah's sizes take 8.1–9.1 µs one by one and 1.8 µs
//! through the replica; BCQ's heads on the 1000 repeated next states take
//! 13 000 a step.
//!
//! The constants are fdlibm's (Copyright (C) 1993 by Sun Microsystems, Inc.:
//! "Permission to use, copy, modify, and distribute this software is freely
//! granted, provided that this notice is preserved.").

/// fdlibm's `ln 2` split in two (`HI` exact in the products below), `1/ln 2`,
/// and the scaled coefficients of `expm1f`'s rational approximation, as
/// their bit patterns.
const LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
const INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
const Q: [f32; 5] = [
    f32::from_bits(0xbd08_8889),
    f32::from_bits(0x3ad0_0d01),
    f32::from_bits(0xb8a6_70cd),
    f32::from_bits(0x3686_7e54),
    f32::from_bits(0xb457_edbb),
];

/// fdlibm's `tanhf` (`s_tanhf.c`): `tanh(x)` with the same bits on every
/// CPU.
pub(crate) fn tanhf(x: f32) -> f32 {
    let bits = x.to_bits();
    let ix = bits & 0x7fff_ffff;
    let negative = bits >> 31 != 0;
    if ix >= 0x7f80_0000 {
        // ±∞ → ±1, NaN → NaN.
        return if negative {
            1.0 / x - 1.0
        } else {
            1.0 / x + 1.0
        };
    }
    let z = if ix < 0x41b0_0000 {
        // |x| < 22.
        if ix == 0 {
            return x;
        }
        if ix < 0x2400_0000 {
            // |x| < 2⁻⁵⁵.
            return x * (1.0 + x);
        }
        let abs = f32::from_bits(ix);
        if ix >= 0x3f80_0000 {
            let t = expm1f(2.0 * abs);
            1.0 - 2.0 / (t + 2.0)
        } else {
            let t = expm1f(-2.0 * abs);
            -t / (t + 2.0)
        }
    } else {
        // |x| ≥ 22: ±1, inexact.
        1.0 - 1.0e-30
    };
    if negative { -z } else { z }
}

/// fdlibm's `expm1f` (`s_expm1f.c`) on the arguments [`tanhf`] passes it
/// (`2⁻⁵⁴ ≤ |y| < 44`, negative ones above −2, so neither its overflow nor
/// its `−1` branch is reached).
fn expm1f(y: f32) -> f32 {
    let bits = y.to_bits();
    let hy = bits & 0x7fff_ffff;
    let negative = bits >> 31 != 0;
    debug_assert!(hy < 0x4230_0000 && (!negative || hy < 0x4000_0000));
    // Argument reduction for |y| > ln2 / 2: y = k·ln2 + (hi − lo).
    let (x, c, k) = if hy > 0x3eb1_7218 {
        let (hi, lo, k) = if hy < 0x3f85_1592 {
            if negative {
                (y + LN2_HI, -LN2_LO, -1)
            } else {
                (y - LN2_HI, LN2_LO, 1)
            }
        } else {
            let k = (INV_LN2 * y + if negative { -0.5 } else { 0.5 }) as i32;
            let t = k as f32;
            (y - t * LN2_HI, t * LN2_LO, k)
        };
        let x = hi - lo;
        (x, (hi - x) - lo, k)
    } else if hy < 0x3300_0000 {
        // |y| < 2⁻²⁵: y itself.
        return y;
    } else {
        (y, 0.0, 0)
    };
    let hfx = 0.5 * x;
    let hxs = x * hfx;
    let r1 = 1.0 + hxs * (Q[0] + hxs * (Q[1] + hxs * (Q[2] + hxs * (Q[3] + hxs * Q[4]))));
    let t = 3.0 - r1 * hfx;
    let e = hxs * ((r1 - t) / (6.0 - x * t));
    if k == 0 {
        return x - (x * e - hxs);
    }
    let e = (x * (e - c) - c) - hxs;
    if k == -1 {
        return 0.5 * (x - e) - 0.5;
    }
    if k == 1 {
        return if x < -0.25 {
            -2.0 * (e - (x + 0.5))
        } else {
            1.0 + 2.0 * (x - e)
        };
    }
    // `v · 2^k` by adding `k` to the exponent field.
    let scale = |v: f32| f32::from_bits(v.to_bits().wrapping_add((k as u32) << 23));
    if k <= -2 || k > 56 {
        return scale(1.0 - (e - x)) - 1.0;
    }
    if k < 23 {
        let one_minus = f32::from_bits(0x3f80_0000 - (0x0100_0000 >> k));
        scale(one_minus - (e - x))
    } else {
        let two_to_minus_k = f32::from_bits(((0x7f - k) as u32) << 23);
        scale((x - (e + two_to_minus_k)) + 1.0)
    }
}

/// `tanh` of every element of `x`, in place, with the bits of
/// [`tanhf`] (`scale · tanh` with `scale`), if the vector replica can
/// run here; whether it ran (else `x` is unchanged, for the caller's scalar
/// loop).
pub(crate) fn tanh_in_place(x: &mut [f32], scale: Option<f32>) -> bool {
    #[cfg(target_arch = "x86_64")]
    if crate::kernels::kernel_path() == crate::KernelPath::Avx512 && replica_agrees() {
        // SAFETY: `replica_agrees` found AVX-512F.
        unsafe { avx512::tanh_slice(x, scale) };
        return true;
    }
    let _ = (x, scale);
    false
}

/// Whether the CPU has AVX-512F and [`avx512::tanh16`] gives [`tanhf`]'s
/// bits on a spread of about 2¹⁷ inputs (every 65 537th bit pattern, which
/// crosses every branch of `tanhf` and `expm1f`, the branch edges and their
/// neighbours, each with both signs); checked once per process (~2 ms).
#[cfg(target_arch = "x86_64")]
pub(crate) fn replica_agrees() -> bool {
    static AGREES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AGREES.get_or_init(|| {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return false;
        }
        // The branch edges: 2⁻⁵⁵, 1 and 22 for `tanhf`; |2x| = 2⁻²⁵,
        // ln2 / 2 and 3 ln2 / 2 for `expm1f`; subnormals, ∞ and NaN.
        let ln2 = std::f32::consts::LN_2;
        let edges = [
            f32::from_bits(0x2400_0000),
            1.0,
            22.0,
            f32::from_bits(0x3280_0000),
            0.25 * ln2,
            0.75 * ln2,
            f32::from_bits(1),
            f32::MIN_POSITIVE,
            f32::INFINITY,
            f32::NAN,
        ];
        let mut inputs: Vec<f32> = (0..1u32 << 16)
            .map(|i| f32::from_bits(i.wrapping_mul(65_537)))
            .chain(edges.iter().flat_map(|&e| {
                [
                    e,
                    f32::from_bits(e.to_bits().wrapping_sub(1)),
                    f32::from_bits(e.to_bits() + 1),
                ]
            }))
            .collect();
        let mut neg: Vec<f32> = inputs.iter().map(|v| -v).collect();
        inputs.append(&mut neg);
        let mut ours = inputs.clone();
        // SAFETY: AVX-512F is present (checked above).
        unsafe { avx512::tanh_slice(&mut ours, None) };
        inputs
            .iter()
            .zip(&ours)
            .all(|(x, y)| tanhf(*x).to_bits() == y.to_bits())
    })
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512 {
    use std::arch::x86_64::*;

    /// [`tanh16`] over a slice (the tail through masked loads and stores),
    /// multiplied by `scale` if given.
    ///
    /// # Safety
    /// The CPU must support AVX-512F.
    #[target_feature(enable = "avx512f")]
    pub(crate) unsafe fn tanh_slice(x: &mut [f32], scale: Option<f32>) {
        let n = x.len();
        let apply = |v: __m512| {
            let t = tanh16(v);
            match scale {
                Some(s) => _mm512_mul_ps(_mm512_set1_ps(s), t),
                None => t,
            }
        };
        let mut i = 0;
        // SAFETY (whole loop): `i + 16 <= n`, or the mask covers `n - i`
        // lanes.
        unsafe {
            while i + 16 <= n {
                let p = x.as_mut_ptr().add(i);
                _mm512_storeu_ps(p, apply(_mm512_loadu_ps(p)));
                i += 16;
            }
            if i < n {
                let mask: __mmask16 = (1u16 << (n - i)) - 1;
                let p = x.as_mut_ptr().add(i);
                _mm512_mask_storeu_ps(p, mask, apply(_mm512_maskz_loadu_ps(mask, p)));
            }
        }
    }

    /// Per-lane `tanhf`, branch by branch as the scalar function: every
    /// operation below is one of its `float` operations, on every lane, and
    /// each lane keeps the branch its own argument takes.
    #[inline]
    #[target_feature(enable = "avx512f")]
    pub(crate) fn tanh16(x: __m512) -> __m512 {
        let f = _mm512_set1_ps;
        let i = _mm512_set1_epi32;
        let bits = _mm512_castps_si512(x);
        let ix = _mm512_and_si512(bits, i(0x7fff_ffff));
        let abs = _mm512_castsi512_ps(ix);
        let negative = _mm512_cmplt_epi32_mask(bits, i(0));
        let flip = |v: __m512, m: __mmask16| {
            _mm512_castsi512_ps(_mm512_mask_xor_epi32(
                _mm512_castps_si512(v),
                m,
                _mm512_castps_si512(v),
                i(i32::MIN),
            ))
        };
        // |x| ≥ 1: t = expm1(2|x|), z = 1 − 2/(t + 2);
        // else t = expm1(−2|x|), z = −t/(t + 2).
        let at_least_one = _mm512_cmpge_epi32_mask(ix, i(0x3f80_0000));
        let up = _mm512_mul_ps(f(2.0), abs);
        let down = _mm512_mul_ps(f(-2.0), abs);
        let y = _mm512_mask_blend_ps(at_least_one, down, up);
        let t = expm1_16(y);
        let sum = _mm512_add_ps(t, f(2.0));
        let z_up = _mm512_sub_ps(f(1.0), _mm512_div_ps(f(2.0), sum));
        let z_down = _mm512_div_ps(flip(t, 0xFFFF), sum);
        let mut z = _mm512_mask_blend_ps(at_least_one, z_down, z_up);
        // |x| ≥ 22: z = 1 − 10⁻³⁰.
        let saturated = _mm512_cmpge_epi32_mask(ix, i(0x41b0_0000));
        z = _mm512_mask_blend_ps(saturated, z, _mm512_sub_ps(f(1.0), f(1.0e-30)));
        // The sign of x.
        z = flip(z, negative);
        // |x| < 2⁻⁵⁵: x · (1 + x); ±0: x.
        let tiny = _mm512_cmplt_epi32_mask(ix, i(0x2400_0000));
        z = _mm512_mask_blend_ps(tiny, z, _mm512_mul_ps(x, _mm512_add_ps(f(1.0), x)));
        let zero = _mm512_cmpeq_epi32_mask(ix, i(0));
        z = _mm512_mask_blend_ps(zero, z, x);
        // ±∞ and NaN: 1/x + 1 (x ≥ 0) or 1/x − 1.
        let special = _mm512_cmpge_epi32_mask(ix, i(0x7f80_0000));
        let inv = _mm512_div_ps(f(1.0), x);
        let edge = _mm512_mask_blend_ps(
            negative,
            _mm512_add_ps(inv, f(1.0)),
            _mm512_sub_ps(inv, f(1.0)),
        );
        _mm512_mask_blend_ps(special, z, edge)
    }

    /// Per-lane `expm1f` on the arguments [`tanh16`] passes it
    /// (`2^-54 ≤ |y| < 44`, negative ones above −2): its argument
    /// reduction, rational approximation and reconstruction, each case on
    /// every lane.
    #[inline]
    #[target_feature(enable = "avx512f")]
    fn expm1_16(y: __m512) -> __m512 {
        // fdlibm's constants, those of the scalar `expm1f`.
        use super::{INV_LN2, LN2_HI, LN2_LO, Q};
        let f = _mm512_set1_ps;
        let i = _mm512_set1_epi32;
        let (add, sub, mul) = (_mm512_add_ps, _mm512_sub_ps, _mm512_mul_ps);
        let bits = _mm512_castps_si512(y);
        let hy = _mm512_and_si512(bits, i(0x7fff_ffff));
        let negative = _mm512_cmplt_epi32_mask(bits, i(0));
        // Argument reduction for |y| > ln2 / 2: y = k·ln2 + (hi − lo).
        let reduce = _mm512_cmpgt_epi32_mask(hy, i(0x3eb1_7218));
        let near = _mm512_cmplt_epi32_mask(hy, i(0x3f85_1592));
        let half = _mm512_mask_blend_ps(negative, f(0.5), f(-0.5));
        let k_far = _mm512_cvttps_epi32(add(mul(f(INV_LN2), y), half));
        let tk = _mm512_cvtepi32_ps(k_far);
        let hi_far = sub(y, mul(tk, f(LN2_HI)));
        let lo_far = mul(tk, f(LN2_LO));
        let hi_near = _mm512_mask_blend_ps(negative, sub(y, f(LN2_HI)), add(y, f(LN2_HI)));
        let lo_near = _mm512_mask_blend_ps(negative, f(LN2_LO), f(-LN2_LO));
        let k_near = _mm512_mask_blend_epi32(negative, i(1), i(-1));
        let hi = _mm512_mask_blend_ps(near, hi_far, hi_near);
        let lo = _mm512_mask_blend_ps(near, lo_far, lo_near);
        let reduced = sub(hi, lo);
        let c = sub(sub(hi, reduced), lo);
        let k = _mm512_maskz_mov_epi32(reduce, _mm512_mask_blend_epi32(near, k_far, k_near));
        let x = _mm512_mask_blend_ps(reduce, y, reduced);
        // The rational approximation on the reduced argument.
        let hfx = mul(f(0.5), x);
        let hxs = mul(x, hfx);
        let mut poly = f(Q[4]);
        for &q in Q[..4].iter().rev() {
            poly = add(f(q), mul(hxs, poly));
        }
        let r1 = add(f(1.0), mul(hxs, poly));
        let t = sub(f(3.0), mul(r1, hfx));
        let e = mul(hxs, _mm512_div_ps(sub(r1, t), sub(f(6.0), mul(x, t))));
        // k = 0 (and |y| < 2⁻²⁵, which returns y itself).
        let k0 = sub(x, sub(mul(x, e), hxs));
        let small = _mm512_cmplt_epi32_mask(hy, i(0x3300_0000));
        let k0 = _mm512_mask_blend_ps(small, k0, y);
        // Every other k: e = x·(e − c) − c − hxs, then by cases.
        let e = sub(sub(mul(x, sub(e, c)), c), hxs);
        let km1 = sub(mul(f(0.5), sub(x, e)), f(0.5));
        let k1_low = mul(f(-2.0), sub(e, add(x, f(0.5))));
        let k1_high = add(f(1.0), mul(f(2.0), sub(x, e)));
        let below = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, f(-0.25));
        let k1 = _mm512_mask_blend_ps(below, k1_high, k1_low);
        // y·2^k by adding k to the exponent field.
        let scale = |v: __m512| {
            _mm512_castsi512_ps(_mm512_add_epi32(
                _mm512_castps_si512(v),
                _mm512_slli_epi32::<23>(k),
            ))
        };
        let far = sub(scale(sub(f(1.0), sub(e, x))), f(1.0));
        let one_minus = _mm512_castsi512_ps(_mm512_sub_epi32(
            i(0x3f80_0000),
            _mm512_srlv_epi32(i(0x0100_0000), k),
        ));
        let mid = scale(sub(one_minus, sub(e, x)));
        let two_to_minus_k =
            _mm512_castsi512_ps(_mm512_slli_epi32::<23>(_mm512_sub_epi32(i(0x7f), k)));
        let high = scale(add(sub(x, add(e, two_to_minus_k)), f(1.0)));
        let is = |v: i32| _mm512_cmpeq_epi32_mask(k, i(v));
        let far_k = _mm512_cmple_epi32_mask(k, i(-2)) | _mm512_cmpgt_epi32_mask(k, i(56));
        let mid_k = _mm512_cmpge_epi32_mask(k, i(2)) & _mm512_cmplt_epi32_mask(k, i(23));
        let mut r = high;
        r = _mm512_mask_blend_ps(mid_k, r, mid);
        r = _mm512_mask_blend_ps(far_k, r, far);
        r = _mm512_mask_blend_ps(is(1), r, k1);
        r = _mm512_mask_blend_ps(is(-1), r, km1);
        _mm512_mask_blend_ps(is(0), r, k0)
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Runs `f` with MXCSR's flush-to-zero and denormals-are-zero bits set
    /// as given, restoring the mode after.
    fn with_mxcsr(ftz_daz: bool, f: impl FnOnce()) {
        #[allow(deprecated)]
        // SAFETY: only this thread's rounding of subnormals changes.
        unsafe {
            let saved = std::arch::x86_64::_mm_getcsr();
            std::arch::x86_64::_mm_setcsr(if ftz_daz {
                saved | 0x8040
            } else {
                saved & !0x8040
            });
            f();
            std::arch::x86_64::_mm_setcsr(saved);
        }
    }

    /// The inputs `start, start + step, …` (as bit patterns) where `f`
    /// (applied to chunks in place) and `want` differ.
    fn mismatches_of(
        start: u64,
        step: u64,
        count: u64,
        f: impl Fn(&mut [f32]),
        want: impl Fn(f32) -> f32,
    ) -> Vec<u32> {
        let mut bad = Vec::new();
        let mut chunk = Vec::with_capacity(4096);
        let mut k = 0;
        while k < count {
            chunk.clear();
            while chunk.len() < 4096 && k < count {
                chunk.push(f32::from_bits((start + k * step) as u32));
                k += 1;
            }
            let mut ours = chunk.clone();
            f(&mut ours);
            for (x, y) in chunk.iter().zip(&ours) {
                if want(*x).to_bits() != y.to_bits() && !(y.is_nan() && want(*x).is_nan()) {
                    bad.push(x.to_bits());
                }
            }
        }
        bad
    }

    /// Where the vector replica and [`tanhf`] differ.
    fn mismatches(start: u64, step: u64, count: u64) -> Vec<u32> {
        mismatches_of(
            start,
            step,
            count,
            // SAFETY: the callers check for AVX-512F.
            |x| unsafe { avx512::tanh_slice(x, None) },
            tanhf,
        )
    }

    /// Every 4099th bit pattern (about a million, both signs), every
    /// pattern around the branch edges, and the first 2¹⁶, through `check`.
    fn sample(check: impl Fn(u64, u64, u64) -> Vec<u32>) -> Vec<u32> {
        let mut bad = check(0, 4099, (1u64 << 32) / 4099);
        for edge in [
            0x2400_0000u64,
            0x3f80_0000,
            0x41b0_0000,
            0x7f80_0000,
            0x3e31_7218,
            0x3f05_1592,
            0x3d80_0000,
        ] {
            for sign in [0, 0x8000_0000u64] {
                bad.extend(check((edge | sign) - 2048, 1, 4096));
            }
        }
        bad.extend(check(0, 1, 1 << 16));
        bad
    }

    /// Whether the C library is glibc 2.36, whose `tanhf` is fdlibm's.
    fn glibc_2_36() -> bool {
        #[cfg(target_env = "gnu")]
        {
            unsafe extern "C" {
                fn gnu_get_libc_version() -> *const std::ffi::c_char;
            }
            // SAFETY: glibc returns a static NUL-terminated string.
            let v = unsafe { std::ffi::CStr::from_ptr(gnu_get_libc_version()) };
            v.to_bytes() == b"2.36"
        }
        #[cfg(not(target_env = "gnu"))]
        false
    }

    /// [`tanhf`] is fdlibm's: where the C library is glibc 2.36 (else it
    /// skips), it has that `tanhf`'s bits on the sample, in both MXCSR
    /// modes; and on a few hand values everywhere.
    #[test]
    fn scalar_tanhf_is_fdlibms() {
        assert_eq!(tanhf(0.0).to_bits(), 0);
        assert_eq!(tanhf(-0.0).to_bits(), (-0.0f32).to_bits());
        assert_eq!(tanhf(f32::INFINITY), 1.0);
        assert_eq!(tanhf(f32::NEG_INFINITY), -1.0);
        assert!(tanhf(f32::NAN).is_nan());
        assert_eq!(tanhf(30.0), 1.0);
        assert_eq!(tanhf(1e-30), 1e-30);
        for (x, want) in [
            (0.5f32, 0.462_117_16f32),
            (1.0, 0.761_594_2),
            (-3.0, -0.995_054_7),
        ] {
            assert!((tanhf(x) - want).abs() <= 2.0 * f32::EPSILON, "{x}");
        }
        if !glibc_2_36() {
            eprintln!("skipped the comparison: the C library is not glibc 2.36");
            return;
        }
        let scalar = |x: &mut [f32]| x.iter_mut().for_each(|v| *v = tanhf(*v));
        for ftz_daz in [false, true] {
            with_mxcsr(ftz_daz, || {
                let bad = sample(|a, b, c| mismatches_of(a, b, c, scalar, f32::tanh));
                assert!(
                    bad.is_empty(),
                    "ftz/daz {ftz_daz}: {} inputs differ from glibc 2.36, e.g. {:#010x}",
                    bad.len(),
                    bad[0]
                );
            });
        }
    }

    /// All 2³² inputs of [`tanhf`] against glibc 2.36's, in both MXCSR
    /// modes: `cargo test -p nn --release tanhf_every_input -- --ignored`.
    #[test]
    #[ignore]
    fn tanhf_every_input() {
        assert!(glibc_2_36(), "needs glibc 2.36 as the reference");
        let scalar = |x: &mut [f32]| x.iter_mut().for_each(|v| *v = tanhf(*v));
        for ftz_daz in [false, true] {
            with_mxcsr(ftz_daz, || {
                let bad = mismatches_of(0, 1, 1 << 32, scalar, f32::tanh);
                assert!(bad.is_empty(), "ftz/daz {ftz_daz}: {} differ", bad.len());
            });
        }
    }

    /// Where the CPU has AVX-512F (else it skips): the replica agrees with
    /// [`tanhf`] at first use, and has its bits on the sample in both MXCSR
    /// modes, directly and through the activations.
    #[test]
    fn vector_tanh_has_the_scalar_bits() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: no AVX-512F");
            return;
        }
        assert!(replica_agrees(), "the replica of fdlibm's tanhf disagrees");
        for ftz_daz in [false, true] {
            with_mxcsr(ftz_daz, || {
                let bad = sample(mismatches);
                assert!(
                    bad.is_empty(),
                    "ftz/daz {ftz_daz}: {} inputs differ, e.g. {:#010x}",
                    bad.len(),
                    bad[0]
                );
            });
        }
        // The scaled head, through the activation: `s · tanh(x)`, the same
        // product.
        let mut x: Vec<f32> = (0..37).map(|k| k as f32 * 0.173 - 3.0).collect();
        let want: Vec<f32> = x.iter().map(|&v| 0.75 * tanhf(v)).collect();
        crate::with_kernel_path(crate::KernelPath::Avx512, || {
            crate::Activation::ScaledTanh(0.75).forward(&mut x)
        });
        assert_eq!(x, want);
    }

    /// All 2³² inputs of the replica, in both MXCSR modes (about two
    /// minutes): `cargo test -p nn --release tanh_every_input -- --ignored`.
    #[test]
    #[ignore]
    fn tanh_every_input() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return;
        }
        for ftz_daz in [false, true] {
            with_mxcsr(ftz_daz, || {
                let bad = mismatches(0, 1, 1 << 32);
                assert!(
                    bad.is_empty(),
                    "ftz/daz {ftz_daz}: {} inputs differ, e.g. {:#010x}",
                    bad.len(),
                    bad[0]
                );
            });
        }
    }
}
