//! The campaign file: TOML parsed into typed cases, every error naming the case and the key,
//! checked whole before anything runs (docs/CAMPAIGNS.md gives the format).

use super::expect::Expectation;
use super::fields;
use super::series::{EventCheck, SeriesCheck};
use serde::Deserialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Which `hil` subcommand a case runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    /// `hil run`: a run folder with summary.json, truth.csv, flight_status.csv.
    Run,
    /// `hil ensemble`: members.jsonl and the statistics (statistics.json).
    Ensemble,
    /// `hil replay`: the replay report (replay.json).
    Replay,
}

impl Kind {
    /// The subcommand's name.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Run => "run",
            Kind::Ensemble => "ensemble",
            Kind::Replay => "replay",
        }
    }

    /// The JSON file of the case's folder that the expectations read.
    pub fn json_file(self) -> &'static str {
        match self {
            Kind::Run => "summary.json",
            Kind::Ensemble => "statistics.json",
            Kind::Replay => "replay.json",
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileToml {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    description: Option<String>,
    #[serde(rename = "case", default)]
    cases: Vec<CaseToml>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CaseToml {
    name: String,
    #[serde(default)]
    description: Option<String>,
    command: Kind,
    #[serde(default)]
    args: Vec<String>,
    #[serde(default)]
    needs: Vec<String>,
    #[serde(default)]
    requires: Option<String>,
    #[serde(default)]
    expect: Vec<String>,
    #[serde(default)]
    series: Vec<toml::Value>,
    #[serde(default)]
    events: Vec<toml::Value>,
}

/// One case: the command and its flags, and what its outputs must show.
#[derive(Debug, Clone)]
pub struct Case {
    /// Unique, a safe folder name.
    pub name: String,
    /// For people (the Markdown summary and the JUnit system-out).
    pub description: String,
    /// The subcommand.
    pub kind: Kind,
    /// Its flags as given (`{out}` is replaced by the campaign's output folder).
    pub args: Vec<String>,
    /// Cases that must have run first (their outputs are this case's inputs).
    pub needs: Vec<String>,
    /// A named prerequisite (`"mcu"`: `MCU_TESTS=0` skips the case, loudly).
    pub requires: Option<String>,
    /// Comparisons on the case's JSON file.
    pub expect: Vec<Expectation>,
    /// Bounds on a CSV column over a time window.
    pub series: Vec<SeriesCheck>,
    /// A column reaching a value within a time.
    pub events: Vec<EventCheck>,
}

/// A parsed, checked campaign.
#[derive(Debug, Clone)]
pub struct Campaign {
    /// Its name (the JUnit testsuite's): the file's `name`, else the file's stem.
    pub name: String,
    /// For people.
    pub description: String,
    /// The folder relative paths of the cases resolve against (the file's).
    pub base: PathBuf,
    /// The cases, in the file's order.
    pub cases: Vec<Case>,
}

/// Whether `name` is safe as a folder name: letters, digits, `_`, `-`, `.`, not starting with
/// `.` or `-`, at most 64 characters.
pub fn safe_name(name: &str) -> bool {
    let ok = |c: char| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.');
    !name.is_empty() && name.len() <= 64 && name.chars().all(ok) && !name.starts_with(['.', '-'])
}

/// Reads and checks the campaign file `path`.
pub fn load(path: &Path) -> Result<Campaign, String> {
    let text = outputs::read_to_string_limited(path, 4 << 20)?;
    parse(&text, path).map_err(|e| format!("{}: {e}", path.display()))
}

/// Parses a campaign's text (`path` names its folder and default name).
pub fn parse(text: &str, path: &Path) -> Result<Campaign, String> {
    let f: FileToml = toml::from_str(text).map_err(|e| e.to_string())?;
    if f.cases.is_empty() {
        return Err("no [[case]]: a campaign needs at least one".into());
    }
    let mut cases = Vec::new();
    let mut seen = BTreeSet::new();
    for c in f.cases {
        let case = check_case(c, &seen)?;
        seen.insert(case.name.clone());
        cases.push(case);
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok(Campaign {
        name: f.name.or(stem).unwrap_or_else(|| "campaign".into()),
        description: f.description.unwrap_or_default(),
        base: if base.as_os_str().is_empty() {
            PathBuf::from(".")
        } else {
            base
        },
        cases,
    })
}

/// One case checked: its name, needs (earlier cases only), flags and expectations.
fn check_case(c: CaseToml, earlier: &BTreeSet<String>) -> Result<Case, String> {
    let n = &c.name;
    if !safe_name(n) {
        return Err(format!("case {n:?}: `name` must be a safe folder name (letters, digits, _ - ., not starting with . or -, at most 64 characters)"));
    }
    if earlier.contains(n) {
        return Err(format!(
            "case {n:?}: `name` used twice (case names must be unique: each is a folder)"
        ));
    }
    for need in &c.needs {
        if !earlier.contains(need) {
            return Err(format!(
                "case {n:?}: `needs` names {need:?}, which is not a case above it"
            ));
        }
    }
    if let Some(r) = &c.requires {
        if r != "mcu" {
            return Err(format!(
                "case {n:?}: `requires` = {r:?}: the only prerequisite known is \"mcu\""
            ));
        }
    }
    check_args(n, c.command, &c.args)?;
    let known = fields::known(c.command, on_socketcan(&c.args));
    let expect = c
        .expect
        .iter()
        .map(|e| {
            Expectation::parse(e, &known).map_err(|m| format!("case {n:?}: `expect` {e:?}: {m}"))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let files = csv_files(c.command);
    let series = c
        .series
        .into_iter()
        .map(|v| SeriesCheck::from_toml(v, files).map_err(|m| format!("case {n:?}: `series`: {m}")))
        .collect::<Result<Vec<_>, _>>()?;
    let events = c
        .events
        .into_iter()
        .map(|v| EventCheck::from_toml(v, files).map_err(|m| format!("case {n:?}: `events`: {m}")))
        .collect::<Result<Vec<_>, _>>()?;
    if expect.is_empty() && series.is_empty() && events.is_empty() {
        return Err(format!(
            "case {n:?}: no `expect`, `series` or `events`: a case must check something"
        ));
    }
    Ok(Case {
        name: c.name,
        description: c.description.unwrap_or_default(),
        kind: c.command,
        args: c.args,
        needs: c.needs,
        requires: c.requires,
        expect,
        series,
        events,
    })
}

/// Whether a run's flags put it on SocketCAN (`--bus vcan0`): then the plant process writes
/// plant_report.json, not summary.json.
pub fn on_socketcan(args: &[String]) -> bool {
    args.iter()
        .enumerate()
        .any(|(k, a)| match a.strip_prefix("--bus=") {
            Some(v) => v != "virtual",
            None => a == "--bus" && args.get(k + 1).is_some_and(|v| v != "virtual"),
        })
}

impl Case {
    /// The JSON file of the case's folder that its expectations read.
    pub fn json_file(&self) -> &'static str {
        match self.kind {
            Kind::Run if on_socketcan(&self.args) => "plant_report.json",
            k => k.json_file(),
        }
    }
}

/// The CSV files a case of `kind` writes (what `series` and `events` may read).
fn csv_files(kind: Kind) -> &'static [&'static str] {
    match kind {
        Kind::Run => &["truth.csv", "flight_status.csv"],
        Kind::Ensemble | Kind::Replay => &[],
    }
}

/// Refuses the flags the campaign sets itself (where the outputs go, and --force).
fn check_args(case: &str, kind: Kind, args: &[String]) -> Result<(), String> {
    let own: &[&str] = match kind {
        Kind::Run => &["--out", "--force", "--monitor"],
        Kind::Ensemble => &["--out", "--force", "--dry-run"],
        Kind::Replay => &["--json", "--force"],
    };
    for a in args {
        let flag = a.split('=').next().unwrap_or(a);
        if own.contains(&flag) {
            return Err(format!("case {case:?}: `args` holds {flag}: the campaign sets it (each case writes into OUT/{case}; --force is the campaign's)"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_str(s: &str) -> Result<Campaign, String> {
        parse(s, Path::new("dir/c.toml"))
    }

    const OK: &str = r#"
[[case]]
name = "a"
command = "run"
args = ["--minutes", "1"]
expect = ["status == \"complete\""]
"#;

    #[test]
    fn a_case_parses_with_its_folder_and_name() {
        let c = parse_str(OK).unwrap();
        assert_eq!(c.name, "c");
        assert_eq!(c.base, PathBuf::from("dir"));
        assert_eq!(c.cases[0].kind, Kind::Run);
    }

    #[test]
    fn duplicate_and_unsafe_names_are_refused() {
        let twice = format!("{OK}{OK}");
        assert!(parse_str(&twice).unwrap_err().contains("used twice"));
        for bad in ["../x", "a/b", ".hidden", "", "-x"] {
            let t = OK.replace("name = \"a\"", &format!("name = {bad:?}"));
            assert!(
                parse_str(&t).unwrap_err().contains("safe folder name"),
                "{bad}"
            );
        }
    }

    #[test]
    fn a_misspelt_field_is_refused_naming_case_and_field() {
        let t = OK.replace("status ==", "detumble_al_s <");
        let e = parse_str(&t).unwrap_err();
        assert!(
            e.contains("case \"a\"") && e.contains("detumble_al_s"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_needs_and_own_flags_are_refused() {
        let t = OK.replace("command", "comand");
        assert!(parse_str(&t).unwrap_err().contains("comand"));
        let t = OK.replace("args = [", "needs = [\"b\"]\nargs = [");
        assert!(parse_str(&t).unwrap_err().contains("needs"));
        let t = OK.replace("\"--minutes\"", "\"--out\", \"x\", \"--minutes\"");
        assert!(parse_str(&t).unwrap_err().contains("--out"));
    }
}
