//! The campaign's results as JUnit XML, in the Jenkins/Ant layout every CI renders: one
//! `testsuite` per campaign, one `testcase` per case, a `failure` per failed expectation
//! (expected vs measured), an `error` for a case that could not run, `skipped` for one not
//! run, the case's wall time, and its run folder as `[[ATTACHMENT|path]]` in `system-out`.
//!
//! Written here rather than with a JUnit crate: quick-junit writes a `skipped` attribute on
//! `testsuites` and one failure per test case, and the Jenkins schema
//! (tests/python/data/junit-jenkins.xsd) allows neither.

use super::{CampaignResult, CaseResult, Outcome};

/// Escapes `s` for XML text and attributes; characters XML 1.0 cannot hold (control
/// characters such as a terminal's ESC) become `?`.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            '\t' | '\n' | '\r' => o.push(c),
            c if (c as u32) < 0x20 || c == '\u{FFFE}' || c == '\u{FFFF}' => o.push('?'),
            c => o.push(c),
        }
    }
    o
}

fn secs(d: std::time::Duration) -> String {
    format!("{:.3}", d.as_secs_f64())
}

/// The JUnit XML document of `r`.
pub fn to_xml(r: &CampaignResult) -> String {
    let [_, failed, errors, skipped] = r.counts();
    let (name, n, t) = (escape(&r.name), r.cases.len(), secs(r.wall));
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    x += &format!("<testsuites name=\"{name}\" tests=\"{n}\" failures=\"{failed}\" errors=\"{errors}\" time=\"{t}\">\n");
    x += &format!("  <testsuite name=\"{name}\" tests=\"{n}\" failures=\"{failed}\" errors=\"{errors}\" skipped=\"{skipped}\" time=\"{t}\">\n");
    if let Some(sig) = r.signal {
        x += &format!("    <system-err>interrupted by signal {sig}: cases not started are skipped</system-err>\n");
    }
    for c in &r.cases {
        x += &testcase(&r.name, c);
    }
    x += "  </testsuite>\n</testsuites>\n";
    x
}

fn testcase(suite: &str, c: &CaseResult) -> String {
    let mut x = format!(
        "    <testcase name=\"{}\" classname=\"{}.{}\" time=\"{}\">\n",
        escape(&c.case.name),
        escape(suite),
        c.case.kind.name(),
        secs(c.wall)
    );
    match &c.outcome {
        Outcome::Passed => {}
        Outcome::Failed => {
            for v in c.verdicts.iter().filter(|v| !v.pass) {
                let m = format!("expected {}; measured {}", v.check, v.measured);
                x += &format!(
                    "      <failure type=\"expectation\" message=\"{}\">{}</failure>\n",
                    escape(&m),
                    escape(&m)
                );
            }
        }
        Outcome::Error(e) => {
            x += &format!(
                "      <error type=\"could_not_run\" message=\"{}\">{}</error>\n",
                escape(e),
                escape(e)
            );
        }
        Outcome::Skipped(why) => x += &format!("      <skipped message=\"{}\"/>\n", escape(why)),
    }
    x += &format!(
        "      <system-out>{}</system-out>\n",
        escape(&system_out(c))
    );
    x += "    </testcase>\n";
    x
}

/// What a case's `system-out` says: its description, command, every verdict, and its
/// folder and log as attachments (the Jenkins JUnit Attachments plugin's syntax).
fn system_out(c: &CaseResult) -> String {
    let mut s = String::new();
    if !c.case.description.is_empty() {
        s += &format!("{}\n", c.case.description);
    }
    s += &format!("hil {} {}\n", c.case.kind.name(), c.case.args.join(" "));
    for v in &c.verdicts {
        let mark = if v.pass { "pass" } else { "FAIL" };
        s += &format!("{mark}: {} (measured {})\n", v.check, v.measured);
    }
    s += &format!("[[ATTACHMENT|{}]]\n", c.folder.display());
    s += &format!("[[ATTACHMENT|{}]]\n", c.log.display());
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_control_characters() {
        assert_eq!(
            escape("a<b & \"c\"\u{1b}[0m"),
            "a&lt;b &amp; &quot;c&quot;?[0m"
        );
    }
}
