//! Dispersions as data: the `[ensemble]` table of a scenario file says which scenario values
//! vary from member to member and how, beyond the initial-rate perturbation of `--sigma-rad-s`.
//!
//! ```toml
//! [ensemble]
//! vary_seed = true                 # sensor noise seed = sim.seed + member index
//! vary_fault_seed = true           # bus fault seed = faults.bus.seed + member index
//! attitude = { uniform = true }    # or { sigma_deg = 10.0 }: a random rotation of q0
//! [ensemble.dispersions]
//! "orbit.mean_anomaly_deg" = { uniform = [0, 360] }
//! "gyro.noise_sigma_rad_s" = { normal = { sigma = 5e-5 } }        # mean: the nominal value
//! "initial.omega0_rad_s[2]" = { normal = { mean = 0.1, sigma = 0.01 } }
//! ```
//!
//! A key is the dotted path of a real-valued scenario setting (`[k]` picks an array element);
//! unknown keys, integer or text settings, empty ranges and negative sigmas are errors that
//! name the key. Every draw comes from a fixed generator keyed by the base seed, the key and
//! the member index, so member K gets the same values whichever shard runs it.

use plant::scenario::Scenario;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A distribution of one scenario value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub enum Distribution {
    /// Uniform on `[lo, hi]` (lo < hi).
    Uniform([f64; 2]),
    /// Gaussian; `mean` defaults to the scenario's nominal value.
    Normal(Normal),
}

/// A Gaussian's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Normal {
    /// Mean (default: the nominal value of the key).
    #[serde(default)]
    pub mean: Option<f64>,
    /// Standard deviation (>= 0).
    pub sigma: f64,
}

/// How the initial attitude varies.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AttitudeDispersion {
    /// A uniformly random attitude (Shoemake's method), ignoring the nominal q0.
    #[serde(default)]
    pub uniform: bool,
    /// A random rotation of the nominal q0: rotation vector with this sigma per axis, deg.
    #[serde(default)]
    pub sigma_deg: Option<f64>,
}

/// The `[ensemble]` table.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dispersions {
    /// Scenario keys and their distributions.
    #[serde(default)]
    pub dispersions: BTreeMap<String, Distribution>,
    /// The initial attitude.
    #[serde(default)]
    pub attitude: Option<AttitudeDispersion>,
    /// Sensor noise seed = sim.seed + member index (as `--vary-seed`).
    #[serde(default)]
    pub vary_seed: bool,
    /// Bus fault seed = faults.bus.seed + member index.
    #[serde(default)]
    pub vary_fault_seed: bool,
}

/// FNV-1a 64 of `s`: names a random stream after its key.
pub(crate) fn fnv64(s: &str) -> u64 {
    use std::hash::Hasher;
    let mut h = fnv::FnvHasher::default();
    h.write(s.as_bytes());
    h.finish()
}

/// SplitMix64's output function (Steele, Lea, Flood 2014): the ensembles' one mixer, for the
/// initial-rate perturbation and the dispersions.
pub(crate) fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The top 53 bits of `z` as a number in (0, 1).
pub(crate) fn unit_of(z: u64) -> f64 {
    ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
}

/// The `j`-th uniform number in (0, 1) of stream `stream` for member `index`.
fn unit(seed: u64, stream: u64, index: usize, j: u64) -> f64 {
    unit_of(splitmix(
        splitmix(seed ^ splitmix(stream)) ^ (index as u64).wrapping_mul(8) ^ j,
    ))
}

