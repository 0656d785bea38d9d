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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_gradient_closed_form() {
        // Independent form: T_z = 3 mu / r^3 (Jy - Jx) ux uy for u in the x-y plane, and no
        // torque with the nadir along a principal axis.
        let j = Vector3::new(1.0, 3.0, 5.0);
        let mu = 398_600.441_8;
        let r = 7000.0;
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let t = gravity_gradient(mu, &Vector3::new(r * c, r * c, 0.0), &j);
        let want = 3.0 * mu / r.powi(3) * (3.0 - 1.0) * c * c;
        assert!((t.z - want).abs() < 1e-15 && t.x == 0.0 && t.y == 0.0);
        assert_eq!(
            gravity_gradient(mu, &Vector3::new(0.0, 0.0, r), &j),
            Vector3::zeros()
        );
        let b = Vector3::new(0.0, 2e-5, 0.0);
        assert_eq!(
            residual_dipole(&Vector3::new(1.0, 0.0, 0.0), &b),
            Vector3::new(0.0, 0.0, 2e-5)
        );
    }
}
