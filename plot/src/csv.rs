//! A small CSV reader: header row, columns picked by name, numbers (and 0/1/true/false).

use crate::PlotError;
use std::collections::HashMap;
use std::path::Path;

/// Columns read from one CSV file, by name.
#[derive(Debug, Default)]
pub(crate) struct Table {
    /// Values of each requested column that was present, in row order.
    pub columns: HashMap<String, Vec<f64>>,
    /// Number of data rows.
    pub rows: usize,
}

impl Table {
    /// Take a column out of the table (present only if it was in the header).
    pub fn take(&mut self, name: &str) -> Option<Vec<f64>> {
        self.columns.remove(name)
    }
}

/// Split one CSV line into fields (RFC 4180 quotes, no embedded newlines).
pub(crate) fn split_fields(line: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut in_quotes = false;
    while let Some(c) = chars.next() {
        if in_quotes {
            if c == '"' {
                if chars.peek() == Some(&'"') {
                    cur.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                cur.push(c);
            }
        } else {
            match c {
                ',' => out.push(std::mem::take(&mut cur)),
                '"' if cur.trim().is_empty() => {
                    cur.clear();
                    in_quotes = true;
                }
                _ => cur.push(c),
            }
        }
    }
    if in_quotes {
        return Err("unterminated quoted field".into());
    }
    out.push(cur);
    Ok(out)
}

/// Parse a numeric field: a float, or `true`/`false`.
fn parse_value(s: &str) -> Option<f64> {
    let s = s.trim();
    if s.eq_ignore_ascii_case("true") {
        return Some(1.0);
    }
    if s.eq_ignore_ascii_case("false") {
        return Some(0.0);
    }
    s.parse::<f64>().ok()
}

/// Read `path`, keeping the columns named in `wanted` that the header has.
///
/// Blank lines are skipped. A row with the wrong number of fields, or a wanted field
/// that is not a number, is an error naming the (1-based) line.
pub(crate) fn read_table(path: &Path, wanted: &[&str]) -> Result<Table, PlotError> {
    read_table_opts(path, wanted, false)
}

/// [`read_table`], except that an empty field reads as NaN: the estimator's columns of
/// `flight_status.csv` are empty on a step where the law did not run.
pub(crate) fn read_table_with_gaps(path: &Path, wanted: &[&str]) -> Result<Table, PlotError> {
    read_table_opts(path, wanted, true)
}

/// The file at `path` parsed by [`parse_table`] with `gaps`.
fn read_table_opts(path: &Path, wanted: &[&str], gaps: bool) -> Result<Table, PlotError> {
    let text = std::fs::read_to_string(path).map_err(|source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_table(path, &text, wanted, gaps)
}

/// Parse CSV text (see [`read_table`]; `gaps`: an empty field is NaN, see
/// [`read_table_with_gaps`]); `path` is only used in errors.
pub(crate) fn parse_table(
    path: &Path,
    text: &str,
    wanted: &[&str],
    gaps: bool,
) -> Result<Table, PlotError> {
    let bad = |line: usize, msg: String| PlotError::Parse {
        path: path.to_path_buf(),
        line,
        msg,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let (hline, header) = lines.next().ok_or_else(|| PlotError::Empty {
        path: path.to_path_buf(),
    })?;
    let names: Vec<String> = split_fields(header.trim_start_matches('\u{feff}'))
        .map_err(|m| bad(hline, m))?
        .into_iter()
        .map(|s| s.trim().to_string())
        .collect();
    let mut picks: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut pick_names = Vec::new();
    for w in wanted {
        if let Some(idx) = names.iter().position(|n| n == w) {
            picks.push((idx, Vec::new()));
            pick_names.push(w.to_string());
        }
    }
    let mut rows = 0;
    for (lineno, line) in lines {
        let fields = split_fields(line).map_err(|m| bad(lineno, m))?;
        if fields.len() != names.len() {
            return Err(bad(
                lineno,
                format!(
                    "expected {} fields (as in the header), found {}",
                    names.len(),
                    fields.len()
                ),
            ));
        }
        for (k, (idx, col)) in picks.iter_mut().enumerate() {
            let raw = &fields[*idx];
            if gaps && raw.trim().is_empty() {
                col.push(f64::NAN);
                continue;
            }
            let v = parse_value(raw).ok_or_else(|| {
                bad(
                    lineno,
                    format!(
                        "column `{}`: `{}` is not a number",
                        pick_names[k],
                        raw.trim()
                    ),
                )
            })?;
            col.push(v);
        }
        rows += 1;
    }
    Ok(Table {
        columns: pick_names
            .into_iter()
            .zip(picks.into_iter().map(|(_, c)| c))
            .collect(),
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_handles_quotes() {
        assert_eq!(split_fields("a,\"b,c\",d").unwrap(), vec!["a", "b,c", "d"]);
        assert_eq!(split_fields("\"x\"\"y\"").unwrap(), vec!["x\"y"]);
        assert_eq!(split_fields("").unwrap(), vec![""]);
        assert!(split_fields("\"open").is_err());
    }

    #[test]
    fn picks_by_name_and_ignores_others() {
        let text = "b,mode,a\r\n1,Safe,2\n\n3,MpcCondition1,4\n";
        let mut t = parse_table(Path::new("x.csv"), text, &["a", "b", "zz"], false).unwrap();
        assert_eq!(t.rows, 2);
        assert_eq!(t.take("a").unwrap(), vec![2.0, 4.0]);
        assert_eq!(t.take("b").unwrap(), vec![1.0, 3.0]);
        assert!(t.take("zz").is_none());
    }

    #[test]
    fn bad_field_names_line() {
        let text = "a,b\n1,2\n\n3,oops\n";
        let e = parse_table(Path::new("x.csv"), text, &["a", "b"], false).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("line 4"), "{s}");
        assert!(s.contains("oops"), "{s}");
        let e = parse_table(Path::new("x.csv"), "a,b\n1\n", &["a"], false).unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
    }

    #[test]
    fn gaps_read_as_nan_only_when_asked() {
        let text = "a,b\n1,\n2,3\n";
        let mut t = parse_table(Path::new("x"), text, &["a", "b"], true).unwrap();
        let b = t.take("b").unwrap();
        assert!(b[0].is_nan() && b[1] == 3.0, "{b:?}");
        assert!(parse_table(Path::new("x"), text, &["b"], false).is_err());
    }

    #[test]
    fn bools_parse() {
        let mut t = parse_table(Path::new("x"), "s\ntrue\n0\nFALSE\n1\n", &["s"], false).unwrap();
        assert_eq!(t.take("s").unwrap(), vec![1.0, 0.0, 0.0, 1.0]);
    }
}