/// A standard normal number (Box-Muller) of stream `stream` for member `index`.
fn normal(seed: u64, stream: u64, index: usize, j: u64) -> f64 {
    let (a, b) = (
        unit(seed, stream, index, 2 * j),
        unit(seed, stream, index, 2 * j + 1),
    );
    (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
}

/// One step of a key path: a table key, then optionally an array element.
fn split_key(key: &str) -> Result<Vec<(String, Option<usize>)>, String> {
    let bad = || {
        format!("[ensemble.dispersions] key {key:?}: expected a dotted scenario key such as \"orbit.mean_anomaly_deg\" or \"initial.omega0_rad_s[0]\"")
    };
    let mut out = Vec::new();
    for part in key.split('.') {
        let (name, idx) = match part.split_once('[') {
            Some((n, rest)) => {
                let i = rest
                    .strip_suffix(']')
                    .and_then(|i| i.parse::<usize>().ok())
                    .ok_or_else(bad)?;
                (n, Some(i))
            }
            None => (part, None),
        };
        if name.is_empty() {
            return Err(bad());
        }
        out.push((name.to_string(), idx));
    }
    Ok(out)
}

/// The float at `key` in `root`, mutable; a clear error when it is not one.
fn float_at<'a>(root: &'a mut toml::Value, key: &str) -> Result<&'a mut f64, String> {
    let path = split_key(key)?;
    if path[0].0 == "flight" {
        return Err(format!("[ensemble.dispersions] key {key:?}: the [flight] table is not dispersed (the flight software's settings are the same in every member)"));
    }
    let mut v = root;
    let mut at = String::new();
    for (name, idx) in &path {
        let table = match v {
            toml::Value::Table(t) => t,
            _ => {
                return Err(format!(
                    "[ensemble.dispersions] key {key:?}: {at} is not a table"
                ))
            }
        };
        let keys: Vec<String> = table.keys().cloned().collect();
        v = table.get_mut(name).ok_or_else(|| {
            format!(
                "[ensemble.dispersions] unknown scenario key {key:?}: no {name:?} in [{}] (its keys: {}; an optional setting must be set in the scenario to be dispersed)",
                if at.is_empty() { "the scenario" } else { &at },
                keys.join(", ")
            )
        })?;
        at = if at.is_empty() {
            name.clone()
        } else {
            format!("{at}.{name}")
        };
        if let Some(i) = idx {
            let arr = match v {
                toml::Value::Array(a) => a,
                _ => {
                    return Err(format!(
                        "[ensemble.dispersions] key {key:?}: {at} is not an array"
                    ))
                }
            };
            let n = arr.len();
            v = arr.get_mut(*i).ok_or_else(|| {
                format!("[ensemble.dispersions] key {key:?}: {at} has {n} elements (index 0..{n})")
            })?;
            at = format!("{at}[{i}]");
        }
    }
    match v {
        toml::Value::Float(f) => Ok(f),
        toml::Value::Array(_) => Err(format!("[ensemble.dispersions] key {key:?} is an array: name one element, e.g. \"{key}[0]\"")),
        toml::Value::Integer(_) => Err(format!("[ensemble.dispersions] key {key:?} is an integer setting; only real-valued ones are dispersed (seeds: vary_seed, vary_fault_seed)")),
        other => Err(format!("[ensemble.dispersions] key {key:?} is a {}, not a real-valued setting", other.type_str())),
    }
}

/// `s` as a TOML value with every table present: a written scenario leaves out `[faults]`
/// when no fault is set, but its keys can still be dispersed.
fn scenario_value(s: &Scenario) -> Result<toml::Value, String> {
    let mut v = toml::Value::try_from(s).map_err(|e| e.to_string())?;
    if let toml::Value::Table(t) = &mut v {
        if !t.contains_key("faults") {
            t.insert(
                "faults".into(),
                toml::Value::try_from(&s.faults).map_err(|e| e.to_string())?,
            );
        }
    }
    Ok(v)
}

/// Hamilton product, scalar first.
fn qmul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// Stream name of the attitude draws (not a scenario key, so it cannot collide with one).
const ATTITUDE_STREAM: &str = "[ensemble].attitude";

impl Dispersions {
    /// Reads the `[ensemble]` table; unknown fields and bad ranges are errors.
    pub fn from_value(v: toml::Value) -> Result<Self, String> {
        let d: Dispersions = v.try_into().map_err(|e| format!("[ensemble]: {e}"))?;
        for (key, dist) in &d.dispersions {
            let ok = match dist {
                Distribution::Uniform([lo, hi]) => lo.is_finite() && hi.is_finite() && lo < hi,
                Distribution::Normal(n) => {
                    n.sigma.is_finite() && n.sigma >= 0.0 && n.mean.is_none_or(f64::is_finite)
                }
            };
            if !ok {
                return Err(format!(
                    "[ensemble.dispersions] {key:?}: {}",
                    match dist {
                        Distribution::Uniform(r) =>
                            format!("uniform = {r:?} must be finite with lo < hi"),
                        Distribution::Normal(n) => format!(
                            "normal sigma = {} must be finite and >= 0 (mean finite)",
                            n.sigma
                        ),
                    }
                ));
            }
        }
        if let Some(a) = &d.attitude {
            match (a.uniform, a.sigma_deg) {
                (true, None) => {}
                (false, Some(s)) if s.is_finite() && s >= 0.0 => {}
                (false, Some(s)) => {
                    return Err(format!(
                        "[ensemble] attitude.sigma_deg = {s} must be finite and >= 0"
                    ))
                }
                _ => {
                    return Err(
                        "[ensemble] attitude: give exactly one of uniform = true or sigma_deg = S"
                            .into(),
                    )
                }
            }
        }
        Ok(d)
    }

    /// Checks every key against `base` (before any member runs).
    pub fn check_keys(&self, base: &Scenario) -> Result<(), String> {
        let mut v = scenario_value(base)?;
        for key in self.dispersions.keys() {
            float_at(&mut v, key)?;
        }
        Ok(())
    }

