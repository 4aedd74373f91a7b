//! `tanh` over `f32` slices sixteen lanes at a time, with the bits of the
//! scalar `libm::tanhf` that [`Float::tanh`](crate::Float::tanh) calls.
//!
//! glibc's `tanhf` (and the `expm1f` it calls) is fdlibm's, unchanged from
//! 1995 through glibc 2.36: a few exact-argument branches around one
//! rational approximation, all in plain `float` operations (no fused
//! multiply-add). [`tanh16`] performs that same sequence of IEEE operations
//! on every lane, computing each branch and selecting per lane, so each
//! lane gets that function's bits — under any MXCSR mode, since both run
//! the same operations in it (every one of the 2³² inputs in both modes
//! matched glibc 2.36). It is used only after a check at first use that it
//! agrees with `libm::tanhf` on a spread of inputs covering every branch
//! ([`replica_agrees`]); elsewhere the scalar function runs. `libm`'s
//! `tanhf` is musl's, not fdlibm's: it differs from glibc 2.36's on
//! 17 054 876 of the 2³² inputs (by up to 3 ulp), 538 of them among the
//! check's 131 132, so at present the check fails and the scalar function
//! runs (`tanh_every_input`, an ignored test of about a minute, compares
//! all 2³² inputs where the replica does run). A policy head calls `tanh`
//! once per action coordinate: 600 values per BC iteration at
//! HalfCheetah's sizes took 8.1–9.1 µs through the C library and take
//! 1.8 µs through the replica; BCQ's heads on the 1000 repeated next states
//! take 13 000 a step.
//!
//! The constants are fdlibm's (Copyright (C) 1993 by Sun Microsystems, Inc.:
//! "Permission to use, copy, modify, and distribute this software is freely
//! granted, provided that this notice is preserved.").

/// `tanh` of every element of `x`, in place, with the bits of
/// `libm::tanhf` (`scale · tanh` with `scale`), if the vector replica can
/// run here; whether it ran (else `x` is unchanged, for the caller's scalar
/// loop).
pub(crate) fn tanh_in_place(x: &mut [f32], scale: Option<f32>) -> bool {
    #[cfg(target_arch = "x86_64")]
    if replica_agrees() {
        // SAFETY: `replica_agrees` found AVX-512F.
        unsafe { avx512::tanh_slice(x, scale) };
        return true;
    }
    let _ = (x, scale);
    false
}

/// Whether the CPU has AVX-512F and [`avx512::tanh16`] gives `libm::tanhf`'s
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
            .all(|(x, y)| libm::tanhf(*x).to_bits() == y.to_bits())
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
        // fdlibm's constants, as their bit patterns: ln 2 split in two
        // (`hi` exact in the products below), 1/ln 2, and the scaled
        // coefficients of the rational approximation.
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

    /// The inputs `start, start + step, …` (as bit patterns) where the
    /// vector `tanh` and `libm::tanhf` differ.
    fn mismatches(start: u64, step: u64, count: u64) -> Vec<u32> {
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
            // SAFETY: the callers check for AVX-512F.
            unsafe { avx512::tanh_slice(&mut ours, None) };
            for (x, y) in chunk.iter().zip(&ours) {
                if libm::tanhf(*x).to_bits() != y.to_bits() {
                    bad.push(x.to_bits());
                }
            }
        }
        bad
    }

    /// Where the CPU has AVX-512F (else it skips): the replica runs only if
    /// it agrees with `libm::tanhf` at first use, and then has its bits on
    /// about a million inputs and every one around the branch edges.
    #[test]
    fn vector_tanh_has_libms_bits() {
        if !std::arch::is_x86_feature_detected!("avx512f") {
            eprintln!("skipped: no AVX-512F");
            return;
        }
        if !replica_agrees() {
            // The replica (of fdlibm's tanhf) disagrees: the scalar runs.
            let mut x = [0.3f32, -2.0, 30.0];
            assert!(!tanh_in_place(&mut x, None));
            crate::Activation::Tanh.forward(&mut x);
            assert_eq!(x, [0.3f32, -2.0, 30.0].map(libm::tanhf));
            return;
        }
        for ftz_daz in [false, true] {
            with_mxcsr(ftz_daz, || {
                // Every 4099th bit pattern (about a million, both signs),
                // and every pattern around the branch edges.
                let mut bad = mismatches(0, 4099, (1u64 << 32) / 4099);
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
                        bad.extend(mismatches((edge | sign) - 2048, 1, 4096));
                    }
                }
                bad.extend(mismatches(0, 1, 1 << 16));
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
        let want: Vec<f32> = x.iter().map(|&v| 0.75 * libm::tanhf(v)).collect();
        crate::Activation::ScaledTanh(0.75).forward(&mut x);
        assert_eq!(x, want);
    }

    /// All 2³² inputs, in both MXCSR modes (about two minutes):
    /// `cargo test -p nn --release tanh_every_input -- --ignored`.
    #[test]
    #[ignore]
    fn tanh_every_input() {
        if !std::arch::is_x86_feature_detected!("avx512f") || !replica_agrees() {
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
