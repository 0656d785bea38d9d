//! `[faults]`: what the bench breaks on purpose. Bus faults (applied by the harness to each
//! node's transmit path, see `bus::faults`), sensor faults (stuck, dead, spikes, bias step) and
//! actuator faults (stuck dipole, reduced m_max, inverted polarity). All off by default.

use bus::faults::FaultSpec;
use serde::{Deserialize, Serialize};

/// `[faults]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSettings {
    /// `[faults.bus]`: on every node's transmit path, probabilities per frame sent (one fault
    /// per frame at most). The bus's own type: its keys are its fields, `drop_ids` a table of
    /// hex ids (`{ "0x030" = 0.1 }`); `seed` seeds the plant's generator, the flight node's
    /// gets seed + 1.
    pub bus: FaultSpec,
    /// `[faults.gyro]`, values in rad/s.
    pub gyro: SensorFaults,
    /// `[faults.magnetometer]`, values in tesla.
    pub magnetometer: SensorFaults,
    /// `[faults.actuator]`.
    pub actuator: ActuatorFaults,
}

/// Faults of one sensor. Windows are `[from_s, until_s]` of simulated time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorFaults {
    /// Output frozen at its value at the window's start.
    pub stuck_s: Option<[f64; 2]>,
    /// No output at all (no frame on the bus).
    pub dead_s: Option<[f64; 2]>,
    /// A spike every this many seconds (0 = none).
    pub spike_every_s: f64,
    /// Spike added to one sample, per axis (rad/s or T).
    pub spike: [f64; 3],
    /// Time of a bias step, s (none when absent).
    pub bias_step_at_s: Option<f64>,
    /// Bias added from then on, per axis (rad/s or T).
    pub bias_step: [f64; 3],
}

/// `[faults.actuator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorFaults {
    /// Dipole stuck at `stuck_am2` during this window.
    pub stuck_s: Option<[f64; 2]>,
    /// The stuck value, A m^2.
    pub stuck_am2: f64,
    /// Usable fraction of m_max (1 = healthy).
    pub m_max_factor: f64,
    /// The coil is wired backwards.
    pub polarity_inverted: bool,
}

impl Default for ActuatorFaults {
    fn default() -> Self {
        Self {
            stuck_s: None,
            stuck_am2: 0.0,
            m_max_factor: 1.0,
            polarity_inverted: false,
        }
    }
}

fn within(w: Option<[f64; 2]>, t: f64) -> bool {
    w.is_some_and(|[a, b]| t >= a && t < b)
}

impl SensorFaults {
    /// Whether the sensor is dead at `t`.
    pub fn dead(&self, t: f64) -> bool {
        within(self.dead_s, t)
    }

    /// Whether the sensor is stuck at `t`.
    pub fn stuck(&self, t: f64) -> bool {
        within(self.stuck_s, t)
    }

    /// What is added to the sample taken at `t` with control period `dt` (spikes, bias step).
    pub fn offset(&self, t: f64, dt: f64) -> [f64; 3] {
        let mut o = [0.0; 3];
        if self.bias_step_at_s.is_some_and(|at| t >= at) {
            for (x, b) in o.iter_mut().zip(self.bias_step) {
                *x += b;
            }
        }
        if self.spike_every_s > 0.0 && t > 0.0 {
            // One sample per period: the first one at or after each multiple of spike_every_s.
            let k = (t / self.spike_every_s).floor();
            if t - k * self.spike_every_s < dt - 1e-9 {
                for (x, s) in o.iter_mut().zip(self.spike) {
                    *x += s;
                }
            }
        }
        o
    }

    fn validate(&self, key: &str) -> Result<(), String> {
        for (name, w) in [("stuck_s", self.stuck_s), ("dead_s", self.dead_s)] {
            if let Some([a, b]) = w {
                if !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a) {
                    return Err(format!("faults.{key}.{name}: must be [from, until] with 0 <= from < until, got [{a}, {b}]"));
                }
            }
        }
        if !(self.spike_every_s.is_finite() && self.spike_every_s >= 0.0) {
            return Err(format!(
                "faults.{key}.spike_every_s: must be >= 0, got {}",
                self.spike_every_s
            ));
        }
        if self
            .spike
            .iter()
            .chain(self.bias_step.iter())
            .any(|x| !x.is_finite())
        {
            return Err(format!("faults.{key}: spike and bias_step must be finite"));
        }
        Ok(())
    }
}

/// "starts at 400 s, at or after the run's end (sim.duration_s = 300 s): ..." if the
/// window `w` of `key` opens only when the run is over.
fn window_within(key: &str, w: Option<[f64; 2]>, duration_s: f64) -> Result<(), String> {
    match w {
        Some([from, _]) if from >= duration_s => Err(format!(
            "{key}: starts at {from} s, at or after the run's end (sim.duration_s = {duration_s} s): the fault would never happen"
        )),
        _ => Ok(()),
    }
}

