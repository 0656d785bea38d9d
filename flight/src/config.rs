//! Flight software settings: a TOML table (`[flight]` in a scenario file, or a file of its own)
//! mapped onto the control core's settings. Every key is optional and defaults to the paper's
//! case; unknown keys are errors.

use flight_core::bdot::{BdotLaw, BdotSettings};
use flight_core::mpc::{ApplyInput, FieldModel, Jacobian, MpcSettings, RecoveryMode};
use flight_core::Controller;
use serde::{Deserialize, Serialize};

/// Which control law the flight software runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, clap::ValueEnum, Default)]
#[serde(rename_all = "lowercase")]
pub enum ControllerChoice {
    /// Single-axis B-dot (paper section III.B).
    Bdot,
    /// C/GMRES nonlinear MPC with switched weights (paper section III.C-E).
    #[default]
    Mpc,
}

/// `[flight]`: the whole flight software configuration.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightToml {
    /// `"bdot"` or `"mpc"`.
    pub controller: Option<ControllerChoice>,
    /// Oldest sensor sample still used, s of simulated time (older: safe mode).
    pub max_sample_age_s: Option<f64>,
    /// Wall-clock wait for a step's sensor frames after its sync, ms.
    pub step_deadline_ms: Option<f64>,
    /// Wall-clock silence after which the node gives up on a running plant, s: no Sync that
    /// fits the step sequence for this long ends the run with an error.
    pub peer_timeout_s: Option<f64>,
    /// Wall-clock wait for the plant's first Sync after the node starts, s (an OBC may be
    /// started before the plant).
    pub wait_start_s: Option<f64>,
    /// `[flight.bdot]`.
    pub bdot: Option<BdotToml>,
    /// `[flight.mpc]`.
    pub mpc: Option<MpcToml>,
    /// `[flight.schedule]`: measure/actuate phases (off when absent).
    pub schedule: Option<ScheduleToml>,
}

/// `[flight.schedule]`: a cycle of control periods whose first ones hold the torquer off so
/// the magnetometer samples no coil field.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleToml {
    /// Control periods per cycle (2..=600; default 10).
    pub cycle_periods: Option<u32>,
    /// Measure (torquer off) periods at the start of each cycle (1..cycle_periods; default 2).
    pub blank_periods: Option<u32>,
}

/// The measure/actuate schedule (`[flight.schedule]`), defined beside the per-step core
/// that applies it.
pub use flight_step::Schedule;

/// `[flight.bdot]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BdotToml {
    /// `"paper"`, `"sign"` or `"proportional"`.
    pub law: Option<String>,
    /// Dipole limit, A m^2.
    pub m_max_am2: Option<f64>,
    /// Gain of the proportional law, A m^2 per T/s.
    pub gain_am2_per_t_s: Option<f64>,
    /// Low-pass time constant on B', s (0 = off).
    pub filter_tau_s: Option<f64>,
}

