//! Flight software settings: a TOML table (`[flight]` in a scenario file, or a file of its own)
//! mapped onto the control core's settings. Every key is optional and defaults to the flight
//! default (the paper's case where the paper gives a value); unknown keys are errors.
//!
//! The way `plant/src/scenario.rs` reads a scenario: serde fills a [`FlightToml`] with the
//! defaults for every key left out, [`FlightToml::validate`] checks every value against its
//! range ([`limits`]) and the rules between keys, naming the first bad key
//! (`flight.mpc.tf_s: ...`), and [`FlightConfig::from_toml`] maps it onto the core's settings.

use flight_core::bdot::{BdotLaw, BdotSettings};
use flight_core::mpc::{
    ApplyInput, FieldModel, Jacobian, MpcSettings, RecoveryMode, DEFAULT_K, DEFAULT_N,
};
use flight_core::Controller;
use serde::{Deserialize, Serialize};

pub use crate::estimator_settings::{EstimatorConfig, EstimatorToml};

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

/// `[flight]`: the whole flight software configuration, as written (serde's defaults for the
/// keys left out: those of [`FlightConfig::default`]); [`FlightToml::validate`] checks it.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlightToml {
    /// `"bdot"` or `"mpc"`.
    pub controller: ControllerChoice,
    /// Oldest sensor sample still used, s of simulated time (older: safe mode).
    pub max_sample_age_s: f64,
    /// Wall-clock wait for a step's sensor frames after its sync, ms.
    pub step_deadline_ms: f64,
    /// Wall-clock silence after which the node gives up on a running plant, s: no Sync that
    /// fits the step sequence for this long ends the run with an error.
    pub peer_timeout_s: f64,
    /// Wall-clock wait for the plant's first Sync after the node starts, s (an OBC may be
    /// started before the plant).
    pub wait_start_s: f64,
    /// `[flight.bdot]`.
    pub bdot: BdotToml,
    /// `[flight.mpc]`.
    pub mpc: MpcToml,
    /// `[flight.schedule]`: measure/actuate phases (off when absent).
    pub schedule: Option<ScheduleToml>,
    /// `[flight.estimator]`: attitude and gyro-bias estimation (off by default).
    pub estimator: EstimatorToml,
    /// `[flight.declare]`: when the node declares itself detumbled.
    pub declare: DeclareToml,
    /// What the MPC does while its gyro is lost and the magnetometer is not: `"off"`
    /// (default: safe mode, torquer off) or `"bdot"` (B-dot on the magnetometer, with
    /// `[flight.bdot]`'s settings). The default is the one that detumbled more members when
    /// the gyro came back (README, "Realistic hardware").
    pub gyro_fallback: GyroFallback,
}

/// `flight.gyro_fallback`: the law the MPC falls back on while its gyro is lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum GyroFallback {
    /// B-dot on the magnetometer (it damps y and z and needs no gyro).
    Bdot,
    /// Safe mode: the torquer off until the gyro is back.
    #[default]
    Off,
}

impl Default for FlightToml {
    fn default() -> Self {
        let c = FlightConfig::default();
        Self {
            controller: c.controller,
            max_sample_age_s: c.max_sample_age_s,
            step_deadline_ms: DEFAULT_STEP_DEADLINE_MS,
            peer_timeout_s: c.peer_timeout_s,
            wait_start_s: c.wait_start_s,
            bdot: BdotToml::default(),
            mpc: MpcToml::default(),
            schedule: None,
            estimator: EstimatorToml::default(),
            declare: DeclareToml::default(),
            gyro_fallback: GyroFallback::default(),
        }
    }
}

/// `[flight.declare]`: the node's own detumble decision (FlightStatus `detumbled`): every
/// rate the law uses, smoothed, below the threshold for the dwell time
/// (`flight_step::DeclareSettings` says why it is built so).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeclareToml {
    /// Threshold on every smoothed |w_i|, deg/s (default 0.1, the paper's).
    pub threshold_deg_s: f64,
    /// Time constant of the rates' first-order smoothing, s (default 60; 0: none).
    pub smoothing_s: f64,
    /// Time below the threshold before the declaration, s (default 60).
    pub dwell_s: f64,
    /// Once declared, withdrawn only when a smoothed |w_i| reaches this, deg/s (at least
    /// `threshold_deg_s`; default 0.1, the threshold: no hysteresis).
    pub withdraw_deg_s: f64,
}

impl Default for DeclareToml {
    fn default() -> Self {
        let d = DeclareSettings::default();
        Self {
            threshold_deg_s: d.threshold_rad_s.to_degrees(),
            smoothing_s: d.smoothing_s,
            dwell_s: d.dwell_s,
            withdraw_deg_s: d.withdraw_rad_s.to_degrees(),
        }
    }
}

