//! The detumble-time distribution of ensembles: one empirical CDF per ensemble (e.g. per
//! controller), over all its members, so the curve of an ensemble in which some members never
//! detumbled levels off below 1.

use crate::figure::{Figure, Panel, Series, YAxis};
use crate::PlotError;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};

/// One ensemble's detumble times.
#[derive(Debug, Clone, PartialEq)]
pub struct CdfCurve {
    /// Legend text.
    pub name: String,
    /// Detumble times of the members that detumbled, minutes.
    pub times_min: Vec<f64>,
    /// All members of the ensemble (the CDF's denominator), detumbled or not.
    pub members: usize,
    /// The members' simulated duration, minutes (where the curve ends).
    pub horizon_min: f64,
}

impl CdfCurve {
    /// The empirical CDF as a step line: (minutes, fraction of members detumbled by then).
    pub fn steps(&self) -> Vec<(f64, f64)> {
        let mut t: Vec<f64> = self
            .times_min
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        t.sort_by(f64::total_cmp);
        let n = self.members.max(1) as f64;
        let mut pts = vec![(0.0, 0.0)];
        for (k, &x) in t.iter().enumerate() {
            pts.push((x, k as f64 / n));
            pts.push((x, (k + 1) as f64 / n));
        }
        let end = self.horizon_min.max(t.last().copied().unwrap_or(0.0));
        pts.push((end, t.len() as f64 / n));
        pts
    }
}

const COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draw `detumble_cdf.png` and `detumble_cdf.svg` into `out_dir` (created if needed).
pub fn plot_detumble_cdf(curves: &[CdfCurve], out_dir: &Path) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        source,
    })?;
    let x_max = curves
        .iter()
        .map(|c| c.steps().last().map_or(0.0, |p| p.0))
        .fold(0.0, f64::max);
    let fig = Figure {
        size: (1200, 700),
        panels: vec![Panel {
            title: "Detumble time (all axes), fraction of members".into(),
            x_max,
            y_desc: "fraction detumbled".into(),
            y: YAxis::Linear(0.0, 1.05),
            series: curves
                .iter()
                .enumerate()
                .map(|(i, c)| Series {
                    name: c.name.clone(),
                    color: COLORS[i % COLORS.len()],
                    pts: c.steps(),
                    dashed: false,
                })
                .collect(),
            hlines: vec![0.5],
            hline_name: "median".into(),
            vlines: vec![],
            vline_name: String::new(),
        }],
    };
    let mut out = Vec::new();
    fig.save(out_dir, "detumble_cdf", &mut out)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_count_every_member() {
        let c = CdfCurve {
            name: "mpc".into(),
            times_min: vec![30.0, 10.0, 20.0],
            members: 4,
            horizon_min: 250.0,
        };
        let s = c.steps();
        assert_eq!(s.first(), Some(&(0.0, 0.0)));
        assert_eq!(s[1..3], [(10.0, 0.0), (10.0, 0.25)]);
        // 3 of 4 detumbled: the curve ends at 0.75 at the horizon.
        assert_eq!(s.last(), Some(&(250.0, 0.75)));
        assert!(s.windows(2).all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
    }
}
