//! `hil compare A B` labels each panel with its own run's controller: with the folders given
//! the other way round, the B-dot run is still titled "B-dot" (and drawn on top).

use flight::ControllerChoice;
use hil::run::{run_in_process, RunOptions};
use std::path::PathBuf;

fn run(controller: ControllerChoice, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("it-compare-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut o = RunOptions::paper(controller);
    o.scenario.sim.duration_s = 60.0;
    o.out_dir = Some(dir.clone());
    run_in_process(&o).expect("the run");
    dir
}

#[test]
fn swapped_folders_keep_their_labels() {
    let bdot = run(ControllerChoice::Bdot, "bdot");
    let mpc = run(ControllerChoice::Mpc, "mpc");
    for (k, (a, b)) in [(&bdot, &mpc), (&mpc, &bdot)].into_iter().enumerate() {
        let out = std::env::temp_dir().join(format!("it-compare-out{k}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let [top, bottom] = hil::compare::panels(a, b).unwrap();
        assert_eq!((&top.dir, top.label.as_str()), (&bdot, "B-dot"));
        assert_eq!((&bottom.dir, bottom.label.as_str()), (&mpc, "MPC"));
        hil::compare::compare_runs(a, b, &out).expect("the figure");
        let svg = std::fs::read_to_string(out.join("comparison.svg")).unwrap();
        let at = |t: &str| {
            svg.find(t)
                .unwrap_or_else(|| panic!("comparison.svg has no title {t:?}"))
        };
        assert!(
            at("B-dot: |angular velocity|") < at("MPC: |angular velocity|"),
            "B-dot's panel first"
        );
        let _ = std::fs::remove_dir_all(&out);
    }
    let _ = std::fs::remove_dir_all(&bdot);
    let _ = std::fs::remove_dir_all(&mpc);
}
