//! Linear algebra: `norm3` (f64, measurement screening), the vector helpers (`vector`) and the
//! Krylov solver (`gmres`), the last two over the MPC's scalar [`Real`](crate::Real).

pub(crate) mod gmres;
pub(crate) mod vector;

/// Euclidean norm of a 3-vector.
pub(crate) fn norm3(a: &[f64; 3]) -> f64 {
    libm::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
}
