//! What the plant did over a run ([`PlantReport`]) and its `plant_report.json`.

use crate::end::RunEnd;
use protocol::checker::Counts;

/// When the angular rates first fell, and stayed, below a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DetumbleStats {
    /// Threshold, rad/s.
    pub threshold_rad_s: f64,
    /// Start of the current stretch with |w_x| below the threshold, s.
    pub x_below_since_s: Option<f64>,
    /// Start of the current stretch with all |w_i| below the threshold, s.
    pub all_below_since_s: Option<f64>,
    /// Largest |w_i| seen per axis, rad/s.
    pub peak_rad_s: [f64; 3],
    /// Rates at the end, rad/s.
    pub final_rad_s: [f64; 3],
}

impl DetumbleStats {
    pub(super) fn update(&mut self, t: f64, w: [f64; 3]) {
        for (p, x) in self.peak_rad_s.iter_mut().zip(w) {
            *p = p.max(x.abs());
        }
        self.final_rad_s = w;
        let thr = self.threshold_rad_s;
        self.x_below_since_s = if w[0].abs() < thr {
            self.x_below_since_s.or(Some(t))
        } else {
            None
        };
        self.all_below_since_s = if w.iter().all(|x| x.abs() < thr) {
            self.all_below_since_s.or(Some(t))
        } else {
            None
        };
    }
}

/// What the plant did over a run.
#[derive(Debug, Clone, Default)]
pub struct PlantReport {
    /// Control steps simulated.
    pub steps: u64,
    /// Simulated time at the end, s.
    pub sim_time_s: f64,
    /// Frames sent.
    pub frames_sent: u64,
    /// Frames received (all, before checking).
    pub frames_received: u64,
    /// Verdict counts of the E2E checker.
    pub checker: Counts,
    /// Commands applied in their own step.
    pub commands_on_time: u64,
    /// Commands for the previous tick (real time: applied if the step's own command has not
    /// arrived yet, else ignored; lockstep: ignored).
    pub commands_late: u64,
    /// Commands that passed the checker but echo neither the current nor the previous tick
    /// (a foreign node, or a board echoing the wrong tick): never applied.
    pub commands_foreign_tick: u64,
    /// Steps with no command of their own.
    pub commands_missed: u64,
    /// DipoleCommand frames (id 0x010) the E2E checker rejected (also in `checker`).
    pub commands_rejected: u64,
    /// Steps in which the actuator's watchdog had zeroed the dipole.
    pub actuator_timeout_steps: u64,
    /// Transient bus errors survived.
    pub bus_errors: u64,
    /// Detumble statistics from the true rates.
    pub detumble: DetumbleStats,
    /// The flight software's own detumble decisions (FlightStatus), beside the true rates.
    pub declaration: super::DeclarationStats,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// The steps' wall-clock timing: Sync lateness (real time) and answer latency.
    pub timing: super::StepTiming,
    /// How the run ended (complete, interrupted, diverged).
    pub end: RunEnd,
}

/// The contents of `plant_report.json` (field names are an interface: scripts read them).
#[derive(Debug, Clone, serde::Serialize)]
struct ReportJson {
    /// "complete", "interrupted" or "diverged" ([`RunEnd::status`]).
    status: &'static str,
    /// Why it did not complete, for people (absent when complete).
    #[serde(skip_serializing_if = "Option::is_none")]
    status_detail: Option<String>,
    steps: u64,
    sim_time_s: f64,
    frames_sent: u64,
    frames_received: u64,
    frames_rejected: u32,
    /// The checker's verdicts (`Counts::rejected_by_reason`; keys sorted).
    frames_rejected_by_reason: serde_json::Map<String, serde_json::Value>,
    frames_lost: u32,
    commands_on_time: u64,
    commands_late: u64,
    commands_foreign_tick: u64,
    commands_missed: u64,
    commands_rejected: u64,
    actuator_timeout_steps: u64,
    bus_errors: u64,
    detumble_x_s: Option<f64>,
    detumble_all_s: Option<f64>,
    /// The flight software's declaration against the truth.
    declaration: super::Declaration,
    wall_time_s: f64,
    /// Real time: how late each Sync left against its schedule (null in lockstep).
    sync_lateness_us: Option<super::Percentiles>,
    /// From each Sync to its step's command (null when none was answered).
    answer_latency_us: Option<super::Percentiles>,
}

impl PlantReport {
    /// The flight software's declaration judged against the true detumble time.
    pub fn declaration(&self) -> super::Declaration {
        self.declaration.judge(self.detumble.all_below_since_s)
    }

    /// `plant_report.json`: one JSON object, with the rejected frames also split by the
    /// checker's verdict (`frames_rejected_by_reason`).
    pub fn to_json(&self) -> String {
        let r = ReportJson {
            status: self.end.status(),
            status_detail: self.end.describe(),
            steps: self.steps,
            sim_time_s: self.sim_time_s,
            frames_sent: self.frames_sent,
            frames_received: self.frames_received,
            frames_rejected: self.checker.rejected(),
            frames_rejected_by_reason: self
                .checker
                .rejected_by_reason()
                .iter()
                .map(|(k, n)| (k.to_string(), (*n).into()))
                .collect(),
            frames_lost: self.checker.lost,
            commands_on_time: self.commands_on_time,
            commands_late: self.commands_late,
            commands_foreign_tick: self.commands_foreign_tick,
            commands_missed: self.commands_missed,
            commands_rejected: self.commands_rejected,
            actuator_timeout_steps: self.actuator_timeout_steps,
            bus_errors: self.bus_errors,
            detumble_x_s: self.detumble.x_below_since_s,
            detumble_all_s: self.detumble.all_below_since_s,
            declaration: self.declaration(),
            wall_time_s: self.wall_time_s,
            sync_lateness_us: self.timing.sync_lateness(),
            answer_latency_us: self.timing.answer_latency(),
        };
        // Serialising plain numbers and options cannot fail.
        serde_json::to_string(&r).unwrap_or_default() + "\n"
    }
}
