//! Scenario: every setting of a run, read from TOML and validated.
//!
//! `Scenario::default()` is the paper's case (Kondo et al., Q-Li 3U CubeSat) and is shipped
//! as `scenarios/paper.toml`. Every table rejects unknown keys so a typo never silently falls
//! back to a default; a missing key does take its default (so partial scenarios are short).
//! Key names carry their units.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::Error;
use crate::igrf::Igrf;
use crate::orbit::TleOrbit;
use crate::time::{format_utc, parse_utc};

/// The whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Scenario {
    /// Mass properties.
    pub spacecraft: Spacecraft,
    /// Initial attitude state.
    pub initial: Initial,
    /// Orbit elements and propagation.
    pub orbit: OrbitSettings,
    /// Geomagnetic field model.
    pub field: FieldSettings,
    /// Magnetorquer.
    pub actuator: ActuatorSettings,
    /// Rate gyro.
    pub gyro: GyroSettings,
    /// Magnetometer.
    pub magnetometer: MagnetometerSettings,
    /// Optional environmental torques.
    pub disturbances: Disturbances,
    /// Run length and time steps.
    pub sim: SimSettings,
    /// Truth log.
    pub log: LogSettings,
    /// Injected faults (all off by default; left out of a written scenario when none are set).
    #[serde(skip_serializing_if = "crate::faults::FaultSettings::is_none")]
    pub faults: crate::faults::FaultSettings,
    /// Flight-software settings: carried, not interpreted, by the plant.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub flight: Option<toml::Table>,
    /// The dispersions of `hil ensemble` (`[ensemble]`): carried, not interpreted, by the
    /// plant, which runs the nominal values (`hil` takes the table out before it builds a
    /// member).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<toml::Table>,
}

/// `[spacecraft]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Spacecraft {
    /// Principal moments of inertia Jx, Jy, Jz, kg m^2 (body axes are principal axes).
    pub inertia_kg_m2: [f64; 3],
}

impl Default for Spacecraft {
    fn default() -> Self {
        // Paper, Table 4.
        Spacecraft {
            inertia_kg_m2: [0.0045870, 0.031420, 0.031249],
        }
    }
}

/// `[initial]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Initial {
    /// Initial body rate (body axes, relative to ECI), rad/s.
    pub omega0_rad_s: [f64; 3],
    /// Initial attitude quaternion, scalar first [w, x, y, z], body -> ECI; must be unit
    /// within 1e-6 (it is then normalised exactly).
    pub q0_wxyz: [f64; 4],
}

impl Default for Initial {
    fn default() -> Self {
        // Paper, Table 6; the paper gives no attitude, identity is the neutral choice.
        Initial {
            omega0_rad_s: [0.1, 0.1, 0.1],
            q0_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }
}

/// `[orbit]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitSettings {
    /// Epoch of the elements and of t = 0, UTC, `YYYY-MM-DDTHH:MM:SS[.fff]Z`.
    pub epoch: String,
    /// Semi-major axis, km.
    pub semi_major_axis_km: f64,
    /// Eccentricity, 0 <= e < 1.
    pub eccentricity: f64,
    /// Inclination, deg.
    pub inclination_deg: f64,
    /// Right ascension of the ascending node, deg.
    pub raan_deg: f64,
    /// Argument of perigee, deg.
    pub arg_perigee_deg: f64,
    /// Mean anomaly at the epoch, deg.
    pub mean_anomaly_deg: f64,
    /// Apply J2 secular drift of RAAN, argument of perigee and mean anomaly.
    pub j2_secular: bool,
    /// Earth's gravitational parameter, km^3/s^2.
    pub mu_km3_s2: f64,
    /// J2 zonal coefficient (dimensionless).
    pub j2: f64,
    /// Equatorial radius the J2 value refers to, km.
    pub j2_radius_km: f64,
    /// A NORAD two-line element set, `tle = ["1 ...", "2 ..."]`, propagated by SGP4 instead of
    /// the elements above (which, with `j2_secular`, are then unused). t = 0 is still `epoch`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tle: Option<Vec<String>>,
    /// Largest distance between `epoch` and the TLE's own epoch, days: SGP4's error grows by
    /// roughly 1-3 km a day from the fit, so an old set is refused rather than silently used.
    pub tle_max_age_days: f64,
}

