//! The floating-point element type of every layer: `f32` for training, `f64` for gradient checks.

use nalgebra::RealField;

use crate::simd::AllLineOps;

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A real scalar the layers can be built on. Implemented for `f32` and `f64` only.
pub trait Float: RealField + Copy + Default + Send + Sync + sealed::Sealed + AllLineOps + 'static {
    /// Converts from `f64`, rounding to nearest for `f32`.
    fn of_f64(x: f64) -> Self;
    /// Converts to `f64` (exact for both `f32` and `f64`).
    fn as_f64(self) -> f64;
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
}
