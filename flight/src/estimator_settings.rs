//! `[flight.estimator]`: the on-board attitude and gyro-bias estimator's settings (the MEKF
//! of `flight_core::estimator`), read and checked the way `config.rs` reads the rest.
//! Off by default: the ideal-sensor cases need no estimator and keep their logs bit for bit.

use crate::config::ConfigError;
use flight_core::estimator::orbit::OrbitElements;
use flight_core::estimator::{time::parse_utc, AnyEstimator, Estimator, EstimatorSettings};
use serde::{Deserialize, Serialize};

/// `[flight.estimator]` as written.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorToml {
    /// Run the estimator and give the controllers the bias-corrected rates (default false).
    pub enabled: bool,
    /// Degree of the on-board IGRF, 1..=13 (default 8: below the plant's 13, for the MCU).
    pub field_degree: usize,
    /// `"f32"` (default: the Cortex-M4F's FPU) or `"f64"`.
    pub precision: String,
    /// UTC of the flight software's time 0 (the Sync's time 0), `YYYY-MM-DDTHH:MM:SSZ`.
    pub start_epoch: String,
    /// Gyro white noise, one sigma per sample, rad/s (the gyro model's figure).
    pub gyro_noise_rad_s: f64,
    /// Gyro sample period, s.
    pub gyro_period_s: f64,
    /// Gyro bias random walk, rad/s/sqrt(s).
    pub gyro_bias_walk_rad_s_per_sqrt_s: f64,
    /// Magnetometer white noise per component, T.
    pub mag_noise_t: f64,
    /// Field-direction error beyond the noise (model, misalignment, scale), T.
    pub field_error_t: f64,
    /// Initial bias uncertainty per axis, one sigma, deg/s.
    pub initial_bias_sigma_deg_s: f64,
    /// Longest gap between steps before the filter restarts, s.
    pub max_gap_s: f64,
    /// `[flight.estimator.orbit]`: the uploaded elements.
    pub orbit: OrbitToml,
}

/// `[flight.estimator.orbit]`: Keplerian elements with their own epoch.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OrbitToml {
    /// Epoch of the elements (UTC).
    pub epoch: String,
    /// Semi-major axis, km.
    pub semi_major_axis_km: f64,
    /// Eccentricity.
    pub eccentricity: f64,
    /// Inclination, deg.
    pub inclination_deg: f64,
    /// RAAN, deg.
    pub raan_deg: f64,
    /// Argument of perigee, deg.
    pub arg_perigee_deg: f64,
    /// Mean anomaly at the epoch, deg.
    pub mean_anomaly_deg: f64,
    /// J2 secular drift of RAAN, perigee and mean anomaly.
    pub j2_secular: bool,
}

const PAPER_EPOCH: &str = "2025-01-01T00:00:00Z";

impl Default for OrbitToml {
    /// The paper's orbit at the plant's default epoch.
    fn default() -> Self {
        let e = OrbitElements::default();
        Self {
            epoch: PAPER_EPOCH.into(),
            semi_major_axis_km: e.a_km,
            eccentricity: e.e,
            inclination_deg: 96.7,
            raan_deg: 100.9,
            arg_perigee_deg: 119.7,
            mean_anomaly_deg: 240.49,
            j2_secular: e.j2_secular,
        }
    }
}

impl Default for EstimatorToml {
    fn default() -> Self {
        let s = EstimatorSettings::default();
        Self {
            enabled: false,
            field_degree: s.field_degree,
            precision: "f32".into(),
            start_epoch: PAPER_EPOCH.into(),
            gyro_noise_rad_s: s.gyro_noise_rad_s,
            gyro_period_s: s.gyro_period_s,
            gyro_bias_walk_rad_s_per_sqrt_s: s.gyro_bias_walk_rad_s_per_sqrt_s,
            mag_noise_t: s.mag_noise_t,
            field_error_t: s.field_error_t,
            initial_bias_sigma_deg_s: s.initial_bias_sigma_rad_s.to_degrees(),
            max_gap_s: s.max_gap_s,
            orbit: OrbitToml::default(),
        }
    }
}

/// The estimator in force (`FlightConfig::estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimatorConfig {
    /// Its settings.
    pub settings: EstimatorSettings,
    /// f64 (else f32).
    pub f64: bool,
}

impl EstimatorConfig {
    /// The estimator these settings describe (the table was checked: it builds).
    pub fn build(&self) -> AnyEstimator {
        // from_toml built it once already (the degree and epoch fit the table); a config
        // made by hand that does not gets the defaults, which always build. Built once: each
        // build parses the IGRF table.
        fn one<R: flight_core::Real>(s: EstimatorSettings) -> Estimator<R> {
            Estimator::new(s).unwrap_or_else(|_| {
                Estimator::new(EstimatorSettings::default()).expect("the defaults build")
            })
        }
        if self.f64 {
            AnyEstimator::F64(one(self.settings))
        } else {
            AnyEstimator::F32(one(self.settings))
        }
    }
}

fn bad(key: &'static str, why: String) -> ConfigError {
    ConfigError::Value { key, why }
}

/// `x` finite and in `lo..=hi`, else an error naming `key`.
fn within(key: &'static str, x: f64, lo: f64, hi: f64, why: &str) -> Result<f64, ConfigError> {
    if x.is_finite() && (lo..=hi).contains(&x) {
        Ok(x)
    } else {
        Err(bad(
            key,
            format!("must be in {lo:?}..={hi:?} ({why}), got {x:?}"),
        ))
    }
}

