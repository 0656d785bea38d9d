//! The fields an expectation may name: taken from the serializers of the structs that write
//! each file (a sample value serialized, its keys walked), so the list cannot drift from them.

use super::spec::Kind;
use crate::ensemble;
use crate::mcu::{ClockCheck, McuTiming};
use crate::replay::ReplayReport;
use crate::run::{RunOptions, Summary};
use flight::{ControllerChoice, FlightReport};
use plant::node::{Percentiles, PlantReport};
use serde_json::Value;

/// The fields of one kind of case's JSON file: a sample of it, and the keys below which any
/// path is taken (free-form values such as the scenario).
#[derive(Debug, Clone)]
pub struct Fields {
    /// The file's name, for messages.
    pub file: &'static str,
    sample: Value,
    free: &'static [&'static str],
}

impl Fields {
    /// Whether `path` (dotted) names a field of the file; if not, why.
    pub fn check(&self, path: &str) -> Result<(), String> {
        let mut node = &self.sample;
        let mut walked = Vec::new();
        for part in path.split('.') {
            if walked.is_empty() && self.free.contains(&part) {
                return Ok(());
            }
            let Some(next) = node.as_object().and_then(|o| o.get(part)) else {
                let here = if walked.is_empty() {
                    self.file.to_string()
                } else {
                    format!("{} in {}", walked.join("."), self.file)
                };
                return Err(format!("unknown field `{path}`: {here} has {}", keys(node)));
            };
            walked.push(part);
            node = next;
        }
        Ok(())
    }
}

fn keys(v: &Value) -> String {
    match v.as_object() {
        Some(o) => o.keys().map(String::as_str).collect::<Vec<_>>().join(", "),
        None => "no fields below it (a value)".into(),
    }
}

/// The fields of the JSON file a case of `kind` writes (a run on SocketCAN: the plant's
/// plant_report.json).
pub fn known(kind: Kind, socketcan: bool) -> Fields {
    match kind {
        Kind::Run if socketcan => Fields {
            file: "plant_report.json",
            sample: plant_sample(),
            free: &[],
        },
        Kind::Run => Fields {
            file: "summary.json",
            sample: summary_sample(),
            free: &["scenario", "settings"],
        },
        Kind::Ensemble => Fields {
            file: "statistics.json",
            sample: serde_json::to_value(ensemble::stats(&[])).unwrap_or(Value::Null),
            free: &[],
        },
        Kind::Replay => Fields {
            file: "replay.json",
            sample: serde_json::to_value(ReplayReport::empty(String::new())).unwrap_or(Value::Null),
            free: &[],
        },
    }
}

const PERCENTILES: Percentiles = Percentiles {
    n: 0,
    median_us: 0,
    p99_us: 0,
    max_us: 0,
};

/// plant_report.json as the plant writes it, its timing percentiles present.
fn plant_sample() -> Value {
    let mut v: Value =
        serde_json::from_str(&PlantReport::default().to_json()).unwrap_or(Value::Null);
    let p = serde_json::to_value(PERCENTILES).unwrap_or(Value::Null);
    for k in ["sync_lateness_us", "answer_latency_us"] {
        v[k] = p.clone();
    }
    v
}

/// summary.json as a run writes it, every optional section present (the timing percentiles,
/// and the `mcu` section of `--flight mcu`).
fn summary_sample() -> Value {
    let opts = RunOptions::paper(ControllerChoice::Mpc);
    let mut s = Summary::from_reports(&opts, &PlantReport::default(), &FlightReport::default());
    s.sync_lateness_us = Some(PERCENTILES);
    s.answer_latency_us = Some(PERCENTILES);
    s.status_detail = Some(String::new());
    let mut v = s.to_json();
    v["mcu"] = serde_json::to_value(mcu_sample()).unwrap_or(Value::Null);
    v
}

fn mcu_sample() -> McuTiming {
    McuTiming {
        elf: String::new(),
        steps: 0,
        instructions_median: 0,
        instructions_worst: 0,
        worst_tick: 0,
        cycles_worst: [0; 2],
        cpi_range: [0.0; 2],
        deadline_s: 0.0,
        clocks: vec![ClockCheck {
            mhz: 0.0,
            worst_ms: 0.0,
            worst_share: 0.0,
            deadline_misses: 0,
        }],
        bridge_lines_rejected: 0,
        firmware_lines_rejected: 0,
        flight_fields: "",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_summary_fields_come_from_its_serializer() {
        let f = known(Kind::Run, false);
        for ok in [
            "detumble_all_s",
            "status",
            "frames_rejected",
            "answer_latency_us.p99_us",
            "final_rates_deg_s.x",
            "plant_checker",
            "mcu.instructions_worst",
            "scenario.sim.duration_s",
        ] {
            assert_eq!(f.check(ok), Ok(()), "{ok}");
        }
        let e = f.check("detumble_al_s").unwrap_err();
        assert!(
            e.contains("detumble_al_s") && e.contains("detumble_all_s"),
            "{e}"
        );
        assert!(f
            .check("answer_latency_us.p98_us")
            .unwrap_err()
            .contains("p99_us"));
        assert!(f.check("status.x").is_err());
    }

    #[test]
    fn ensemble_and_replay_fields_too() {
        assert_eq!(known(Kind::Ensemble, false).check("fraction"), Ok(()));
        assert!(known(Kind::Ensemble, false).check("fractoin").is_err());
        assert_eq!(known(Kind::Replay, false).check("mismatched"), Ok(()));
        assert_eq!(known(Kind::Replay, false).check("latency.p99_ms"), Ok(()));
        assert!(known(Kind::Replay, false).check("mismatches").is_err());
        let plant = known(Kind::Run, true);
        assert_eq!(plant.check("commands_missed"), Ok(()));
        assert_eq!(plant.check("answer_latency_us.p99_us"), Ok(()));
        assert!(plant
            .check("recoveries")
            .unwrap_err()
            .contains("plant_report.json"));
    }
}
