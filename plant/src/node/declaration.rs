//! The flight software's own detumble decision (FlightStatus `detumbled`), judged against the
//! true rates: the plant is the only node that knows them, and it hears every FlightStatus,
//! so this works for any board on the bus, ours or not.

use serde::{Deserialize, Serialize};

/// How far the declaration may be from the truth's detumble time and still agree, s (5 min:
/// a dwell and a smoothing of a minute or two, plus the rates' slow decay near the threshold).
pub const DECLARATION_TOLERANCE_S: f64 = 300.0;

/// A declaration made while some true |w_i| is above this many times the detumble threshold
/// is counted as unfounded (0.2 deg/s for the paper's 0.1).
pub const UNFOUNDED_FACTOR: f64 = 2.0;

/// What the FlightStatus frames said, step by step, beside the true rates.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DeclarationStats {
    /// FlightStatus frames heard (accepted by the checker).
    pub reports: u64,
    /// Of those, the ones with `detumbled` set.
    pub declared_reports: u64,
    /// First time a FlightStatus declared, s.
    pub first_s: Option<f64>,
    /// Start of the current stretch in which every FlightStatus declared, s.
    pub since_s: Option<f64>,
    /// Declaring reports while some true |w_i| was above [`UNFOUNDED_FACTOR`] x the threshold.
    pub unfounded_reports: u64,
    /// Largest true |w_i| at a declaring report, rad/s.
    pub max_true_rate_rad_s: f64,
}

impl DeclarationStats {
    /// Takes one FlightStatus's `detumbled` at simulated time `t_s`, with the true rates
    /// then and the detumble threshold (rad/s).
    pub fn note(&mut self, t_s: f64, declared: bool, true_w: [f64; 3], threshold_rad_s: f64) {
        self.reports += 1;
        if !declared {
            self.since_s = None;
            return;
        }
        self.declared_reports += 1;
        self.first_s.get_or_insert(t_s);
        self.since_s.get_or_insert(t_s);
        let w = true_w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        self.max_true_rate_rad_s = self.max_true_rate_rad_s.max(w);
        if w > UNFOUNDED_FACTOR * threshold_rad_s {
            self.unfounded_reports += 1;
        }
    }

    /// The verdict against the truth's detumble time (all |w_i| below the threshold from then
    /// to the end; `None`: not detumbled).
    pub fn judge(&self, truth_s: Option<f64>) -> Declaration {
        let held_s = self.since_s;
        let verdict = match (self.reports, truth_s, held_s) {
            (0, _, _) => Verdict::NotReported,
            (_, None, None) => Verdict::Agrees,
            (_, Some(_), None) => Verdict::Never,
            (_, None, Some(_)) => Verdict::Unfounded,
            (_, Some(t), Some(d)) if d < t - DECLARATION_TOLERANCE_S => Verdict::Early,
            (_, Some(t), Some(d)) if d > t + DECLARATION_TOLERANCE_S => Verdict::Late,
            _ => Verdict::Agrees,
        };
        Declaration {
            verdict,
            declared_s: held_s,
            first_declared_s: self.first_s,
            minus_truth_s: held_s.zip(truth_s).map(|(d, t)| d - t),
            reports: self.reports,
            declared_reports: self.declared_reports,
            unfounded_reports: self.unfounded_reports,
            max_true_rate_declared_deg_s: (self.declared_reports > 0)
                .then(|| self.max_true_rate_rad_s.to_degrees()),
        }
    }
}

/// The flight software's declaration against the truth (summary.json's `declaration`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Declared within [`DECLARATION_TOLERANCE_S`] of the truth's detumble time, or neither
    /// detumbled nor declared at the end.
    Agrees,
    /// Declared, and held to the end, more than the tolerance before the truth detumbled.
    Early,
    /// Declared more than the tolerance after the truth detumbled.
    Late,
    /// The truth detumbled; the flight software did not declare it (or not at the end).
    Never,
    /// Declared at the end while the truth had not detumbled.
    Unfounded,
    /// No FlightStatus frame was heard (a board that does not send it).
    NotReported,
}

impl Verdict {
    /// Its name in summary.json (`agrees`, `not_reported`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Agrees => "agrees",
            Verdict::Early => "early",
            Verdict::Late => "late",
            Verdict::Never => "never",
            Verdict::Unfounded => "unfounded",
            Verdict::NotReported => "not_reported",
        }
    }
}

/// The declaration's record in summary.json, ensemble lines and plant_report.json.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Declaration {
    /// The verdict (see [`Verdict`]).
    pub verdict: Verdict,
    /// Start of the declared stretch that lasts to the end, s (null: not declared at the end).
    pub declared_s: Option<f64>,
    /// First declaration of the run, s (it may have been withdrawn since).
    pub first_declared_s: Option<f64>,
    /// `declared_s` less the truth's detumble time (`detumble_all_s`), s.
    pub minus_truth_s: Option<f64>,
    /// FlightStatus frames heard.
    pub reports: u64,
    /// Of those, the ones that declared.
    pub declared_reports: u64,
    /// Declaring reports while some true |w_i| was above twice the threshold (0.2 deg/s).
    pub unfounded_reports: u64,
    /// Largest true |w_i| at a declaring report, deg/s (null: never declared).
    pub max_true_rate_declared_deg_s: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdict_names_are_the_json_ones() {
        use Verdict::*;
        for v in [Agrees, Early, Late, Never, Unfounded, NotReported] {
            assert_eq!(serde_json::to_value(v).unwrap(), v.name());
        }
    }

    const THR: f64 = 0.1 * core::f64::consts::PI / 180.0;

    fn run(declared_from: Option<f64>, truth_from: f64) -> DeclarationStats {
        let mut d = DeclarationStats::default();
        for k in 0..6000 {
            let t = k as f64;
            let w = if t >= truth_from {
                0.5 * THR
            } else {
                3.0 * THR
            };
            d.note(t, declared_from.is_some_and(|f| t >= f), [w, 0.0, 0.0], THR);
        }
        d
    }

    #[test]
    fn verdicts() {
        let v =
            |d: Option<f64>, truth: Option<f64>| run(d, truth.unwrap_or(1e9)).judge(truth).verdict;
        assert_eq!(v(Some(1100.0), Some(1000.0)), Verdict::Agrees);
        assert_eq!(v(Some(1400.0), Some(1000.0)), Verdict::Late);
        assert_eq!(v(Some(600.0), Some(1000.0)), Verdict::Early);
        assert_eq!(v(None, Some(1000.0)), Verdict::Never);
        assert_eq!(v(Some(1000.0), None), Verdict::Unfounded);
        assert_eq!(v(None, None), Verdict::Agrees);
        let silent = DeclarationStats::default().judge(Some(1.0));
        assert_eq!(silent.verdict, Verdict::NotReported);
    }

    #[test]
    fn unfounded_reports_are_counted_and_withdrawals_restart_the_stretch() {
        // Declared from 600 s while the truth is at 3x the threshold until 1000 s.
        let d = run(Some(600.0), 1000.0);
        assert_eq!(d.unfounded_reports, 400);
        assert!((d.max_true_rate_rad_s - 3.0 * THR).abs() < 1e-15);
        let mut d = run(Some(1100.0), 1000.0);
        d.note(6000.0, false, [0.0; 3], THR);
        d.note(6001.0, true, [0.0; 3], THR);
        let j = d.judge(Some(1000.0));
        assert_eq!(j.declared_s, Some(6001.0));
        assert_eq!(j.first_declared_s, Some(1100.0));
        assert_eq!(j.verdict, Verdict::Late);
        assert_eq!(j.minus_truth_s, Some(5001.0));
    }
}
