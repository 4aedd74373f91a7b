//! Adam with the exact update of `torch.optim.Adam` (L2 `weight_decay` added
//! to the gradient, not AdamW).

use std::any::TypeId;

use crate::{Float, KernelPath, Parameters};

/// Hyperparameters of [`Adam`]; the defaults are PyTorch's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamConfig {
    /// Learning rate (default 1e-3).
    pub lr: f64,
    /// Decay of the first-moment estimate (default 0.9).
    pub beta1: f64,
    /// Decay of the second-moment estimate (default 0.999).
    pub beta2: f64,
    /// Added to `√v̂` in the denominator (default 1e-8).
    pub eps: f64,
    /// L2 penalty: `weight_decay · θ` is added to the gradient (default 0).
    pub weight_decay: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

impl AdamConfig {
    /// The PyTorch defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        Self {
            lr,
            ..Self::default()
        }
    }

    /// The same configuration with L2 penalty `weight_decay`.
    pub fn weight_decay(self, weight_decay: f64) -> Self {
        Self {
            weight_decay,
            ..self
        }
    }
}

/// The Adam optimiser state for one network: step count and the first and
/// second moment of every parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T = f32> {
    config: AdamConfig,
    step: u64,
    m: Vec<Vec<T>>,
    v: Vec<Vec<T>>,
}

impl<T: Float> Adam<T> {
    /// Fresh state (zero moments, step 0) for the parameters of `net`.
    pub fn new(net: &impl Parameters<T>, config: AdamConfig) -> Self {
        let zeros: Vec<Vec<T>> = (0..net.num_tensors())
            .map(|i| vec![T::ZERO; net.tensor(i).len()])
            .collect();
        Self {
            config,
            step: 0,
            m: zeros.clone(),
            v: zeros,
        }
    }

    /// The hyperparameters.
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// Changes the learning rate for subsequent steps.
    pub fn set_lr(&mut self, lr: f64) {
        self.config.lr = lr;
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// First-moment estimates, one vector per parameter tensor.
    pub fn first_moments(&self) -> &[Vec<T>] {
        &self.m
    }

    /// Second-moment estimates, one vector per parameter tensor.
    pub fn second_moments(&self) -> &[Vec<T>] {
        &self.v
    }

    /// Restores a saved state: step count and both moments.
    pub(crate) fn restore(&mut self, step: u64, m: Vec<Vec<T>>, v: Vec<Vec<T>>) {
        self.step = step;
        self.m = m;
        self.v = v;
    }

    /// One update of every parameter of `net` from its current gradient:
    ///
    /// ```text
    /// g ← g + weight_decay·θ
    /// m ← m + (1−β₁)(g − m)            v ← β₂v + (1−β₂)g²
    /// θ ← θ − lr/(1−β₁ᵗ) · m / (√v / √(1−β₂ᵗ) + ε)
    /// ```
    ///
    /// # Panics
    /// If `net` does not have the layout this state was created for.
    pub fn step(&mut self, net: &mut impl Parameters<T>) {
        let _flush = crate::denormal::FlushSubnormals::new();
        let mut step = self.begin_step(net.num_tensors());
        for i in 0..net.num_tensors() {
            let (theta, grad) = net.tensor_mut(i);
            step.update(i, theta, grad);
        }
    }

    /// Starts one step whose tensors are then updated one by one with
    /// [`AdamStep::update`], each as soon as its gradient is ready (while
    /// it is still in cache): the same updates as [`Adam::step`].
    ///
    /// # Panics
    /// If the state was created for a network with another tensor count.
    pub(crate) fn begin_step(&mut self, tensors: usize) -> AdamStep<'_, T> {
        assert_eq!(tensors, self.m.len(), "optimiser built for another network");
        self.step += 1;
        let c = &self.config;
        let t = self.step as f64;
        let step_size = T::from_f64(c.lr / (1.0 - libm::pow(c.beta1, t)));
        let bc2_sqrt = T::from_f64((1.0 - libm::pow(c.beta2, t)).sqrt());
        let (b1c, b2, b2c) = (
            T::from_f64(1.0 - c.beta1),
            T::from_f64(c.beta2),
            T::from_f64(1.0 - c.beta2),
        );
        let k = Constants {
            step_size,
            bc2_sqrt,
            b1c,
            b2,
            b2c,
            eps: T::from_f64(c.eps),
            wd: T::from_f64(c.weight_decay),
            decay: c.weight_decay != 0.0,
            // From step ≈ 16 600 on (β₂ = 0.999, f32) √(1 − β₂ᵗ) rounds to
            // one, and `x / 1` is `x` exactly: the division is skipped,
            // one of the three divider operations per parameter.
            unit_bc2: bc2_sqrt == T::from_f64(1.0),
            bc2_reciprocal: (TypeId::of::<T>() == TypeId::of::<f32>()
                && bc2_sqrt != T::from_f64(1.0))
            .then(|| reciprocal_rn(bc2_sqrt.to_f64() as f32))
            .flatten(),
        };
        AdamStep { adam: self, k }
    }
}

