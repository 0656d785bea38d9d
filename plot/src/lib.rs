//! Figures of one closed-loop detumbling run, in the layout of the paper (Kondo et al.,
//! single-magnetorquer detumbling, figures 1-4), written as PNG and SVG.
//!
//! Inputs are the CSV logs of a run directory: `truth.csv` (true body rates) and, when present,
//! `flight_status.csv` (one row per control step: dipole, dummy input, GMRES residual, switches).
//! Columns are read by name; unknown columns are ignored. Long series are reduced to a min/max
//! envelope per pixel column, so files stay small while peaks stay visible.
//!
//! Text is drawn with DejaVu Sans, bundled in the crate (`assets/DejaVuSans.ttf`, licence in
//! `assets/LICENSE_DEJAVU`), so no system font library is needed.
//!
//! Time on every x axis is in minutes since the first row of `truth.csv`.
//!
//! With the on-board estimator's columns in `flight_status.csv`, [`plot_run`] also draws its
//! bias estimate against the true bias and the attitude error (see [`load_estimator`]).

#![deny(missing_docs)]

mod cdf;
mod csv;
mod decimate;
mod estimator;
mod figure;

use std::path::{Path, PathBuf};

pub use cdf::{plot_detumble_cdf, CdfCurve};
pub use estimator::{angle_between_deg, load_estimator, EstimatorData};
use figure::{Figure, Panel, Series, YAxis};
use plotters::style::RGBColor;

/// Everything went wrong that can go wrong while reading logs or drawing figures.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A file could not be read or a directory could not be created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A line of a CSV file could not be parsed.
    #[error("{}: line {line}: {msg}", path.display())]
    Parse {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number in the file (the header is line 1).
        line: usize,
        /// What was wrong.
        msg: String,
    },
    /// A column the figures need is not in the header.
    #[error("{}: missing column `{column}` in the header", path.display())]
    MissingColumn {
        /// The CSV file.
        path: PathBuf,
        /// The column (or group of alternatives) that was looked for.
        column: String,
    },
    /// A file that must have data has no data rows (or not even a header).
    #[error("{}: no data rows", path.display())]
    Empty {
        /// The CSV file.
        path: PathBuf,
    },
    /// The bundled font could not be loaded.
    #[error("bundled font could not be registered: {0}")]
    Font(String),
    /// Drawing or encoding a figure failed.
    #[error("drawing {}: {msg}", path.display())]
    Draw {
        /// The output file.
        path: PathBuf,
        /// The backend's message.
        msg: String,
    },
}

/// True state of the run, from `truth.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthData {
    /// Simulated time, s (column `t_s`).
    pub t_s: Vec<f64>,
    /// Body rates about x, y, z, deg/s (columns `w?_deg_s`, or `w?_rad_s` converted).
    pub w_deg_s: [Vec<f64>; 3],
}

/// Per-step flight software outputs, from `flight_status.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusData {
    /// Simulated time of the step, s (column `t_s`).
    pub t_s: Vec<f64>,
    /// Commanded dipole m_x, A m^2 (column `mx_am2`).
    pub mx_am2: Vec<f64>,
    /// Dummy input v, A m^2 (column `v_am2`), if the column exists.
    pub v_am2: Option<Vec<f64>>,
    /// Norm of the optimality residual F (column `f_norm`), if the column exists.
    pub f_norm: Option<Vec<f64>>,
    /// Whether the controller switched condition at this step (column `switched`), if present.
    pub switched: Option<Vec<bool>>,
}

/// The parsed logs of one run directory.
#[derive(Debug, Clone, PartialEq)]
pub struct RunData {
    /// Contents of `truth.csv`.
    pub truth: TruthData,
    /// Contents of `flight_status.csv`, if the file exists and has rows.
    pub status: Option<StatusData>,
}

impl RunData {
    /// Time origin of the figures: the first `t_s` of `truth.csv`, s.
    pub fn t0_s(&self) -> f64 {
        self.truth.t_s.first().copied().unwrap_or(0.0)
    }

    /// Last time of the run relative to [`RunData::t0_s`], in minutes (at least a tiny span).
    fn span_min(&self) -> f64 {
        let t0 = self.t0_s();
        let mut end = self.truth.t_s.last().copied().unwrap_or(t0);
        if let Some(s) = &self.status {
            if let Some(&l) = s.t_s.last() {
                end = end.max(l);
            }
        }
        ((end - t0) / 60.0).max(1e-3)
    }
}

