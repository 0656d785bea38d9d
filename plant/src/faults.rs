//! `[faults]`: what the bench breaks on purpose. Bus faults (applied by the harness to each
//! node's transmit path, see `bus::faults`), sensor faults (stuck, dead, spikes, bias step) and
//! actuator faults (stuck dipole, reduced m_max, inverted polarity). All off by default.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// `[faults]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSettings {
    /// `[faults.bus]`: on every node's transmit path.
    pub bus: BusFaults,
    /// `[faults.gyro]`, values in rad/s.
    pub gyro: SensorFaults,
    /// `[faults.magnetometer]`, values in tesla.
    pub magnetometer: SensorFaults,
    /// `[faults.actuator]`.
    pub actuator: ActuatorFaults,
}

/// `[faults.bus]`: probabilities per frame sent (one fault per frame at most).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct BusFaults {
    /// Drop a frame.
    pub drop: f64,
    /// Per-id drop probability, keys like "0x030", overriding `drop`.
    pub drop_ids: BTreeMap<String, f64>,
    /// Send a frame twice.
    pub duplicate: f64,
    /// Flip one bit.
    pub corrupt: f64,
    /// Cut the DLC to 4.
    pub truncate: f64,
    /// Hold a frame back behind `delay_frames` later ones.
    pub delay: f64,
    /// Frames that overtake a delayed one.
    pub delay_frames: usize,
    /// An outage starts every this many frames (0 = none).
    pub burst_every_frames: u64,
    /// Frames lost per outage.
    pub burst_len_frames: u64,
    /// Seed of the fault generators (the plant uses it, the flight node seed + 1).
    pub seed: u64,
}

impl BusFaults {
    /// The ids of `drop_ids`, parsed; an error names the bad key.
    pub fn drop_ids_parsed(&self) -> Result<Vec<(u16, f64)>, String> {
        self.drop_ids
            .iter()
            .map(|(k, v)| {
                let t = k.trim_start_matches("0x").trim_start_matches("0X");
                u16::from_str_radix(t, 16)
                    .ok()
                    .filter(|i| *i <= 0x7FF)
                    .map(|i| (i, *v))
                    .ok_or_else(|| {
                        format!("faults.bus.drop_ids: {k:?} is not an 11-bit hex id like \"0x030\"")
                    })
            })
            .collect()
    }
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
        for (id, p) in b.drop_ids_parsed()? {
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

    /// The bus fault spec for a node (`salt` separates the plant's and the flight's streams).
    pub fn bus_spec(&self, salt: u64) -> Result<bus::faults::FaultSpec, String> {
        let b = &self.bus;
        let spec = bus::faults::FaultSpec {
            drop: b.drop,
            drop_ids: b.drop_ids_parsed()?,
            duplicate: b.duplicate,
            corrupt: b.corrupt,
            truncate: b.truncate,
            delay: b.delay,
            delay_frames: b.delay_frames,
            burst_every_frames: b.burst_every_frames,
            burst_len_frames: b.burst_len_frames,
            seed: b.seed.wrapping_add(salt),
        };
        spec.validate()?;
        Ok(spec)
    }
}
