//! Flushing subnormal floats to zero during the networks' arithmetic.
//!
//! A saturated `tanh` or a dead unit sends gradients, and through Adam the
//! moment estimates, into the subnormal range, where every x86 multiply-add
//! takes a microcode assist a hundred times slower than normal: a BCQ run on
//! Pendulum fell from 30 to 4 iterations/s within 2000 iterations. Setting the
//! FTZ and DAZ bits of MXCSR for the duration of each forward pass, backward
//! pass and optimiser step treats subnormals as zero there (as GPU and most
//! deep-learning CPU kernels do), and restores the caller's mode afterwards,
//! so the physics and everything else keep IEEE semantics.

/// FTZ (bit 15) and DAZ (bit 6) of MXCSR.
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = 0x8040;

/// While alive, the current thread flushes subnormals to zero.
pub(crate) struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushSubnormals {
    /// Sets FTZ and DAZ, remembering the thread's mode.
    #[inline]
    pub(crate) fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: reading and writing MXCSR only changes how this thread
            // rounds subnormal results and operands; no memory is touched.
            #[allow(deprecated)]
            let saved = unsafe { std::arch::x86_64::_mm_getcsr() };
            if saved & FTZ_DAZ != FTZ_DAZ {
                // SAFETY: as above.
                #[allow(deprecated)]
                unsafe {
                    std::arch::x86_64::_mm_setcsr(saved | FTZ_DAZ)
                };
            }
            FlushSubnormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushSubnormals {}
    }
}

impl Drop for FlushSubnormals {
    #[inline]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if self.saved & FTZ_DAZ != FTZ_DAZ {
            // SAFETY: restores the mode read in `new`.
            #[allow(deprecated)]
            unsafe {
                std::arch::x86_64::_mm_setcsr(self.saved)
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn subnormals_flush_inside_and_not_outside() {
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        let half = std::hint::black_box(0.5f32);
        assert!((tiny * half) > 0.0, "IEEE outside: a subnormal result");
        {
            let _flush = FlushSubnormals::new();
            assert_eq!(
                std::hint::black_box(tiny) * std::hint::black_box(half),
                0.0,
                "flushed inside"
            );
        }
        assert!(
            (std::hint::black_box(tiny) * half) > 0.0,
            "the caller's mode is restored"
        );
    }
}