/// Name of the truth log inside a run directory.
pub const TRUTH_FILE: &str = "truth.csv";
/// Name of the flight status log inside a run directory.
pub const STATUS_FILE: &str = "flight_status.csv";

fn missing(path: &Path, column: &str) -> PlotError {
    PlotError::MissingColumn {
        path: path.to_path_buf(),
        column: column.to_string(),
    }
}

/// Read `dir/truth.csv` and, if present, `dir/flight_status.csv`.
///
/// `truth.csv` needs `t_s` and either `wx_deg_s, wy_deg_s, wz_deg_s` or
/// `wx_rad_s, wy_rad_s, wz_rad_s`. `flight_status.csv` needs `t_s` and `mx_am2`; `v_am2`,
/// `f_norm` and `switched` are optional. A malformed row is a [`PlotError::Parse`] naming the
/// line.
pub fn load_run(dir: &Path) -> Result<RunData, PlotError> {
    let tpath = dir.join(TRUTH_FILE);
    let names = [
        "t_s", "wx_deg_s", "wy_deg_s", "wz_deg_s", "wx_rad_s", "wy_rad_s", "wz_rad_s",
    ];
    let mut t = csv::read_table(&tpath, &names)?;
    if t.rows == 0 {
        return Err(PlotError::Empty { path: tpath });
    }
    let t_s = t.take("t_s").ok_or_else(|| missing(&tpath, "t_s"))?;
    let deg = (t.take("wx_deg_s"), t.take("wy_deg_s"), t.take("wz_deg_s"));
    let rad = (t.take("wx_rad_s"), t.take("wy_rad_s"), t.take("wz_rad_s"));
    let w_deg_s = match (deg, rad) {
        ((Some(x), Some(y), Some(z)), _) => [x, y, z],
        (_, (Some(x), Some(y), Some(z))) => {
            [x, y, z].map(|v| v.into_iter().map(f64::to_degrees).collect())
        }
        _ => {
            return Err(missing(
                &tpath,
                "wx_deg_s/wy_deg_s/wz_deg_s (or wx_rad_s/wy_rad_s/wz_rad_s)",
            ))
        }
    };
    let truth = TruthData { t_s, w_deg_s };

    let spath = dir.join(STATUS_FILE);
    let status = if spath.is_file() {
        let mut s = csv::read_table(&spath, &["t_s", "mx_am2", "v_am2", "f_norm", "switched"])?;
        if s.rows == 0 {
            None
        } else {
            Some(StatusData {
                t_s: s.take("t_s").ok_or_else(|| missing(&spath, "t_s"))?,
                mx_am2: s.take("mx_am2").ok_or_else(|| missing(&spath, "mx_am2"))?,
                v_am2: s.take("v_am2"),
                f_norm: s.take("f_norm"),
                switched: s
                    .take("switched")
                    .map(|v| v.into_iter().map(|x| x != 0.0).collect()),
            })
        }
    } else {
        None
    };
    Ok(RunData { truth, status })
}

/// Pixel columns the series are reduced to (about the plot width of a 1200 px figure).
const BUCKETS: usize = 1200;
/// Floor of the log-scale rate plots, deg/s.
const RATE_FLOOR: f64 = 1e-4;
/// Rate threshold of the paper's conditions, deg/s.
const RATE_LIMIT: f64 = 0.1;
/// Size of single-figure outputs, px.
const SIZE: (u32, u32) = (1200, 700);
/// Size of the two-panel comparison, px.
const SIZE_COMPARISON: (u32, u32) = (1200, 1100);

const AXIS_COLORS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
];
const AXIS_NAMES: [&str; 3] = ["x", "y", "z"];

/// Minutes since `t0` of a series of times in seconds.
fn minutes(t_s: &[f64], t0: f64) -> Vec<f64> {
    t_s.iter().map(|t| (t - t0) / 60.0).collect()
}

/// Smallest power of ten not below `v` (for positive `v`).
fn decade_up(v: f64) -> f64 {
    10f64.powf(v.log10().ceil())
}

/// Largest power of ten not above `v` (for positive `v`).
fn decade_down(v: f64) -> f64 {
    10f64.powf(v.log10().floor())
}