    /// Applies member `index`'s draws to `s` (random streams keyed by `seed`, the base
    /// scenario's seed); returns the values drawn, by key. `s` is validated afterwards.
    pub fn apply(
        &self,
        s: &mut Scenario,
        seed: u64,
        index: usize,
    ) -> Result<BTreeMap<String, f64>, String> {
        let mut drawn = BTreeMap::new();
        if self.vary_seed {
            s.sim.seed = seed.wrapping_add(index as u64);
        }
        if self.vary_fault_seed {
            s.faults.bus.seed = s.faults.bus.seed.wrapping_add(index as u64);
        }
        if let Some(a) = &self.attitude {
            let st = fnv64(ATTITUDE_STREAM);
            let q = if a.uniform {
                // Shoemake, "Uniform random rotations" (Graphics Gems III).
                let (u1, u2, u3) = (
                    unit(seed, st, index, 0),
                    unit(seed, st, index, 1),
                    unit(seed, st, index, 2),
                );
                let tau = 2.0 * std::f64::consts::PI;
                let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
                [
                    b * (tau * u3).cos(),
                    a * (tau * u2).sin(),
                    a * (tau * u2).cos(),
                    b * (tau * u3).sin(),
                ]
            } else {
                let sig = a.sigma_deg.unwrap_or(0.0).to_radians();
                let r: [f64; 3] = std::array::from_fn(|k| sig * normal(seed, st, index, k as u64));
                let angle = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
                let dq = if angle > 0.0 {
                    let k = (0.5 * angle).sin() / angle;
                    [(0.5 * angle).cos(), k * r[0], k * r[1], k * r[2]]
                } else {
                    [1.0, 0.0, 0.0, 0.0]
                };
                qmul(s.initial.q0_wxyz, dq)
            };
            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
            s.initial.q0_wxyz = q.map(|x| x / n);
            for (k, x) in s.initial.q0_wxyz.iter().enumerate() {
                drawn.insert(format!("initial.q0_wxyz[{k}]"), *x);
            }
        }
        if !self.dispersions.is_empty() {
            let mut v = scenario_value(s)?;
            for (key, dist) in &self.dispersions {
                let f = float_at(&mut v, key)?;
                let st = fnv64(key);
                *f = match dist {
                    Distribution::Uniform([lo, hi]) => lo + (hi - lo) * unit(seed, st, index, 0),
                    Distribution::Normal(n) => {
                        n.mean.unwrap_or(*f) + n.sigma * normal(seed, st, index, 0)
                    }
                };
                drawn.insert(key.clone(), *f);
            }
            *s = v
                .try_into()
                .map_err(|e| format!("member {index}: dispersed scenario: {e}"))?;
        }
        s.validate().map_err(|e| {
            format!("member {index}: the dispersed scenario is invalid ({drawn:?}): {e}")
        })?;
        Ok(drawn)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Result<Dispersions, String> {
        let t: toml::Table = toml::from_str(text).unwrap();
        Dispersions::from_value(t["ensemble"].clone())
    }

    #[test]
    fn bad_tables_are_named() {
        let e = table("[ensemble]\nfoo = 1").unwrap_err();
        assert!(e.contains("foo"), "{e}");
        let e = table("[ensemble.dispersions]\n\"orbit.mean_anomaly_deg\" = { uniform = [5, 1] }")
            .unwrap_err();
        assert!(e.contains("lo < hi"), "{e}");
        let e = table(
            "[ensemble.dispersions]\n\"gyro.noise_sigma_rad_s\" = { normal = { sigma = -1 } }",
        )
        .unwrap_err();
        assert!(e.contains(">= 0"), "{e}");
        let e = table("[ensemble.dispersions]\n\"x\" = { triangular = [0, 1] }").unwrap_err();
        assert!(e.contains("triangular"), "{e}");
        let base = Scenario::default();
        // Fault settings and sensor errors are real-valued keys like any other.
        table("[ensemble.dispersions]\n\"faults.bus.drop\" = { uniform = [0, 0.05] }\n\"faults.actuator.m_max_factor\" = { uniform = [0.5, 1] }\n\"gyro.bias_rad_s[1]\" = { normal = { sigma = 1e-4 } }")
            .unwrap()
            .check_keys(&base)
            .unwrap();
        for (key, what) in [
            ("orbit.mean_anomaly", "unknown scenario key"),
            ("initial.omega0_rad_s", "is an array"),
            ("initial.omega0_rad_s[3]", "has 3 elements"),
            ("sim.seed", "integer"),
            ("field.model", "not a real-valued"),
            ("flight.horizon_s", "[flight]"),
            ("orbit..x", "dotted"),
        ] {
            let d = table(&format!(
                "[ensemble.dispersions]\n\"{key}\" = {{ uniform = [0, 1] }}"
            ))
            .unwrap();
            let e = d.check_keys(&base).unwrap_err();
            assert!(e.contains(what), "{key}: {e}");
        }
    }

    #[test]
    fn draws_follow_their_distribution_and_repeat() {
        let d = table(
            "[ensemble]\nvary_seed = true\nattitude = { uniform = true }\n[ensemble.dispersions]\n\"orbit.mean_anomaly_deg\" = { uniform = [10, 20] }\n\"initial.omega0_rad_s[1]\" = { normal = { sigma = 0.01 } }",
        )
        .unwrap();
        let base = Scenario::default();
        d.check_keys(&base).unwrap();
        let n = 2000;
        let (mut ma, mut w) = (Vec::new(), Vec::new());
        for k in 0..n {
            let mut s = base.clone();
            let drawn = d.apply(&mut s, 1, k).unwrap();
            assert_eq!(s.orbit.mean_anomaly_deg, drawn["orbit.mean_anomaly_deg"]);
            assert_eq!(s.sim.seed, 1 + k as u64);
            let qn: f64 = s.initial.q0_wxyz.iter().map(|x| x * x).sum();
            assert!((qn - 1.0).abs() < 1e-12);
            ma.push(s.orbit.mean_anomaly_deg);
            w.push(s.initial.omega0_rad_s[1]);
            // The same member draws the same values again.
            let mut again = base.clone();
            assert_eq!(d.apply(&mut again, 1, k).unwrap(), drawn);
        }
        assert!(ma.iter().all(|x| (10.0..=20.0).contains(x)));
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        // Uniform on [10, 20]: mean 15, sd 2.89; 5 sigma of the sample mean for n = 2000.
        assert!((mean(&ma) - 15.0).abs() < 5.0 * 2.89 / (n as f64).sqrt());
        // Normal about the nominal 0.1 with sigma 0.01.
        let m = mean(&w);
        let sd = (w.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n as f64).sqrt();
        assert!((m - 0.1).abs() < 5.0 * 0.01 / (n as f64).sqrt(), "{m}");
        assert!(
            (sd - 0.01).abs() < 5.0 * 0.01 / (2.0 * n as f64).sqrt(),
            "{sd}"
        );
        // Other keys untouched.
        let mut s = base.clone();
        d.apply(&mut s, 1, 0).unwrap();
        assert_eq!(s.orbit.inclination_deg, base.orbit.inclination_deg);
        assert_eq!(s.initial.omega0_rad_s[0], base.initial.omega0_rad_s[0]);
    }

    #[test]
    fn fault_settings_disperse_though_a_written_scenario_leaves_them_out() {
        let d = table("[ensemble]\nvary_fault_seed = true\n[ensemble.dispersions]\n\"faults.bus.drop\" = { uniform = [0.01, 0.05] }")
            .unwrap();
        let mut s = Scenario::default();
        let drawn = d.apply(&mut s, 1, 4).unwrap();
        assert_eq!(s.faults.bus.drop, drawn["faults.bus.drop"]);
        assert!((0.01..=0.05).contains(&s.faults.bus.drop));
        assert_eq!(s.faults.bus.seed, Scenario::default().faults.bus.seed + 4);
        // The member's scenario written and read back keeps the drawn value, to the bit.
        let back = Scenario::from_toml_str(&s.to_toml_string()).unwrap();
        assert_eq!(back.faults.bus.drop.to_bits(), s.faults.bus.drop.to_bits());
    }

    #[test]
    fn a_value_the_scenario_refuses_names_the_member() {
        let d = table("[ensemble.dispersions]\n\"actuator.m_max_am2\" = { uniform = [-20, -10] }")
            .unwrap();
        let e = d.apply(&mut Scenario::default(), 1, 3).unwrap_err();
        assert!(
            e.contains("member 3") && e.contains("actuator.m_max_am2"),
            "{e}"
        );
    }

    #[test]
    fn small_attitude_rotation_has_its_sigma() {
        let d = table("[ensemble]\nattitude = { sigma_deg = 2.0 }").unwrap();
        let n = 2000;
        let mut sq = 0.0;
        for k in 0..n {
            let mut s = Scenario::default();
            d.apply(&mut s, 9, k).unwrap();
            let angle = 2.0 * s.initial.q0_wxyz[0].clamp(-1.0, 1.0).acos();
            sq += angle.to_degrees().powi(2);
        }
        // |r|^2 of a 3-D Gaussian with sigma 2 deg has mean 3 * 4 = 12 deg^2.
        let ms = sq / n as f64;
        assert!(
            (ms - 12.0).abs() < 5.0 * 12.0 * (2.0 / 3.0 / n as f64).sqrt(),
            "{ms}"
        );
    }
}
