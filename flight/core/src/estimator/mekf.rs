//! The multiplicative extended Kalman filter of Lefferts, Markley & Shuster (1982): a
//! quaternion reference attitude, and a 6-state error (attitude error `a`, 3, in body axes,
//! and gyro bias error, 3) whose covariance is propagated with the bias-corrected gyro and
//! updated with the magnetometer's direction against the model field rotated into body
//! axes by the estimate.
//!
//! Conventions: `q = [w, x, y, z]` turns body into inertial axes (the plant's `q0_wxyz`);
//! `q_true = q (x) [1, a/2]`; the gyro measures `w + bias + noise`.
//! Numerical form: Joseph updates, one scalar component at a time (no matrix inverse), and
//! the covariance symmetrised after each step, so that f32 keeps it positive.

use crate::Real;

/// 6 x 6 covariance.
pub type Cov<R> = [[R; 6]; 6];

/// Noise figures of the filter, in its scalar.
#[derive(Debug, Clone, Copy)]
pub struct Noise<R> {
    /// Gyro angle random walk, rad/sqrt(s).
    pub arw: R,
    /// Gyro bias random walk, rad/s/sqrt(s).
    pub rrw: R,
    /// One sigma of a measured field direction's components (unit vector), rad.
    pub direction: R,
}

/// The filter's state.
#[derive(Debug, Clone, Copy)]
pub struct Mekf<R> {
    /// Reference attitude, body to inertial, `[w, x, y, z]`.
    pub q: [R; 4],
    /// Gyro bias estimate, rad/s.
    pub bias: [R; 3],
    /// Covariance of (attitude error, bias error).
    pub p: Cov<R>,
}

/// `[v x]`, the cross-product matrix.
fn skew<R: Real>(v: [R; 3]) -> [[R; 3]; 3] {
    [
        [R::ZERO, -v[2], v[1]],
        [v[2], R::ZERO, -v[0]],
        [-v[1], v[0], R::ZERO],
    ]
}

/// Hamilton product `a (x) b`.
pub fn quat_mul<R: Real>(a: [R; 4], b: [R; 4]) -> [R; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// `q` scaled to unit norm (the identity if it has none).
fn normalised<R: Real>(q: [R; 4]) -> [R; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n > R::ZERO && n.is_finite()) {
        return [R::ONE, R::ZERO, R::ZERO, R::ZERO];
    }
    q.map(|x| x / n)
}

/// `v` (inertial axes) in body axes: `R(q)^T v`.
pub fn to_body<R: Real>(q: [R; 4], v: [R; 3]) -> [R; 3] {
    let conj = [q[0], -q[1], -q[2], -q[3]];
    let p = quat_mul(quat_mul(conj, [R::ZERO, v[0], v[1], v[2]]), q);
    [p[1], p[2], p[3]]
}

/// The shortest rotation taking unit vector `from` onto unit vector `to`, as a quaternion.
pub fn align<R: Real>(from: [R; 3], to: [R; 3]) -> [R; 4] {
    let c = from[0] * to[0] + from[1] * to[1] + from[2] * to[2];
    let x = [
        from[1] * to[2] - from[2] * to[1],
        from[2] * to[0] - from[0] * to[2],
        from[0] * to[1] - from[1] * to[0],
    ];
    if c < R::lit(-0.999_999, -0.9999) {
        // Opposite: half a turn about any axis perpendicular to `from`.
        let axis = if from[0].abs() < R::lit(0.9, 0.9) {
            [R::ZERO, from[2], -from[1]]
        } else {
            [-from[2], R::ZERO, from[0]]
        };
        return normalised([R::ZERO, axis[0], axis[1], axis[2]]);
    }
    normalised([R::ONE + c, x[0], x[1], x[2]])
}

impl<R: Real> Mekf<R> {
    /// A filter at attitude `q` and zero bias with covariance `p`.
    pub fn new(q: [R; 4], p: Cov<R>) -> Self {
        Self {
            q: normalised(q),
            bias: [R::ZERO; 3],
            p,
        }
    }

