//! Element-wise activations, applied in place and differentiated from their
//! outputs.

use crate::Float;

/// The non-linearity after a layer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// `y = x`.
    Identity,
    /// `y = max(x, 0)`.
    Relu,
    /// `y = tanh(x)`.
    Tanh,
    /// `y = scale · tanh(x)`: an actor head bounded by `±scale`
    /// (`max_action`, or BCQ's `Φ · max_action`).
    ScaledTanh(f64),
}

impl Activation {
    /// Replaces every pre-activation in `x` by its activation.
    pub fn forward<T: Float>(self, x: &mut [T]) {
        match self {
            Activation::Identity => {}
            Activation::Relu => x.iter_mut().for_each(|v| *v = v.max(T::ZERO)),
            Activation::Tanh | Activation::ScaledTanh(_) => {
                let scale = match self {
                    Activation::ScaledTanh(scale) => Some(scale),
                    _ => None,
                };
                // The vector `tanh` where it runs, with the scalar one's bits.
                let vector = |x: &mut [f32]| crate::tanh::tanh_in_place(x, scale.map(|s| s as f32));
                if as_f32(x).is_some_and(vector) {
                    return;
                }
                match scale.map(T::from_f64) {
                    None => x.iter_mut().for_each(|v| *v = v.tanh()),
                    Some(s) => x.iter_mut().for_each(|v| *v = s * v.tanh()),
                }
            }
        }
    }

    /// Turns `dy`, the gradient with respect to the outputs `y`, into the
    /// gradient with respect to the pre-activations, in place.
    ///
    /// # Panics
    /// If the slices differ in length.
    #[inline(always)]
    pub fn backward<T: Float>(self, y: &[T], dy: &mut [T]) {
        assert_eq!(
            y.len(),
            dy.len(),
            "activation output and gradient differ in length"
        );
        match self {
            Activation::Identity => {}
            Activation::Relu => dy
                .iter_mut()
                .zip(y)
                .for_each(|(g, &v)| *g = if v > T::ZERO { *g } else { T::ZERO }),
            Activation::Tanh => dy
                .iter_mut()
                .zip(y)
                .for_each(|(g, &v)| *g *= T::ONE - v * v),
            Activation::ScaledTanh(scale) => {
                let s = T::from_f64(scale);
                let inv = T::from_f64(1.0 / scale);
                dy.iter_mut().zip(y).for_each(|(g, &v)| {
                    let t = v * inv;
                    *g *= s * (T::ONE - t * t);
                });
            }
        }
    }

    /// Whether the activation is usable: a scaled tanh needs a finite, non-zero scale.
    pub fn is_valid(self) -> bool {
        match self {
            Activation::ScaledTanh(s) => s.is_finite() && s != 0.0,
            _ => true,
        }
    }
}

/// `x` as `f32`s, if that is what `T` is.
fn as_f32<T: Float>(x: &mut [T]) -> Option<&mut [f32]> {
    (std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>()).then(|| {
        // SAFETY: `T` is `f32` (checked just above).
        unsafe { std::slice::from_raw_parts_mut(x.as_mut_ptr().cast::<f32>(), x.len()) }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Checks `backward` against central differences of `forward` at points
    /// away from ReLU's kink.
    fn check(act: Activation) {
        let xs: Vec<f64> = (0..41).map(|i| -2.05 + 0.1 * i as f64).collect();
        let mut y = xs.clone();
        act.forward(&mut y);
        let mut g = vec![1.0; xs.len()];
        act.backward(&y, &mut g);
        let h = 1e-6;
        for (i, &x) in xs.iter().enumerate() {
            let mut p = [x + h];
            let mut m = [x - h];
            act.forward(&mut p);
            act.forward(&mut m);
            let fd = (p[0] - m[0]) / (2.0 * h);
            assert!((fd - g[i]).abs() < 1e-8, "{act:?} at {x}: {fd} vs {}", g[i]);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        check(Activation::Identity);
        check(Activation::Relu);
        check(Activation::Tanh);
        check(Activation::ScaledTanh(0.05));
        check(Activation::ScaledTanh(-3.0));
    }

    /// `tanh` is fdlibm's in `f32` (ported, `crate::tanh::tanhf`) and
    /// `libm`'s in `f64`, on every
    /// 65 537th `f32` bit pattern (every branch, both signs).
    #[test]
    fn tanh_is_the_deterministic_one() {
        let same = |x: f64, y: f64| x.to_bits() == y.to_bits() || x.is_nan() && y.is_nan();
        let xs: Vec<f32> = (0..1u32 << 16)
            .map(|i| f32::from_bits(i.wrapping_mul(65_537)))
            .collect();
        for scale in [None, Some(0.75f32)] {
            let act = scale.map_or(Activation::Tanh, |s| Activation::ScaledTanh(s.into()));
            let mut y = xs.clone();
            act.forward(&mut y);
            for (&x, &y) in xs.iter().zip(&y) {
                let want = scale.map_or(1.0, |s| s) * crate::tanh::tanhf(x);
                assert!(
                    same(y.into(), want.into()),
                    "{act:?}({x:e}): {y:e}, not {want:e}"
                );
            }
            let xs: Vec<f64> = xs.iter().map(|&x| f64::from(x) * 1.37).collect();
            let mut y = xs.clone();
            act.forward(&mut y);
            for (&x, &y) in xs.iter().zip(&y) {
                let want = scale.map_or(1.0, f64::from) * libm::tanh(x);
                assert!(same(y, want), "{act:?}({x:e}): {y:e}, not {want:e}");
            }
        }
    }
}