/// One [`Adam`] step in progress (from [`Adam::begin_step`]).
pub(crate) struct AdamStep<'a, T> {
    adam: &'a mut Adam<T>,
    k: Constants<T>,
}

impl<T: Float> AdamStep<'_, T> {
    /// Updates tensor `i` of the network, `theta`, from its gradient.
    ///
    /// # Panics
    /// If the tensor does not have the length the state was created for.
    pub(crate) fn update(&mut self, i: usize, theta: &mut [T], grad: &[T]) {
        let (m, v) = (&mut self.adam.m[i], &mut self.adam.v[i]);
        assert_eq!(theta.len(), m.len(), "optimiser built for another network");
        assert!(
            grad.len() == theta.len() && v.len() == theta.len(),
            "optimiser built for another network"
        );
        match crate::kernels::kernel_path() {
            // SAFETY: the path's CPU features are present (`kernel_path`
            // only returns available paths).
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx512 => unsafe { update_avx512(theta, grad, m, v, &self.k) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            KernelPath::Avx2 => unsafe { update_avx2(theta, grad, m, v, &self.k) },
            _ => update(theta, grad, m, v, &self.k),
        }
    }
}

/// The per-step scalars of the update.
struct Constants<T> {
    step_size: T,
    bc2_sqrt: T,
    b1c: T,
    b2: T,
    b2c: T,
    eps: T,
    wd: T,
    decay: bool,
    /// `bc2_sqrt` is exactly one.
    unit_bc2: bool,
    /// `RN(1/bc2_sqrt)` for the divider-free division of the `f32` AVX-512
    /// update ([`reciprocal_rn`]), found once per step; `None` when
    /// `bc2_sqrt` is one, `T` is not `f32`, or the reciprocal is not normal.
    bc2_reciprocal: Option<f32>,
}

/// The update of one tensor, element by element (the same IEEE operations in
/// the same order whatever vector width the compiler picks, so every CPU
/// computes the same bits).
#[inline(always)]
fn update<T: Float>(theta: &mut [T], grad: &[T], m: &mut [T], v: &mut [T], k: &Constants<T>) {
    for (((p, &g), m), v) in theta
        .iter_mut()
        .zip(grad)
        .zip(m.iter_mut())
        .zip(v.iter_mut())
    {
        let g = if k.decay { g + k.wd * *p } else { g };
        *m += k.b1c * (g - *m);
        *v = k.b2 * *v + k.b2c * g * g;
        let denom = if k.unit_bc2 {
            v.sqrt() + k.eps
        } else {
            v.sqrt() / k.bc2_sqrt + k.eps
        };
        *p -= k.step_size * (*m / denom);
    }
}

/// [`update`] compiled for AVX2 (8 lanes, the division itself).
///
/// # Safety
/// The CPU must support AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn update_avx2<T: Float>(
    theta: &mut [T],
    grad: &[T],
    m: &mut [T],
    v: &mut [T],
    k: &Constants<T>,
) {
    update(theta, grad, m, v, k);
}