    /// Moves the estimate over `dt` s with the measured rate `omega` (rad/s): the reference
    /// attitude by the bias-corrected rate (exact rotation), the covariance by the
    /// second-order transition matrix and the discrete process noise of the gyro model.
    // Long: the quaternion step, the transition matrix and P = Phi P Phi^T + Q are one
    // formula on shared arrays.
    pub fn propagate(&mut self, omega: [R; 3], dt: R, noise: &Noise<R>) {
        let w: [R; 3] = core::array::from_fn(|i| omega[i] - self.bias[i]);
        let th: [R; 3] = w.map(|x| x * dt);
        let n = (th[0] * th[0] + th[1] * th[1] + th[2] * th[2]).sqrt();
        let half = n * R::lit(0.5, 0.5);
        let s = if n > R::ZERO {
            half.sin() / n
        } else {
            R::lit(0.5, 0.5)
        };
        self.q = normalised(quat_mul(
            self.q,
            [half.cos(), th[0] * s, th[1] * s, th[2] * s],
        ));
        // Phi = [[A, B], [0, I]]: A = I - [th x] + [th x]^2 / 2, B = -(I dt - [th x] dt / 2).
        let k = skew(th);
        let mut a = [[R::ZERO; 3]; 3];
        let mut b = [[R::ZERO; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let mut k2 = R::ZERO;
                for l in 0..3 {
                    k2 += k[i][l] * k[l][j];
                }
                let id = if i == j { R::ONE } else { R::ZERO };
                a[i][j] = id - k[i][j] + R::lit(0.5, 0.5) * k2;
                b[i][j] = -(id * dt - R::lit(0.5, 0.5) * k[i][j] * dt);
            }
        }
        let mut phi = [[R::ZERO; 6]; 6];
        for i in 0..3 {
            for j in 0..3 {
                phi[i][j] = a[i][j];
                phi[i][j + 3] = b[i][j];
            }
            phi[i + 3][i + 3] = R::ONE;
        }
        let mut fp = [[R::ZERO; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                let mut s = R::ZERO;
                for l in 0..6 {
                    s += phi[i][l] * self.p[l][j];
                }
                fp[i][j] = s;
            }
        }
        let (v2, u2) = (noise.arw * noise.arw, noise.rrw * noise.rrw);
        let dt2 = dt * dt;
        let q11 = v2 * dt + u2 * dt2 * dt / R::from_usize(3);
        let q12 = -u2 * dt2 * R::lit(0.5, 0.5);
        let q22 = u2 * dt;
        for i in 0..6 {
            for j in 0..6 {
                let mut s = R::ZERO;
                for l in 0..6 {
                    s += fp[i][l] * phi[j][l];
                }
                self.p[i][j] = s;
            }
        }
        for i in 0..3 {
            self.p[i][i] += q11;
            self.p[i][i + 3] += q12;
            self.p[i + 3][i] += q12;
            self.p[i + 3][i + 3] += q22;
        }
        self.symmetrise();
    }

    /// Updates with a measured field direction `meas` (unit, body axes) against the model's
    /// `model` (unit, inertial axes): three scalar Joseph updates, then the error state folded
    /// into the attitude and bias. Returns the squared innovation norm.
    pub fn update(&mut self, meas: [R; 3], model: [R; 3], noise: &Noise<R>) -> R {
        let pred = to_body(self.q, model);
        // b_true = b_pred + [b_pred x] a: H = [[b_pred x], 0].
        let h3 = skew(pred);
        let r = noise.direction * noise.direction;
        let mut dx = [R::ZERO; 6];
        let mut innov2 = R::ZERO;
        for c in 0..3 {
            let h = [h3[c][0], h3[c][1], h3[c][2], R::ZERO, R::ZERO, R::ZERO];
            let mut ph = [R::ZERO; 6];
            for i in 0..6 {
                for j in 0..3 {
                    ph[i] += self.p[i][j] * h[j];
                }
            }
            let mut s = r;
            for j in 0..3 {
                s += h[j] * ph[j];
            }
            if !(s > R::ZERO && s.is_finite()) {
                continue;
            }
            let k = ph.map(|x| x / s);
            let mut nu = meas[c] - pred[c];
            innov2 += nu * nu;
            for j in 0..6 {
                nu -= h[j] * dx[j];
            }
            for i in 0..6 {
                dx[i] += k[i] * nu;
            }
            self.joseph(&k, &h, r);
        }
        let half = R::lit(0.5, 0.5);
        self.q = normalised(quat_mul(
            self.q,
            [R::ONE, dx[0] * half, dx[1] * half, dx[2] * half],
        ));
        for i in 0..3 {
            self.bias[i] += dx[i + 3];
        }
        self.symmetrise();
        innov2
    }

    /// `P = (I - k h) P (I - k h)^T + r k k^T`.
    fn joseph(&mut self, k: &[R; 6], h: &[R; 6], r: R) {
        let mut m = [[R::ZERO; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                let id = if i == j { R::ONE } else { R::ZERO };
                m[i][j] = id - k[i] * h[j];
            }
        }
        let mut mp = [[R::ZERO; 6]; 6];
        for i in 0..6 {
            for j in 0..6 {
                let mut s = R::ZERO;
                for l in 0..6 {
                    s += m[i][l] * self.p[l][j];
                }
                mp[i][j] = s;
            }
        }
        for i in 0..6 {
            for j in 0..6 {
                let mut s = R::ZERO;
                for l in 0..6 {
                    s += mp[i][l] * m[j][l];
                }
                self.p[i][j] = s + r * k[i] * k[j];
            }
        }
    }

    fn symmetrise(&mut self) {
        for i in 0..6 {
            for j in 0..i {
                let s = (self.p[i][j] + self.p[j][i]) * R::lit(0.5, 0.5);
                self.p[i][j] = s;
                self.p[j][i] = s;
            }
        }
    }

    /// Every number of the state and covariance is finite and the variances positive.
    pub fn healthy(&self) -> bool {
        self.q.iter().chain(self.bias.iter()).all(|x| x.is_finite())
            && self.p.iter().flatten().all(|x| x.is_finite())
            && (0..6).all(|i| self.p[i][i] > R::ZERO)
    }
}
