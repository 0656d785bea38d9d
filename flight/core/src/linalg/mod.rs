//! Linear algebra. `norm3` (f64, measurement screening) lives here; the vector helpers
//! (`vector.rs`) and the Krylov solver (`gmres.rs`) are written in a scalar `R` and mounted
//! once per MPC precision (`crate::mpc`'s `double` = f64 and `single` = f32), so both
//! precisions run the same code.

/// Euclidean norm of a 3-vector.
pub(crate) fn norm3(a: &[f64; 3]) -> f64 {
    libm::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
}
