//! The house rules a newcomer can rely on, checked on the source itself:
//! * no product function over 80 lines unless a `// Long:` comment above it says why;
//! * every library crate denies missing docs;
//! * library code never imports the command line (`crate::cli`), so the two cannot form a
//!   circle;
//! * comments do not point to a tracker's "issue N" (a reader may not have it);
//! * the README names every script in `scripts/`.

use std::path::{Path, PathBuf};

/// The longest product function without a stated reason.
const MAX_LINES: usize = 80;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The workspace's product sources: every `src/` and `benches/` `.rs` file of a crate
/// (tests, examples, the fuzz crate and build output excluded).
fn product_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() {
                if !matches!(
                    name.as_str(),
                    "target" | ".git" | "fuzz" | "tests" | "examples" | "node_modules"
                ) {
                    walk(&p, out);
                }
            } else if name.ends_with(".rs") {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(&root(), &mut out);
    out.retain(|p| {
        let s = p.to_string_lossy();
        s.contains("/src/") || s.contains("/benches/")
    });
    out.sort();
    out
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root())
        .unwrap_or(p)
        .to_string_lossy()
        .into_owned()
}

/// `text` without string literals and `//` comments, for counting braces.
fn code_only(line: &str) -> String {
    let mut out = String::new();
    let mut chars = line.chars().peekable();
    let mut in_str = false;
    while let Some(c) = chars.next() {
        if in_str {
            match c {
                '\\' => {
                    chars.next();
                }
                '"' => in_str = false,
                _ => {}
            }
            continue;
        }
        match c {
            '"' => in_str = true,
            '\'' => {
                // A char literal such as '{' (a lifetime has no closing quote nearby).
                let rest: String = chars.clone().take(3).collect();
                if rest.len() >= 2 && (rest.as_bytes()[1] == b'\'' || rest.starts_with('\\')) {
                    for _ in 0..rest.find('\'').map_or(0, |k| k + 1) {
                        chars.next();
                    }
                }
            }
            '/' if chars.peek() == Some(&'/') => break,
            _ => out.push(c),
        }
    }
    out
}

/// Is `line` the start of a function definition?
fn fn_name(line: &str) -> Option<&str> {
    let t = line.trim_start();
    let mut rest = t;
    for prefix in [
        "pub(crate) ",
        "pub(super) ",
        "pub ",
        "const ",
        "async ",
        "unsafe ",
    ] {
        rest = rest.strip_prefix(prefix).unwrap_or(rest);
    }
    let rest = rest.strip_prefix("fn ")?;
    let end = rest.find(|c: char| !(c.is_alphanumeric() || c == '_'))?;
    Some(&rest[..end])
}

/// The functions of `text` longer than [`MAX_LINES`] with no `// Long:` reason in the six
/// lines above them: (name, first line, lines).
fn long_functions(text: &str) -> Vec<(String, usize, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    // Unit tests are not product code.
    let end = lines
        .iter()
        .position(|l| l.starts_with("#[cfg(test)]"))
        .unwrap_or(lines.len());
    let mut found = Vec::new();
    let mut i = 0;
    while i < end {
        let Some(name) = fn_name(lines[i]) else {
            i += 1;
            continue;
        };
        let (mut depth, mut started, mut j) = (0i32, false, i);
        while j < end {
            let code = code_only(lines[j]);
            if !started && code.contains(';') && !code.contains('{') {
                break; // a declaration without a body (a trait method)
            }
            for c in code.chars() {
                match c {
                    '{' => {
                        depth += 1;
                        started = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if started && depth <= 0 {
                break;
            }
            j += 1;
        }
        let n = j + 1 - i;
        let reason = lines[i.saturating_sub(6)..i]
            .iter()
            .any(|l| l.contains("// Long:"));
        if started && n > MAX_LINES && !reason {
            found.push((name.to_string(), i + 1, n));
        }
        i = if started { j + 1 } else { i + 1 };
    }
    found
}

#[test]
fn the_length_check_sees_a_long_function_and_its_reason() {
    let body = "    x += 1;\n".repeat(MAX_LINES);
    let long = format!("fn big() {{\n{body}}}\nfn small() {{ let s = \"}}\"; }}\n");
    assert_eq!(
        long_functions(&long),
        vec![("big".into(), 1, MAX_LINES + 2)]
    );
    let reasoned = format!("// Long: a table, row by row.\n{long}");
    assert!(long_functions(&reasoned).is_empty());
}

#[test]
fn no_product_function_is_long_without_a_reason() {
    let mut long = Vec::new();
    for f in product_files() {
        let text = std::fs::read_to_string(&f).unwrap();
        for (name, line, n) in long_functions(&text) {
            long.push(format!("{}:{line} {name} ({n} lines)", rel(&f)));
        }
    }
    assert!(
        long.is_empty(),
        "functions over {MAX_LINES} lines without a `// Long:` reason above them:\n{}",
        long.join("\n")
    );
}

/// The workspace members whose crate has a library (`src/lib.rs`).
fn library_crates() -> Vec<PathBuf> {
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).unwrap();
    let start = manifest.find("members = [").unwrap() + "members = [".len();
    let end = start + manifest[start..].find(']').unwrap();
    manifest[start..end]
        .split(',')
        .map(|s| s.trim().trim_matches('"'))
        .filter(|s| !s.is_empty())
        .map(|m| root().join(m).join("src/lib.rs"))
        .filter(|p| p.exists())
        .collect()
}

#[test]
fn every_library_crate_denies_missing_docs() {
    let libs = library_crates();
    assert!(libs.len() >= 8, "{libs:?}");
    let without: Vec<String> = libs
        .iter()
        .filter(|p| {
            !std::fs::read_to_string(p)
                .unwrap()
                .contains("#![deny(missing_docs)]")
        })
        .map(|p| rel(p))
        .collect();
    assert!(
        without.is_empty(),
        "library crates without #![deny(missing_docs)]: {without:?}"
    );
}

#[test]
fn library_code_never_imports_the_command_line() {
    let mut bad = Vec::new();
    for f in product_files() {
        let r = rel(&f);
        if r.starts_with("hil/src/cli/") || r == "hil/src/main.rs" || r == "hil/src/lib.rs" {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        if text.contains("crate::cli") || text.contains("hil::cli") {
            bad.push(r);
        }
    }
    assert!(bad.is_empty(), "library files using the CLI: {bad:?}");
}

#[test]
fn comments_do_not_point_to_tracker_issues() {
    let mut bad = Vec::new();
    for f in product_files() {
        let text = std::fs::read_to_string(&f).unwrap();
        for (k, line) in text.lines().enumerate() {
            let Some(c) = line.find("//") else {
                continue;
            };
            let comment = line[c..].to_lowercase();
            let mut words = comment.split(|ch: char| !ch.is_alphanumeric());
            while let Some(w) = words.next() {
                if w == "issue"
                    && words
                        .clone()
                        .next()
                        .is_some_and(|n| n.parse::<u32>().is_ok())
                {
                    bad.push(format!("{}:{}", rel(&f), k + 1));
                }
            }
        }
    }
    assert!(bad.is_empty(), "comments naming a tracker's issue: {bad:?}");
}

#[test]
fn the_readme_names_every_script() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let mut missing = Vec::new();
    for e in std::fs::read_dir(root().join("scripts")).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') || name == "requirements.txt" || name == "__pycache__" {
            continue;
        }
        if !readme.contains(&name) {
            missing.push(name);
        }
    }
    missing.sort();
    assert!(
        missing.is_empty(),
        "scripts/ entries the README does not name: {missing:?}"
    );
}

