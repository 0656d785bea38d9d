//! The f32 instantiation of the MPC (the flight default), for the Cortex-M4F's
//! single-precision FPU (f64 is software floating point there): the same source as the f64
//! one (see `mpc/double.rs`) mounted with `R = f32`. Settings, measurements and outputs stay
//! f64 (converted once per update); times are kept in f64 and only the time since start and
//! the period enter `R`.
//! Forward differences of `F` are noise in f32 (`h = 1e-6` is below the resolution of `U`),
//! so use it with [`Jacobian::Analytic`] (the flight config
//! rejects f32 with difference Jacobians).

/// The scalar of this instantiation.
pub type R = f32;

/// GMRES stops on a lucky breakdown once `|h_{j+1,j}| <= BREAKDOWN * beta` (about ten f32
/// roundings of `beta`; the f64 instantiation uses 1e-14).
const BREAKDOWN: R = 1e-6;

/// Smallest `v` a projection step returns: `rho = R2 / (2 v)` and its square in `||F||`
/// must stay finite in f32 (`f32::MIN_POSITIVE` would give `rho ~ 1e37`; the f64
/// instantiation uses `f64::MIN_POSITIVE`).
const V_MIN: R = 1e-12;

#[inline(always)]
fn sqrt(x: R) -> R {
    libm::sqrtf(x)
}

#[inline(always)]
fn exp(x: R) -> R {
    libm::expf(x)
}

/// A setting or measurement (f64) in `R` (rounded to nearest).
#[inline(always)]
fn real(x: f64) -> R {
    x as f32
}

/// A value in `R` as f64 (outputs).
#[inline(always)]
fn wide(x: R) -> f64 {
    f64::from(x)
}

// The scalar-generic files, mounted with this module's `R` (`super::mount_real`).
super::mount_real!();