/// Default epoch: the paper gives none. 2025-01-01T00:00:00Z is exactly IGRF-14's 2025.0
/// main-field epoch, so the field uses the model's own coefficients with no interpolation,
/// and a 250-min run stays far inside the 1900-2030 validity.
pub const DEFAULT_EPOCH: &str = "2025-01-01T00:00:00Z";

impl Default for OrbitSettings {
    fn default() -> Self {
        // Paper, Table 7. Pure two-body by default: the paper names only the six elements.
        OrbitSettings {
            epoch: DEFAULT_EPOCH.to_string(),
            semi_major_axis_km: 6691.6,
            eccentricity: 0.00046440,
            inclination_deg: 96.700,
            raan_deg: 100.90,
            arg_perigee_deg: 119.70,
            mean_anomaly_deg: 240.49,
            j2_secular: false,
            mu_km3_s2: 398_600.441_8,
            j2: 1.082_626_68e-3,
            j2_radius_km: 6378.137,
            tle: None,
            tle_max_age_days: 30.0,
        }
    }
}

/// Which geomagnetic model to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FieldModel {
    /// Full IGRF-14, degree 13, with secular variation.
    Igrf14,
    /// Centred tilted dipole from IGRF-14's g10, g11, h11 (time-interpolated).
    Dipole,
}

/// `[field]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldSettings {
    /// Model: `"igrf14"` or `"dipole"`.
    pub model: FieldModel,
    /// Spacing of the exact field evaluations, s; in between the ECI field (and position) is
    /// interpolated linearly. At 1 s the interpolation error is < 0.05 nT (field direction
    /// turns ~2 rev/orbit), far below the 2 nT bus LSB, and the cost is negligible.
    pub eval_interval_s: f64,
}

impl Default for FieldSettings {
    fn default() -> Self {
        FieldSettings {
            model: FieldModel::Igrf14,
            eval_interval_s: 1.0,
        }
    }
}

/// `[actuator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorSettings {
    /// Saturation of the x-axis dipole, A m^2.
    pub m_max_am2: f64,
    /// First-order coil lag time constant, s; 0 = the dipole follows the command at once.
    pub time_constant_s: f64,
    /// With no valid command for longer than this, the dipole is forced to 0, s; 0 = never.
    pub command_timeout_s: f64,
    /// `[actuator.pwm]`: PWM drive from a fixed supply (off when absent: the dipole is the
    /// held command, with the optional lag above).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pwm: Option<PwmSettings>,
}

/// `[actuator.pwm]`: an H-bridge driving the coil from a fixed supply with edge-aligned PWM.
///
/// The command sets the duty `|m| / m_full` (rounded to `duty_steps`, capped at 1) and the
/// polarity; within each PWM period the bridge applies the supply for the on-time and shorts
/// the coil for the rest, so the current rises and decays with the coil's L/R.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PwmSettings {
    /// PWM frequency, Hz; its period must divide `sim.control_period_s`.
    pub frequency_hz: f64,
    /// Duty resolution: the on-time is a whole number of 1/`duty_steps` of a period.
    pub duty_steps: u32,
    /// Supply voltage across the coil when on, V.
    pub supply_v: f64,
    /// Coil resistance, ohm.
    pub coil_resistance_ohm: f64,
    /// Coil inductance, H (L/R is the current's rise and decay time constant).
    pub coil_inductance_h: f64,
    /// Dipole per ampere of coil current (turns x area x core gain), A m^2 per A.
    pub dipole_per_amp_am2_per_a: f64,
}