/// `[flight.mpc]`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcToml {
    /// Horizon steps N (5, 10, 20 or 50).
    pub n: Option<usize>,
    /// GMRES iterations k_max (3, 5 or 10).
    pub k_max: Option<usize>,
    /// Final horizon length Tf, s.
    pub tf_s: Option<f64>,
    /// Horizon growth rate alpha, 1/s.
    pub alpha: Option<f64>,
    /// Continuation gain zeta, 1/s.
    pub zeta: Option<f64>,
    /// Forward-difference step h, s.
    pub h: Option<f64>,
    /// Input weight R1.
    pub r1: Option<f64>,
    /// Dummy-input weight R2.
    pub r2: Option<f64>,
    /// [Qx, Qy, Qz] of condition 1 (|w_x| above the threshold).
    pub q1: Option<[f64; 3]>,
    /// [Qx, Qy, Qz] of condition 2.
    pub q2: Option<[f64; 3]>,
    /// |w_x| threshold of the weight switch, deg/s.
    pub switch_threshold_deg_s: Option<f64>,
    /// Hysteresis band above the threshold, deg/s.
    pub hysteresis_deg_s: Option<f64>,
    /// `"hold"` (the paper) or `"predict"` (the default: B' = -w x B over the horizon).
    pub field_model: Option<String>,
    /// Dipole limit, A m^2.
    pub m_max_am2: Option<f64>,
    /// Inertia the controller's model uses, kg m^2.
    pub inertia_kg_m2: Option<[f64; 3]>,
    /// Which U[0] is applied over [t_k, t_k + dt): `"updated"` (the default: after the update
    /// at t_k, as C/GMRES does) or `"previous"` (the one from before it, a one-period delay).
    pub apply: Option<String>,
    /// `"resolve"` (re-solve F = 0 when v <= 0, ||F|| too large, ...; spread over updates
    /// within the budget, m_x = 0 meanwhile) or `"off"` (the paper's algorithm as
    /// published: triggers are only counted).
    pub recovery: Option<String>,
    /// Hard per-update budget in evaluations of F (the optimality residual), the worst case
    /// of one update whatever the state: 4 ..= 64. The continuation step uses
    /// min(k_max, budget - 3) GMRES iterations + 3 evaluations. One evaluation at N = 20 is
    /// ~8.5 k Cortex-M4F instructions in f32 (analytic Jacobians), ~0.34 M in software f64
    /// with differences and ~0.50 M with analytic Jacobians (`scripts/mcu-cycles`), so an f64
    /// build on an M4F wants N x budget <= ~200 to stay within 50 % of 0.1 s at 80 MHz.
    pub max_residual_evals: Option<usize>,
    /// Recovery effort (a recovery re-solves F = 0 from the current state): projection
    /// sweeps (1..=10), Newton iterations (1..=50) and GMRES restarts per Newton iteration
    /// (1..=8). A recovery is spread over updates by `max_residual_evals`, so these set how
    /// many updates it lasts, not the cost of one; one Newton iteration (restarts x
    /// (k_max + 1) + 2 evaluations) must fit the budget.
    pub recovery_sweeps: Option<usize>,
    /// See `recovery_sweeps`.
    pub recovery_newton_iters: Option<usize>,
    /// See `recovery_sweeps`.
    pub recovery_gmres_restarts: Option<usize>,
    /// Jacobian-vector products of the continuation and the recovery: `"analytic"` (exact
    /// tangent-linear sweeps; the default, and what f32 needs) or `"difference"` (forward
    /// differences with step h, the paper's C/GMRES; f64 only).
    pub jacobian: Option<String>,
    /// Floating-point precision of the MPC: `"f32"` (default: the Cortex-M4F's hardware FPU)
    /// or `"f64"` (software floating point on an M4F, ~40 x the instructions).
    pub precision: Option<String>,
}

/// Floating-point precision the MPC computes in (`flight.mpc.precision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum MpcPrecision {
    /// f64: `flight_core::mpc::Mpc`.
    F64,
    /// f32: `flight_core::mpc::single::Mpc`, with analytic Jacobians (the default).
    #[default]
    F32,
}

/// A bad setting, naming its key.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// TOML syntax or an unknown key.
    #[error("flight settings: {0}")]
    Toml(#[from] toml::de::Error),
    /// A value outside its domain.
    #[error("flight settings: {key}: {why}")]
    Value {
        /// The key, e.g. `flight.mpc.tf_s`.
        key: &'static str,
        /// What is wrong.
        why: String,
    },
    /// The settings file could not be read.
    #[error("flight settings file {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The error.
        source: std::io::Error,
    },
}

