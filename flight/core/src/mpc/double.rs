//! The f64 instantiation of the MPC ([`Mpc`](super::Mpc) and friends are
//! re-exported from here). The files under `mpc/real/` and `linalg/{vector,gmres}.rs` are
//! written once in the scalar `R`; this module mounts them with `R = f64` and
//! [`super::single`] with `R = f32`, so both precisions run the same source (two
//! instantiations rather than a trait over the scalar: float literals then need no
//! conversion and the f64 code is what it was, operation for operation).

/// The scalar of this instantiation.
pub type R = f64;

/// GMRES stops on a lucky breakdown once `|h_{j+1,j}| <= BREAKDOWN * beta`.
const BREAKDOWN: R = 1e-14;

/// Smallest `v` a projection step returns (its `rho = R2 / (2 v)` must stay finite).
const V_MIN: R = R::MIN_POSITIVE;

#[inline(always)]
fn sqrt(x: R) -> R {
    libm::sqrt(x)
}

#[inline(always)]
fn exp(x: R) -> R {
    libm::exp(x)
}

/// A setting or measurement (f64) in `R`.
#[inline(always)]
fn real(x: f64) -> R {
    x
}

/// A value in `R` as f64 (outputs).
#[inline(always)]
fn wide(x: R) -> f64 {
    x
}

// The scalar-generic files, mounted with this module's `R` (`super::mount_real`).
super::mount_real!();