impl Default for PwmSettings {
    fn default() -> Self {
        // The figures of scenarios/realistic_pwm.toml (reasoned there).
        PwmSettings {
            frequency_hz: 200.0,
            duty_steps: 256,
            supply_v: 5.0,
            coil_resistance_ohm: 25.0,
            coil_inductance_h: 0.125,
            dipole_per_amp_am2_per_a: 50.0,
        }
    }
}

impl PwmSettings {
    /// Coil time constant L/R, s.
    pub fn time_constant_s(&self) -> f64 {
        self.coil_inductance_h / self.coil_resistance_ohm
    }

    /// Steady-state coil current with the supply on, V/R, A.
    pub fn full_current_a(&self) -> f64 {
        self.supply_v / self.coil_resistance_ohm
    }

    /// Dipole at 100 % duty in steady state (the supply limit), A m^2.
    pub fn full_dipole_am2(&self) -> f64 {
        self.dipole_per_amp_am2_per_a * self.full_current_a()
    }

    /// PWM period, s.
    pub fn period_s(&self) -> f64 {
        1.0 / self.frequency_hz
    }
}

/// Misalignment, scale-factor and cross-axis errors of a 3-axis sensor, drawn once per run
/// from the scenario seed: measured = (I + S + C) R(delta) truth, with S diagonal
/// (N(0, scale_factor_sigma^2)), C off-diagonal (N(0, cross_axis_sigma^2)) and R(delta) the
/// rotation by a vector of N(0, misalignment_sigma_rad^2) components.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorErrors {
    /// Standard deviation of each misalignment angle, rad.
    pub misalignment_sigma_rad: f64,
    /// Standard deviation of each axis's scale-factor error (0.01 = 1 %).
    pub scale_factor_sigma: f64,
    /// Standard deviation of each cross-axis coupling term.
    pub cross_axis_sigma: f64,
}

impl Default for SensorErrors {
    fn default() -> Self {
        // Datasheet-class MEMS/AMR figures: ~0.5 deg mounting, 0.5 % scale, 0.3 % cross-axis.
        SensorErrors {
            misalignment_sigma_rad: 0.0087,
            scale_factor_sigma: 0.005,
            cross_axis_sigma: 0.003,
        }
    }
}

/// `[magnetometer.coil_coupling]`: the torquer coil's field at the magnetometer, proportional
/// to the coil current (a 3 x 1 calibration matrix: one coil). Needs `[actuator.pwm]`, which
/// models the current.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoilCoupling {
    /// Field at the sensor per ampere of coil current, body axes, T/A.
    pub t_per_a: [f64; 3],
}

impl Default for CoilCoupling {
    fn default() -> Self {
        // 1e-6 T per A m^2 on x (the realistic mode's old coupling) at 50 A m^2/A, plus a
        // tenth of it off-axis.
        CoilCoupling {
            t_per_a: [5.0e-5, 5.0e-6, -5.0e-6],
        }
    }
}

impl Default for ActuatorSettings {
    fn default() -> Self {
        // m_max from Table 5; the paper models no lag. 1 s = 10 missed control periods.
        ActuatorSettings {
            m_max_am2: 10.0,
            time_constant_s: 0.0,
            command_timeout_s: 1.0,
            pwm: None,
        }
    }
}

/// Sensor fidelity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorMode {
    /// Exact truth, only the protocol's quantisation and saturation.
    Ideal,
    /// Noise, bias and the other error terms of the settings, then quantisation.
    Realistic,
}

/// `[gyro]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GyroSettings {
    /// `"ideal"` or `"realistic"`.
    pub mode: SensorMode,
    /// Sampling period, s (a multiple of the integrator step).
    pub sample_period_s: f64,
    /// White noise, standard deviation per sample (not a density), rad/s.
    pub noise_sigma_rad_s: f64,
    /// Constant bias, rad/s.
    pub bias_rad_s: [f64; 3],
    /// Bias random walk: the bias steps by N(0, sigma^2 dt) each sample, rad/s/sqrt(s).
    pub bias_walk_rad_s_per_sqrt_s: f64,
    /// Measurement range per axis, rad/s; beyond it the output clips and flags saturation.
    pub range_rad_s: f64,
    /// `[gyro.errors]`: misalignment, scale-factor and cross-axis errors (any mode; none
    /// when absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub errors: Option<SensorErrors>,
}