/// `RN(1/c)`, the `f32` nearest to `1/c`: the `f64` quotient rounded to
/// `f32`, then the nearest of it and its two neighbours (the double
/// rounding can miss by one ulp; each product `c·y` is exact in `f64`, and
/// so is `1 − c·y`). `None` unless `c` and `1/c` are normal numbers.
fn reciprocal_rn(c: f32) -> Option<f32> {
    let y = (1.0 / f64::from(c)) as f32;
    if !(c.is_normal() && c > 0.0 && y.is_normal()) {
        return None;
    }
    let miss = |y: f32| (1.0 - f64::from(c) * f64::from(y)).abs();
    [y.next_down(), y, y.next_up()]
        .into_iter()
        .min_by(|&a, &b| miss(a).total_cmp(&miss(b)))
}

/// [`update`] for `f32` on AVX-512 (16 lanes at a time), with the same
/// IEEE operations in the same order, except that the division by the
/// per-step constant `c = √(1 − β₂ᵗ)` is done without the divider, whose
/// throughput bounds this loop (a square root and two divisions per
/// parameter): with `y = RN(1/c)`,
///
/// ```text
/// q₀ = x·y,  q₁ = q₀ + (x − c·q₀)·y,  q₂ = q₁ + (x − c·q₁)·y   (each step one FMA)
/// ```
///
/// `q₂` is `RN(x / c)`, the quotient division returns, by Markstein's
/// theorem (a quotient within one ulp of `x / c`, corrected once with a
/// reciprocal within half an ulp of `1/c` and an exact FMA remainder,
/// rounds correctly) applied to `q₁`, which is within one ulp because `q₀`
/// is within two; the theorem needs no underflow or overflow, and here
/// `x = √v` is zero or at least 2⁻⁷⁵ and `c ≤ 1` is normal. Lanes whose
/// `q₀` is not finite (`v` infinite or NaN) take the division itself. The
/// result is tested against the division exhaustively over the
/// significands of `x` for the constants of the first steps.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_avx512<T: Float>(
    theta: &mut [T],
    grad: &[T],
    m: &mut [T],
    v: &mut [T],
    k: &Constants<T>,
) {
    match k.bc2_reciprocal {
        // SAFETY: a reciprocal is only found when `T` is `f32`, so the
        // slices and constants are `f32`'s; AVX-512F as the caller promised.
        Some(y) => unsafe {
            update_f32_avx512(
                &mut *(std::ptr::from_mut(theta) as *mut [f32]),
                &*(std::ptr::from_ref(grad) as *const [f32]),
                &mut *(std::ptr::from_mut(m) as *mut [f32]),
                &mut *(std::ptr::from_mut(v) as *mut [f32]),
                &*std::ptr::from_ref(k).cast::<Constants<f32>>(),
                y,
            )
        },
        _ => update(theta, grad, m, v, k),
    }
}

/// `x / c` for one vector, `y = RN(1/c)` (see [`update_avx512`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn divide_by_constant(
    x: std::arch::x86_64::__m512,
    c: std::arch::x86_64::__m512,
    y: std::arch::x86_64::__m512,
) -> std::arch::x86_64::__m512 {
    use std::arch::x86_64::*;
    let q0 = _mm512_mul_ps(x, y);
    let q1 = _mm512_fmadd_ps(_mm512_fnmadd_ps(c, q0, x), y, q0);
    let q2 = _mm512_fmadd_ps(_mm512_fnmadd_ps(c, q1, x), y, q1);
    // Infinite or NaN lanes: what the division gives (∞ / c = ∞).
    let finite = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(_mm512_abs_ps(q0), _mm512_set1_ps(f32::INFINITY));
    if finite == 0xFFFF {
        q2
    } else {
        _mm512_mask_blend_ps(finite, _mm512_div_ps(x, c), q2)
    }
}

