//! The closed loop with the messages carried as CSP packets over CAN
//! (`bus::csp::CspBus`, `--transport csp1|csp2`): the physics must not notice the transport.

use bus::csp::Transport;
use flight::ControllerChoice;
use hil::run::{run_in_process, RunOptions, Summary};
use protocol::csp::Version;
use std::path::Path;

fn run(transport: Transport, dir: &Path, faults: bool) -> Summary {
    let mut o = RunOptions::paper(ControllerChoice::Mpc);
    o.scenario.sim.duration_s = 180.0;
    o.out_dir = Some(dir.to_path_buf());
    o.flight_bus_log = true;
    o.transport = transport;
    if faults {
        let b = &mut o.scenario.faults.bus;
        (b.drop, b.corrupt, b.seed) = (0.01, 0.01, 5);
    }
    run_in_process(&o).expect("run")
}

fn logs(dir: &Path) -> [Vec<u8>; 3] {
    ["truth.csv", "bus.log", "flight_bus.log"].map(|f| std::fs::read(dir.join(f)).unwrap())
}

/// CSP 1 and CSP 2 give the native run's truth.csv byte for byte, and the same bus logs (the
/// nodes log the native frames they send and read; the CFP frames are below them).
#[test]
fn csp_transports_give_the_native_truth_byte_for_byte() {
    let dir = std::env::temp_dir().join(format!("hil-csp-{}", std::process::id()));
    let native = run(Transport::Native, &dir.join("native"), false);
    let want = logs(&dir.join("native"));
    assert!(want[0].len() > 1000 && want[1].len() > 1000);
    for (name, t) in [
        ("csp1", Transport::Csp(Version::V1)),
        ("csp2", Transport::Csp(Version::V2)),
    ] {
        let s = run(t, &dir.join(name), false);
        let got = logs(&dir.join(name));
        assert!(got[0] == want[0], "{name}: truth.csv differs from native");
        assert!(got[1] == want[1], "{name}: bus.log differs from native");
        assert!(
            got[2] == want[2],
            "{name}: flight_bus.log differs from native"
        );
        assert_eq!(s.frames_rejected, 0, "{name}");
        assert_eq!(s.commands_missed, native.commands_missed, "{name}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Lost and corrupted CFP frames on the wire: the run stays deterministic (the reassembly's
/// buffer reuse goes by frame order, not by the clock) and the losses show (the truth differs
/// from the clean run's).
#[test]
fn csp_with_wire_faults_is_deterministic() {
    let dir = std::env::temp_dir().join(format!("hil-cspf-{}", std::process::id()));
    let t = Transport::Csp(Version::V1);
    run(t, &dir.join("a"), true);
    run(t, &dir.join("b"), true);
    run(t, &dir.join("clean"), false);
    let (a, b) = (logs(&dir.join("a")), logs(&dir.join("b")));
    assert!(a == b, "two identical faulted CSP runs differ");
    assert!(
        a[0] != logs(&dir.join("clean"))[0],
        "the faults changed nothing"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
