//! The scalar the MPC computes in: [`Real`], implemented for f64 (the host default) and f32
//! (the flight default, for the Cortex-M4F's single-precision FPU; f64 is software floating
//! point there). The MPC ([`crate::mpc::Mpc`]), its problem, tangent, continuation and
//! recovery, and the linear algebra under it are written once over `R: Real`; each precision
//! is a monomorphisation of that one source, so both run the same operations in the same order.
//!
//! Settings, measurements and outputs stay f64 and cross into `R` at the edges
//! ([`Real::from_f64`], [`Real::to_f64`]).

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

mod sealed {
    /// Only f32 and f64 implement [`super::Real`]: the MPC's constants are tuned for them.
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// An IEEE scalar the MPC can compute in (f32 or f64; sealed).
///
/// Every method is `#[inline(always)]` and maps to exactly the operation the scalar's own
/// code would use (`libm::sqrt`/`sqrtf`, `as` conversions), so a generic function compiles
/// to what a hand-written f32 or f64 copy would.
pub trait Real:
    sealed::Sealed
    + Copy
    + Default
    + Debug
    + PartialEq
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// GMRES stops on a lucky breakdown once `|h_{j+1,j}| <= BREAKDOWN * beta`: 1e-14 in
    /// f64, 1e-6 in f32 (about ten f32 roundings of `beta`).
    const BREAKDOWN: Self;
    /// Smallest `v` a projection step returns: `rho = R2 / (2 v)` and its square in `||F||`
    /// must stay finite (`f64::MIN_POSITIVE` in f64; 1e-12 in f32, where `f32::MIN_POSITIVE`
    /// would give `rho ~ 1e37`).
    const V_MIN: Self;

    /// A literal given in both precisions, each rounded once from its decimal text (a
    /// conversion of the f64 would round twice); written with the crate's `lit!` macro.
    fn lit(wide: f64, narrow: f32) -> Self;
    /// A setting or measurement (f64) in this scalar, rounded to nearest.
    fn from_f64(x: f64) -> Self;
    /// A value as f64 (outputs; exact).
    fn to_f64(self) -> f64;
    /// A count (horizon steps) in this scalar.
    fn from_usize(n: usize) -> Self;
    /// Square root (correctly rounded, pure-Rust `libm`: the same bits on host and MCU).
    fn sqrt(self) -> Self;
    /// `e^x` (pure-Rust `libm`).
    fn exp(self) -> Self;
    /// Sine (pure-Rust `libm`; the estimator's orbit and attitude).
    fn sin(self) -> Self;
    /// Cosine (pure-Rust `libm`).
    fn cos(self) -> Self;
    /// `|self|` with the sign of `sign`.
    fn copysign(self, sign: Self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// Neither infinite nor NaN.
    fn is_finite(self) -> bool;
    /// NaN.
    fn is_nan(self) -> bool;
    /// The larger of two values (the other one if either is NaN).
    fn max(self, other: Self) -> Self;
    /// The smaller of two values (the other one if either is NaN).
    fn min(self, other: Self) -> Self;
}

/// A float literal in the scalar `R` in scope: `lit!(0.5)` is `0.5_f64` or `0.5_f32`, each
/// rounded once from the decimal text (so the f32 code has the constants it would have
/// written itself).
macro_rules! lit {
    ($x:literal) => {
        <R as $crate::Real>::lit($x, $x)
    };
}
pub(crate) use lit;

macro_rules! impl_real {
    ($t:ident, $breakdown:expr, $v_min:expr, $sqrt:path, $exp:path, $sin:path, $cos:path, $copysign:path) => {
        impl Real for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const BREAKDOWN: Self = $breakdown;
            const V_MIN: Self = $v_min;

            #[inline(always)]
            fn lit(wide: f64, narrow: f32) -> Self {
                impl_real!(@pick $t, wide, narrow)
            }
            #[inline(always)]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline(always)]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            #[inline(always)]
            fn from_usize(n: usize) -> Self {
                n as $t
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                $sqrt(self)
            }
            #[inline(always)]
            fn exp(self) -> Self {
                $exp(self)
            }
            #[inline(always)]
            fn sin(self) -> Self {
                $sin(self)
            }
            #[inline(always)]
            fn cos(self) -> Self {
                $cos(self)
            }
            #[inline(always)]
            fn copysign(self, sign: Self) -> Self {
                $copysign(self, sign)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$t>::abs(self)
            }
            #[inline(always)]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
            #[inline(always)]
            fn is_nan(self) -> bool {
                <$t>::is_nan(self)
            }
            #[inline(always)]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline(always)]
            fn min(self, other: Self) -> Self {
                <$t>::min(self, other)
            }
        }
    };
    (@pick f64, $wide:ident, $narrow:ident) => {{
        let _ = $narrow;
        $wide
    }};
    (@pick f32, $wide:ident, $narrow:ident) => {{
        let _ = $wide;
        $narrow
    }};
}

impl_real!(
    f64,
    1e-14,
    f64::MIN_POSITIVE,
    libm::sqrt,
    libm::exp,
    libm::sin,
    libm::cos,
    libm::copysign
);
impl_real!(
    f32,
    1e-6,
    1e-12,
    libm::sqrtf,
    libm::expf,
    libm::sinf,
    libm::cosf,
    libm::copysignf
);

#[cfg(test)]
mod tests {
    use super::Real;

    #[test]
    fn literals_are_rounded_once_per_precision() {
        // 0.1 is not exact in either precision; each picks its own nearest value.
        assert_eq!(<f32 as Real>::lit(0.1, 0.1), 0.1_f32);
        assert_eq!(<f64 as Real>::lit(0.1, 0.1), 0.1_f64);
        assert_eq!(<f32 as Real>::from_f64(0.1), 0.1_f32);
        assert_eq!(f32::V_MIN.to_f64(), f64::from(1e-12_f32));
        assert_eq!(<f64 as Real>::V_MIN, f64::MIN_POSITIVE);
    }

    #[test]
    fn maths_is_libm() {
        assert_eq!(Real::sqrt(2.0_f64).to_bits(), libm::sqrt(2.0).to_bits());
        assert_eq!(Real::exp(-0.5_f32).to_bits(), libm::expf(-0.5).to_bits());
        assert_eq!(<f32 as Real>::from_usize(20), 20.0);
        assert!(!Real::is_finite(f32::NAN) && Real::is_nan(f64::NAN));
        assert_eq!(Real::max(f32::NAN, 1.0), 1.0);
    }
}