/// The body of [`update_avx512`] for `f32`; the tail (under 16 elements)
/// goes through [`update`] with the division.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_f32_avx512(
    theta: &mut [f32],
    grad: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    k: &Constants<f32>,
    reciprocal: f32,
) {
    use std::arch::x86_64::*;
    let n = theta.len();
    assert!(grad.len() == n && m.len() == n && v.len() == n);
    let set = _mm512_set1_ps;
    let (b1c, b2, b2c, eps, wd, step) = (
        set(k.b1c),
        set(k.b2),
        set(k.b2c),
        set(k.eps),
        set(k.wd),
        set(k.step_size),
    );
    let (c, y) = (set(k.bc2_sqrt), set(reciprocal));
    let body = n - n % 16;
    for i in (0..body).step_by(16) {
        // SAFETY: `i + 16 <= n`, the length of all four slices.
        unsafe {
            let (tp, gp) = (theta.as_mut_ptr().add(i), grad.as_ptr().add(i));
            let (mp, vp) = (m.as_mut_ptr().add(i), v.as_mut_ptr().add(i));
            let p = _mm512_loadu_ps(tp);
            let mut g = _mm512_loadu_ps(gp);
            if k.decay {
                g = _mm512_add_ps(g, _mm512_mul_ps(wd, p));
            }
            let m0 = _mm512_loadu_ps(mp);
            let m1 = _mm512_add_ps(m0, _mm512_mul_ps(b1c, _mm512_sub_ps(g, m0)));
            let v1 = _mm512_add_ps(
                _mm512_mul_ps(b2, _mm512_loadu_ps(vp)),
                _mm512_mul_ps(_mm512_mul_ps(b2c, g), g),
            );
            let denom = _mm512_add_ps(divide_by_constant(_mm512_sqrt_ps(v1), c, y), eps);
            let p1 = _mm512_sub_ps(p, _mm512_mul_ps(step, _mm512_div_ps(m1, denom)));
            _mm512_storeu_ps(tp, p1);
            _mm512_storeu_ps(mp, m1);
            _mm512_storeu_ps(vp, v1);
        }
    }
    update(
        &mut theta[body..],
        &grad[body..],
        &mut m[body..],
        &mut v[body..],
        k,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Linear;
    use crate::testutil::rng;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_vector_updates_compute_the_same_bits() {
        let n = 1037;
        let f = |k: usize| ((k * 7919 % 1000) as f32 / 500.0 - 1.0) * 1e-2;
        let (theta, mut grad): (Vec<f32>, Vec<f32>) =
            ((0..n).map(f).collect(), (0..n).map(|k| f(k + 3)).collect());
        let (m, mut v): (Vec<f32>, Vec<f32>) = (
            (0..n).map(|k| f(k + 5)).collect(),
            (0..n).map(|k| f(k + 9).abs()).collect(),
        );
        // Moments that are zero, subnormal or overflow, and a NaN gradient.
        (v[0], grad[0]) = (0.0, 0.0);
        v[1] = f32::MIN_POSITIVE / 8.0;
        (v[2], grad[2]) = (f32::MAX, 1e25);
        grad[3] = f32::NAN;
        v[40] = 1e30;
        for (bc2_sqrt, decay) in [
            (0.03, true),
            (bias_correction(0.999, 1.0), false),
            (1.0, false),
        ] {
            let k = Constants {
                step_size: 1e-3,
                bc2_sqrt,
                b1c: 0.1,
                b2: 0.999,
                b2c: 1e-3,
                eps: 1e-8,
                wd: 1e-2,
                decay,
                unit_bc2: bc2_sqrt == 1.0,
                bc2_reciprocal: (bc2_sqrt != 1.0).then(|| reciprocal_rn(bc2_sqrt)).flatten(),
            };
            let (mut t1, mut m1, mut v1) = (theta.clone(), m.clone(), v.clone());
            update(&mut t1, &grad, &mut m1, &mut v1, &k);
            let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            for path in [KernelPath::Avx512, KernelPath::Avx2] {
                if !path.available() {
                    continue;
                }
                let (mut t2, mut m2, mut v2) = (theta.clone(), m.clone(), v.clone());
                // SAFETY: the path's CPU features are present.
                unsafe {
                    if path == KernelPath::Avx512 {
                        update_avx512(&mut t2, &grad, &mut m2, &mut v2, &k)
                    } else {
                        update_avx2(&mut t2, &grad, &mut m2, &mut v2, &k)
                    }
                };
                assert_eq!(
                    (bits(&t1), bits(&m1), bits(&v1)),
                    (bits(&t2), bits(&m2), bits(&v2)),
                    "{path}"
                );
            }
            assert!(v1[2].is_infinite() && t1[3].is_nan());
        }
    }

    /// `√(1 − β₂ᵗ)` in `f32`, as [`Adam::step`] computes it.
    fn bias_correction(beta2: f64, t: f64) -> f32 {
        (1.0 - libm::pow(beta2, t)).sqrt() as f32
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn dividing_by_the_bias_correction_without_the_divider_is_exact() {
        use std::arch::x86_64::*;
        if !std::arch::is_x86_feature_detected!("avx512f") {
            return;
        }
        // The constants of the first steps (where they change fastest) and
        // a spread of later ones, for β₂ = 0.999 and two other values.
        let mut constants: Vec<f32> = (1..=16)
            .chain([64, 100, 333, 1000, 4096, 10_000, 16_000])
            .map(|t| bias_correction(0.999, f64::from(t)))
            .collect();
        constants.extend([1, 7, 50].map(|t| bias_correction(0.99, f64::from(t))));
        constants.extend([
            0.5,
            0.75,
            1.0 - f32::EPSILON / 2.0,
            1e-3,
            0.1 + f32::EPSILON,
        ]);
        // Every significand of x at four binades (from the smallest √v of a
        // subnormal v to the largest finite), then special values.
        let specials = [
            0.0,
            f32::MIN_POSITIVE,
            1.0,
            f32::MAX.sqrt(),
            f32::MAX,
            f32::INFINITY,
            f32::NAN,
        ];
        let mut xs: Vec<f32> = Vec::with_capacity(1 << 23);
        let mut mismatches = 0;
        for exponent in [-75, 0, 1, 63] {
            xs.clear();
            xs.extend((0..1u32 << 23).map(|s| f32::from_bits(((exponent + 127) as u32) << 23 | s)));
            xs.extend(specials);
            for &c in &constants {
                let y = reciprocal_rn(c).unwrap();
                for chunk in xs.chunks_exact(16) {
                    // SAFETY: AVX-512F was detected above; 16 floats.
                    mismatches += unsafe {
                        let (cv, yv) = (_mm512_set1_ps(c), _mm512_set1_ps(y));
                        let x = _mm512_loadu_ps(chunk.as_ptr());
                        let (fast, exact) = (divide_by_constant(x, cv, yv), _mm512_div_ps(x, cv));
                        let same = _mm512_cmpeq_epi32_mask(
                            _mm512_castps_si512(fast),
                            _mm512_castps_si512(exact),
                        );
                        (!same).count_ones()
                    };
                }
            }
        }
        assert_eq!(mismatches, 0);
        assert_eq!(reciprocal_rn(0.0), None);
        assert_eq!(reciprocal_rn(f32::MIN_POSITIVE / 2.0), None);
    }

    #[test]
    fn a_unit_bias_correction_skips_only_an_exact_division() {
        // Late in training √(1 − β₂ᵗ) is 1.0 in f32: skipping `/ 1` must give
        // the bits of the division, and the flag must be set exactly then.
        let n = 517;
        let f = |k: usize| ((k * 7919 % 1000) as f32 / 500.0 - 1.0) * 1e-2;
        let grad: Vec<f32> = (0..n).map(|k| f(k + 3)).collect();
        let start = || -> (Vec<f32>, Vec<f32>, Vec<f32>) {
            (
                (0..n).map(f).collect(),
                (0..n).map(|k| f(k + 5)).collect(),
                (0..n).map(|k| f(k + 9).abs()).collect(),
            )
        };
        let mut k = Constants {
            step_size: 1e-3,
            bc2_sqrt: 1.0,
            b1c: 0.1,
            b2: 0.999,
            b2c: 1e-3,
            eps: 1e-8,
            wd: 0.0,
            decay: false,
            unit_bc2: false,
            bc2_reciprocal: None,
        };
        let (mut t1, mut m1, mut v1) = start();
        update(&mut t1, &grad, &mut m1, &mut v1, &k);
        k.unit_bc2 = true;
        let (mut t2, mut m2, mut v2) = start();
        update(&mut t2, &grad, &mut m2, &mut v2, &k);
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&t1), bits(&t2));
        assert_eq!((bits(&m1), bits(&v1)), (bits(&m2), bits(&v2)));
        let unit = |t: f64| (1.0 - libm::pow(0.999, t)).sqrt() as f32 == 1.0;
        assert!(!unit(16_000.0) && unit(17_000.0));
    }

    /// A one-parameter "network" whose gradient is set by hand.
    struct Scalar {
        value: Vec<f64>,
        grad: Vec<f64>,
    }

    impl Parameters<f64> for Scalar {
        fn num_tensors(&self) -> usize {
            1
        }
        fn tensor_name(&self, _: usize) -> String {
            "x".into()
        }
        fn tensor_shape(&self, _: usize) -> Vec<usize> {
            vec![1]
        }
        fn tensor(&self, _: usize) -> &[f64] {
            &self.value
        }
        fn tensor_mut(&mut self, _: usize) -> (&mut [f64], &[f64]) {
            (&mut self.value, &self.grad)
        }
    }

    #[test]
    fn two_steps_match_the_hand_computed_pytorch_update() {
        // θ₀ = 1, gradients 0.5 then −0.25, lr 0.1, β = (0.9, 0.999), ε = 1e-8, wd 0.1.
        // Step 1: g = 0.5 + 0.1·1 = 0.6; m = 0.06; v = 0.001·0.36 = 3.6e-4;
        //   step size = 0.1/(1−0.9) = 1; denom = √3.6e-4/√0.001 + 1e-8 = 0.6 + 1e-8;
        //   θ₁ = 1 − 0.06/0.60000001 = 0.900000001666666...
        // Step 2: g = −0.25 + 0.1·θ₁ = −0.1599999998333333; m = 0.9·0.06 + 0.1·g = 0.038000000016666...;
        //   v = 0.999·3.6e-4 + 0.001·g² = 3.8523999994666...e-4;
        //   step size = 0.1/(1−0.81) = 0.526315789473684...; √(1−0.999²) = 0.0447101778...;
        //   θ₂ = θ₁ − step·m/(√v/0.0447101778 + 1e-8) = 0.854441367...
        let mut x = Scalar {
            value: vec![1.0],
            grad: vec![0.5],
        };
        let config = AdamConfig {
            lr: 0.1,
            weight_decay: 0.1,
            ..AdamConfig::default()
        };
        let mut adam = Adam::new(&x, config);
        adam.step(&mut x);
        assert!(
            (x.value[0] - 0.900_000_001_666_666_7).abs() < 1e-15,
            "{}",
            x.value[0]
        );
        assert!((adam.first_moments()[0][0] - 0.06).abs() < 1e-16);
        assert!((adam.second_moments()[0][0] - 3.6e-4).abs() < 1e-18);
        x.grad[0] = -0.25;
        adam.step(&mut x);
        let g: f64 = -0.25 + 0.1 * 0.900_000_001_666_666_7;
        let m = 0.9 * 0.06 + 0.1 * g;
        let v = 0.999 * 3.6e-4 + 0.001 * g * g;
        let expected = 0.900_000_001_666_666_7
            - (0.1 / 0.19) * m / (v.sqrt() / (1.0f64 - 0.998001).sqrt() + 1e-8);
        assert!((adam.first_moments()[0][0] - 0.038_000_000_016_666_67).abs() < 1e-15);
        assert!((adam.second_moments()[0][0] - 3.852_399_999_466_666_7e-4).abs() < 1e-16);
        assert!(
            (x.value[0] - expected).abs() < 1e-14,
            "{} vs {expected}",
            x.value[0]
        );
        assert!(
            (x.value[0] - EXPECTED_THETA2).abs() < 1e-12,
            "{}",
            x.value[0]
        );
        assert_eq!(adam.steps(), 2);
    }

    /// θ₂ of the two-step example, evaluated once from the formulas above.
    const EXPECTED_THETA2: f64 = 0.854_441_367_461_762_5;

    #[test]
    fn zero_gradient_without_decay_leaves_parameters_unchanged() {
        let mut layer = Linear::<f32>::new(&[3], 2, &mut rng(0));
        let before = layer.weight().to_vec();
        let mut adam = Adam::new(&layer, AdamConfig::default());
        adam.step(&mut layer);
        assert_eq!(layer.weight(), &before[..]);
    }
}
