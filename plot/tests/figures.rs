//! End-to-end tests: synthetic run directories -> figures on disk.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A fresh, empty directory under the system temp dir, removed on drop unless the test
/// failed or `PLOT_KEEP_TEST_OUTPUT` is set (to look at the figures).
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let d = std::env::temp_dir().join(format!("plot-test-{}-{n}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() && std::env::var_os("PLOT_KEEP_TEST_OUTPUT").is_none() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

const TRUTH_HEADER: &str = "t_s,wx_rad_s,wy_rad_s,wz_rad_s,wx_deg_s,wy_deg_s,wz_deg_s,qw,qx,qy,qz,r_eci_x_km,r_eci_y_km,r_eci_z_km,b_eci_x_nt,b_eci_y_nt,b_eci_z_nt,b_body_x_nt,b_body_y_nt,b_body_z_nt,mx_am2";
const STATUS_HEADER: &str = "tick,t_s,mx_am2,v_am2,f_norm,mode,phase,switched,recovered,gmres_iterations,faults,compute_time_us";

/// Write a synthetic 250-minute run: decaying oscillating rates (1 Hz truth) and, if `mpc`,
/// a 10 Hz status log with v, ||F|| and a few switches; otherwise a B-dot-like status log.
fn write_run(dir: &Path, mpc: bool, minutes: usize) {
    let n = minutes * 60;
    let tau = if mpc { 3000.0 } else { 9000.0 };
    let mut s = String::with_capacity(n * 200);
    s.push_str(TRUTH_HEADER);
    s.push('\n');
    for i in 0..=n {
        let t = i as f64;
        let d = (-t / tau).exp();
        let w = [
            0.1 * d * (t / 700.0).cos(),
            0.1 * d * (t / 300.0).sin(),
            0.1 * d * (t / 500.0 + 1.0).cos(),
        ];
        let wd = w.map(f64::to_degrees);
        writeln!(
            s,
            "{t},{},{},{},{},{},{},1,0,0,0,7000,0,0,2e4,1e4,-3e4,2e4,1e4,-3e4,{}",
            w[0],
            w[1],
            w[2],
            wd[0],
            wd[1],
            wd[2],
            0.2 * (t / 50.0).sin()
        )
        .unwrap();
    }
    std::fs::write(dir.join("truth.csv"), s).unwrap();

    let steps = n * 10;
    let mut s = String::with_capacity(steps * 90);
    // Columns in a different order from the truth writer's, plus an unknown one.
    s.push_str(STATUS_HEADER);
    s.push_str(",extra_note\n");
    for k in 0..=steps {
        let t = k as f64 * 0.1;
        let mx = 0.2 * (t / 7.0).sin().signum() * (-t / 6000.0).exp();
        let (v, f, mode, sw) = if mpc {
            let sw = u8::from(k > 0 && k % 30_000 == 0);
            (
                0.05 + 0.01 * (t / 20.0).cos(),
                1e-3 * (1.0 + (t / 90.0).sin().abs()) + if k % 9_000 == 5 { 1.2 } else { 0.0 },
                if (k / 30_000) % 2 == 0 {
                    "MpcCondition1"
                } else {
                    "MpcCondition2"
                },
                sw,
            )
        } else {
            (0.0, 0.0, "Detumble", 0)
        };
        writeln!(
            s,
            "{},{t},{mx},{v},{f},{mode},0,{sw},0,3,0,12.5,\"note, with comma\"",
            k % 65536
        )
        .unwrap();
    }
    std::fs::write(dir.join("flight_status.csv"), s).unwrap();
}

fn names(files: &[PathBuf]) -> Vec<String> {
    files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect()
}

/// A PNG that decodes, has the expected size, and is not one colour.
fn check_png(p: &Path) {
    let bytes = std::fs::read(p).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{}", p.display());
    assert!(
        bytes.len() > 20_000,
        "{} is only {} bytes",
        p.display(),
        bytes.len()
    );
    let img = image::load_from_memory(&bytes).unwrap().to_rgb8();
    assert!(img.width() >= 1000 && img.height() >= 600);
    let first = *img.get_pixel(0, 0);
    let differing = img.pixels().filter(|px| **px != first).count();
    assert!(
        differing > 10_000,
        "{}: only {differing} non-background pixels",
        p.display()
    );
}

fn check_svg(p: &Path, must_contain: &[&str]) {
    let text = std::fs::read_to_string(p).unwrap();
    assert!(text.starts_with("<svg"), "{}", p.display());
    assert!(
        text.len() < 2_000_000,
        "{} is {} bytes",
        p.display(),
        text.len()
    );
    for m in must_contain {
        assert!(text.contains(m), "{} lacks {m:?}", p.display());
    }
}

#[test]
fn mpc_run_all_figures() {
    let dir = TempDir::new("mpc");
    write_run(&dir, true, 250);
    let files = plot::plot_run(&dir, "MPC test run").unwrap();
    assert_eq!(
        names(&files),
        [
            "rates.png",
            "rates.svg",
            "rates_log.png",
            "rates_log.svg",
            "inputs.png",
            "inputs.svg",
            "residual.png",
            "residual.svg"
        ]
    );
    for f in &files {
        assert!(f.is_file());
        if f.extension().unwrap() == "png" {
            check_png(f);
        } else {
            check_svg(f, &["Time [min]", "MPC test run"]);
        }
    }
    check_svg(
        &dir.join("rates.svg"),
        &["Angular velocity [deg/s]", "0.1 deg/s"],
    );
    check_svg(
        &dir.join("rates_log.svg"),
        &["|Angular velocity| [deg/s]", "10⁻⁴"],
    );
    check_svg(&dir.join("inputs.svg"), &["m_x [A m²]", "v [A m²]"]);
    check_svg(
        &dir.join("residual.svg"),
        &["||F||", "condition switch (5)"],
    );
    // The peaks of ||F|| survive decimation (the title also reports the maximum).
    check_svg(&dir.join("residual.svg"), &["max 1.2"]);

    let run = plot::load_run(&dir).unwrap();
    assert_eq!(run.truth.t_s.len(), 15_001);
    let st = run.status.unwrap();
    assert_eq!(st.t_s.len(), 150_001);
    assert_eq!(st.switched.unwrap().iter().filter(|s| **s).count(), 5);
}

#[test]
fn bdot_run_and_comparison() {
    let bdot = TempDir::new("bdot");
    let mpc = TempDir::new("mpc2");
    write_run(&bdot, false, 60);
    write_run(&mpc, true, 60);
    let files = plot::plot_run(&bdot, "B-dot").unwrap();
    // No residual figure for B-dot (all f_norm zero); inputs has only m_x.
    assert_eq!(
        names(&files),
        [
            "rates.png",
            "rates.svg",
            "rates_log.png",
            "rates_log.svg",
            "inputs.png",
            "inputs.svg"
        ]
    );
    let inputs = std::fs::read_to_string(bdot.join("inputs.svg")).unwrap();
    assert!(inputs.contains("m_x [A m²]") && !inputs.contains("v [A m²]"));

    let cmp = TempDir::new("cmp");
    let out = cmp.join("nested");
    let files = plot::plot_comparison(&bdot, &mpc, &out).unwrap();
    assert_eq!(names(&files), ["comparison.png", "comparison.svg"]);
    check_png(&out.join("comparison.png"));
    check_svg(&out.join("comparison.svg"), &["B-dot", "MPC", "Time [min]"]);
}

#[test]
fn truth_only_and_rad_columns() {
    let dir = TempDir::new("truthonly");
    let mut s = String::from("t_s,wx_rad_s,wy_rad_s,wz_rad_s\n");
    for i in 0..600 {
        let t = i as f64;
        writeln!(s, "{t},{},{},-0.01", 0.05 * (t / 60.0).sin(), 0.002).unwrap();
    }
    std::fs::write(dir.join("truth.csv"), s).unwrap();
    let files = plot::plot_run(&dir, "truth only").unwrap();
    assert_eq!(
        names(&files),
        ["rates.png", "rates.svg", "rates_log.png", "rates_log.svg"]
    );
    let run = plot::load_run(&dir).unwrap();
    assert!((run.truth.w_deg_s[2][0] + 0.01f64.to_degrees()).abs() < 1e-12);
    assert!(run.status.is_none());
    check_png(&dir.join("rates.png"));
}

#[test]
fn malformed_csv_names_line() {
    let dir = TempDir::new("bad");
    std::fs::write(
        dir.join("truth.csv"),
        "t_s,wx_deg_s,wy_deg_s,wz_deg_s\n0,1,2,3\n1,1,2,3\n2,1,x2,3\n",
    )
    .unwrap();
    let e = plot::plot_run(&dir, "bad").unwrap_err();
    assert!(matches!(e, plot::PlotError::Parse { line: 4, .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("truth.csv") && msg.contains("line 4") && msg.contains("wy_deg_s"),
        "{msg}"
    );

    std::fs::write(
        dir.join("truth.csv"),
        "t_s,wx_deg_s,wy_deg_s,wz_deg_s\n0,1,2,3\n1,1,2\n",
    )
    .unwrap();
    let e = plot::load_run(&dir).unwrap_err();
    assert!(e.to_string().contains("line 3"), "{e}");

    std::fs::write(dir.join("truth.csv"), "t_s,wx_deg_s\n0,1\n").unwrap();
    let e = plot::load_run(&dir).unwrap_err();
    assert!(matches!(e, plot::PlotError::MissingColumn { .. }), "{e:?}");

    std::fs::write(dir.join("truth.csv"), "t_s,wx_deg_s,wy_deg_s,wz_deg_s\n").unwrap();
    assert!(matches!(
        plot::load_run(&dir),
        Err(plot::PlotError::Empty { .. })
    ));

    std::fs::write(
        dir.join("truth.csv"),
        "t_s,wx_deg_s,wy_deg_s,wz_deg_s\n0,1,2,3\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("flight_status.csv"),
        format!("{STATUS_HEADER}\n0,0,0.1,0,0,Safe,0,0,0,0,0,1\n1,0.1,zz,0,0,Safe,0,0,0,0,0,1\n"),
    )
    .unwrap();
    let e = plot::load_run(&dir).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("flight_status.csv") && msg.contains("line 3") && msg.contains("mx_am2"),
        "{msg}"
    );

    let missing = TempDir::new("missing");
    assert!(matches!(
        plot::load_run(&missing),
        Err(plot::PlotError::Io { .. })
    ));
}

/// The estimator's error about z at `t` s in the synthetic run below, deg: 30 deg decaying to
/// a 1 deg floor.
fn synthetic_error_deg(t: f64) -> f64 {
    1.0 + 29.0 * (-t / 600.0).exp()
}

/// A quaternion `[w, x, y, z]` of `deg` degrees about z.
fn about_z(deg: f64) -> [f64; 4] {
    let h = deg.to_radians() / 2.0;
    [h.cos(), 0.0, 0.0, h.sin()]
}

/// A 60-minute run with the estimator's columns: the body turns about z, the estimate lags it
/// by [`synthetic_error_deg`], its bias converges on the true one; the filter does not run
/// for the first 2 s, and a few steps have no estimate (empty fields).
fn write_estimator_run(dir: &Path) {
    let mut s = String::from(TRUTH_HEADER);
    s.push_str(",gyro_bias_x_deg_s,gyro_bias_y_deg_s,gyro_bias_z_deg_s\n");
    let true_bias = |t: f64| [0.05, -0.03 + 1e-6 * t, 0.02];
    for i in 0..=3600 {
        let t = i as f64;
        let q = about_z(0.5 * t);
        let b = true_bias(t);
        writeln!(
            s,
            "{t},0,0,0.0087,0,0,0.5,{},{},{},{},7000,0,0,2e4,1e4,-3e4,2e4,1e4,-3e4,0,{},{},{}",
            q[0], q[1], q[2], q[3], b[0], b[1], b[2]
        )
        .unwrap();
    }
    std::fs::write(dir.join("truth.csv"), s).unwrap();
    let mut s = format!(
        "{STATUS_HEADER},bias_x_deg_s,bias_y_deg_s,bias_z_deg_s,est_running,est_qw,est_qx,est_qy,est_qz,est_att_sigma_deg\n"
    );
    for k in 0..=36_000 {
        let t = k as f64 * 0.1;
        write!(s, "{k},{t},0.1,0,0,Detumble,0,0,0,0,0,10").unwrap();
        if k % 997 == 500 {
            s.push_str(",,,,,,,,,\n");
            continue;
        }
        if t < 2.0 {
            s.push_str(",0,0,0,0,1,0,0,0,0\n");
            continue;
        }
        let g = 1.0 - (-t / 900.0).exp();
        let b = true_bias(t).map(|x| g * x);
        let e = synthetic_error_deg(t);
        let q = about_z(0.5 * t - e);
        writeln!(
            s,
            ",{},{},{},1,{},{},{},{},{}",
            b[0],
            b[1],
            b[2],
            q[0],
            q[1],
            q[2],
            q[3],
            1.5 * e
        )
        .unwrap();
    }
    std::fs::write(dir.join("flight_status.csv"), s).unwrap();
}

#[test]
fn estimator_figure_only_with_its_columns() {
    let dir = TempDir::new("estimator");
    write_estimator_run(&dir);
    let files = plot::plot_run(&dir, "estimator run").unwrap();
    assert_eq!(
        names(&files)[4..],
        ["inputs.png", "inputs.svg", "estimator.png", "estimator.svg"]
    );
    check_png(&dir.join("estimator.png"));
    check_svg(
        &dir.join("estimator.svg"),
        &[
            "Gyro bias [deg/s]",
            "estimate x",
            "true z",
            "Attitude error",
            "estimator run",
        ],
    );
    let e = plot::load_estimator(&dir).unwrap().expect("the columns");
    // Every truth row from 2 s on has a step at its time, except those of the empty steps.
    let err = &e.attitude_error_deg;
    assert!(err.len() > 3500 && err.len() < 3599, "{}", err.len());
    assert!(
        err.iter().all(|p| p.0 >= 2.0),
        "not running at {:?}",
        err[0]
    );
    for &(t, a) in err {
        assert!((a - synthetic_error_deg(t)).abs() < 1e-6, "{t}: {a}");
    }
    // Steps whose filter does not run are no estimate.
    assert!(e.bias_deg_s[0][..20].iter().all(|x| x.is_nan()));
    assert!(e.bias_deg_s[0][20].is_finite());

    // Without the columns: no figure, no data.
    let plain = TempDir::new("no-estimator");
    write_run(&plain, true, 10);
    assert!(plot::load_estimator(&plain).unwrap().is_none());
    let files = plot::plot_run(&plain, "plain").unwrap();
    assert!(names(&files).iter().all(|n| !n.starts_with("estimator")));
}
