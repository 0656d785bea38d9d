//! Ensemble records carry each member's exact inputs, so member K reruns alone bit
//! for bit with every output of a run; dispersions beyond the initial rates; merging shards
//! refuses mixed ensembles and duplicates and names what is missing. Short members (5 min).

use flight::ControllerChoice;
use hil::ensemble::dispersion::Dispersions;
use hil::ensemble::records::{self, differences, Located};
use hil::ensemble::rerun::{check_rerun, member_from_record};
use hil::ensemble::{run_ensemble, run_members, stats, Ensemble, Perturbation, Record};
use hil::run::{run_in_process, RunOptions};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("it-ensrec-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn base(minutes: f64) -> RunOptions {
    let mut b = RunOptions::paper(ControllerChoice::Mpc);
    b.scenario.sim.duration_s = minutes * 60.0;
    b
}

const P: Perturbation = Perturbation {
    omega_sigma_rad_s: 1e-3,
    vary_seed: false,
};

fn dispersed(runs: usize) -> Ensemble {
    let t: toml::Table = toml::from_str(
        r#"
        [ensemble]
        vary_seed = true
        attitude = { sigma_deg = 20.0 }
        [ensemble.dispersions]
        "orbit.mean_anomaly_deg" = { uniform = [0, 360] }
        "gyro.noise_sigma_rad_s" = { normal = { sigma = 1e-4 } }
        "#,
    )
    .unwrap();
    let mut b = base(5.0);
    b.scenario.gyro.mode = plant::scenario::SensorMode::Realistic;
    Ensemble {
        dispersions: Some(Dispersions::from_value(t["ensemble"].clone()).unwrap()),
        ..Ensemble::new(b, P, runs)
    }
}

fn write(path: &std::path::Path, recs: &[Record]) {
    let text: String = recs.iter().map(|r| r.to_line().unwrap() + "\n").collect();
    std::fs::write(path, text).unwrap();
}