impl Default for GyroSettings {
    fn default() -> Self {
        // Realistic figures are MEMS-class (0.02 deg/s noise, ~0.05 deg/s bias); ideal mode
        // is the paper's perfect measurement. Range = what the bus can carry. The bias walk,
        // 1e-5 rad/s/sqrt(s) (124 deg/h/sqrt(h)), is a pessimistic choice, not a datasheet
        // figure; it sets the on-board bias estimate's error (docs/ESTIMATOR.md, the error
        // budget).
        GyroSettings {
            mode: SensorMode::Ideal,
            sample_period_s: 0.1,
            noise_sigma_rad_s: 3.5e-4,
            bias_rad_s: [1.0e-3, -7.0e-4, 5.0e-4],
            bias_walk_rad_s_per_sqrt_s: 1.0e-5,
            range_rad_s: protocol::scale::RATE_MAX_RAD_S,
            errors: None,
        }
    }
}

/// `[magnetometer]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MagnetometerSettings {
    /// `"ideal"` or `"realistic"`.
    pub mode: SensorMode,
    /// Sampling period, s (a multiple of the integrator step).
    pub sample_period_s: f64,
    /// White noise, standard deviation per sample, T.
    pub noise_sigma_t: f64,
    /// Constant bias (body axes), T.
    pub bias_t: [f64; 3],
    /// Field the torquer's own dipole adds at the sensor, realistic mode only:
    /// B_extra_body = k * m_x * [1, 0, 0], in T per A m^2. A point dipole on its axis gives
    /// k = 2e-7 / d^3 (d in m); the default 1e-6 (10 uT at 10 A m^2, ~0.6 m equivalent
    /// distance) is a visible but non-saturating disturbance.
    pub torquer_coupling_t_per_am2: f64,
    /// Measurement range per axis, T.
    pub range_t: f64,
    /// `[magnetometer.coil_coupling]`: the coil's field from its current (any mode; none when
    /// absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coil_coupling: Option<CoilCoupling>,
    /// `[magnetometer.errors]`: misalignment, scale-factor and cross-axis errors (any mode;
    /// none when absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub errors: Option<SensorErrors>,
}

impl Default for MagnetometerSettings {
    fn default() -> Self {
        MagnetometerSettings {
            mode: SensorMode::Ideal,
            sample_period_s: 0.1,
            noise_sigma_t: 5.0e-8,
            bias_t: [3.0e-7, -2.0e-7, 1.5e-7],
            torquer_coupling_t_per_am2: 1.0e-6,
            range_t: protocol::scale::FIELD_MAX_T,
            coil_coupling: None,
            errors: None,
        }
    }
}

/// `[disturbances]` (all off by default, as in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbances {
    /// Gravity-gradient torque 3 mu / r^3 (u x J u).
    pub gravity_gradient: bool,
    /// Residual magnetic dipole of the spacecraft (body axes), A m^2.
    pub residual_dipole_am2: [f64; 3],
}

/// `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Run length, s (250 min in the paper).
    pub duration_s: f64,
    /// Flight control period, s.
    pub control_period_s: f64,
    /// Fixed RK4 step, s; must divide the control period.
    pub integrator_step_s: f64,
    /// Seed of all random streams.
    pub seed: u64,
}

impl Default for SimSettings {
    fn default() -> Self {
        // 0.02 s: 5 steps per control period, energy and momentum drift < 1e-12 relative
        // over 250 min (see tests), half the cost of 0.01 s.
        SimSettings {
            duration_s: 15_000.0,
            control_period_s: 0.1,
            integrator_step_s: 0.02,
            seed: 1,
        }
    }
}

