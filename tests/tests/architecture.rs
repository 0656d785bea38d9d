//! docs/ARCHITECTURE.md stays true: every crate folder and file it names exists, every
//! workspace member is in its crate table, and every function it names is in the file named
//! just before it.

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn doc() -> String {
    std::fs::read_to_string(root().join("docs/ARCHITECTURE.md")).expect("docs/ARCHITECTURE.md")
}

/// Every `...` span of the document, in order.
fn code_spans(doc: &str) -> Vec<String> {
    doc.split('`')
        .enumerate()
        .filter(|(i, _)| i % 2 == 1)
        .map(|(_, s)| s.to_string())
        .collect()
}

fn is_path(s: &str) -> bool {
    s.contains('/') && !s.contains(' ') && !s.starts_with("thumbv")
}

#[test]
fn every_named_path_exists() {
    let doc = doc();
    let paths: Vec<String> = code_spans(&doc)
        .into_iter()
        .filter(|s| is_path(s))
        .collect();
    assert!(paths.len() > 20, "the document names files: {paths:?}");
    let missing: Vec<&String> = paths.iter().filter(|p| !root().join(p).exists()).collect();
    assert!(
        missing.is_empty(),
        "docs/ARCHITECTURE.md names missing paths: {missing:?}"
    );
}

#[test]
fn every_workspace_member_is_in_the_crate_table() {
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).expect("Cargo.toml");
    let v: toml_members::Members = toml_members::parse(&manifest);
    let doc = doc();
    assert!(v.0.len() >= 8, "members: {:?}", v.0);
    for m in &v.0 {
        let cell = format!("| `{m}/` |");
        assert!(
            doc.contains(&cell),
            "workspace member {m} is not in docs/ARCHITECTURE.md's crate table ({cell})"
        );
        assert!(root().join(m).join("Cargo.toml").exists(), "{m}/Cargo.toml");
    }
}

#[test]
fn every_named_function_is_in_its_file() {
    // "`file.rs` `name`" (one space between): `name` must be defined in that file.
    let doc = doc();
    let parts: Vec<&str> = doc.split('`').collect();
    let mut checked = 0;
    let mut wrong = vec![];
    // parts[i] with odd i are code spans; parts[i + 1] is the text up to the next span.
    for i in (1..parts.len().saturating_sub(2)).step_by(2) {
        let (file, between, name) = (parts[i], parts[i + 1], parts[i + 2]);
        if !(is_path(file) && file.ends_with(".rs") && between == " ") {
            continue;
        }
        let name = name.rsplit("::").next().unwrap_or(name);
        let text = std::fs::read_to_string(root().join(file)).unwrap_or_default();
        let defined = ["fn ", "struct ", "enum ", "trait ", "mod ", "const "]
            .iter()
            .any(|k| text.contains(&format!("{k}{name}")));
        checked += 1;
        if !defined {
            wrong.push(format!("{file} {name}"));
        }
    }
    assert!(
        checked >= 8,
        "only {checked} functions named after their file"
    );
    assert!(wrong.is_empty(), "named but not defined there: {wrong:?}");
}

/// The `members` list of the workspace manifest, without a TOML parser dependency.
mod toml_members {
    pub struct Members(pub Vec<String>);
    pub fn parse(manifest: &str) -> Members {
        let start = manifest.find("members = [").expect("members") + "members = [".len();
        let end = start + manifest[start..].find(']').expect("]");
        Members(
            manifest[start..end]
                .split(',')
                .map(|s| s.trim().trim_matches('"').to_string())
                .filter(|s| !s.is_empty())
                .collect(),
        )
    }
}

/// The workspace crates a manifest depends on (`[dependencies]` only), by package name.
fn workspace_deps(manifest: &str, crates: &[String]) -> Vec<String> {
    let mut in_deps = false;
    let mut out = Vec::new();
    for line in manifest.lines() {
        let t = line.trim();
        if t.starts_with('[') {
            in_deps = t == "[dependencies]";
            continue;
        }
        if !in_deps || t.starts_with('#') {
            continue;
        }
        let name = t.split(['=', '.', ' ']).next().unwrap_or("").trim();
        if crates.iter().any(|c| c == name) {
            out.push(name.to_string());
        }
    }
    out.sort();
    out
}

#[test]
fn the_drawn_edges_are_the_manifests_dependencies() {
    let doc = doc();
    let manifest = std::fs::read_to_string(root().join("Cargo.toml")).expect("Cargo.toml");
    let members = toml_members::parse(&manifest).0;
    let mut names = Vec::new();
    for m in &members {
        let text = std::fs::read_to_string(root().join(m).join("Cargo.toml")).unwrap();
        let name = text
            .lines()
            .find_map(|l| l.strip_prefix("name = "))
            .map(|n| n.trim_matches('"').to_string())
            .unwrap();
        names.push((m.clone(), name, text));
    }
    let crates: Vec<String> = names.iter().map(|(_, n, _)| n.clone()).collect();
    let mut checked = 0;
    for (_, name, text) in &names {
        let prefix = format!("- `{name}` uses: ");
        let Some(line) = doc.lines().find(|l| l.starts_with(&prefix)) else {
            assert_eq!(
                name, "integration-tests",
                "docs/ARCHITECTURE.md has no `{prefix}` line"
            );
            continue;
        };
        let mut drawn: Vec<String> = code_spans(&line[prefix.len()..]);
        drawn.sort();
        assert_eq!(
            drawn,
            workspace_deps(text, &crates),
            "docs/ARCHITECTURE.md's edges of `{name}` differ from its Cargo.toml"
        );
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} crates' edges drawn");
}