/// Member K of a dispersed ensemble, rerun from its record alone with an output folder: the
/// same results as the record, to the last bit (wall time aside), and the full run outputs.
#[test]
fn a_member_reruns_bit_for_bit_from_its_record() {
    let dir = tmp("rerun");
    let e = dispersed(3);
    let recs = run_ensemble(&e, &[0, 1, 2], 2, |_| {}).unwrap();
    let file = dir.join("r.jsonl");
    write(&file, &recs);
    // The members really differ in what was dispersed.
    let inputs: Vec<_> = recs.iter().map(|r| r.inputs().unwrap().clone()).collect();
    assert!(inputs
        .windows(2)
        .all(|w| w[0].mean_anomaly_deg != w[1].mean_anomaly_deg
            && w[0].q0_wxyz != w[1].q0_wxyz
            && w[0].dispersed["gyro.noise_sigma_rad_s"]
                != w[1].dispersed["gyro.noise_sigma_rad_s"]));

    let (mut o, rec) = member_from_record(&file, "1").unwrap();
    assert_eq!(rec, recs[1]);
    let out = dir.join("member1");
    o.out_dir = Some(out.clone());
    let s = run_in_process(&o).unwrap();
    let note = check_rerun(&o, &rec, &s).unwrap();
    assert!(note.contains("equal the ensemble record"), "{note}");
    let Record::Done(recorded) = &rec else {
        panic!("member 1 failed: {rec:?}")
    };
    let rerun = hil::ensemble::result_from_summary(1, &o, &s);
    assert_eq!(differences(recorded, &rerun), Vec::<String>::new());
    assert_eq!(rerun.omega0_rad_s, recorded.omega0_rad_s);
    assert_eq!(
        o.scenario.orbit.mean_anomaly_deg,
        inputs[1].mean_anomaly_deg
    );
    for f in ["truth.csv", "bus.log", "flight_status.csv", "summary.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // A rerun that does not match is refused, naming the field.
    let mut wrong = recorded.clone();
    wrong.detumble_x_s = Some(-1.0);
    let e = check_rerun(&o, &Record::Done(wrong), &s).unwrap_err();
    assert!(e.contains("detumble_x_s"), "{e}");
    // An index the file does not hold.
    let Err(e) = member_from_record(&file, "7") else {
        panic!("member 7 is not in the file")
    };
    assert!(e.contains("no record of member 7"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without an [ensemble] table the members are those of `run_members` (the default ensemble
/// is unchanged), and shards merged give the statistics of the whole, bit for bit.
#[test]
fn shards_merge_to_the_whole_and_mixed_shards_are_refused() {
    let dir = tmp("merge");
    let e = Ensemble::new(base(5.0), P, 4);
    let whole = run_ensemble(&e, &[0, 1, 2, 3], 2, |_| {}).unwrap();
    let plain = run_members(&base(5.0), &P, &[0, 1, 2, 3], 2, |_| {}).unwrap();
    let done: Vec<_> = whole
        .iter()
        .map(|r| match r {
            Record::Done(m) => m.clone(),
            Record::Failed(f) => panic!("{f:?}"),
        })
        .collect();
    for (a, b) in done.iter().zip(&plain) {
        assert!(differences(a, b).is_empty(), "{:?}", differences(a, b));
    }
    let (s0, s1) = (dir.join("s0.jsonl"), dir.join("s1.jsonl"));
    let shard = |i| run_ensemble(&e, &[i, i + 2], 1, |_| {}).unwrap();
    write(&s0, &shard(0));
    write(&s1, &shard(1));
    let m = records::merge(records::read_files(&[s1.clone(), s0.clone()]).unwrap()).unwrap();
    assert!(m.incomplete().is_none());
    assert_eq!(stats(&m.results), stats(&done));
    assert_eq!(m.info, Some(e.info()));

    // The same shard twice.
    let err = records::merge(records::read_files(&[s0.clone(), s0.clone()]).unwrap()).unwrap_err();
    assert!(err.contains("member 0 appears twice"), "{err}");
    // A shard of another ensemble (another sigma).
    let other = Ensemble::new(
        base(5.0),
        Perturbation {
            omega_sigma_rad_s: 2e-3,
            ..P
        },
        4,
    );
    let s1b = dir.join("s1b.jsonl");
    write(&s1b, &run_ensemble(&other, &[1], 1, |_| {}).unwrap());
    let err = records::merge(records::read_files(&[s0.clone(), s1b]).unwrap()).unwrap_err();
    assert!(
        err.contains("another ensemble") && err.contains("sigma_rad_s"),
        "{err}"
    );
    // One shard alone: the others are named as missing.
    let m = records::merge(records::read_files(std::slice::from_ref(&s0)).unwrap()).unwrap();
    assert_eq!(m.missing, vec![1, 3]);
    assert!(m.incomplete().unwrap().contains("1, 3"));
    // A failed member's line is kept and reported, with its inputs.
    let Record::Done(m1) = &whole[1] else {
        unreachable!()
    };
    let failed = Record::Failed(hil::ensemble::FailedMember {
        index: 1,
        failed: "the bus failed".into(),
        ensemble: m1.ensemble.clone().unwrap(),
        inputs: m1.inputs.clone().unwrap(),
    });
    let line = failed.to_line().unwrap();
    assert_eq!(Record::from_line(&line).unwrap(), failed);
    let m = records::merge(vec![
        Located {
            record: whole[0].clone(),
            at: "a:1".into(),
        },
        Located {
            record: failed,
            at: "a:2".into(),
        },
    ])
    .unwrap();
    let why = m.incomplete().unwrap();
    assert!(
        why.contains("member 1 failed: the bus failed") && why.contains("2, 3"),
        "{why}"
    );
    // A line that is not a record names its file and line.
    let bad = dir.join("bad.jsonl");
    std::fs::write(&bad, "{\"index\": 1}\n").unwrap();
    let err = records::read_files(&[bad]).unwrap_err();
    assert!(err.contains("bad.jsonl:1"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