impl DeclareToml {
    /// The settings, every value checked against its [`limits`] range.
    pub fn settings(&self) -> Result<DeclareSettings, ConfigError> {
        let thr = check(
            "flight.declare.threshold_deg_s",
            self.threshold_deg_s,
            limits::DECLARE_THRESHOLD_DEG_S,
        )?;
        let withdraw = check(
            "flight.declare.withdraw_deg_s",
            self.withdraw_deg_s,
            limits::DECLARE_THRESHOLD_DEG_S,
        )?;
        if withdraw < thr {
            return Err(ConfigError::Value {
                key: "flight.declare.withdraw_deg_s",
                why: format!(
                    "must be at least flight.declare.threshold_deg_s ({thr}), got {withdraw}"
                ),
            });
        }
        Ok(DeclareSettings {
            threshold_rad_s: thr.to_radians(),
            withdraw_rad_s: withdraw.to_radians(),
            smoothing_s: check(
                "flight.declare.smoothing_s",
                self.smoothing_s,
                limits::DECLARE_SMOOTHING_S,
            )?,
            dwell_s: check(
                "flight.declare.dwell_s",
                self.dwell_s,
                limits::DECLARE_DWELL_S,
            )?,
        })
    }
}

/// The detumble decision's settings (`[flight.declare]`), defined beside the per-step core
/// that makes it.
pub use flight_step::DeclareSettings;

/// `[flight.schedule]`: a cycle of control periods whose first ones hold the torquer off so
/// the magnetometer samples no coil field.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleToml {
    /// Control periods per cycle (2..=600; default 10).
    pub cycle_periods: u32,
    /// Measure (torquer off) periods at the start of each cycle (1..cycle_periods; default 2).
    pub blank_periods: u32,
}

impl Default for ScheduleToml {
    fn default() -> Self {
        Self {
            cycle_periods: 10,
            blank_periods: 2,
        }
    }
}

/// The measure/actuate schedule (`[flight.schedule]`), defined beside the per-step core
/// that applies it.
pub use flight_step::Schedule;

/// `[flight.bdot]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BdotToml {
    /// `"paper"`, `"sign"` or `"proportional"`.
    pub law: String,
    /// Dipole limit, A m^2.
    pub m_max_am2: f64,
    /// Gain of the proportional law, A m^2 per T/s.
    pub gain_am2_per_t_s: f64,
    /// Low-pass time constant on B', s (0 = off).
    pub filter_tau_s: f64,
}

impl Default for BdotToml {
    fn default() -> Self {
        let b = BdotSettings::default();
        Self {
            law: name_of(&BDOT_LAWS, b.law).into(),
            m_max_am2: b.m_max,
            gain_am2_per_t_s: b.gain_am2_per_t_s,
            filter_tau_s: b.filter_tau_s,
        }
    }
}

/// `[flight.mpc]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MpcToml {
    /// Horizon steps N (with `k_max`, one of [`SIZES`]).
    pub n: usize,
    /// GMRES iterations k_max (with `n`, one of [`SIZES`]).
    pub k_max: usize,
    /// Final horizon length Tf, s.
    pub tf_s: f64,
    /// Horizon growth rate alpha, 1/s.
    pub alpha: f64,
    /// Continuation gain zeta, 1/s.
    pub zeta: f64,
    /// Forward-difference step h, s.
    pub h: f64,
    /// Input weight R1.
    pub r1: f64,
    /// Dummy-input weight R2.
    pub r2: f64,
    /// [Qx, Qy, Qz] of condition 1 (|w_x| above the threshold).
    pub q1: [f64; 3],
    /// [Qx, Qy, Qz] of condition 2.
    pub q2: [f64; 3],
    /// |w_x| threshold of the weight switch, deg/s. `None` (left out): the core's default,
    /// kept in rad/s exactly (a round trip through degrees could move its last bit).
    pub switch_threshold_deg_s: Option<f64>,
    /// Hysteresis band above the threshold, deg/s (`None`: the core's default, as above).
    pub hysteresis_deg_s: Option<f64>,
    /// `"hold"` (the paper) or `"predict"` (the default: B' = -w x B over the horizon).
    pub field_model: String,
    /// Dipole limit, A m^2.
    pub m_max_am2: f64,
    /// Inertia the controller's model uses, kg m^2.
    pub inertia_kg_m2: [f64; 3],
    /// Which U[0] is applied over [t_k, t_k + dt): `"updated"` (the default: after the update
    /// at t_k, as C/GMRES does) or `"previous"` (the one from before it, a one-period delay).
    pub apply: String,
    /// `"resolve"` (re-solve F = 0 when v <= 0, ||F|| too large, ...; spread over updates
    /// within the budget, m_x = 0 meanwhile) or `"off"` (the paper's algorithm as
    /// published: triggers are only counted).
    pub recovery: String,
    /// Hard per-update budget in evaluations of F (the optimality residual), the worst case
    /// of one update whatever the state: 4 ..= 64. The continuation step uses
    /// min(k_max, budget - 3) GMRES iterations + 3 evaluations. One evaluation at N = 20 is
    /// ~8.5 k Cortex-M4F instructions in f32 (analytic Jacobians), ~0.34 M in software f64
    /// with differences and ~0.50 M with analytic Jacobians (`scripts/mcu-cycles`), so an f64
    /// build on an M4F wants N x budget <= ~200 to stay within 50 % of 0.1 s at 80 MHz.
    pub max_residual_evals: usize,
    /// Recovery effort (a recovery re-solves F = 0 from the current state): projection
    /// sweeps (1..=10), Newton iterations (1..=50) and GMRES restarts per Newton iteration
    /// (1..=8). A recovery is spread over updates by `max_residual_evals`, so these set how
    /// many updates it lasts, not the cost of one; one Newton iteration (restarts x
    /// (k_max + 1) + 2 evaluations) must fit the budget.
    pub recovery_sweeps: usize,
    /// See `recovery_sweeps`.
    pub recovery_newton_iters: usize,
    /// See `recovery_sweeps`.
    pub recovery_gmres_restarts: usize,
    /// Jacobian-vector products of the continuation and the recovery: `"analytic"` (exact
    /// tangent-linear sweeps; the default, and what f32 needs) or `"difference"` (forward
    /// differences with step h, the paper's C/GMRES; f64 only).
    pub jacobian: String,
    /// Floating-point precision of the MPC: `"f32"` (default: the Cortex-M4F's hardware FPU)
    /// or `"f64"` (software floating point on an M4F, ~40 x the instructions).
    pub precision: String,
}

