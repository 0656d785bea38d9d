//! Drawing stacked time-series panels on any plotters backend (PNG and SVG).

use crate::PlotError;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The bundled font (DejaVu Sans, from matplotlib's mpl-data; see assets/LICENSE_DEJAVU).
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Register the bundled font under the family names plotters asks for. Idempotent.
pub(crate) fn ensure_font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        for name in ["sans-serif", "serif", "monospace", "DejaVu Sans"] {
            plotters::style::register_font(name, FontStyle::Normal, FONT_TTF)
                .map_err(|_| format!("DejaVuSans.ttf is not a valid font (family {name})"))?;
        }
        Ok(())
    })
    .clone()
    .map_err(PlotError::Font)
}

/// One line of a panel.
pub(crate) struct Series {
    /// Legend text.
    pub name: String,
    /// Line colour.
    pub color: RGBColor,
    /// Points (minutes, value), already decimated.
    pub pts: Vec<(f64, f64)>,
    /// Drawn dashed (a reference beside a solid line of the same colour).
    pub dashed: bool,
}

/// Y axis of a panel.
pub(crate) enum YAxis {
    /// Linear from .0 to .1.
    Linear(f64, f64),
    /// Base-10 logarithmic from .0 to .1 (both positive).
    Log(f64, f64),
}

/// One chart: time in minutes on x.
pub(crate) struct Panel {
    pub title: String,
    /// End of the x axis, minutes (it starts at 0).
    pub x_max: f64,
    pub y_desc: String,
    pub y: YAxis,
    pub series: Vec<Series>,
    /// Dashed horizontal reference lines.
    pub hlines: Vec<f64>,
    /// Legend text of the reference lines.
    pub hline_name: String,
    /// Vertical event lines, minutes.
    pub vlines: Vec<f64>,
    /// Legend text of the event lines.
    pub vline_name: String,
}

/// Panels stacked top to bottom.
pub(crate) struct Figure {
    pub size: (u32, u32),
    pub panels: Vec<Panel>,
}

impl Figure {
    /// Write `dir/stem.png` and `dir/stem.svg`, pushing their paths to `out`.
    pub fn save(&self, dir: &Path, stem: &str, out: &mut Vec<PathBuf>) -> Result<(), PlotError> {
        ensure_font()?;
        let png = dir.join(format!("{stem}.png"));
        let err = |path: &Path| {
            let path = path.to_path_buf();
            move |msg: String| PlotError::Draw { path, msg }
        };
        {
            let root = BitMapBackend::new(&png, self.size).into_drawing_area();
            self.draw(&root).map_err(err(&png))?;
            root.present().map_err(|e| err(&png)(e.to_string()))?;
        }
        out.push(png);
        let svg = dir.join(format!("{stem}.svg"));
        {
            let root = SVGBackend::new(&svg, self.size).into_drawing_area();
            self.draw(&root).map_err(err(&svg))?;
            root.present().map_err(|e| err(&svg)(e.to_string()))?;
        }
        out.push(svg);
        Ok(())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let areas = root.split_evenly((self.panels.len().max(1), 1));
        for (p, area) in self.panels.iter().zip(areas.iter()) {
            match p.y {
                YAxis::Linear(a, b) => {
                    // A tick at zero computed as lo + k step can be off by rounding (-2.8e-17).
                    let tiny = (b - a).abs() * 1e-9;
                    let label = |v: &f64| fmt_linear(if v.abs() < tiny { 0.0 } else { *v });
                    draw_panel(area, p, a..b, (a, b), label)?
                }
                YAxis::Log(a, b) => {
                    // Nudge the start below the decade so that plotters labels it.
                    let a = a * (1.0 - 1e-9);
                    draw_panel(area, p, (a..b).log_scale(), (a, b), |v| fmt_log(*v))?
                }
            }
        }
        Ok(())
    }
}

