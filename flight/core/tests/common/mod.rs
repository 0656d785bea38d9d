//! Shared test plant: RK4 rigid body (paper inertia) and simple field models.
//!
//! `no_std`-clean (`core` and `libm` maths only): the MCU cycle bench runs it on the target.
#![allow(dead_code, clippy::needless_range_loop)]

pub const J: [f64; 3] = [0.004_587_0, 0.031_420, 0.031_249];
pub const ORBIT_S: f64 = 94.0 * 60.0;

pub fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub fn energy(w: &[f64; 3]) -> f64 {
    0.5 * (J[0] * w[0] * w[0] + J[1] * w[1] * w[1] + J[2] * w[2] * w[2])
}

/// Dipole-like inertial field on a polar orbit, 20-40 uT, period 94 min.
pub fn field_orbit(t: f64) -> [f64; 3] {
    let th = 2.0 * core::f64::consts::PI * t / ORBIT_S + 0.3;
    let r = [libm::cos(th), 0.0, libm::sin(th)];
    let mr = -r[2];
    let b0 = 2.0e-5;
    [
        b0 * 3.0 * mr * r[0],
        b0 * 3.0 * mr * r[1],
        b0 * (3.0 * mr * r[2] + 1.0),
    ]
}

/// Inertial -> body with q = body->inertial (scalar first): R(q)^T v.
pub fn to_body(q: &[f64; 4], v: &[f64; 3]) -> [f64; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// Dipole law `m(w, b_body)` evaluated inside the integrator.
pub type DipoleLaw<'a> = &'a dyn Fn(&[f64; 3], &[f64; 3]) -> [f64; 3];

/// Plant state: body rate and attitude quaternion.
#[derive(Clone, Copy, Debug)]
pub struct Plant {
    pub w: [f64; 3],
    pub q: [f64; 4],
    pub t: f64,
}

impl Plant {
    pub fn paper() -> Self {
        Self {
            w: [0.1; 3],
            q: [1.0, 0.0, 0.0, 0.0],
            t: 0.0,
        }
    }

    /// Body field for an inertial field function.
    pub fn b_body(&self, field: &dyn Fn(f64) -> [f64; 3]) -> [f64; 3] {
        to_body(&self.q, &field(self.t))
    }

    /// RK4 step with a dipole law evaluated at each stage (`dipole(w, b_body)`).
    pub fn step(&mut self, h: f64, field: &dyn Fn(f64) -> [f64; 3], dipole: DipoleLaw) {
        let deriv = |s: &[f64; 7], t: f64| -> [f64; 7] {
            let w = [s[0], s[1], s[2]];
            let q = [s[3], s[4], s[5], s[6]];
            let b = to_body(&q, &field(t));
            let m = dipole(&w, &b);
            let tq = cross(&m, &b);
            let jw = [J[0] * w[0], J[1] * w[1], J[2] * w[2]];
            let g = cross(&w, &jw);
            [
                (tq[0] - g[0]) / J[0],
                (tq[1] - g[1]) / J[1],
                (tq[2] - g[2]) / J[2],
                -0.5 * (q[1] * w[0] + q[2] * w[1] + q[3] * w[2]),
                0.5 * (q[0] * w[0] + q[2] * w[2] - q[3] * w[1]),
                0.5 * (q[0] * w[1] + q[3] * w[0] - q[1] * w[2]),
                0.5 * (q[0] * w[2] + q[1] * w[1] - q[2] * w[0]),
            ]
        };
        let s0 = [
            self.w[0], self.w[1], self.w[2], self.q[0], self.q[1], self.q[2], self.q[3],
        ];
        let add = |a: &[f64; 7], b: &[f64; 7], c: f64| {
            let mut r = *a;
            for k in 0..7 {
                r[k] += c * b[k];
            }
            r
        };
        let t = self.t;
        let k1 = deriv(&s0, t);
        let k2 = deriv(&add(&s0, &k1, h / 2.0), t + h / 2.0);
        let k3 = deriv(&add(&s0, &k2, h / 2.0), t + h / 2.0);
        let k4 = deriv(&add(&s0, &k3, h), t + h);
        let mut s = s0;
        for k in 0..7 {
            s[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]);
        }
        let n = libm::sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5] + s[6] * s[6]);
        self.w = [s[0], s[1], s[2]];
        self.q = [s[3] / n, s[4] / n, s[5] / n, s[6] / n];
        self.t += h;
    }
}

/// `minutes` of closed loop on the paper's case: `c` updated at 10 Hz from exact rates and the
/// orbit field, its m_x held over five 0.02 s RK4 steps; `each` sees every output.
pub fn run_closed_loop(
    c: &mut dyn flight_core::Controller,
    minutes: f64,
    mut each: impl FnMut(&flight_core::Output),
) -> Plant {
    let mut p = Plant::paper();
    let steps = (minutes * 600.0) as usize;
    for _ in 0..steps {
        let b = p.b_body(&field_orbit);
        let o = c.update(&flight_core::Measurement {
            t_s: p.t,
            omega_rad_s: p.w,
            b_body_t: b,
        });
        each(&o);
        let m = o.m_x_am2;
        for _ in 0..5 {
            p.step(0.02, &field_orbit, &|_, _| [m, 0.0, 0.0]);
        }
    }
    p
}