/// The truth log's file name, the only value `log.truth_log` takes.
pub const DEFAULT_TRUTH_LOG: &str = "truth.csv";

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogSettings {
    /// Truth CSV file name: must be [`DEFAULT_TRUTH_LOG`]. The key is kept so that scenario
    /// files that spell it out still load, but any other name is refused rather than honoured:
    /// `plant` and `hil` write it under this one name and the readers of a run folder (the
    /// figures, the MCAP export) look for it there, and a name the run ignored would be
    /// echoed in summary.json as if it had been used.
    pub truth_log: String,
    /// Interval between truth rows, s.
    pub interval_s: f64,
}

impl Default for LogSettings {
    fn default() -> Self {
        LogSettings {
            truth_log: DEFAULT_TRUTH_LOG.to_string(),
            interval_s: 1.0,
        }
    }
}

/// Relative tolerance for "is an integer multiple of".
const MULTIPLE_TOL: f64 = 1e-9;

/// Whether `big` is an integer multiple (>= 1) of `step`.
pub fn is_multiple(big: f64, step: f64) -> bool {
    let n = (big / step).round();
    n >= 1.0 && (n * step - big).abs() <= MULTIPLE_TOL * big
}

fn finite(key: &str, v: f64) -> Result<f64, Error> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(key, format!("must be finite, got {v}")))
    }
}

fn positive(key: &str, v: f64) -> Result<f64, Error> {
    finite(key, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(key, format!("must be > 0, got {v}")))
    }
}

fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<f64, Error> {
    finite(key, v)?;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(Error::invalid(
            key,
            format!("must be in [{lo}, {hi}], got {v}"),
        ))
    }
}

fn non_negative(key: &str, v: f64) -> Result<f64, Error> {
    finite(key, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(key, format!("must be >= 0, got {v}")))
    }
}

fn all(key: &str, v: &[f64], f: fn(&str, f64) -> Result<f64, Error>) -> Result<(), Error> {
    v.iter().try_for_each(|&x| f(key, x).map(|_| ()))
}

/// An interval of something that happens during the run: one longer than the run never
/// happens a second time, so the setting cannot mean what it says.
fn at_most_the_run(key: &str, v: f64, duration_s: f64) -> Result<(), Error> {
    if v <= duration_s * (1.0 + MULTIPLE_TOL) {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            format!("must not be longer than the run (sim.duration_s = {duration_s} s), got {v} s"),
        ))
    }
}

/// A `faults` message "faults.KEY: what" as an [`Error::Invalid`] naming KEY.
fn fault_error(message: String) -> Error {
    let key = message.split(':').next().unwrap_or("faults").to_string();
    let message = message
        .split_once(": ")
        .map(|x| x.1.to_string())
        .unwrap_or(message);
    Error::Invalid { key, message }
}

fn multiple_of_step(key: &str, v: f64, step: f64) -> Result<(), Error> {
    if is_multiple(v, step) {
        Ok(())
    } else {
        Err(Error::invalid(
            key,
            format!("must be an integer multiple of sim.integrator_step_s = {step}, got {v}"),
        ))
    }
}

fn validate_pwm(p: &PwmSettings, act: &ActuatorSettings, cp: f64) -> Result<(), Error> {
    // 1 Hz .. 100 kHz: below, a PWM period is longer than most control periods; above, the
    // sub-steps at its edges would cost ~ 2e6 RK4 steps per simulated second.
    let f = within("actuator.pwm.frequency_hz", p.frequency_hz, 1.0, 1e5)?;
    if !is_multiple(cp, 1.0 / f) {
        return Err(Error::invalid(
            "actuator.pwm.frequency_hz",
            format!("its period must divide sim.control_period_s = {cp} into whole PWM periods, got {f} Hz"),
        ));
    }
    if !(2..=65_536).contains(&p.duty_steps) {
        return Err(Error::invalid(
            "actuator.pwm.duty_steps",
            format!("must be in 2..=65536, got {}", p.duty_steps),
        ));
    }
    within("actuator.pwm.supply_v", p.supply_v, 1e-3, 1e3)?;
    within(
        "actuator.pwm.coil_resistance_ohm",
        p.coil_resistance_ohm,
        1e-3,
        1e6,
    )?;
    within(
        "actuator.pwm.coil_inductance_h",
        p.coil_inductance_h,
        1e-9,
        1e3,
    )?;
    within(
        "actuator.pwm.dipole_per_amp_am2_per_a",
        p.dipole_per_amp_am2_per_a,
        1e-6,
        1e6,
    )?;
    if act.time_constant_s != 0.0 {
        return Err(Error::invalid(
            "actuator.time_constant_s",
            "must be 0 with [actuator.pwm] (the coil's L/R sets the current's rise)",
        ));
    }
    Ok(())
}