/// Tick label of a linear axis: few digits, no trailing zeros.
fn fmt_linear(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        return format!("{v:.1e}");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Tick label of a log axis: powers of ten as 10ⁿ.
fn fmt_log(v: f64) -> String {
    let e = v.log10();
    if (e - e.round()).abs() < 1e-9 {
        let e = e.round() as i32;
        let sup: String = e
            .to_string()
            .chars()
            .map(|c| match c {
                '-' => '⁻',
                '0' => '⁰',
                '1' => '¹',
                '2' => '²',
                '3' => '³',
                '4' => '⁴',
                '5' => '⁵',
                '6' => '⁶',
                '7' => '⁷',
                '8' => '⁸',
                _ => '⁹',
            })
            .collect();
        format!("10{sup}")
    } else {
        format!("{v:e}")
    }
}

fn de<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

// Long: one panel's drawing calls (axes, grid, ticks, series, legend) in paint order.
fn draw_panel<DB, Y>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
    y: Y,
    (ylo, yhi): (f64, f64),
    yfmt: impl Fn(&f64) -> String,
) -> Result<(), String>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let x_max = if p.x_max > 0.0 { p.x_max } else { 1.0 };
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(50)
        .y_label_area_size(85)
        .build_cartesian_2d(0f64..x_max, y)
        .map_err(de)?;
    chart
        .configure_mesh()
        .x_desc("Time [min]")
        .y_desc(p.y_desc.as_str())
        .axis_desc_style(("sans-serif", 18))
        .label_style(("sans-serif", 15))
        .y_label_formatter(&yfmt)
        .x_label_formatter(&|v| fmt_linear(*v))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(200, 200, 200))
        .draw()
        .map_err(de)?;

    if !p.vlines.is_empty() {
        let color = RGBColor(148, 103, 189);
        let style = color.mix(0.8).stroke_width(2);
        chart
            .draw_series(
                p.vlines
                    .iter()
                    .map(move |&t| DashedPathElement::new(vec![(t, ylo), (t, yhi)], 6, 4, style)),
            )
            .map_err(de)?
            .label(p.vline_name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
            });
        // A marker at the foot of each event line.
        chart
            .draw_series(
                p.vlines
                    .iter()
                    .map(move |&t| TriangleMarker::new((t, ylo), 7, color.filled())),
            )
            .map_err(de)?;
    }
    for s in &p.series {
        let color = s.color;
        if s.dashed {
            let style = color.stroke_width(2);
            chart
                .draw_series(DashedLineSeries::new(s.pts.iter().copied(), 8, 5, style))
                .map_err(de)?
                .label(s.name.as_str())
                .legend(move |(x, y)| {
                    DashedPathElement::new(vec![(x, y), (x + 20, y)], 5, 3, style)
                });
            continue;
        }
        chart
            .draw_series(LineSeries::new(
                s.pts.iter().copied(),
                color.stroke_width(1),
            ))
            .map_err(de)?
            .label(s.name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
            });
    }
    let dash = BLACK.mix(0.7).stroke_width(1);
    for (i, &h) in p.hlines.iter().enumerate() {
        let anno = chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, h), (x_max, h)],
                8,
                6,
                dash,
            ))
            .map_err(de)?;
        if i == 0 {
            anno.label(p.hline_name.as_str()).legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 20, y)], 5, 3, dash)
            });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(("sans-serif", 16))
        .draw()
        .map_err(de)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels() {
        assert_eq!(fmt_log(1e-4), "10⁻⁴");
        assert_eq!(fmt_log(10.0), "10¹");
        assert_eq!(fmt_log(1.0), "10⁰");
        assert_eq!(fmt_linear(0.1), "0.1");
        assert_eq!(fmt_linear(-2.5), "-2.5");
        assert_eq!(fmt_linear(250.0), "250");
        assert_eq!(fmt_linear(0.0), "0");
    }

    #[test]
    fn font_registers() {
        ensure_font().unwrap();
        ensure_font().unwrap();
    }
}
