//! Expectations on the time series of a run folder's CSV files (truth.csv,
//! flight_status.csv; docs/OUTPUTS.md gives their columns): bounds on a column over a window
//! of simulated time, and a column reaching a value within a time.

use super::expect::Verdict;
use serde::Deserialize;
use std::io::BufRead;
use std::path::Path;

/// Every sample of `column` with `from_s <= t_s <= to_s` within the bounds given.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeriesCheck {
    /// The CSV file of the case's folder.
    pub file: String,
    /// Its column.
    pub column: String,
    /// Start of the window, simulated s (default 0).
    #[serde(default)]
    pub from_s: f64,
    /// End of the window, simulated s (default: the end of the run).
    #[serde(default)]
    pub to_s: Option<f64>,
    /// |value| <= this.
    #[serde(default)]
    pub max_abs: Option<f64>,
    /// value >= this.
    #[serde(default)]
    pub min: Option<f64>,
    /// value <= this.
    #[serde(default)]
    pub max: Option<f64>,
}

/// The first row at or after `after_s` whose `column` equals `equals` comes at most
/// `within_s` later.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventCheck {
    /// The CSV file of the case's folder.
    pub file: String,
    /// Its column.
    pub column: String,
    /// The value (text as in the file, e.g. `"Safe"`; a number is compared as a number).
    pub equals: toml::Value,
    /// Where the search starts, simulated s (default 0).
    #[serde(default)]
    pub after_s: f64,
    /// The longest wait, s.
    pub within_s: f64,
}

fn from_value<T: serde::de::DeserializeOwned>(v: toml::Value, files: &[&str]) -> Result<T, String> {
    let file = v.get("file").and_then(|f| f.as_str()).map(str::to_string);
    let t: T = v
        .try_into()
        .map_err(|e: toml::de::Error| e.message().to_string())?;
    match file {
        Some(f) if files.contains(&f.as_str()) => Ok(t),
        Some(f) => Err(format!("`file` = {f:?}: this case writes {}", names(files))),
        None => Err("no `file`".into()),
    }
}

fn names(files: &[&str]) -> String {
    if files.is_empty() {
        "no CSV file (only `hil run` cases have time series)".into()
    } else {
        files.join(", ")
    }
}

impl SeriesCheck {
    /// Parses one `series` entry; `files` are the CSV files the case writes.
    pub fn from_toml(v: toml::Value, files: &[&str]) -> Result<Self, String> {
        let s: Self = from_value(v, files)?;
        if s.max_abs.is_none() && s.min.is_none() && s.max.is_none() {
            return Err(format!(
                "{} `{}`: give `max_abs`, `min` or `max`",
                s.file, s.column
            ));
        }
        Ok(s)
    }

    /// The check in words.
    pub fn describe(&self) -> String {
        let mut b = Vec::new();
        if let Some(m) = self.max_abs {
            b.push(format!("|{}| <= {m}", self.column));
        }
        if let Some(m) = self.min {
            b.push(format!("{} >= {m}", self.column));
        }
        if let Some(m) = self.max {
            b.push(format!("{} <= {m}", self.column));
        }
        let to = self
            .to_s
            .map(|t| format!(" to {t} s"))
            .unwrap_or(" on".into());
        format!(
            "{}: {} from {} s{to}",
            self.file,
            b.join(" and "),
            self.from_s
        )
    }

    /// Reads the case's file in `dir` and checks the window.
    pub fn check(&self, dir: &Path) -> Result<Verdict, String> {
        let (mut lo, mut hi, mut n) = (f64::INFINITY, f64::NEG_INFINITY, 0u64);
        let mut worst: Option<(f64, f64)> = None;
        for_rows(&dir.join(&self.file), &self.column, |t, cell| {
            if t < self.from_s || self.to_s.is_some_and(|e| t > e) || cell.is_empty() {
                return Ok(true);
            }
            let x: f64 = cell.parse().map_err(|_| {
                format!(
                    "{}: `{}` = {cell:?} at t = {t} s is no number",
                    self.file, self.column
                )
            })?;
            n += 1;
            lo = lo.min(x);
            hi = hi.max(x);
            if !self.within(x) && worst.is_none() {
                worst = Some((t, x));
            }
            Ok(true)
        })?;
        let pass = n > 0 && worst.is_none();
        let measured = match (n, worst) {
            (0, _) => "no samples in the window".to_string(),
            (_, Some((t, x))) => {
                format!("{x} at t = {t} s (first outside; range {lo} to {hi} over {n} samples)")
            }
            _ => format!("range {lo} to {hi} over {n} samples"),
        };
        Ok(Verdict {
            check: self.describe(),
            measured,
            pass,
        })
    }

    fn within(&self, x: f64) -> bool {
        self.max_abs.is_none_or(|m| x.abs() <= m)
            && self.min.is_none_or(|m| x >= m)
            && self.max.is_none_or(|m| x <= m)
    }
}

impl EventCheck {
    /// Parses one `events` entry; `files` are the CSV files the case writes.
    pub fn from_toml(v: toml::Value, files: &[&str]) -> Result<Self, String> {
        let e: Self = from_value(v, files)?;
        if e.equals.as_str().is_none()
            && e.equals.as_float().is_none()
            && e.equals.as_integer().is_none()
        {
            return Err(format!(
                "{} `{}`: `equals` must be a string or a number",
                e.file, e.column
            ));
        }
        if !(e.within_s.is_finite() && e.within_s >= 0.0) {
            return Err(format!(
                "{} `{}`: `within_s` must be >= 0",
                e.file, e.column
            ));
        }
        Ok(e)
    }

    fn wanted(&self) -> String {
        match &self.equals {
            toml::Value::String(s) => s.clone(),
            v => v.to_string(),
        }
    }