fn validate_errors(table: &str, e: &SensorErrors) -> Result<(), Error> {
    // Bounds: a 0.1 rad (5.7 deg) misalignment or a 10 % scale error is a broken sensor, not
    // a calibration residual.
    within(
        &format!("{table}.misalignment_sigma_rad"),
        e.misalignment_sigma_rad,
        0.0,
        0.1,
    )?;
    within(
        &format!("{table}.scale_factor_sigma"),
        e.scale_factor_sigma,
        0.0,
        0.1,
    )?;
    within(
        &format!("{table}.cross_axis_sigma"),
        e.cross_axis_sigma,
        0.0,
        0.1,
    )?;
    Ok(())
}

/// Largest |omega0| a scenario may start with, rad/s: the flight software's screening limit
/// (`flight_core::MeasurementLimits::max_rate_rad_s`); faster is not a tumble a CubeSat survives.
pub const MAX_OMEGA0_RAD_S: f64 = 20.0;

impl Scenario {
    /// Parse and validate a TOML scenario.
    pub fn from_toml_str(text: &str) -> Result<Scenario, Error> {
        let s: Scenario = toml::from_str(text)?;
        s.validate()?;
        Ok(s)
    }

    /// Read, parse and validate a TOML scenario file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Scenario, Error> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Scenario::from_toml_str(&text)
    }

    /// The scenario as TOML text (round-trips through [`Scenario::from_toml_str`]).
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("scenario serialises")
    }

    /// Epoch as Unix seconds (UTC, leap seconds ignored).
    pub fn epoch_unix_s(&self) -> Result<f64, Error> {
        parse_utc(&self.orbit.epoch).map_err(|m| Error::invalid("orbit.epoch", m))
    }

    /// The SGP4 orbit of `orbit.tle`, when one is given: parsed, within `tle_max_age_days` of
    /// the epoch, and propagated without error over the whole run.
    pub fn tle_orbit(&self) -> Result<Option<TleOrbit>, Error> {
        let o = &self.orbit;
        let Some(lines) = &o.tle else {
            return Ok(None);
        };
        let [l1, l2] = lines.as_slice() else {
            return Err(Error::invalid(
                "orbit.tle",
                format!(
                    "must be the two lines of the element set, got {} strings",
                    lines.len()
                ),
            ));
        };
        let t0 = self.epoch_unix_s()?;
        let orbit = TleOrbit::new(l1, l2, t0, self.sim.duration_s)
            .map_err(|m| Error::invalid("orbit.tle", m))?;
        let age_days = (t0 - orbit.tle_epoch_unix_s()) / 86_400.0;
        let span_days = age_days
            .abs()
            .max((age_days + self.sim.duration_s / 86_400.0).abs());
        if span_days.is_nan() || span_days > o.tle_max_age_days {
            return Err(Error::invalid(
                "orbit.epoch",
                format!(
                    "the run ({} + {} s) lies up to {span_days:.1} days from the TLE's epoch ({}), more than orbit.tle_max_age_days = {}: set orbit.epoch near the TLE's epoch or raise the limit",
                    o.epoch,
                    self.sim.duration_s,
                    format_utc(orbit.tle_epoch_unix_s()),
                    o.tle_max_age_days
                ),
            ));
        }
        Ok(Some(orbit))
    }

    /// Check every value; the first problem is returned, naming its key.
    // Long: a flat list of independent checks, one per key, in the order of the file's tables;
    // splitting it would scatter the keys' bounds.
    pub fn validate(&self) -> Result<(), Error> {
        let sc = &self.spacecraft;
        let j = sc.inertia_kg_m2;
        all("spacecraft.inertia_kg_m2", &j, positive)?;
        if j[0] + j[1] < j[2] || j[1] + j[2] < j[0] || j[0] + j[2] < j[1] {
            return Err(Error::invalid(
                "spacecraft.inertia_kg_m2",
                format!("violates the triangle inequality of a rigid body, got {j:?}"),
            ));
        }

        let ini = &self.initial;
        all("initial.omega0_rad_s", &ini.omega0_rad_s, finite)?;
        let wn = ini.omega0_rad_s.iter().map(|x| x * x).sum::<f64>().sqrt();
        if wn > MAX_OMEGA0_RAD_S {
            return Err(Error::invalid(
                "initial.omega0_rad_s",
                format!("|omega0| must be <= {MAX_OMEGA0_RAD_S} rad/s (the flight software's gyro screening limit), got {wn} rad/s"),
            ));
        }
        all("initial.q0_wxyz", &ini.q0_wxyz, finite)?;
        let qn = ini.q0_wxyz.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (qn - 1.0).abs() > 1e-6 {
            return Err(Error::invalid(
                "initial.q0_wxyz",
                format!("must be a unit quaternion (|q| - 1 within 1e-6), got |q| = {qn}"),
            ));
        }

        let o = &self.orbit;
        let a = positive("orbit.semi_major_axis_km", o.semi_major_axis_km)?;
        let e = non_negative("orbit.eccentricity", o.eccentricity)?;
        if e >= 1.0 {
            return Err(Error::invalid(
                "orbit.eccentricity",
                format!("must be < 1 (elliptic orbit), got {e}"),
            ));
        }
        finite("orbit.inclination_deg", o.inclination_deg)?;
        finite("orbit.raan_deg", o.raan_deg)?;
        finite("orbit.arg_perigee_deg", o.arg_perigee_deg)?;
        finite("orbit.mean_anomaly_deg", o.mean_anomaly_deg)?;
        positive("orbit.mu_km3_s2", o.mu_km3_s2)?;
        non_negative("orbit.j2", o.j2)?;
        let re = positive("orbit.j2_radius_km", o.j2_radius_km)?;
        if a * (1.0 - e) <= re {
            return Err(Error::invalid(
                "orbit.semi_major_axis_km",
                format!(
                    "perigee radius {} km is inside the Earth ({re} km)",
                    a * (1.0 - e)
                ),
            ));
        }

        non_negative("orbit.tle_max_age_days", o.tle_max_age_days)?;
        self.tle_orbit()?;

        if let Err(message) = self.faults.validate() {
            return Err(fault_error(message));
        }

        let sim = &self.sim;
        let dur = positive("sim.duration_s", sim.duration_s)?;
        // Bounded so that no value makes a run hang (a 1e-12 s step is 1e11 steps per period)
        // or a step meaningless.
        let cp = within("sim.control_period_s", sim.control_period_s, 1e-3, 60.0)?;
        let h = within("sim.integrator_step_s", sim.integrator_step_s, 1e-5, 60.0)?;
        if !is_multiple(cp, h) {
            return Err(Error::invalid(
                "sim.integrator_step_s",
                format!("must divide sim.control_period_s = {cp} into whole steps, got {h}"),
            ));
        }
        if dur < cp * (1.0 - MULTIPLE_TOL) {
            // The step loop would run no step at all and still report a complete run.
            return Err(Error::invalid(
                "sim.duration_s",
                format!("must be at least one control period (sim.control_period_s = {cp} s), got {dur} s"),
            ));
        }

        if let Err(message) = self.faults.validate_within(dur) {
            return Err(fault_error(message));
        }

        let t0 = self.epoch_unix_s()?;
        let (lo, hi) = Igrf::igrf14().validity_unix_s();
        if t0 < lo || t0 + dur > hi {
            return Err(Error::invalid(
                "orbit.epoch",
                format!(
                    "run {} + {dur} s must lie within the IGRF-14 validity \
                     1900-01-01T00:00:00Z..2030-01-01T00:00:00Z",
                    o.epoch
                ),
            ));
        }

        within(
            "field.eval_interval_s",
            self.field.eval_interval_s,
            1e-5,
            3600.0,
        )?;

        let act = &self.actuator;
        positive("actuator.m_max_am2", act.m_max_am2)?;
        non_negative("actuator.time_constant_s", act.time_constant_s)?;
        non_negative("actuator.command_timeout_s", act.command_timeout_s)?;
        if let Some(p) = &act.pwm {
            validate_pwm(p, act, cp)?;
        }

        let g = &self.gyro;
        positive("gyro.sample_period_s", g.sample_period_s)?;
        multiple_of_step("gyro.sample_period_s", g.sample_period_s, h)?;
        at_most_the_run("gyro.sample_period_s", g.sample_period_s, dur)?;
        non_negative("gyro.noise_sigma_rad_s", g.noise_sigma_rad_s)?;
        all("gyro.bias_rad_s", &g.bias_rad_s, finite)?;
        non_negative(
            "gyro.bias_walk_rad_s_per_sqrt_s",
            g.bias_walk_rad_s_per_sqrt_s,
        )?;
        positive("gyro.range_rad_s", g.range_rad_s)?;
        if let Some(e) = &g.errors {
            validate_errors("gyro.errors", e)?;
        }

        let m = &self.magnetometer;
        positive("magnetometer.sample_period_s", m.sample_period_s)?;
        multiple_of_step("magnetometer.sample_period_s", m.sample_period_s, h)?;
        at_most_the_run("magnetometer.sample_period_s", m.sample_period_s, dur)?;
        non_negative("magnetometer.noise_sigma_t", m.noise_sigma_t)?;
        all("magnetometer.bias_t", &m.bias_t, finite)?;
        finite(
            "magnetometer.torquer_coupling_t_per_am2",
            m.torquer_coupling_t_per_am2,
        )?;
        positive("magnetometer.range_t", m.range_t)?;
        if let Some(c) = &m.coil_coupling {
            all("magnetometer.coil_coupling.t_per_a", &c.t_per_a, finite)?;
            // 1e-3 T/A is already a field of 100 uT at 0.1 A, twice the Earth's.
            for &k in &c.t_per_a {
                within("magnetometer.coil_coupling.t_per_a", k, -1e-3, 1e-3)?;
            }
            if act.pwm.is_none() {
                return Err(Error::invalid(
                    "magnetometer.coil_coupling",
                    "needs [actuator.pwm], which models the coil current",
                ));
            }
            if m.mode == SensorMode::Realistic && m.torquer_coupling_t_per_am2 != 0.0 {
                return Err(Error::invalid(
                    "magnetometer.torquer_coupling_t_per_am2",
                    "must be 0 with [magnetometer.coil_coupling] (the coil's field would be counted twice)",
                ));
            }
        }
        if let Some(e) = &m.errors {
            validate_errors("magnetometer.errors", e)?;
        }

        all(
            "disturbances.residual_dipole_am2",
            &self.disturbances.residual_dipole_am2,
            finite,
        )?;

        if self.log.truth_log != DEFAULT_TRUTH_LOG {
            return Err(Error::invalid(
                "log.truth_log",
                format!("the truth log is always {DEFAULT_TRUTH_LOG:?} in the run's output folder (the tools that read a run find it by that name), got {:?}: leave the key out", self.log.truth_log),
            ));
        }
        positive("log.interval_s", self.log.interval_s)?;
        at_most_the_run("log.interval_s", self.log.interval_s, dur)?;
        Ok(())
    }
}