impl Default for MpcToml {
    fn default() -> Self {
        let s = MpcSettings::default();
        Self {
            n: s.n,
            k_max: s.k_max,
            tf_s: s.tf_s,
            alpha: s.alpha,
            zeta: s.zeta,
            h: s.h,
            r1: s.r1,
            r2: s.r2,
            q1: s.q1,
            q2: s.q2,
            switch_threshold_deg_s: None,
            hysteresis_deg_s: None,
            field_model: name_of(&FIELD_MODELS, s.field_model).into(),
            m_max_am2: s.m_max,
            inertia_kg_m2: s.inertia,
            apply: name_of(&APPLY_INPUTS, s.apply).into(),
            recovery: name_of(&RECOVERY_MODES, s.recovery).into(),
            max_residual_evals: s.max_residual_evals,
            recovery_sweeps: s.recovery_sweeps,
            recovery_newton_iters: s.recovery_newton_iters,
            recovery_gmres_restarts: s.recovery_gmres_restarts,
            jacobian: name_of(&JACOBIANS, s.jacobian).into(),
            precision: name_of(&PRECISIONS, MpcPrecision::default()).into(),
        }
    }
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

/// The names a string-valued key takes, and what each selects: the one list both the check
/// and the mapping read.
type Choices<T> = [(&'static str, T)];

const BDOT_LAWS: [(&str, BdotLaw); 3] = [
    ("paper", BdotLaw::Paper),
    ("sign", BdotLaw::Sign),
    ("proportional", BdotLaw::Proportional),
];
const FIELD_MODELS: [(&str, FieldModel); 2] =
    [("hold", FieldModel::Hold), ("predict", FieldModel::Predict)];
const APPLY_INPUTS: [(&str, ApplyInput); 2] = [
    ("updated", ApplyInput::Updated),
    ("previous", ApplyInput::Previous),
];
const RECOVERY_MODES: [(&str, RecoveryMode); 2] = [
    ("resolve", RecoveryMode::Resolve),
    ("off", RecoveryMode::Off),
];
const JACOBIANS: [(&str, Jacobian); 2] = [
    ("difference", Jacobian::Difference),
    ("analytic", Jacobian::Analytic),
];
const PRECISIONS: [(&str, MpcPrecision); 2] =
    [("f64", MpcPrecision::F64), ("f32", MpcPrecision::F32)];

/// The name of `v` in `table` (every value of the core's enums has one: the tables list
/// them all; "" would only show in a written-out default, never as a chosen value).
fn name_of<T: PartialEq>(table: &Choices<T>, v: T) -> &'static str {
    table.iter().find(|(_, x)| *x == v).map_or("", |(n, _)| n)
}

/// The value `name` selects under `key`, or an error listing the names.
fn choose<T: Copy>(key: &'static str, table: &Choices<T>, name: &str) -> Result<T, ConfigError> {
    if let Some((_, v)) = table.iter().find(|(n, _)| *n == name) {
        return Ok(*v);
    }
    let mut names = String::new();
    for (i, (n, _)) in table.iter().enumerate() {
        if i > 0 {
            names.push_str(if i + 1 == table.len() { " or " } else { ", " });
        }
        names.push_str(&format!("{n:?}"));
    }
    Err(ConfigError::Value {
        key,
        why: format!("must be {names}, got {name:?}"),
    })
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
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// The attitude and gyro-bias estimator (`[flight.estimator]`); `None`: off, the
    /// controllers see the measured rates.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub estimator: Option<EstimatorConfig>,
    /// When the node declares itself detumbled (`[flight.declare]`).
    pub declare: DeclareSettings,
    /// The MPC's law while its gyro is lost (`flight.gyro_fallback`).
    pub gyro_fallback: GyroFallback,
}

/// Default of `flight.step_deadline_ms`: generous for a loaded 2-core machine; only waited
/// out when frames are lost.
const DEFAULT_STEP_DEADLINE_MS: f64 = 200.0;

impl Default for FlightConfig {
    fn default() -> Self {
        Self {
            controller: ControllerChoice::Mpc,
            bdot: BdotSettings::default(),
            mpc: MpcSettings::default(),
            mpc_precision: MpcPrecision::F32,
            // Two and a half control periods: one lost frame is bridged with the held sample.
            max_sample_age_s: 0.25,
            step_deadline_s: DEFAULT_STEP_DEADLINE_MS / 1000.0,
            // 100 control periods, 5 x the harness's lockstep command timeout (2 s): only a
            // plant that stopped or a bus that lost everything is this quiet.
            peer_timeout_s: 10.0,
            // Time to start the plant by hand after the OBC (scripts use --ready-file instead).
            wait_start_s: 60.0,
            schedule: None,
            estimator: None,
            declare: DeclareSettings::default(),
            gyro_fallback: GyroFallback::Off,
        }
    }
}

/// The range of every real-valued setting, and why. The node's own bounds keep a value from
/// overflowing a `Duration` or an `Instant` (a panic) or making an endless wait; the control
/// laws' keep each value physically meaningful, so that no accepted setting gives NaN steps
/// (`m_max_am2 = 1e308` squares to inf, `alpha = 1e300` times Tf overflows).
pub mod limits {
    /// `flight.max_sample_age_s`: an hour (beyond it the staleness check means nothing).
    pub const MAX_SAMPLE_AGE_S: f64 = 3600.0;
    /// `flight.step_deadline_ms`: 10 s for one step's frames.
    pub const STEP_DEADLINE_MS: f64 = 10_000.0;
    /// `flight.peer_timeout_s`: an hour.
    pub const PEER_TIMEOUT_S: f64 = 3600.0;
    /// `flight.wait_start_s`: a day.
    pub const WAIT_START_S: f64 = 86_400.0;

    /// A range `lo..=hi` of a finite real (`lo` itself excluded when `lo_open`), with the
    /// reason for it that an error quotes.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct Range {
        /// Lower end.
        pub lo: f64,
        /// `lo` itself is out of range.
        pub lo_open: bool,
        /// Upper end (in range).
        pub hi: f64,
        /// Why these ends.
        pub why: &'static str,
    }

    impl Range {
        /// `(lo, hi]`.
        pub const fn above(lo: f64, hi: f64, why: &'static str) -> Self {
            Self {
                lo,
                lo_open: true,
                hi,
                why,
            }
        }

        /// `[lo, hi]`.
        pub const fn from(lo: f64, hi: f64, why: &'static str) -> Self {
            Self {
                lo,
                lo_open: false,
                hi,
                why,
            }
        }

        /// Whether `x` is finite and in range.
        pub fn contains(&self, x: f64) -> bool {
            x.is_finite() && (x > self.lo || (!self.lo_open && x == self.lo)) && x <= self.hi
        }
    }

    /// `flight.max_sample_age_s`, s.
    pub const SAMPLE_AGE: Range = Range::above(
        0.0,
        MAX_SAMPLE_AGE_S,
        "an hour: beyond it the staleness check means nothing",
    );
    /// `flight.step_deadline_ms`, ms.
    pub const STEP_DEADLINE: Range =
        Range::above(0.0, STEP_DEADLINE_MS, "10 s for one step's frames");
    /// `flight.peer_timeout_s`, s.
    pub const PEER_TIMEOUT: Range = Range::above(0.0, PEER_TIMEOUT_S, "an hour of silence");
    /// `flight.wait_start_s`, s.
    pub const WAIT_START: Range = Range::above(0.0, WAIT_START_S, "a day");
    /// `flight.declare.threshold_deg_s`, deg/s.
    pub const DECLARE_THRESHOLD_DEG_S: Range = Range::above(
        0.0,
        10.0,
        "a detumbled CubeSat turns below ~1 deg/s; above 10 deg/s nothing is detumbled",
    );
    /// `flight.declare.smoothing_s`, s.
    pub const DECLARE_SMOOTHING_S: Range = Range::from(
        0.0,
        600.0,
        "the rates decay over minutes: a longer smoothing lags the truth by more than that",
    );
    /// `flight.declare.dwell_s`, s.
    pub const DECLARE_DWELL_S: Range = Range::from(0.0, 86_400.0, "a day");

    /// Dipole limit (`flight.bdot.m_max_am2`, `flight.mpc.m_max_am2`), A m^2.
    pub const M_MAX_AM2: Range = Range::from(
        1e-3,
        100.0,
        "a CubeSat torquer gives ~0.1-1 A m^2 (the paper's case 10), 100 is a large spacecraft's; below 1e-3 no torquer, and the square stays well inside f32",
    );
    /// `flight.bdot.gain_am2_per_t_s`, A m^2 per T/s.
    pub const BDOT_GAIN: Range = Range::above(
        0.0,
        1e12,
        "|B'| is ~1e-6 T/s in a tumble and below 1e-10 T/s magnetometer noise: a larger gain saturates on noise, the sign law",
    );
    /// `flight.bdot.filter_tau_s`, s.
    pub const BDOT_FILTER_TAU_S: Range = Range::from(
        0.0,
        600.0,
        "the field turns ~2 rev per 90-min orbit and a tumble in seconds: a longer low-pass averages B' away",
    );
    /// `flight.mpc.tf_s`, s.
    pub const MPC_TF_S: Range = Range::from(
        1e-2,
        600.0,
        "the paper's 25 s; below 10 ms the horizon predicts nothing a 0.1-s loop acts on, above 10 min the held-field model is meaningless",
    );
    /// `flight.mpc.alpha`, 1/s.
    pub const MPC_ALPHA: Range = Range::from(
        1e-4,
        100.0,
        "at 1e-4 1/s the horizon needs 12.8 h to reach 99 % of Tf; at 100 1/s it is there within a period, faster changes nothing",
    );
    /// `flight.mpc.zeta`, 1/s.
    pub const MPC_ZETA: Range = Range::above(
        0.0,
        1000.0,
        "zeta dt = 1 is dead-beat, above 2 the Euler update diverges: 1000 1/s is that at a 2-ms period",
    );
    /// `flight.mpc.h`, s.
    pub const MPC_H: Range = Range::from(
        1e-12,
        1e-2,
        "the forward difference of F: below 1e-12 rounding noise in f64, above 1e-2 truncation error",
    );
    /// `flight.mpc.r1`, `flight.mpc.r2`.
    pub const MPC_R: Range = Range::from(
        1e-9,
        1e6,
        "the paper's R2 = 1e-5; below 1e-9 the weight is 0 next to the others (R2 = 0 lets v vanish), above 1e6 it swamps the rate weights in f32",
    );
    /// Each of `flight.mpc.q1`, `flight.mpc.q2`.
    pub const MPC_Q: Range = Range::from(
        0.0,
        1e6,
        "the default Qx is 10^3.5; above 1e6 a weight swamps the others in f32",
    );
    /// `flight.mpc.switch_threshold_deg_s`, deg/s.
    pub const SWITCH_THRESHOLD_DEG_S: Range = Range::above(
        0.0,
        1000.0,
        "the paper's 0.1 deg/s; the gyro screening limit is 20 rad/s (1146 deg/s): a threshold above is never crossed",
    );
    /// `flight.mpc.hysteresis_deg_s`, deg/s.
    pub const HYSTERESIS_DEG_S: Range = Range::from(
        0.0,
        1000.0,
        "as the threshold: a band above the gyro screening limit is never left",
    );
    /// Each of `flight.mpc.inertia_kg_m2`, kg m^2.
    pub const INERTIA_KG_M2: Range = Range::from(
        1e-4,
        1e3,
        "a 1U CubeSat is ~2e-3 kg m^2, the paper's 3U ~0.03; 1e3 is a 1-t spacecraft",
    );
}

/// `x` if it lies in `r`, else an error naming `key`.
fn check(key: &'static str, x: f64, r: limits::Range) -> Result<f64, ConfigError> {
    if r.contains(x) {
        return Ok(x);
    }
    let why = if !x.is_finite() || x < r.lo || (r.lo_open && x == r.lo) {
        let op = if r.lo_open { ">" } else { ">=" };
        format!(
            "must be a finite number {op} {:?}, got {x:?} ({})",
            r.lo, r.why
        )
    } else {
        format!("must be at most {:?}, got {x:?} ({})", r.hi, r.why)
    };
    Err(ConfigError::Value { key, why })
}

/// Every element of `v` in `r`, else an error naming `key` and the whole value.
fn check_all(key: &'static str, v: &[f64; 3], r: limits::Range) -> Result<(), ConfigError> {
    match v.iter().find(|x| !r.contains(**x)) {
        Some(&x) => Err(ConfigError::Value {
            key,
            why: match check(key, x, r) {
                Err(ConfigError::Value { why, .. }) => format!("{v:?}: element {why}"),
                _ => format!("{v:?}"),
            },
        }),
        None => Ok(()),
    }
}

/// `x` in `lo..=hi`, else an error naming `key`.
fn check_count(key: &'static str, x: usize, lo: usize, hi: usize) -> Result<usize, ConfigError> {
    if (lo..=hi).contains(&x) {
        Ok(x)
    } else {
        Err(ConfigError::Value {
            key,
            why: format!("must be in {lo}..={hi}, got {x}"),
        })
    }
}

/// Upper bound of `flight.mpc.max_residual_evals`.
pub const MAX_RESIDUAL_EVALS: usize = 64;

/// A controller of one compiled size, from its settings.
type Build = fn(MpcSettings) -> Box<dyn Controller + Send>;

/// One compiled MPC size (static memory for horizon `n` and `k_max` GMRES iterations) and
/// its constructors in either precision.
#[derive(Debug, Clone, Copy)]
pub struct MpcSize {
    /// Horizon steps N.
    pub n: usize,
    /// GMRES iterations k_max.
    pub k_max: usize,
    f32: Build,
    f64: Build,
}

impl MpcSize {
    const fn of<const N: usize, const K: usize>() -> Self {
        fn f32<const N: usize, const K: usize>(s: MpcSettings) -> Box<dyn Controller + Send> {
            Box::new(flight_core::mpc::single::Mpc::<N, K>::new(s))
        }
        fn f64<const N: usize, const K: usize>(s: MpcSettings) -> Box<dyn Controller + Send> {
            Box::new(flight_core::mpc::Mpc::<N, K>::new(s))
        }
        Self {
            n: N,
            k_max: K,
            f32: f32::<N, K>,
            f64: f64::<N, K>,
        }
    }
}

/// The compiled (N, k_max) sizes: the one list that `flight.mpc.n`/`k_max` are checked
/// against and that [`FlightConfig::build_controller`] builds from.
pub const SIZES: [MpcSize; 9] = [
    MpcSize::of::<5, 3>(),
    MpcSize::of::<5, 5>(),
    MpcSize::of::<10, 3>(),
    MpcSize::of::<10, 5>(),
    MpcSize::of::<10, 10>(),
    MpcSize::of::<20, 5>(),
    MpcSize::of::<20, 10>(),
    MpcSize::of::<50, 5>(),
    MpcSize::of::<50, 10>(),
];

/// The size of the flight default (`flight_core::mpc::DEFAULT_N`, `DEFAULT_K`; one of
/// [`SIZES`], a test checks).
const DEFAULT_SIZE: MpcSize = MpcSize::of::<DEFAULT_N, DEFAULT_K>();

/// The compiled size for (n, k_max), if there is one.
pub fn mpc_size(n: usize, k_max: usize) -> Option<MpcSize> {
    SIZES.iter().copied().find(|z| (z.n, z.k_max) == (n, k_max))
}

impl FlightToml {
    /// Checks every value, naming the first bad key: each real against its [`limits`] range
    /// (NaN and inf refused), each name against its list, the rules between keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            "flight.max_sample_age_s",
            self.max_sample_age_s,
            limits::SAMPLE_AGE,
        )?;
        let deadline_ms = check(
            "flight.step_deadline_ms",
            self.step_deadline_ms,
            limits::STEP_DEADLINE,
        )?;
        let peer = check(
            "flight.peer_timeout_s",
            self.peer_timeout_s,
            limits::PEER_TIMEOUT,
        )?;
        if peer <= deadline_ms / 1000.0 {
            return Err(ConfigError::Value {
                key: "flight.peer_timeout_s",
                why: format!(
                    "must be longer than flight.step_deadline_ms ({} s), got {peer} s",
                    deadline_ms / 1000.0
                ),
            });
        }
        check("flight.wait_start_s", self.wait_start_s, limits::WAIT_START)?;
        if let Some(s) = &self.schedule {
            s.validate()?;
        }
        self.bdot.validate()?;
        self.estimator.config()?;
        self.declare.settings()?;
        self.mpc.validate()
    }
}