/// The |w| series of a run for a log plot, floored at [`RATE_FLOOR`].
fn abs_rate_series(run: &RunData, span: f64) -> Vec<Series> {
    let tm = minutes(&run.truth.t_s, run.t0_s());
    (0..3)
        .map(|i| {
            let y: Vec<f64> = run.truth.w_deg_s[i]
                .iter()
                .map(|w| w.abs().max(RATE_FLOOR))
                .collect();
            Series {
                name: format!("|ω{}|", AXIS_NAMES[i]),
                color: AXIS_COLORS[i],
                pts: decimate::envelope(&tm, &y, 0.0, span, BUCKETS),
                dashed: false,
            }
        })
        .collect()
}

/// Upper end of a log axis that holds all `series` and the 0.1 deg/s line.
fn log_top(series: &[Series]) -> f64 {
    let max = series
        .iter()
        .flat_map(|s| s.pts.iter().map(|p| p.1))
        .fold(RATE_LIMIT, f64::max);
    decade_up(max * 1.05)
}

fn rates_figure(run: &RunData, label: &str) -> Figure {
    let span = run.span_min();
    let tm = minutes(&run.truth.t_s, run.t0_s());
    let series: Vec<Series> = (0..3)
        .map(|i| Series {
            name: format!("ω{}", AXIS_NAMES[i]),
            color: AXIS_COLORS[i],
            pts: decimate::envelope(&tm, &run.truth.w_deg_s[i], 0.0, span, BUCKETS),
            dashed: false,
        })
        .collect();
    let (mut lo, mut hi) = (-RATE_LIMIT, RATE_LIMIT);
    for p in series.iter().flat_map(|s| s.pts.iter()) {
        lo = lo.min(p.1);
        hi = hi.max(p.1);
    }
    let pad = 0.05 * (hi - lo);
    Figure {
        size: SIZE,
        panels: vec![Panel {
            title: format!("Angular velocity — {label}"),
            x_max: span,
            y_desc: "Angular velocity [deg/s]".into(),
            y: YAxis::Linear(lo - pad, hi + pad),
            series,
            hlines: vec![RATE_LIMIT, -RATE_LIMIT],
            hline_name: "±0.1 deg/s".into(),
            vlines: vec![],
            vline_name: String::new(),
        }],
    }
}

fn rates_log_figure(run: &RunData, label: &str) -> Figure {
    let span = run.span_min();
    let series = abs_rate_series(run, span);
    let top = log_top(&series);
    Figure {
        size: SIZE,
        panels: vec![abs_rate_panel(
            format!("|Angular velocity| (log scale) — {label}"),
            span,
            top,
            series,
        )],
    }
}

/// A log-scale panel of |ω| per axis up to `top`, with the 0.1 deg/s detumbling line.
fn abs_rate_panel(title: String, span: f64, top: f64, series: Vec<Series>) -> Panel {
    Panel {
        title,
        x_max: span,
        y_desc: "|Angular velocity| [deg/s]".into(),
        y: YAxis::Log(RATE_FLOOR, top),
        series,
        hlines: vec![RATE_LIMIT],
        hline_name: "0.1 deg/s".into(),
        vlines: vec![],
        vline_name: String::new(),
    }
}

