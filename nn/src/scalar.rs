//! The floating-point element type of every layer: `f32` for training, `f64` for gradient checks.

use nalgebra::RealField;

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A real scalar the layers can be built on. Implemented for `f32` and `f64` only.
pub trait Float: RealField + Copy + Default + Send + Sync + sealed::Sealed + 'static {
    /// Converts from `f64`, rounding to nearest for `f32`.
    fn of_f64(x: f64) -> Self;
    /// Converts to `f64` (exact for both `f32` and `f64`).
    fn as_f64(self) -> f64;
    /// `self * a + b` with a single rounding. Only fast where the CPU has FMA; the kernels call it
    /// only from code compiled with that feature enabled.
    fn fused_mul_add(self, a: Self, b: Self) -> Self;
}

impl Float for f32 {
    #[inline(always)]
    fn of_f64(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        f64::from(self)
    }
    #[inline(always)]
    fn fused_mul_add(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
}

impl Float for f64 {
    #[inline(always)]
    fn of_f64(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn as_f64(self) -> f64 {
        self
    }
    #[inline(always)]
    fn fused_mul_add(self, a: Self, b: Self) -> Self {
        self.mul_add(a, b)
    }
}
