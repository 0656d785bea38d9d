//! Rigid-body attitude: unit quaternion (scalar first, body -> ECI) and body rates, Euler's
//! equations in principal axes, and one fixed-step classical RK4 step.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Attitude and body rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeState {
    /// Body -> ECI rotation: v_eci = q v_body q*.
    pub q: Quaternion<f64>,
    /// Body angular rate relative to ECI, in body axes, rad/s.
    pub w: Vector3<f64>,
}

/// Rotate a body-frame vector into ECI with a (near-)unit quaternion.
#[inline]
pub fn body_to_eci(q: &Quaternion<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    UnitQuaternion::new_unchecked(*q).transform_vector(v)
}

/// Rotate an ECI vector into body axes with a (near-)unit quaternion.
#[inline]
pub fn eci_to_body(q: &Quaternion<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    UnitQuaternion::new_unchecked(*q).inverse_transform_vector(v)
}

/// Quaternion as `[w, x, y, z]` (scalar first).
pub fn quat_to_array(q: &Quaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Quaternion from `[w, x, y, z]` (scalar first).
pub fn quat_from_array(a: [f64; 4]) -> Quaternion<f64> {
    Quaternion::new(a[0], a[1], a[2], a[3])
}

/// Euler's equations with diagonal inertia `j`: w' = J^-1 (T - w x J w).
#[inline]
pub fn omega_dot(j: &Vector3<f64>, w: &Vector3<f64>, torque: &Vector3<f64>) -> Vector3<f64> {
    let h = j.component_mul(w);
    (torque - w.cross(&h)).component_div(j)
}

/// Quaternion kinematics for a body-rate vector: q' = q (0, w) / 2.
#[inline]
pub fn q_dot(q: &Quaternion<f64>, w: &Vector3<f64>) -> Quaternion<f64> {
    q * Quaternion::from_imag(*w) * 0.5
}

/// Rotational kinetic energy 1/2 w^T J w, J.
pub fn kinetic_energy(j: &Vector3<f64>, w: &Vector3<f64>) -> f64 {
    0.5 * w.dot(&j.component_mul(w))
}

/// Angular momentum in ECI, R(q) J w, N m s.
pub fn angular_momentum_eci(j: &Vector3<f64>, s: &AttitudeState) -> Vector3<f64> {
    body_to_eci(&s.q, &j.component_mul(&s.w))
}

/// One classical RK4 step of length `h` from `s`, with the quaternion renormalised at the end
/// (RK4 does not preserve the norm; renormalising keeps it a rotation without biasing rates).
///
/// `torque(tau, state)` gives the body torque at `tau` seconds into the step (0, h/2 or h),
/// so the caller can hold or interpolate inputs exactly at the stage times.
pub fn rk4_step(
    s: &AttitudeState,
    h: f64,
    j: &Vector3<f64>,
    mut torque: impl FnMut(f64, &AttitudeState) -> Vector3<f64>,
) -> AttitudeState {
    let mut deriv = |tau: f64, st: &AttitudeState| {
        // Stage quaternions drift off unit norm by O(h^2); rotate inputs with the normalised one.
        let st_n = AttitudeState {
            q: st.q.normalize(),
            w: st.w,
        };
        let t = torque(tau, &st_n);
        (q_dot(&st.q, &st.w), omega_dot(j, &st.w, &t))
    };
    let add = |a: &AttitudeState, d: &(Quaternion<f64>, Vector3<f64>), k: f64| AttitudeState {
        q: a.q + d.0 * k,
        w: a.w + d.1 * k,
    };
    let k1 = deriv(0.0, s);
    let k2 = deriv(0.5 * h, &add(s, &k1, 0.5 * h));
    let k3 = deriv(0.5 * h, &add(s, &k2, 0.5 * h));
    let k4 = deriv(h, &add(s, &k3, h));
    let q = s.q + (k1.0 + (k2.0 + k3.0) * 2.0 + k4.0) * (h / 6.0);
    let w = s.w + (k1.1 + (k2.1 + k3.1) * 2.0 + k4.1) * (h / 6.0);
    AttitudeState {
        q: q.normalize(),
        w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spin_about_principal_axis_rotates_quaternion_at_the_rate() {
        // Independent reference: a pure spin w about z gives q = (cos(wt/2), 0, 0, sin(wt/2)).
        let j = Vector3::new(1.0, 2.0, 3.0);
        let mut s = AttitudeState {
            q: Quaternion::new(1.0, 0.0, 0.0, 0.0),
            w: Vector3::new(0.0, 0.0, 0.3),
        };
        for _ in 0..1000 {
            s = rk4_step(&s, 0.01, &j, |_, _| Vector3::zeros());
        }
        let a: f64 = 0.3 * 10.0 / 2.0;
        assert!((s.q.w - a.cos()).abs() < 1e-12 && (s.q.k - a.sin()).abs() < 1e-12);
        // Body x axis seen in ECI turns counter-clockwise about z.
        let x = body_to_eci(&s.q, &Vector3::x());
        assert!((x.x - 3.0f64.cos()).abs() < 1e-12 && (x.y - 3.0f64.sin()).abs() < 1e-12);
    }
}