/// Resolved flight settings (Serialize: the settings in force, for reports such as summary.json).
#[derive(Debug, Clone, Serialize)]
pub struct FlightConfig {
    /// The control law.
    pub controller: ControllerChoice,
    /// B-dot settings.
    pub bdot: BdotSettings,
    /// MPC settings (N and k_max select the compiled size).
    pub mpc: MpcSettings,
    /// Precision of the MPC (selects the f64 or f32 instantiation).
    pub mpc_precision: MpcPrecision,
    /// Oldest sensor sample still used, s of simulated time.
    pub max_sample_age_s: f64,
    /// Wall-clock wait for a step's frames after its sync, s.
    pub step_deadline_s: f64,
    /// Wall-clock wait for the next step once the plant has started, s: longer without a Sync
    /// that fits the step sequence and the node ends with [`crate::node::FlightError::PeerLost`].
    pub peer_timeout_s: f64,
    /// Wall-clock wait for the plant's first Sync, s, from the start of
    /// [`crate::FlightNode::run`]; then [`crate::node::FlightError::NoPlant`].
    pub wait_start_s: f64,
    /// Measure/actuate schedule (`[flight.schedule]`); `None`: the torquer acts every period.
    pub schedule: Option<Schedule>,
}

impl Default for FlightConfig {
    fn default() -> Self {
        Self {
            controller: ControllerChoice::Mpc,
            bdot: BdotSettings::default(),
            mpc: MpcSettings::default(),
            mpc_precision: MpcPrecision::F32,
            // Two and a half control periods: one lost frame is bridged with the held sample.
            max_sample_age_s: 0.25,
            // Generous for a loaded 2-core machine; only waited out when frames are lost.
            step_deadline_s: 0.2,
            // 100 control periods, 5 x the harness's lockstep command timeout (2 s): only a
            // plant that stopped or a bus that lost everything is this quiet.
            peer_timeout_s: 10.0,
            // Time to start the plant by hand after the OBC (scripts use --ready-file instead).
            wait_start_s: 60.0,
            schedule: None,
        }
    }
}

/// Upper bounds of the node's own (non-MPC) settings. A larger value would overflow a
/// `Duration` or an `Instant` (a panic), or make a wait that is effectively endless.
pub mod limits {
    /// `flight.max_sample_age_s`: an hour (beyond it the staleness check means nothing).
    pub const MAX_SAMPLE_AGE_S: f64 = 3600.0;
    /// `flight.step_deadline_ms`: 10 s for one step's frames.
    pub const STEP_DEADLINE_MS: f64 = 10_000.0;
    /// `flight.peer_timeout_s`: an hour.
    pub const PEER_TIMEOUT_S: f64 = 3600.0;
    /// `flight.wait_start_s`: a day.
    pub const WAIT_START_S: f64 = 86_400.0;
}

fn positive(key: &'static str, v: Option<f64>) -> Result<Option<f64>, ConfigError> {
    match v {
        Some(x) if !(x.is_finite() && x > 0.0) => Err(ConfigError::Value {
            key,
            why: format!("must be a finite number > 0, got {x}"),
        }),
        other => Ok(other),
    }
}

fn bounded(key: &'static str, v: Option<f64>, max: f64) -> Result<Option<f64>, ConfigError> {
    match positive(key, v)? {
        Some(x) if x > max => Err(ConfigError::Value {
            key,
            why: format!("must be at most {max}, got {x}"),
        }),
        other => Ok(other),
    }
}

fn non_negative(key: &'static str, v: Option<f64>) -> Result<Option<f64>, ConfigError> {
    match v {
        Some(x) if !(x.is_finite() && x >= 0.0) => Err(ConfigError::Value {
            key,
            why: format!("must be a finite number >= 0, got {x}"),
        }),
        other => Ok(other),
    }
}

/// Upper bound of `flight.mpc.max_residual_evals`.
pub const MAX_RESIDUAL_EVALS: usize = 64;

/// Supported (N, k_max) pairs: each is a separate compiled size (static memory).
pub const SIZES: [(usize, usize); 9] = [
    (5, 3),
    (5, 5),
    (10, 3),
    (10, 5),
    (10, 10),
    (20, 5),
    (20, 10),
    (50, 5),
    (50, 10),
];