impl SensorFaults {
    /// Refuses a fault that the run of `duration_s` would never reach (a window or bias step
    /// at or after its end, a spike period not shorter than the run): a fault scenario that
    /// silently tests nothing.
    fn validate_within(&self, key: &str, duration_s: f64) -> Result<(), String> {
        window_within(&format!("faults.{key}.stuck_s"), self.stuck_s, duration_s)?;
        window_within(&format!("faults.{key}.dead_s"), self.dead_s, duration_s)?;
        if let Some(at) = self.bias_step_at_s.filter(|&at| at >= duration_s) {
            return Err(format!("faults.{key}.bias_step_at_s: {at} s is at or after the run's end (sim.duration_s = {duration_s} s): the fault would never happen"));
        }
        if self.spike_every_s > 0.0 && self.spike_every_s >= duration_s {
            return Err(format!("faults.{key}.spike_every_s: the first spike comes at {} s, at or after the run's end (sim.duration_s = {duration_s} s): it would never happen", self.spike_every_s));
        }
        Ok(())
    }
}

impl ActuatorFaults {
    /// The dipole the coil really produces for a command `m` at `t`, given `m_max`.
    pub fn apply(&self, t: f64, m: f64, m_max: f64) -> f64 {
        if within(self.stuck_s, t) {
            return self.stuck_am2;
        }
        let lim = m_max * self.m_max_factor;
        let m = m.clamp(-lim, lim);
        if self.polarity_inverted {
            -m
        } else {
            m
        }
    }
}

impl FaultSettings {
    /// No fault at all (the default).
    pub fn is_none(&self) -> bool {
        *self == Self::default()
    }

    /// Checks every value; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        let b = &self.bus;
        for (k, v) in [
            ("drop", b.drop),
            ("duplicate", b.duplicate),
            ("corrupt", b.corrupt),
            ("truncate", b.truncate),
            ("delay", b.delay),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!(
                    "faults.bus.{k}: probability must be in 0..=1, got {v}"
                ));
            }
        }
        for &(id, p) in &b.drop_ids {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!(
                    "faults.bus.drop_ids: probability of 0x{id:03X} must be in 0..=1, got {p}"
                ));
            }
        }
        if b.burst_len_frames > b.burst_every_frames {
            return Err(format!(
                "faults.bus.burst_len_frames: {} exceeds burst_every_frames {}",
                b.burst_len_frames, b.burst_every_frames
            ));
        }
        self.gyro.validate("gyro")?;
        self.magnetometer.validate("magnetometer")?;
        let a = &self.actuator;
        if !(a.m_max_factor.is_finite() && (0.0..=1.0).contains(&a.m_max_factor)) {
            return Err(format!(
                "faults.actuator.m_max_factor: must be in 0..=1, got {}",
                a.m_max_factor
            ));
        }
        if !a.stuck_am2.is_finite() {
            return Err("faults.actuator.stuck_am2: must be finite".into());
        }
        if let Some([x, y]) = a.stuck_s {
            if !(x.is_finite() && y.is_finite() && x >= 0.0 && y > x) {
                return Err(format!("faults.actuator.stuck_s: must be [from, until] with 0 <= from < until, got [{x}, {y}]"));
            }
        }
        Ok(())
    }

    /// Checks that every sensor and actuator fault set happens within a run of `duration_s`;
    /// the message names the key.
    pub fn validate_within(&self, duration_s: f64) -> Result<(), String> {
        self.gyro.validate_within("gyro", duration_s)?;
        self.magnetometer
            .validate_within("magnetometer", duration_s)?;
        window_within("faults.actuator.stuck_s", self.actuator.stuck_s, duration_s)
    }

    /// The bus fault spec for a node (`salt` separates the plant's and the flight's streams).
    pub fn bus_spec(&self, salt: u64) -> Result<FaultSpec, String> {
        let spec = FaultSpec {
            seed: self.bus.seed.wrapping_add(salt),
            ..self.bus.clone()
        };
        spec.validate()?;
        Ok(spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<FaultSettings, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    #[test]
    fn bus_table_reads_into_the_bus_spec() {
        let f =
            parse("[bus]\ndrop = 0.05\ndrop_ids = { \"0x030\" = 0.1, \"31\" = 0.2 }\nseed = 4\n")
                .unwrap();
        assert_eq!(
            f.bus,
            FaultSpec {
                drop: 0.05,
                drop_ids: vec![(0x030, 0.1), (0x031, 0.2)],
                seed: 4,
                ..Default::default()
            }
        );
        f.validate().unwrap();
        assert_eq!(f.bus_spec(1).unwrap().seed, 5);
        // Written back with canonical keys, and read again the same.
        let text = toml::to_string(&f).unwrap();
        assert!(text.contains("\n0x030 = 0.1\n"), "{text}");
        assert_eq!(parse(&text).unwrap(), f);
    }

    #[test]
    fn bad_bus_keys_are_named() {
        let e = parse("[bus]\ndrop_ids = { \"0xZZ\" = 0.1 }\n").unwrap_err();
        assert!(
            e.contains("drop_ids: \"0xZZ\" is not an 11-bit hex id like \"0x030\""),
            "{e}"
        );
        let e = parse("[bus]\ndrop_ids = { \"0x800\" = 0.1 }\n").unwrap_err();
        assert!(e.contains("\"0x800\" is not an 11-bit hex id"), "{e}");
        let e = parse("[bus]\ndorp = 0.1\n").unwrap_err();
        assert!(e.contains("dorp"), "{e}");
        let f = parse("[bus]\ndrop_ids = { \"0x030\" = 1.5 }\n").unwrap();
        assert_eq!(
            f.validate().unwrap_err(),
            "faults.bus.drop_ids: probability of 0x030 must be in 0..=1, got 1.5"
        );
    }
}
