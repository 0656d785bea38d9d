//! The plant as the HIL process drives it: once per control step, command the dipole,
//! advance, read the sensors.

use nalgebra::Vector3;

use crate::actuator::Actuator;
use crate::attitude::{eci_to_body, quat_from_array, quat_to_array, rk4_step, AttitudeState};
use crate::disturbances::{gravity_gradient, residual_dipole};
use crate::error::Error;
use crate::field::{EarthField, FieldTrack};
use crate::gyro::{Gyro, GyroSample};
use crate::magnetometer::{MagSample, Magnetometer};
use crate::orbit::{Elements, Orbit, OrbitModel, J2};
use crate::scenario::Scenario;
use crate::truth_log::TruthRow;

/// A running plant. Deterministic: the same scenario (seed included) and the same call
/// sequence give bit-identical results.
#[derive(Debug, Clone)]
pub struct Simulation {
    scenario: Scenario,
    inertia: Vector3<f64>,
    step_s: f64,
    /// Time = t_base + n_steps * step_s: counting whole steps avoids summing round-off.
    t_base: f64,
    n_steps: u64,
    state: AttitudeState,
    track: FieldTrack,
    actuator: Actuator,
    gyro: Gyro,
    mag: Magnetometer,
    residual: Vector3<f64>,
    gravity_gradient: bool,
    mu: f64,
    /// Scratch of the PWM sub-stepping (edges, then (offset, length) sub-steps).
    pwm_edges: Vec<f64>,
    pwm_segments: Vec<(f64, f64)>,
}

impl Simulation {
    /// Build the plant at t = 0 from a scenario (validated again here); the sensors hold
    /// their t = 0 samples.
    pub fn new(scenario: &Scenario) -> Result<Simulation, Error> {
        scenario.validate()?;
        let s = scenario;
        let o = &s.orbit;
        let el = Elements {
            a_km: o.semi_major_axis_km,
            e: o.eccentricity,
            i: o.inclination_deg.to_radians(),
            raan: o.raan_deg.to_radians(),
            argp: o.arg_perigee_deg.to_radians(),
            m0: o.mean_anomaly_deg.to_radians(),
        };
        let j2 = o.j2_secular.then_some(J2 {
            j2: o.j2,
            radius_km: o.j2_radius_km,
        });
        let orbit = match s.tle_orbit()? {
            Some(tle) => OrbitModel::Tle(Box::new(tle)),
            None => OrbitModel::Kepler(Orbit::new(el, o.mu_km3_s2, j2)),
        };
        let epoch = s.epoch_unix_s()?;
        let track = FieldTrack::new(
            EarthField::new(s.field.model),
            orbit,
            epoch,
            s.field.eval_interval_s,
        );
        let h = s.sim.integrator_step_s;
        let mut sim = Simulation {
            scenario: s.clone(),
            inertia: Vector3::from(s.spacecraft.inertia_kg_m2),
            step_s: h,
            t_base: 0.0,
            n_steps: 0,
            state: AttitudeState {
                q: quat_from_array(s.initial.q0_wxyz).normalize(),
                w: Vector3::from(s.initial.omega0_rad_s),
            },
            track,
            actuator: Actuator::new(&s.actuator),
            gyro: Gyro::new(&s.gyro, s.sim.seed, h),
            mag: Magnetometer::new(&s.magnetometer, s.sim.seed, h),
            residual: Vector3::from(s.disturbances.residual_dipole_am2),
            gravity_gradient: s.disturbances.gravity_gradient,
            mu: o.mu_km3_s2,
            pwm_edges: Vec::new(),
            pwm_segments: Vec::new(),
        };
        sim.sample_sensors();
        Ok(sim)
    }

    /// The scenario this plant was built from.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// Sim time since the epoch, s.
    pub fn time_s(&self) -> f64 {
        self.t_base + self.n_steps as f64 * self.step_s
    }

    /// Command the x-axis dipole now (clipped to +-m_max, held until the next command, fed to
    /// the coil lag, resets the watchdog). Returns false, ignoring it, if it is not finite.
    pub fn command_dipole(&mut self, m_x_am2: f64) -> bool {
        let t = self.time_s();
        self.actuator.command(t, m_x_am2)
    }

