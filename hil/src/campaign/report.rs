//! The campaign's results for people: a Markdown summary (a table per case: each
//! expectation, the value measured, pass or fail) and one progress line per case on stderr.

use super::{CampaignResult, CaseResult, Outcome};

/// The Markdown summary's name in the campaign's output folder.
pub const FILE: &str = "summary.md";

/// A case's outcome in one word.
pub fn word(o: &Outcome) -> &'static str {
    match o {
        Outcome::Passed => "PASS",
        Outcome::Failed => "FAIL",
        Outcome::Error(_) => "ERROR",
        Outcome::Skipped(_) => "SKIP",
    }
}

/// Prints the progress line of case `k` of `n`: name, outcome, wall time, and the first
/// failed expectation or the error.
pub fn progress(r: &CaseResult, k: usize, n: usize) {
    let why = match &r.outcome {
        Outcome::Failed => r
            .verdicts
            .iter()
            .find(|v| !v.pass)
            .map(|v| format!(": expected {}, measured {}", v.check, v.measured))
            .unwrap_or_default(),
        Outcome::Error(e) | Outcome::Skipped(e) => format!(": {e}"),
        Outcome::Passed => String::new(),
    };
    eprintln!(
        "hil campaign: [{}/{n}] {} {} {:.1} s{why}",
        k + 1,
        r.case.name,
        word(&r.outcome),
        r.wall.as_secs_f64()
    );
}

fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// The Markdown summary of `r`.
pub fn to_markdown(r: &CampaignResult) -> String {
    let [passed, failed, errors, skipped] = r.counts();
    let mut m = format!("# Campaign {}\n\n", r.name);
    m += &format!(
        "{} cases: {passed} passed, {failed} failed, {errors} could not run, {skipped} skipped; {:.1} s wall time.\n",
        r.cases.len(),
        r.wall.as_secs_f64()
    );
    if let Some(sig) = r.signal {
        m += &format!("\nInterrupted by signal {sig}: the cases not started are skipped.\n");
    }
    for c in &r.cases {
        m += &case_section(c);
    }
    m
}

fn case_section(c: &CaseResult) -> String {
    let mut m = format!(
        "\n## {} ({}, {:.1} s)\n\n",
        c.case.name,
        word(&c.outcome),
        c.wall.as_secs_f64()
    );
    if !c.case.description.is_empty() {
        m += &format!("{}\n\n", c.case.description);
    }
    m += &format!(
        "`hil {} {}` into `{}`\n\n",
        c.case.kind.name(),
        c.case.args.join(" "),
        c.folder.display()
    );
    if let Outcome::Error(e) | Outcome::Skipped(e) = &c.outcome {
        m += &format!("{}: {}\n\n", word(&c.outcome), cell(e));
    }
    if !c.verdicts.is_empty() {
        m += "| expectation | measured | result |\n|---|---|---|\n";
        for v in &c.verdicts {
            let ok = if v.pass { "pass" } else { "**FAIL**" };
            m += &format!("| `{}` | {} | {ok} |\n", cell(&v.check), cell(&v.measured));
        }
    }
    m
}