fn epoch(key: &'static str, text: &str) -> Result<f64, ConfigError> {
    parse_utc(text).ok_or_else(|| {
        bad(
            key,
            format!("expected YYYY-MM-DDTHH:MM:SS[.fff]Z, got {text:?}"),
        )
    })
}

impl EstimatorToml {
    /// The settings in force (`None` when disabled), every value checked, naming the key.
    pub fn config(&self) -> Result<Option<EstimatorConfig>, ConfigError> {
        let s = self.settings()?;
        let f64 = match self.precision.as_str() {
            "f32" => false,
            "f64" => true,
            other => {
                return Err(bad(
                    "flight.estimator.precision",
                    format!("must be \"f32\" or \"f64\", got {other:?}"),
                ))
            }
        };
        Ok(self.enabled.then_some(EstimatorConfig { settings: s, f64 }))
    }

    // Long: one checked line per key, in the table's order.
    fn settings(&self) -> Result<EstimatorSettings, ConfigError> {
        if !(1..=13).contains(&self.field_degree) {
            return Err(bad(
                "flight.estimator.field_degree",
                format!(
                    "must be in 1..=13 (IGRF-14's degrees), got {}",
                    self.field_degree
                ),
            ));
        }
        let o = &self.orbit;
        let deg =
            |key, x| within(key, x, -360.0, 360.0, "an angle in degrees").map(f64::to_radians);
        let elements = OrbitElements {
            epoch_unix_s: epoch("flight.estimator.orbit.epoch", &o.epoch)?,
            a_km: within(
                "flight.estimator.orbit.semi_major_axis_km",
                o.semi_major_axis_km,
                6478.0,
                50_000.0,
                "100 km above the Earth to beyond geostationary",
            )?,
            e: within(
                "flight.estimator.orbit.eccentricity",
                o.eccentricity,
                0.0,
                0.9,
                "an elliptic orbit",
            )?,
            i_rad: within(
                "flight.estimator.orbit.inclination_deg",
                o.inclination_deg,
                0.0,
                180.0,
                "inclination",
            )?
            .to_radians(),
            raan_rad: deg("flight.estimator.orbit.raan_deg", o.raan_deg)?,
            argp_rad: deg("flight.estimator.orbit.arg_perigee_deg", o.arg_perigee_deg)?,
            m0_rad: deg(
                "flight.estimator.orbit.mean_anomaly_deg",
                o.mean_anomaly_deg,
            )?,
            j2_secular: o.j2_secular,
            ..OrbitElements::default()
        };
        let noise = |key, x| within(key, x, 0.0, 1.0, "a sensor figure, >= 0");
        let s = EstimatorSettings {
            field_degree: self.field_degree,
            elements,
            start_unix_s: epoch("flight.estimator.start_epoch", &self.start_epoch)?,
            gyro_noise_rad_s: noise("flight.estimator.gyro_noise_rad_s", self.gyro_noise_rad_s)?,
            gyro_period_s: within(
                "flight.estimator.gyro_period_s",
                self.gyro_period_s,
                1e-4,
                10.0,
                "a gyro's sample period",
            )?,
            gyro_bias_walk_rad_s_per_sqrt_s: noise(
                "flight.estimator.gyro_bias_walk_rad_s_per_sqrt_s",
                self.gyro_bias_walk_rad_s_per_sqrt_s,
            )?,
            mag_noise_t: noise("flight.estimator.mag_noise_t", self.mag_noise_t)?,
            field_error_t: within(
                "flight.estimator.field_error_t",
                self.field_error_t,
                1e-9,
                1e-5,
                "1 nT to a quarter of the field: some error must be allowed, or the filter trusts the model absolutely",
            )?,
            initial_bias_sigma_rad_s: within(
                "flight.estimator.initial_bias_sigma_deg_s",
                self.initial_bias_sigma_deg_s,
                1e-4,
                10.0,
                "deg/s",
            )?
            .to_radians(),
            max_gap_s: within("flight.estimator.max_gap_s", self.max_gap_s, 0.01, 60.0, "s")?,
        };
        // The table must cover the start epoch at this degree.
        Estimator::<f64>::new(s).map_err(|e| {
            bad(
                "flight.estimator.start_epoch",
                format!("the on-board IGRF-14 cannot be evaluated there: {e:?}"),
            )
        })?;
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_by_default_on_when_asked_bad_values_named() {
        assert_eq!(EstimatorToml::default().config().unwrap(), None);
        let t: EstimatorToml = toml::from_str("enabled = true\nfield_degree = 6").unwrap();
        let c = t.config().unwrap().unwrap();
        assert_eq!((c.settings.field_degree, c.f64), (6, false));
        assert_eq!(c.settings.elements, OrbitElements::default());
        for (text, key) in [
            ("field_degree = 14", "flight.estimator.field_degree"),
            ("precision = \"f16\"", "flight.estimator.precision"),
            (
                "start_epoch = \"2025-01-01\"",
                "flight.estimator.start_epoch",
            ),
            (
                "start_epoch = \"2040-01-01T00:00:00Z\"",
                "flight.estimator.start_epoch",
            ),
            ("mag_noise_t = nan", "flight.estimator.mag_noise_t"),
            (
                "[orbit]\neccentricity = 1.0",
                "flight.estimator.orbit.eccentricity",
            ),
            (
                "[orbit]\nsemi_major_axis_km = 100.0",
                "flight.estimator.orbit.semi_major_axis_km",
            ),
        ] {
            let t: EstimatorToml = toml::from_str(text).unwrap();
            match t.config() {
                Err(ConfigError::Value { key: k, .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
        assert!(toml::from_str::<EstimatorToml>("enable = true").is_err());
    }
}