    /// The check in words.
    pub fn describe(&self) -> String {
        format!(
            "{}: {} == {} within {} s of t = {} s",
            self.file,
            self.column,
            self.wanted(),
            self.within_s,
            self.after_s
        )
    }

    fn matches(&self, cell: &str) -> bool {
        match (&self.equals, cell.parse::<f64>()) {
            (toml::Value::String(s), _) => cell == s,
            (v, Ok(x)) => v.as_float().or(v.as_integer().map(|i| i as f64)) == Some(x),
            _ => false,
        }
    }

    /// Reads the case's file in `dir` and finds the first matching row.
    pub fn check(&self, dir: &Path) -> Result<Verdict, String> {
        let mut first = None;
        for_rows(&dir.join(&self.file), &self.column, |t, cell| {
            if t >= self.after_s && self.matches(cell) {
                first = Some(t);
                return Ok(false);
            }
            Ok(true)
        })?;
        let (measured, pass) = match first {
            Some(t) => (
                format!("first at t = {t} s ({:.3} s after)", t - self.after_s),
                t - self.after_s <= self.within_s + 1e-9,
            ),
            None => ("never".to_string(), false),
        };
        Ok(Verdict {
            check: self.describe(),
            measured,
            pass,
        })
    }
}

/// Calls `f(t_s, cell of column)` for each row of the CSV file at `path` until it returns
/// false. An unknown column is an error naming it and listing the header's columns.
fn for_rows(
    path: &Path,
    column: &str,
    mut f: impl FnMut(f64, &str) -> Result<bool, String>,
) -> Result<(), String> {
    let name = path.display();
    let file = std::fs::File::open(path).map_err(|e| format!("cannot read {name}: {e}"))?;
    let mut lines = std::io::BufReader::new(file).lines();
    let header = match lines.next() {
        Some(h) => h.map_err(|e| format!("cannot read {name}: {e}"))?,
        None => return Err(format!("{name} is empty (no header)")),
    };
    let cols: Vec<&str> = header.split(',').collect();
    let at = |c: &str| cols.iter().position(|h| *h == c);
    let (Some(ti), Some(ci)) = (at("t_s"), at(column)) else {
        return Err(format!(
            "{name} has no column `{column}` (or no t_s); its columns: {}",
            cols.join(", ")
        ));
    };
    for (k, line) in lines.enumerate() {
        let line = line.map_err(|e| format!("cannot read {name}: {e}"))?;
        let cells: Vec<&str> = line.split(',').collect();
        let bad = || format!("{name}: line {} is malformed", k + 2);
        let t: f64 = cells.get(ti).and_then(|c| c.parse().ok()).ok_or_else(bad)?;
        if !f(t, cells.get(ci).ok_or_else(bad)?)? {
            break;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir_with(csv: &str) -> std::path::PathBuf {
        let d =
            std::env::temp_dir().join(format!("hil-series-{}-{}", std::process::id(), csv.len()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("flight_status.csv"), csv).unwrap();
        d
    }

    const CSV: &str =
        "tick,t_s,mx_am2,mode\n0,0,1.5,Init\n1,1,0.5,Detumble\n2,2,-0.05,Safe\n3,3,0.02,Safe\n";
    const FILES: &[&str] = &["flight_status.csv"];

    fn series(s: &str) -> Result<SeriesCheck, String> {
        SeriesCheck::from_toml(toml::from_str(s).unwrap(), FILES)
    }

    #[test]
    fn windows_bounds_and_unknown_columns() {
        let d = dir_with(CSV);
        let ok = series("file = 'flight_status.csv'\ncolumn = 'mx_am2'\nfrom_s = 2\nmax_abs = 0.1")
            .unwrap();
        assert!(ok.check(&d).unwrap().pass);
        let bad =
            series("file = 'flight_status.csv'\ncolumn = 'mx_am2'\nfrom_s = 1\nmax_abs = 0.1")
                .unwrap();
        let v = bad.check(&d).unwrap();
        assert!(
            !v.pass && v.measured.starts_with("0.5 at t = 1 s"),
            "{}",
            v.measured
        );
        let e = series("file = 'flight_status.csv'\ncolumn = 'm_x'\nmax = 1")
            .unwrap()
            .check(&d)
            .unwrap_err();
        assert!(e.contains("`m_x`") && e.contains("mx_am2, mode"), "{e}");
        assert!(series("file = 'truth.csv'\ncolumn = 'x'\nmax = 1")
            .unwrap_err()
            .contains("writes flight_status.csv"));
        assert!(series("file = 'flight_status.csv'\ncolumn = 'x'")
            .unwrap_err()
            .contains("max_abs"));
        assert!(series("file = 'flight_status.csv'\ncolumn = 'x'\nmax = 1\nmx = 2").is_err());
    }

    #[test]
    fn events_find_the_first_row() {
        let d = dir_with(CSV);
        let ev = |s: &str| EventCheck::from_toml(toml::from_str(s).unwrap(), FILES).unwrap();
        let v = ev("file = 'flight_status.csv'\ncolumn = 'mode'\nequals = 'Safe'\nafter_s = 1\nwithin_s = 1").check(&d).unwrap();
        assert!(v.pass, "{}", v.measured);
        let v = ev("file = 'flight_status.csv'\ncolumn = 'mode'\nequals = 'Safe'\nwithin_s = 1")
            .check(&d)
            .unwrap();
        assert!(!v.pass && v.measured.contains("t = 2 s"), "{}", v.measured);
        let v = ev("file = 'flight_status.csv'\ncolumn = 'tick'\nequals = 9\nwithin_s = 1")
            .check(&d)
            .unwrap();
        assert_eq!(v.measured, "never");
    }
}