    /// Integrate from t to t + `dt_s` with the fixed RK4 step (a shorter last step takes up
    /// any remainder), holding the command, applying lag and watchdog, and taking sensor
    /// samples whose times are reached.
    pub fn advance(&mut self, dt_s: f64) -> Result<(), Error> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(Error::BadInterval(dt_s));
        }
        let h = self.step_s;
        let n_full = (dt_s / h + 1e-9).floor() as u64;
        for _ in 0..n_full {
            self.step(h);
            self.n_steps += 1;
            self.sample_sensors();
        }
        let rest = dt_s - n_full as f64 * h;
        if rest > 1e-9 * h {
            let t_end = self.time_s() + rest;
            self.step(rest);
            self.t_base = t_end;
            self.n_steps = 0;
            self.sample_sensors();
        }
        Ok(())
    }

    fn step(&mut self, h: f64) {
        if self.actuator.has_pwm() {
            return self.step_pwm(h);
        }
        let t0 = self.time_s();
        self.actuator.check_timeout(t0);
        let torques = self.torques();
        let track = &mut self.track;
        let act = &self.actuator;
        self.state = rk4_step(&self.state, h, &self.inertia, |tau, st| {
            let (b_eci, r_eci) = track.at(t0 + tau);
            torques.at(st, &b_eci, &r_eci, act.dipole_at(tau))
        });
        self.actuator.finish_step(h);
    }

    /// The torque model of both step paths (continuous and PWM drive).
    fn torques(&self) -> Torques {
        Torques {
            residual: self.residual,
            has_residual: self.residual != Vector3::zeros(),
            gravity_gradient: self.gravity_gradient,
            mu: self.mu,
            inertia: self.inertia,
        }
    }

    /// A step with a PWM drive: one RK4 sub-step between each pair of PWM edges, so the
    /// dipole within each is the smooth exponential of the coil's L/R towards a constant drive
    /// level (RK4 then integrates it to its usual order; across an edge it would not).
    fn step_pwm(&mut self, h: f64) {
        let t0 = self.time_s();
        self.actuator.check_timeout(t0);
        let mut edges = std::mem::take(&mut self.pwm_edges);
        let mut segments = std::mem::take(&mut self.pwm_segments);
        self.actuator.segments(t0, h, &mut edges, &mut segments);
        let torques = self.torques();
        for &(s0, len) in &segments {
            let ts = t0 + s0;
            self.actuator.begin_segment(ts + 0.5 * len);
            let track = &mut self.track;
            let act = &self.actuator;
            self.state = rk4_step(&self.state, len, &self.inertia, |tau, st| {
                let (b_eci, r_eci) = track.at(ts + tau);
                torques.at(st, &b_eci, &r_eci, act.dipole_at(tau))
            });
            self.actuator.finish_step(len);
        }
        self.pwm_edges = edges;
        self.pwm_segments = segments;
    }

    fn sample_sensors(&mut self) {
        let t = self.time_s();
        if self.gyro.due(t) {
            self.gyro.take(t, &self.state.w);
        }
        if self.mag.due(t) {
            let (b_eci, _) = self.track.at(t);
            let b = eci_to_body(&self.state.q, &b_eci);
            self.mag.take(
                t,
                &b,
                self.actuator.applied_am2(),
                self.actuator.coil_current_a(),
            );
        }
    }

    /// Latest gyro sample; `fresh` only on its first read.
    pub fn sample_gyro(&mut self) -> GyroSample {
        self.gyro.read()
    }

    /// Latest magnetometer sample; `fresh` only on its first read.
    pub fn sample_mag(&mut self) -> MagSample {
        self.mag.read()
    }

    /// True state now.
    pub fn truth(&self) -> TruthRow {
        let t = self.time_s();
        let (b_eci, _) = self.track.peek(t);
        let b_body = eci_to_body(&self.state.q, &b_eci);
        let w = self.state.w;
        TruthRow {
            t_s: t,
            w_rad_s: w.into(),
            w_deg_s: [w.x.to_degrees(), w.y.to_degrees(), w.z.to_degrees()],
            q_wxyz: quat_to_array(&self.state.q),
            r_eci_km: self.track.orbit().state_at(t).r_km,
            b_eci_nt: (b_eci * 1e9).into(),
            b_body_nt: (b_body * 1e9).into(),
            mx_am2: self.actuator.applied_am2(),
            gyro_bias_deg_s: self.gyro.bias_rad_s().map(f64::to_degrees),
        }
    }

    /// True body rate, rad/s.
    pub fn omega_rad_s(&self) -> [f64; 3] {
        self.state.w.into()
    }

    /// True attitude quaternion [w, x, y, z], body -> ECI.
    pub fn quaternion_wxyz(&self) -> [f64; 4] {
        quat_to_array(&self.state.q)
    }

    /// Attitude state (quaternion and rate).
    pub fn attitude(&self) -> AttitudeState {
        self.state
    }

    /// Dipole being produced now, A m^2.
    pub fn applied_dipole_am2(&self) -> f64 {
        self.actuator.applied_am2()
    }

    /// Coil current now, A (0 without `[actuator.pwm]`, which models it).
    pub fn coil_current_a(&self) -> f64 {
        self.actuator.coil_current_a()
    }

    /// Duty of the held command after rounding to the PWM resolution (0 without PWM).
    pub fn pwm_duty(&self) -> f64 {
        self.actuator.duty()
    }

    /// Whether the command watchdog has switched the torquer off.
    pub fn actuator_timed_out(&self) -> bool {
        self.actuator.timed_out()
    }

    /// Whether the run has reached `sim.duration_s`.
    pub fn finished(&self) -> bool {
        self.time_s() + 1e-9 * self.step_s >= self.scenario.sim.duration_s
    }
}

/// The body torque at one RK4 stage: the torquer's m x B (dipole on body x), the residual
/// dipole's and the gravity gradient's, each when enabled.
struct Torques {
    residual: Vector3<f64>,
    has_residual: bool,
    gravity_gradient: bool,
    mu: f64,
    inertia: Vector3<f64>,
}

impl Torques {
    fn at(
        &self,
        st: &AttitudeState,
        b_eci: &Vector3<f64>,
        r_eci: &Vector3<f64>,
        dipole_x: f64,
    ) -> Vector3<f64> {
        let b = eci_to_body(&st.q, b_eci);
        let mut torque = Vector3::new(0.0, -b.z, b.y) * dipole_x;
        if self.has_residual {
            torque += residual_dipole(&self.residual, &b);
        }
        if self.gravity_gradient {
            torque += gravity_gradient(self.mu, &eci_to_body(&st.q, r_eci), &self.inertia);
        }
        torque
    }
}