/// Linear y range holding `pts` (with a margin), never empty.
fn linear_range(pts: &[(f64, f64)]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in pts {
        lo = lo.min(p.1);
        hi = hi.max(p.1);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-12 {
        let d = (hi.abs() * 0.1).max(1e-3);
        return (lo - d, hi + d);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

fn inputs_figure(run: &RunData, status: &StatusData, label: &str) -> Figure {
    let span = run.span_min();
    let tm = minutes(&status.t_s, run.t0_s());
    let mx = decimate::envelope(&tm, &status.mx_am2, 0.0, span, BUCKETS);
    let mut panels = vec![Panel {
        title: format!("Control input m_x — {label}"),
        x_max: span,
        y_desc: "m_x [A m²]".into(),
        y: {
            let (a, b) = linear_range(&mx);
            YAxis::Linear(a, b)
        },
        series: vec![Series {
            name: "m_x".into(),
            color: AXIS_COLORS[2],
            pts: mx,
            dashed: false,
        }],
        hlines: vec![],
        hline_name: String::new(),
        vlines: vec![],
        vline_name: String::new(),
    }];
    if let Some(v) = &status.v_am2 {
        if v.iter().any(|x| *x != 0.0 && x.is_finite()) {
            let vp = decimate::envelope(&tm, v, 0.0, span, BUCKETS);
            let (a, b) = linear_range(&vp);
            panels[0].title = format!("Control inputs m_x and v — {label}");
            panels.push(Panel {
                title: "Dummy input v".into(),
                x_max: span,
                y_desc: "v [A m²]".into(),
                y: YAxis::Linear(a, b),
                series: vec![Series {
                    name: "v".into(),
                    color: AXIS_COLORS[0],
                    pts: vp,
                    dashed: false,
                }],
                hlines: vec![],
                hline_name: String::new(),
                vlines: vec![],
                vline_name: String::new(),
            });
        }
    }
    Figure { size: SIZE, panels }
}

fn residual_figure(run: &RunData, status: &StatusData, f: &[f64], label: &str) -> Option<Figure> {
    let max = f
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    if max <= 0.0 {
        return None;
    }
    let min_pos = f
        .iter()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0)
        .fold(f64::INFINITY, f64::min);
    let floor = decade_down(min_pos).max(decade_up(max) * 1e-12);
    let span = run.span_min();
    let tm = minutes(&status.t_s, run.t0_s());
    let y: Vec<f64> = f.iter().map(|x| x.max(floor)).collect();
    let mut top = decade_up(max * 1.05);
    if top <= floor {
        top = floor * 10.0;
    }
    let switches: Vec<f64> = match &status.switched {
        Some(sw) => tm
            .iter()
            .zip(sw)
            .filter(|(_, s)| **s)
            .map(|(t, _)| *t)
            .collect(),
        None => vec![],
    };
    let n_switch = switches.len();
    let vlines = decimate::thin_instants(&switches, span / BUCKETS as f64);
    Some(Figure {
        size: SIZE,
        panels: vec![Panel {
            title: format!("GMRES residual ||F|| (max {max:.3}) — {label}"),
            x_max: span,
            y_desc: "||F||".into(),
            y: YAxis::Log(floor, top),
            series: vec![Series {
                name: "||F||".into(),
                color: AXIS_COLORS[2],
                pts: decimate::envelope(&tm, &y, 0.0, span, BUCKETS),
                dashed: false,
            }],
            hlines: vec![],
            hline_name: String::new(),
            vlines,
            vline_name: format!("condition switch ({n_switch})"),
        }],
    })
}

/// The estimator's figure: its bias estimate per axis (solid) against the true bias (dashed,
/// same colour) on top, and the attitude error with the filter's one-sigma below (log scale;
/// the panel is left out when neither has a value).
fn estimator_figure(run: &RunData, est: &EstimatorData, label: &str) -> Figure {
    let (span, t0) = (run.span_min(), run.t0_s());
    let tm = minutes(&est.t_s, t0);
    let mut bias: Vec<Series> = (0..3)
        .map(|i| Series {
            name: format!("estimate {}", AXIS_NAMES[i]),
            color: AXIS_COLORS[i],
            pts: decimate::envelope(&tm, &est.bias_deg_s[i], 0.0, span, BUCKETS),
            dashed: false,
        })
        .collect();
    if let Some((t, b)) = &est.true_bias {
        let tt = minutes(t, t0);
        bias.extend((0..3).map(|i| Series {
            name: format!("true {}", AXIS_NAMES[i]),
            color: AXIS_COLORS[i],
            pts: decimate::envelope(&tt, &b[i], 0.0, span, BUCKETS),
            dashed: true,
        }));
    }
    let all: Vec<(f64, f64)> = bias.iter().flat_map(|s| s.pts.iter().copied()).collect();
    let (lo, hi) = linear_range(&all);
    let mut panels = vec![Panel {
        title: format!("Gyro bias: estimate and truth — {label}"),
        x_max: span,
        y_desc: "Gyro bias [deg/s]".into(),
        y: YAxis::Linear(lo, hi),
        series: bias,
        hlines: vec![],
        hline_name: String::new(),
        vlines: vec![],
        vline_name: String::new(),
    }];
    panels.extend(attitude_panel(est, &tm, t0, span));
    let size = if panels.len() > 1 {
        SIZE_COMPARISON
    } else {
        SIZE
    };
    Figure { size, panels }
}

/// The estimator figure's lower panel: the attitude error and the filter's one sigma (`tm`:
/// the steps' times, minutes), log scale; `None` when neither has a positive value.
fn attitude_panel(est: &EstimatorData, tm: &[f64], t0: f64, span: f64) -> Option<Panel> {
    let mut att = Vec::new();
    if !est.attitude_error_deg.is_empty() {
        let (t, e): (Vec<f64>, Vec<f64>) = est.attitude_error_deg.iter().copied().unzip();
        att.push(Series {
            name: "error, truth vs estimate".into(),
            color: AXIS_COLORS[2],
            pts: decimate::envelope(&minutes(&t, t0), &e, 0.0, span, BUCKETS),
            dashed: false,
        });
    }
    if let Some(sig) = &est.att_sigma_deg {
        att.push(Series {
            name: "filter's one sigma".into(),
            color: AXIS_COLORS[0],
            pts: decimate::envelope(tm, sig, 0.0, span, BUCKETS),
            dashed: true,
        });
    }
    let positive = att.iter().flat_map(|s| s.pts.iter().map(|p| p.1));
    let (min, max) = positive
        .filter(|y| *y > 0.0)
        .fold((f64::INFINITY, 0.0_f64), |(a, b), y| (a.min(y), b.max(y)));
    if max <= 0.0 {
        return None;
    }
    // Floored so that a near-zero error does not stretch the axis over many decades.
    let floor = decade_down(min).max(1e-3);
    for s in &mut att {
        s.pts.iter_mut().for_each(|p| p.1 = p.1.max(floor));
    }
    Some(Panel {
        title: "Attitude error (truth vs estimate) and the filter's one sigma".into(),
        x_max: span,
        y_desc: "Angle [deg]".into(),
        y: YAxis::Log(floor, decade_up(max * 1.05).max(floor * 10.0)),
        series: att,
        hlines: vec![],
        hline_name: String::new(),
        vlines: vec![],
        vline_name: String::new(),
    })
}

/// Draw the figures of the run in `dir` into `dir`, with `label` in the titles.
///
/// Writes `rates`, `rates_log` and, when `flight_status.csv` is present, `inputs`, (unless
/// every `f_norm` is zero or the column is absent) `residual` and, when it has the
/// estimator's columns, `estimator`, each as `.png` and `.svg`. Returns the paths written.
pub fn plot_run(dir: &Path, label: &str) -> Result<Vec<PathBuf>, PlotError> {
    let run = load_run(dir)?;
    let mut out = Vec::new();
    rates_figure(&run, label).save(dir, "rates", &mut out)?;
    rates_log_figure(&run, label).save(dir, "rates_log", &mut out)?;
    if let Some(status) = &run.status {
        inputs_figure(&run, status, label).save(dir, "inputs", &mut out)?;
        if let Some(f) = &status.f_norm {
            if let Some(fig) = residual_figure(&run, status, f, label) {
                fig.save(dir, "residual", &mut out)?;
            }
        }
        if let Some(est) = load_estimator(dir)? {
            estimator_figure(&run, &est, label).save(dir, "estimator", &mut out)?;
        }
    }
    Ok(out)
}

/// Draw `comparison.png` and `comparison.svg` into `out_dir` (created if needed): |ω| per axis,
/// log scale, of the B-dot run (top panel) and the MPC run (bottom panel), on common axes.
pub fn plot_comparison(
    bdot_dir: &Path,
    mpc_dir: &Path,
    out_dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    plot_comparison_labelled((bdot_dir, "B-dot"), (mpc_dir, "MPC"), out_dir)
}

/// [`plot_comparison`] of any two run folders, each panel titled with its run's label (`top`
/// first).
pub fn plot_comparison_labelled(
    top: (&Path, &str),
    bottom: (&Path, &str),
    out_dir: &Path,
) -> Result<Vec<PathBuf>, PlotError> {
    let a = load_run(top.0)?;
    let b = load_run(bottom.0)?;
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let span = a.span_min().max(b.span_min());
    let sa = abs_rate_series(&a, span);
    let sb = abs_rate_series(&b, span);
    let y_top = log_top(&sa).max(log_top(&sb));
    let panel = |label: &str, series| {
        abs_rate_panel(format!("{label}: |angular velocity|"), span, y_top, series)
    };
    let fig = Figure {
        size: SIZE_COMPARISON,
        panels: vec![panel(top.1, sa), panel(bottom.1, sb)],
    };
    let mut out = Vec::new();
    fig.save(out_dir, "comparison", &mut out)?;
    Ok(out)
}