impl ScheduleToml {
    /// Checks the cycle and its measure phase.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let cycle = self.cycle_periods;
        if !(2..=600).contains(&cycle) {
            return Err(ConfigError::Value {
                key: "flight.schedule.cycle_periods",
                why: format!("must be in 2..=600, got {cycle}"),
            });
        }
        let blank = self.blank_periods;
        if !(1..cycle).contains(&blank) {
            return Err(ConfigError::Value {
                key: "flight.schedule.blank_periods",
                why: format!(
                    "must be in 1..{cycle} (at least one measure and one actuate period per cycle of flight.schedule.cycle_periods), got {blank}"
                ),
            });
        }
        Ok(())
    }
}

impl BdotToml {
    /// Checks the law's name and its reals.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.settings(BdotSettings::default()).map(|_| ())
    }

    /// `base` with this table's values, checked.
    fn settings(&self, base: BdotSettings) -> Result<BdotSettings, ConfigError> {
        Ok(BdotSettings {
            law: choose("flight.bdot.law", &BDOT_LAWS, &self.law)?,
            m_max: check("flight.bdot.m_max_am2", self.m_max_am2, limits::M_MAX_AM2)?,
            gain_am2_per_t_s: check(
                "flight.bdot.gain_am2_per_t_s",
                self.gain_am2_per_t_s,
                limits::BDOT_GAIN,
            )?,
            filter_tau_s: check(
                "flight.bdot.filter_tau_s",
                self.filter_tau_s,
                limits::BDOT_FILTER_TAU_S,
            )?,
            ..base
        })
    }
}

