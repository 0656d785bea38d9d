//! Member K of an ensemble on its own: its run options rebuilt from the inputs its record
//! carries (the whole scenario as TOML, the flight settings' text, the controller), and the
//! rerun's results checked against the record.

use super::records::{self, differences};
use super::Record;
use crate::run::{RunOptions, Summary};
use clap::ValueEnum;
use flight::{ControllerChoice, FlightConfig};
use plant::scenario::Scenario;

/// The run options of member `k` (its index, as text from the command line), from its record
/// in `file`, and the record. The caller sets the output folder.
pub fn member_from_record(file: &std::path::Path, k: &str) -> Result<(RunOptions, Record), String> {
    let index: usize = k
        .parse()
        .map_err(|_| format!("--member FILE K: K must be a member index, got {k:?}"))?;
    let rec = records::find_member(file, index)?;
    let (Some(inputs), Some(info)) = (rec.inputs(), rec.ensemble()) else {
        return Err(format!(
            "{}: member {index}'s record has no inputs (written by an older version): rerun the ensemble",
            file.display()
        ));
    };
    let scenario = Scenario::from_toml_str(&inputs.scenario_toml)
        .map_err(|e| format!("member {index}'s recorded scenario: {e}"))?;
    let mut flight = match (&inputs.flight_settings_toml, &scenario.flight) {
        (Some(t), _) => FlightConfig::from_toml_str(t).map_err(|e| e.to_string())?,
        (None, Some(t)) => {
            FlightConfig::from_toml_str(&toml::to_string(t).map_err(|e| e.to_string())?)
                .map_err(|e| e.to_string())?
        }
        (None, None) => FlightConfig::default(),
    };
    flight.controller = <ControllerChoice as ValueEnum>::from_str(&info.controller, true)
        .map_err(|_| format!("member {index}: unknown controller {:?}", info.controller))?;
    check_record(&rec, &scenario).map_err(|e| {
        format!(
            "{}: member {index}'s record is not consistent: {e}",
            file.display()
        )
    })?;
    let opts = RunOptions {
        scenario,
        flight,
        ..RunOptions::paper(ControllerChoice::Mpc)
    };
    Ok((opts, rec))
}

/// Every setting a record states twice agrees with itself: the ensemble's settings with the
/// member's own scenario, the inputs with that scenario, the flight settings' hash with their
/// text. An edited record is refused rather than rerun as if it were the member.
fn check_record(rec: &Record, scenario: &Scenario) -> Result<(), String> {
    let (Some(inputs), Some(info)) = (rec.inputs(), rec.ensemble()) else {
        return Ok(());
    };
    let mut bad = Vec::new();
    let mut same = |name: &str, recorded: String, member: String| {
        if recorded != member {
            bad.push(format!(
                "{name}: recorded {recorded}, the member's scenario has {member}"
            ));
        }
    };
    same(
        "duration_s",
        format!("{:?}", info.duration_s),
        format!("{:?}", scenario.sim.duration_s),
    );
    same(
        "q0_wxyz",
        format!("{:?}", inputs.q0_wxyz),
        format!("{:?}", scenario.initial.q0_wxyz),
    );
    same(
        "mean_anomaly_deg",
        format!("{:?}", inputs.mean_anomaly_deg),
        format!("{:?}", scenario.orbit.mean_anomaly_deg),
    );
    same(
        "fault_seed",
        inputs.fault_seed.to_string(),
        scenario.faults.bus.seed.to_string(),
    );
    same(
        "flight_hash",
        info.flight_hash.clone(),
        super::hex_hash(inputs.flight_settings_toml.as_deref().unwrap_or("")),
    );
    if let Record::Done(m) = rec {
        same("seed", m.seed.to_string(), scenario.sim.seed.to_string());
        same(
            "omega0_rad_s",
            format!("{:?}", m.omega0_rad_s),
            format!("{:?}", scenario.initial.omega0_rad_s),
        );
        same("controller", m.controller.clone(), info.controller.clone());
    }
    if info.runs <= rec.index() {
        bad.push(format!(
            "index {} is not below the ensemble's runs {}",
            rec.index(),
            info.runs
        ));
    }
    if bad.is_empty() {
        Ok(())
    } else {
        Err(bad.join("; "))
    }
}

/// Compares a member rerun's results with its record: a line saying they agree, or an error
/// naming what differs.
pub fn check_rerun(o: &RunOptions, rec: &Record, s: &Summary) -> Result<String, String> {
    let rerun = super::result_from_summary(rec.index(), o, s);
    match rec {
        Record::Done(m) => {
            let d = differences(m, &rerun);
            if !d.is_empty() {
                return Err(format!(
                    "member {}'s rerun differs from its record: {}",
                    m.index,
                    d.join("; ")
                ));
            }
            Ok(format!(
                "member {}: the rerun's results equal the ensemble record",
                m.index
            ))
        }
        Record::Failed(f) => Ok(format!(
            "member {} failed in the ensemble ({}); this rerun completed",
            f.index, f.failed
        )),
    }
}