/// Whether `text` names something that produces figures: a script, a cargo command, a `hil`
/// command or a test or bench file.
fn names_a_source(text: &str) -> bool {
    [
        "scripts/", "cargo ", "`hil ", "hil run", "tests/", "benches/", ".rs`", ".py`",
    ]
    .iter()
    .any(|s| text.contains(s))
}

/// Whether a table cell holds a measured figure: a number with a unit or a ratio.
fn holds_a_figure(cell: &str) -> bool {
    const UNITS: [&str; 12] = [
        "x", "%", "us", "ms", "ns", "min", "s", "k", "M", "nT", "deg/s", "B",
    ];
    let words: Vec<&str> = cell.split_whitespace().collect();
    words.windows(2).any(|w| {
        let number = w[0].trim_start_matches(['+', '-', '~', '<', '>', '=']);
        !number.is_empty()
            && number.chars().all(|c| c.is_ascii_digit() || c == '.')
            && number.chars().any(|c| c.is_ascii_digit())
            && UNITS.contains(&w[1].trim_end_matches([',', ';', ')', '.']))
    }) || words.iter().any(|w| {
        // "9284x", "3.5x", "80.7%"
        let w = w.trim_end_matches([',', ';', ')']);
        let body = w.strip_suffix('x').or_else(|| w.strip_suffix('%'));
        body.is_some_and(|b| !b.is_empty() && b.chars().all(|c| c.is_ascii_digit() || c == '.'))
    })
}

/// README figures come from somewhere a reader can rerun: every table row holding a measured
/// figure names its command, script or test, in the row or in the lines just above its table
/// (the heading and the sentence that introduce it). Tables of chosen settings (a `chosen`
/// column) state choices, not measurements.
#[test]
fn every_readme_figure_names_its_source() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let lines: Vec<&str> = readme.lines().collect();
    let mut bad = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if !lines[i].starts_with('|') {
            i += 1;
            continue;
        }
        let end = (i..lines.len())
            .find(|&j| !lines[j].starts_with('|'))
            .unwrap_or(lines.len());
        let context = lines[i.saturating_sub(8)..i].join("\n");
        let settings = lines[i].contains("| chosen |");
        for (k, row) in lines.iter().enumerate().take(end).skip(i + 2) {
            let figure = row.split('|').any(holds_a_figure);
            if figure && !settings && !names_a_source(row) && !names_a_source(&context) {
                bad.push(format!("README.md:{}: {}", k + 1, row));
            }
        }
        i = end;
    }
    assert!(
        bad.is_empty(),
        "README table rows with figures but no command, script or test that produces them:\n{}",
        bad.join("\n")
    );
}

#[test]
fn the_figure_check_sees_figures() {
    assert!(holds_a_figure(" 9284x "));
    assert!(holds_a_figure("34.7 min"));
    assert!(holds_a_figure("1.00-1.03 ms at 168 MHz") || holds_a_figure("2.5 ms"));
    assert!(!holds_a_figure("not reached"));
    assert!(!holds_a_figure("`apply = \"updated\"`"));
    assert!(names_a_source("(`scripts/mcu-cycles`, one run)"));
    assert!(!names_a_source("a common ADCS rate"));
}