impl MpcToml {
    /// Checks the size, every real, every name, and that a recovery's Newton iteration fits
    /// the per-update budget.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.settings(MpcSettings::default()).map(|_| ())
    }

    /// The precision named, checked.
    pub fn precision(&self) -> Result<MpcPrecision, ConfigError> {
        choose("flight.mpc.precision", &PRECISIONS, &self.precision)
    }

    /// `base` with this table's values, checked.
    fn settings(&self, base: MpcSettings) -> Result<MpcSettings, ConfigError> {
        if mpc_size(self.n, self.k_max).is_none() {
            let sizes: Vec<_> = SIZES.iter().map(|z| (z.n, z.k_max)).collect();
            return Err(ConfigError::Value {
                key: "flight.mpc.n",
                why: format!(
                    "(n, k_max) = ({}, {}) is not a compiled size; choose one of {sizes:?}",
                    self.n, self.k_max
                ),
            });
        }
        let mut s = MpcSettings {
            n: self.n,
            k_max: self.k_max,
            tf_s: check("flight.mpc.tf_s", self.tf_s, limits::MPC_TF_S)?,
            alpha: check("flight.mpc.alpha", self.alpha, limits::MPC_ALPHA)?,
            zeta: check("flight.mpc.zeta", self.zeta, limits::MPC_ZETA)?,
            h: check("flight.mpc.h", self.h, limits::MPC_H)?,
            r1: check("flight.mpc.r1", self.r1, limits::MPC_R)?,
            r2: check("flight.mpc.r2", self.r2, limits::MPC_R)?,
            ..base
        };
        check_all("flight.mpc.q1", &self.q1, limits::MPC_Q)?;
        check_all("flight.mpc.q2", &self.q2, limits::MPC_Q)?;
        (s.q1, s.q2) = (self.q1, self.q2);
        if let Some(x) = self.switch_threshold_deg_s {
            let key = "flight.mpc.switch_threshold_deg_s";
            s.switch_threshold_rad_s = check(key, x, limits::SWITCH_THRESHOLD_DEG_S)?.to_radians();
        }
        if let Some(x) = self.hysteresis_deg_s {
            let key = "flight.mpc.hysteresis_deg_s";
            s.hysteresis_rad_s = check(key, x, limits::HYSTERESIS_DEG_S)?.to_radians();
        }
        s.field_model = choose("flight.mpc.field_model", &FIELD_MODELS, &self.field_model)?;
        s.m_max = check("flight.mpc.m_max_am2", self.m_max_am2, limits::M_MAX_AM2)?;
        s.apply = choose("flight.mpc.apply", &APPLY_INPUTS, &self.apply)?;
        s.recovery = choose("flight.mpc.recovery", &RECOVERY_MODES, &self.recovery)?;
        self.budget(&mut s)?;
        s.jacobian = choose("flight.mpc.jacobian", &JACOBIANS, &self.jacobian)?;
        if s.jacobian == Jacobian::Difference && self.precision()? == MpcPrecision::F32 {
            return Err(ConfigError::Value {
                key: "flight.mpc.jacobian",
                why: "\"difference\" with precision = \"f32\": forward differences \
                      with step h are rounding noise in f32; use \"analytic\""
                    .into(),
            });
        }
        check_all(
            "flight.mpc.inertia_kg_m2",
            &self.inertia_kg_m2,
            limits::INERTIA_KG_M2,
        )?;
        s.inertia = self.inertia_kg_m2;
        Ok(s)
    }

    /// The per-update budget and the recovery's effort into `s`, checked: one Newton
    /// iteration of a recovery must fit the budget.
    fn budget(&self, s: &mut MpcSettings) -> Result<(), ConfigError> {
        // One GMRES iteration; below k_max + 3 the continuation is cut to budget - 3.
        let evals_lo = 4;
        s.max_residual_evals = check_count(
            "flight.mpc.max_residual_evals",
            self.max_residual_evals,
            evals_lo,
            MAX_RESIDUAL_EVALS,
        )?;
        s.recovery_sweeps = check_count("flight.mpc.recovery_sweeps", self.recovery_sweeps, 1, 10)?;
        s.recovery_newton_iters = check_count(
            "flight.mpc.recovery_newton_iters",
            self.recovery_newton_iters,
            1,
            50,
        )?;
        s.recovery_gmres_restarts = check_count(
            "flight.mpc.recovery_gmres_restarts",
            self.recovery_gmres_restarts,
            1,
            8,
        )?;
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
        Ok(())
    }
}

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

    /// The settings a parsed table gives, every value checked ([`FlightToml::validate`]).
    pub fn from_toml(t: FlightToml) -> Result<Self, ConfigError> {
        t.validate()?;
        let d = Self::default();
        Ok(Self {
            controller: t.controller,
            bdot: t.bdot.settings(d.bdot)?,
            mpc: t.mpc.settings(d.mpc)?,
            mpc_precision: t.mpc.precision()?,
            max_sample_age_s: t.max_sample_age_s,
            step_deadline_s: t.step_deadline_ms / 1000.0,
            peer_timeout_s: t.peer_timeout_s,
            wait_start_s: t.wait_start_s,
            schedule: t.schedule.map(|s| Schedule {
                cycle_periods: s.cycle_periods,
                blank_periods: s.blank_periods,
            }),
            estimator: t.estimator.config()?,
            declare: t.declare.settings()?,
            gyro_fallback: t.gyro_fallback,
        })
    }

    /// Sets `flight.wait_start_s` (also the `flight` binary's `--wait-start-s`), checked.
    pub fn set_wait_start_s(&mut self, v: Option<f64>) -> Result<(), ConfigError> {
        if let Some(x) = v {
            self.wait_start_s = check("flight.wait_start_s", x, limits::WAIT_START)?;
        }
        Ok(())
    }

    /// The B-dot that runs while the MPC's gyro is lost (`None`: MPC with the fallback off,
    /// or B-dot itself, which needs no gyro); its limit as [`Self::build_controller`]'s.
    pub fn build_fallback(&self) -> Option<flight_core::bdot::Bdot> {
        if self.controller != ControllerChoice::Mpc || self.gyro_fallback == GyroFallback::Off {
            return None;
        }
        let mut b = self.bdot;
        if let Some(s) = self.schedule {
            b.m_max *= s.duty();
        }
        Some(flight_core::bdot::Bdot::new(b))
    }

    /// The configured controller, sized by (N, k_max), in the configured precision. With a
    /// schedule its dipole limit is the torquer's times the duty: the mean a cycle can deliver.
    pub fn build_controller(&self) -> Box<dyn Controller + Send> {
        use flight_core::bdot::Bdot;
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
                // from_toml admits only SIZES; a FlightConfig built by hand (its fields are
                // public) with another (n, k_max) gets the flight default's size, which the
                // controller then reports as its own.
                let size = mpc_size(s.n, s.k_max).unwrap_or(DEFAULT_SIZE);
                match self.mpc_precision {
                    MpcPrecision::F32 => (size.f32)(s),
                    MpcPrecision::F64 => (size.f64)(s),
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
                "[declare]\nthreshold_deg_s = 0",
                "flight.declare.threshold_deg_s",
            ),
            ("[declare]\nsmoothing_s = -1", "flight.declare.smoothing_s"),
            ("[declare]\ndwell_s = inf", "flight.declare.dwell_s"),
            (
                "[declare]\nwithdraw_deg_s = 0.05",
                "flight.declare.withdraw_deg_s",
            ),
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

    #[test]
    fn absent_keys_give_exactly_the_defaults() {
        // An empty file, empty tables, and every default written out are the defaults, bit
        // for bit (the degree keys left out keep the core's radian values).
        for text in [
            "",
            "[bdot]\n[mpc]",
            "controller = \"mpc\"\nstep_deadline_ms = 200",
        ] {
            assert_eq!(
                FlightConfig::from_toml_str(text).unwrap(),
                FlightConfig::default(),
                "{text:?}"
            );
        }
        assert!(FlightToml::default().validate().is_ok());
        assert!(SIZES
            .iter()
            .any(|z| (z.n, z.k_max) == (DEFAULT_SIZE.n, DEFAULT_SIZE.k_max)));
        // Each choice list names every value of its enum once, in both directions.
        assert_eq!(
            choose("k", &FIELD_MODELS, name_of(&FIELD_MODELS, FieldModel::Hold)).unwrap(),
            FieldModel::Hold
        );
        let e = choose("flight.bdot.law", &BDOT_LAWS, "magic")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("must be \"paper\", \"sign\" or \"proportional\", got \"magic\""),
            "{e}"
        );
    }

    #[test]
    fn every_compiled_size_builds_a_controller_of_its_size() {
        for z in SIZES {
            for p in ["f32", "f64"] {
                let text = format!(
                    "[mpc]\nn = {}\nk_max = {}\nprecision = \"{p}\"",
                    z.n, z.k_max
                );
                let c = FlightConfig::from_toml_str(&text).unwrap();
                let mut ctrl = c.build_controller();
                let mut o = flight_core::Output::ZERO;
                for k in 0..3 {
                    o = ctrl.update(&flight_core::Measurement {
                        t_s: 0.1 * k as f64,
                        omega_rad_s: [0.1, 0.1, 0.1],
                        b_body_t: [2e-5, -1e-5, 3e-5],
                    });
                }
                // The continuation uses min(k_max, budget - 3) GMRES iterations: k_max here.
                assert_eq!(
                    usize::from(o.gmres_iterations),
                    z.k_max.min(10),
                    "{text}: {o:?}"
                );
            }
        }
        let e = FlightConfig::from_toml_str("[mpc]\nn = 20\nk_max = 3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("flight.mpc.n") && e.contains("(20, 10)"), "{e}");
    }

    #[test]
    fn reals_that_cannot_work_are_refused_naming_their_key() {
        let keys = [
            "bdot.m_max_am2",
            "bdot.gain_am2_per_t_s",
            "bdot.filter_tau_s",
            "mpc.tf_s",
            "mpc.alpha",
            "mpc.zeta",
            "mpc.h",
            "mpc.r1",
            "mpc.r2",
            "mpc.switch_threshold_deg_s",
            "mpc.hysteresis_deg_s",
            "mpc.m_max_am2",
        ];
        for key in keys {
            let (table, name) = key.split_once('.').unwrap();
            for v in ["1e308", "1e300", "inf", "-inf", "nan", "-1"] {
                let text = format!("[{table}]\n{name} = {v}");
                let e = FlightConfig::from_toml_str(&text).unwrap_err().to_string();
                assert!(e.contains(&format!("flight.{key}:")), "{text}: {e}");
            }
        }
        for key in ["mpc.q1", "mpc.q2", "mpc.inertia_kg_m2"] {
            let (table, name) = key.split_once('.').unwrap();
            for v in ["1e308", "1e300", "inf", "nan", "-1"] {
                let text = format!("[{table}]\n{name} = [1e-2, {v}, 1e-2]");
                let e = FlightConfig::from_toml_str(&text).unwrap_err().to_string();
                assert!(e.contains(&format!("flight.{key}:")), "{text}: {e}");
            }
        }
        // The message says the range and why.
        let e = FlightConfig::from_toml_str("[mpc]\nm_max_am2 = 1e308")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("must be at most 100.0, got 1e308") && e.contains("CubeSat torquer"),
            "{e}"
        );
        // The ends are in range (closed) or out (open).
        let c = FlightConfig::from_toml_str(
            "[mpc]\nm_max_am2 = 100\nalpha = 1e-4\nh = 1e-2\nq1 = [0, 0, 1e6]\n[bdot]\nm_max_am2 = 1e-3\nfilter_tau_s = 0",
        )
        .unwrap();
        assert_eq!(
            (c.mpc.m_max, c.mpc.alpha, c.bdot.m_max),
            (100.0, 1e-4, 1e-3)
        );
        for text in ["[mpc]\nzeta = 0", "[bdot]\ngain_am2_per_t_s = 0"] {
            assert!(FlightConfig::from_toml_str(text).is_err(), "{text}");
        }
        // Settings within the limits run: no NaN from the largest dipole limit and alpha.
        let c = FlightConfig::from_toml_str("[mpc]\nm_max_am2 = 100\nalpha = 100").unwrap();
        let mut ctrl = c.build_controller();
        for k in 0..5 {
            let o = ctrl.update(&flight_core::Measurement {
                t_s: 0.1 * k as f64,
                omega_rad_s: [0.1, 0.1, 0.1],
                b_body_t: [2e-5, -1e-5, 3e-5],
            });
            assert!(o.f_norm.is_finite() && o.v.is_finite(), "{o:?}");
        }
    }
}
