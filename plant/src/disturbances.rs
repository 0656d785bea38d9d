//! Optional environmental torques (body axes, N m).

use nalgebra::Vector3;

/// Gravity-gradient torque 3 mu / r^3 (u x J u), with `r_body_km` the position of the
/// spacecraft from Earth's centre in body axes and `j` the principal inertia.
#[inline]
pub fn gravity_gradient(
    mu_km3_s2: f64,
    r_body_km: &Vector3<f64>,
    j: &Vector3<f64>,
) -> Vector3<f64> {
    let r = r_body_km.norm();
    let u = r_body_km / r;
    // mu/r^3 has units 1/s^2 whether in km or m, so km is fine here.
    u.cross(&j.component_mul(&u)) * (3.0 * mu_km3_s2 / (r * r * r))
}

/// Torque of a residual dipole `m_am2` in field `b_body_t`: m x B.
#[inline]
pub fn residual_dipole(m_am2: &Vector3<f64>, b_body_t: &Vector3<f64>) -> Vector3<f64> {
    m_am2.cross(b_body_t)
}