impl FlightConfig {
    /// Parses a `[flight]` table's contents (the table itself, not the whole scenario).
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let t: FlightToml = toml::from_str(text)?;
        Self::from_toml(t)
    }

    /// Reads a settings file holding the `[flight]` keys at its top level.
    pub fn from_path(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Applies a parsed table over the defaults, checking every value.
    pub fn from_toml(t: FlightToml) -> Result<Self, ConfigError> {
        let mut c = Self::default();
        if let Some(x) = t.controller {
            c.controller = x;
        }
        if let Some(x) = bounded(
            "flight.max_sample_age_s",
            t.max_sample_age_s,
            limits::MAX_SAMPLE_AGE_S,
        )? {
            c.max_sample_age_s = x;
        }
        if let Some(x) = bounded(
            "flight.step_deadline_ms",
            t.step_deadline_ms,
            limits::STEP_DEADLINE_MS,
        )? {
            c.step_deadline_s = x / 1000.0;
        }
        if let Some(x) = bounded(
            "flight.peer_timeout_s",
            t.peer_timeout_s,
            limits::PEER_TIMEOUT_S,
        )? {
            c.peer_timeout_s = x;
        }
        if c.peer_timeout_s <= c.step_deadline_s {
            return Err(ConfigError::Value {
                key: "flight.peer_timeout_s",
                why: format!(
                    "must be longer than flight.step_deadline_ms ({} s), got {} s",
                    c.step_deadline_s, c.peer_timeout_s
                ),
            });
        }
        c.set_wait_start_s(t.wait_start_s)?;
        if let Some(s) = t.schedule {
            let cycle = s.cycle_periods.unwrap_or(10);
            if !(2..=600).contains(&cycle) {
                return Err(ConfigError::Value {
                    key: "flight.schedule.cycle_periods",
                    why: format!("must be in 2..=600, got {cycle}"),
                });
            }
            let blank = s.blank_periods.unwrap_or(2);
            if !(1..cycle).contains(&blank) {
                return Err(ConfigError::Value {
                    key: "flight.schedule.blank_periods",
                    why: format!(
                        "must be in 1..{cycle} (at least one measure and one actuate period per cycle of flight.schedule.cycle_periods), got {blank}"
                    ),
                });
            }
            c.schedule = Some(Schedule {
                cycle_periods: cycle,
                blank_periods: blank,
            });
        }
        if let Some(b) = t.bdot {
            if let Some(l) = b.law {
                c.bdot.law = match l.as_str() {
                    "paper" => BdotLaw::Paper,
                    "sign" => BdotLaw::Sign,
                    "proportional" => BdotLaw::Proportional,
                    other => {
                        return Err(ConfigError::Value {
                            key: "flight.bdot.law",
                            why: format!(
                                "must be \"paper\", \"sign\" or \"proportional\", got {other:?}"
                            ),
                        })
                    }
                };
            }
            if let Some(x) = positive("flight.bdot.m_max_am2", b.m_max_am2)? {
                c.bdot.m_max = x;
            }
            if let Some(x) = positive("flight.bdot.gain_am2_per_t_s", b.gain_am2_per_t_s)? {
                c.bdot.gain_am2_per_t_s = x;
            }
            if let Some(x) = non_negative("flight.bdot.filter_tau_s", b.filter_tau_s)? {
                c.bdot.filter_tau_s = x;
            }
        }
        if let Some(m) = t.mpc {
            let s = &mut c.mpc;
            if let Some(n) = m.n {
                s.n = n;
            }
            if let Some(k) = m.k_max {
                s.k_max = k;
            }
            if !SIZES.contains(&(s.n, s.k_max)) {
                return Err(ConfigError::Value {
                    key: "flight.mpc.n",
                    why: format!(
                        "(n, k_max) = ({}, {}) is not a compiled size; choose one of {SIZES:?}",
                        s.n, s.k_max
                    ),
                });
            }
            macro_rules! set_pos {
                ($field:ident, $key:literal) => {
                    if let Some(x) = positive($key, m.$field)? {
                        s.$field = x;
                    }
                };
            }
            set_pos!(tf_s, "flight.mpc.tf_s");
            set_pos!(alpha, "flight.mpc.alpha");
            set_pos!(zeta, "flight.mpc.zeta");
            set_pos!(h, "flight.mpc.h");
            set_pos!(r1, "flight.mpc.r1");
            set_pos!(r2, "flight.mpc.r2");
            for (key, v, dst) in [
                ("flight.mpc.q1", m.q1, &mut s.q1),
                ("flight.mpc.q2", m.q2, &mut s.q2),
            ] {
                if let Some(q) = v {
                    if q.iter().any(|x| !(x.is_finite() && *x >= 0.0)) {
                        return Err(ConfigError::Value {
                            key,
                            why: format!("weights must be finite and >= 0, got {q:?}"),
                        });
                    }
                    *dst = q;
                }
            }
            if let Some(x) = positive(
                "flight.mpc.switch_threshold_deg_s",
                m.switch_threshold_deg_s,
            )? {
                s.switch_threshold_rad_s = x.to_radians();
            }
            if let Some(x) = non_negative("flight.mpc.hysteresis_deg_s", m.hysteresis_deg_s)? {
                s.hysteresis_rad_s = x.to_radians();
            }
            if let Some(f) = m.field_model {
                s.field_model = match f.as_str() {
                    "hold" => FieldModel::Hold,
                    "predict" => FieldModel::Predict,
                    other => {
                        return Err(ConfigError::Value {
                            key: "flight.mpc.field_model",
                            why: format!("must be \"hold\" or \"predict\", got {other:?}"),
                        })
                    }
                };
            }
            if let Some(x) = positive("flight.mpc.m_max_am2", m.m_max_am2)? {
                s.m_max = x;
            }
            if let Some(a) = m.apply {
                s.apply = match a.as_str() {
                    "updated" => ApplyInput::Updated,
                    "previous" => ApplyInput::Previous,
                    other => {
                        return Err(ConfigError::Value {
                            key: "flight.mpc.apply",
                            why: format!("must be \"updated\" or \"previous\", got {other:?}"),
                        })
                    }
                };
            }
            if let Some(r) = m.recovery {
                s.recovery = match r.as_str() {
                    "resolve" => RecoveryMode::Resolve,
                    "off" => RecoveryMode::Off,
                    other => {
                        return Err(ConfigError::Value {
                            key: "flight.mpc.recovery",
                            why: format!("must be \"resolve\" or \"off\", got {other:?}"),
                        })
                    }
                };
            }
            // One GMRES iteration; below k_max + 3 the continuation is cut to budget - 3.
            let evals_lo = 4;
            for (key, v, dst, lo, hi) in [
                (
                    "flight.mpc.max_residual_evals",
                    m.max_residual_evals,
                    &mut s.max_residual_evals,
                    evals_lo,
                    MAX_RESIDUAL_EVALS,
                ),
                (
                    "flight.mpc.recovery_sweeps",
                    m.recovery_sweeps,
                    &mut s.recovery_sweeps,
                    1,
                    10,
                ),
                (
                    "flight.mpc.recovery_newton_iters",
                    m.recovery_newton_iters,
                    &mut s.recovery_newton_iters,
                    1,
                    50,
                ),
                (
                    "flight.mpc.recovery_gmres_restarts",
                    m.recovery_gmres_restarts,
                    &mut s.recovery_gmres_restarts,
                    1,
                    8,
                ),
            ] {
                match v {
                    Some(x) if x < lo || x > hi => {
                        return Err(ConfigError::Value {
                            key,
                            why: format!("must be in {lo}..={hi}, got {x}"),
                        })
                    }
                    Some(x) => *dst = x,
                    None => {}
                }
            }
            let newton = 2 * s.recovery_gmres_restarts + 2;
            if s.recovery == RecoveryMode::Resolve && newton > s.max_residual_evals {
                return Err(ConfigError::Value {
                    key: "flight.mpc.recovery_gmres_restarts",
                    why: format!(
                        "one Newton iteration of a recovery (F, {} x (>= 1 GMRES iteration + 1), \
                         one line-search trial: {newton} evaluations of F) exceeds \
                         flight.mpc.max_residual_evals = {}",
                        s.recovery_gmres_restarts, s.max_residual_evals
                    ),
                });
            }
            if let Some(p) = m.precision {
                c.mpc_precision = match p.as_str() {
                    "f64" => MpcPrecision::F64,
                    "f32" => MpcPrecision::F32,
                    other => {
                        return Err(ConfigError::Value {
                            key: "flight.mpc.precision",
                            why: format!("must be \"f64\" or \"f32\", got {other:?}"),
                        })
                    }
                };
            }
            s.jacobian = match (m.jacobian.as_deref(), c.mpc_precision) {
                (None, _) | (Some("analytic"), _) => Jacobian::Analytic,
                (Some("difference"), MpcPrecision::F64) => Jacobian::Difference,
                (Some("difference"), MpcPrecision::F32) => {
                    return Err(ConfigError::Value {
                        key: "flight.mpc.jacobian",
                        why: "\"difference\" with precision = \"f32\": forward differences \
                              with step h are rounding noise in f32; use \"analytic\""
                            .into(),
                    })
                }
                (Some(other), _) => {
                    return Err(ConfigError::Value {
                        key: "flight.mpc.jacobian",
                        why: format!("must be \"difference\" or \"analytic\", got {other:?}"),
                    })
                }
            };
            if let Some(j) = m.inertia_kg_m2 {
                if j.iter().any(|x| !(x.is_finite() && *x > 0.0)) {
                    return Err(ConfigError::Value {
                        key: "flight.mpc.inertia_kg_m2",
                        why: format!("must be finite and > 0, got {j:?}"),
                    });
                }
                s.inertia = j;
            }
        }
        Ok(c)
    }

    /// Sets `flight.wait_start_s` (also the `flight` binary's `--wait-start-s`), checked.
    pub fn set_wait_start_s(&mut self, v: Option<f64>) -> Result<(), ConfigError> {
        if let Some(x) = bounded("flight.wait_start_s", v, limits::WAIT_START_S)? {
            self.wait_start_s = x;
        }
        Ok(())
    }

    /// The configured controller, sized by (N, k_max), in the configured precision. With a
    /// schedule its dipole limit is the torquer's times the duty: the mean a cycle can deliver.
    pub fn build_controller(&self) -> Box<dyn Controller + Send> {
        use flight_core::bdot::Bdot;
        use flight_core::mpc::single::Mpc as Mpc32;
        use flight_core::mpc::Mpc;
        let duty = self.schedule.map_or(1.0, |s| s.duty());
        match self.controller {
            ControllerChoice::Bdot => {
                let mut b = self.bdot;
                if self.schedule.is_some() {
                    b.m_max *= duty;
                }
                Box::new(Bdot::new(b))
            }
            ControllerChoice::Mpc => {
                let mut s = self.mpc;
                if self.schedule.is_some() {
                    s.m_max *= duty;
                }
                // One arm per compiled size (from_toml admits only SIZES; anything else falls
                // back to the paper's), for either precision.
                macro_rules! sized {
                    ($mpc:ident) => {
                        match (s.n, s.k_max) {
                            (5, 3) => Box::new($mpc::<5, 3>::new(s)),
                            (5, 5) => Box::new($mpc::<5, 5>::new(s)),
                            (10, 3) => Box::new($mpc::<10, 3>::new(s)),
                            (10, 10) => Box::new($mpc::<10, 10>::new(s)),
                            (20, 5) => Box::new($mpc::<20, 5>::new(s)),
                            (20, 10) => Box::new($mpc::<20, 10>::new(s)),
                            (50, 5) => Box::new($mpc::<50, 5>::new(s)),
                            (50, 10) => Box::new($mpc::<50, 10>::new(s)),
                            _ => Box::new($mpc::<10, 5>::new(s)),
                        }
                    };
                }
                match self.mpc_precision {
                    MpcPrecision::F32 => sized!(Mpc32),
                    MpcPrecision::F64 => sized!(Mpc),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_overrides() {
        let c = FlightConfig::from_toml_str("").unwrap();
        assert_eq!(c.controller, ControllerChoice::Mpc);
        let c = FlightConfig::from_toml_str("controller = \"bdot\"\n[bdot]\nlaw = \"sign\"\n[mpc]\nn = 20\ntf_s = 12.5\nfield_model = \"predict\"").unwrap();
        assert_eq!(c.controller, ControllerChoice::Bdot);
        assert_eq!(c.bdot.law, BdotLaw::Sign);
        assert_eq!(
            (c.mpc.n, c.mpc.tf_s, c.mpc.field_model),
            (20, 12.5, FieldModel::Predict)
        );
        let c = FlightConfig::from_toml_str(
            "[mpc]\nrecovery_sweeps = 1\nrecovery_newton_iters = 2\nrecovery_gmres_restarts = 1",
        )
        .unwrap();
        assert_eq!(
            (
                c.mpc.recovery_sweeps,
                c.mpc.recovery_newton_iters,
                c.mpc.recovery_gmres_restarts
            ),
            (1, 2, 1)
        );
        // The defaults pass the checks a [mpc] table triggers.
        let c = FlightConfig::from_toml_str("[mpc]").unwrap();
        assert_eq!(c.mpc, MpcSettings::default());
        let c = FlightConfig::from_toml_str(
            "[mpc]\napply = \"previous\"\nrecovery = \"off\"\nmax_residual_evals = 64",
        )
        .unwrap();
        assert_eq!(
            (c.mpc.apply, c.mpc.recovery, c.mpc.max_residual_evals),
            (ApplyInput::Previous, RecoveryMode::Off, 64)
        );
        // Precision and Jacobian: f32 with analytic Jacobians by default; f64 may take
        // differences (the paper's C/GMRES), f32 may not.
        let c = FlightConfig::from_toml_str("").unwrap();
        assert_eq!(
            (c.mpc_precision, c.mpc.jacobian),
            (MpcPrecision::F32, Jacobian::Analytic)
        );
        let c = FlightConfig::from_toml_str("[mpc]\nprecision = \"f64\"").unwrap();
        assert_eq!(
            (c.mpc_precision, c.mpc.jacobian),
            (MpcPrecision::F64, Jacobian::Analytic)
        );
        let c =
            FlightConfig::from_toml_str("[mpc]\nprecision = \"f64\"\njacobian = \"difference\"")
                .unwrap();
        assert_eq!(
            (c.mpc_precision, c.mpc.jacobian),
            (MpcPrecision::F64, Jacobian::Difference)
        );
        assert_eq!(FlightConfig::default().mpc_precision, MpcPrecision::F32);
        // The f32 controller it builds runs: a finite, bounded command from the second sample.
        let c = FlightConfig::from_toml_str("[mpc]\nprecision = \"f32\"").unwrap();
        let mut ctrl = c.build_controller();
        let mut o = flight_core::Output::ZERO;
        for k in 0..3 {
            o = ctrl.update(&flight_core::Measurement {
                t_s: 0.1 * k as f64,
                omega_rad_s: [0.1, 0.1, 0.1],
                b_body_t: [2e-5, -1e-5, 3e-5],
            });
        }
        assert!(
            !o.rejected && o.m_x_am2.is_finite() && o.m_x_am2.abs() <= 10.0,
            "{o:?}"
        );
        assert!(o.f_norm.is_finite() && o.residual_evals > 0, "{o:?}");
        let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/flight_mcu.toml");
        let c = FlightConfig::from_path(std::path::Path::new(shipped)).unwrap();
        assert_eq!(c.mpc.recovery_newton_iters, 2);
    }

    #[test]
    fn bad_values_name_their_key() {
        for (text, key) in [
            ("[mpc]\ntf_s = -1", "flight.mpc.tf_s"),
            ("[mpc]\nn = 7", "flight.mpc.n"),
            ("[bdot]\nlaw = \"magic\"", "flight.bdot.law"),
            ("[mpc]\nfield_model = \"guess\"", "flight.mpc.field_model"),
            ("max_sample_age_s = 0", "flight.max_sample_age_s"),
            (
                "[mpc]\nrecovery_newton_iters = 0",
                "flight.mpc.recovery_newton_iters",
            ),
            (
                "[mpc]\nrecovery_newton_iters = 600",
                "flight.mpc.recovery_newton_iters",
            ),
            (
                "[mpc]\nrecovery_gmres_restarts = 400",
                "flight.mpc.recovery_gmres_restarts",
            ),
            ("[mpc]\nrecovery_sweeps = 11", "flight.mpc.recovery_sweeps"),
            (
                "[mpc]\nmax_residual_evals = 65",
                "flight.mpc.max_residual_evals",
            ),
            (
                "[mpc]\nmax_residual_evals = 3",
                "flight.mpc.max_residual_evals",
            ),
            (
                "[mpc]\nmax_residual_evals = 8\nrecovery_gmres_restarts = 4",
                "flight.mpc.recovery_gmres_restarts",
            ),
            ("[mpc]\napply = \"later\"", "flight.mpc.apply"),
            ("[mpc]\njacobian = \"exact\"", "flight.mpc.jacobian"),
            ("[mpc]\nprecision = \"f16\"", "flight.mpc.precision"),
            (
                "[mpc]\nprecision = \"f32\"\njacobian = \"difference\"",
                "flight.mpc.jacobian",
            ),
            ("[mpc]\nrecovery = \"maybe\"", "flight.mpc.recovery"),
        ] {
            let e = FlightConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        for (text, key) in [
            ("step_deadline_ms = 1e300", "flight.step_deadline_ms"),
            ("step_deadline_ms = 10001", "flight.step_deadline_ms"),
            ("max_sample_age_s = 1e300", "flight.max_sample_age_s"),
            ("peer_timeout_s = 1e300", "flight.peer_timeout_s"),
            ("peer_timeout_s = inf", "flight.peer_timeout_s"),
            ("peer_timeout_s = 0", "flight.peer_timeout_s"),
            ("wait_start_s = 1e300", "flight.wait_start_s"),
            ("wait_start_s = -1", "flight.wait_start_s"),
            // The idle timeout must outlast one step's wait.
            (
                "step_deadline_ms = 5000\npeer_timeout_s = 5",
                "flight.peer_timeout_s",
            ),
        ] {
            let e = FlightConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        let c = FlightConfig::from_toml_str(
            "step_deadline_ms = 10000\npeer_timeout_s = 3600\nwait_start_s = 86400\nmax_sample_age_s = 3600",
        )
        .unwrap();
        assert_eq!(
            (c.step_deadline_s, c.peer_timeout_s, c.wait_start_s),
            (10.0, 3600.0, 86400.0)
        );
        let mut c = FlightConfig::default();
        let e = c.set_wait_start_s(Some(1e300)).unwrap_err().to_string();
        assert!(
            e.contains("flight.wait_start_s") && e.contains("at most"),
            "{e}"
        );
        for (text, key) in [
            (
                "[schedule]\ncycle_periods = 1",
                "flight.schedule.cycle_periods",
            ),
            (
                "[schedule]\ncycle_periods = 601",
                "flight.schedule.cycle_periods",
            ),
            (
                "[schedule]\nblank_periods = 0",
                "flight.schedule.blank_periods",
            ),
            (
                "[schedule]\ncycle_periods = 4\nblank_periods = 4",
                "flight.schedule.blank_periods",
            ),
            ("[schedule]\nblank = 1", "unknown field `blank`"),
        ] {
            let e = FlightConfig::from_toml_str(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
        let s = FlightConfig::from_toml_str("[schedule]")
            .unwrap()
            .schedule
            .unwrap();
        assert_eq!((s.cycle_periods, s.blank_periods, s.duty()), (10, 2, 0.8));
        assert!(FlightConfig::default().schedule.is_none());
        let e = FlightConfig::from_toml_str("[mpc]\nhorizon = 3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `horizon`"), "{e}");
    }
}
