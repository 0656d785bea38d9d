//! `Plan::check` against the kernel: for random (input, output) paths spelt with `.`, `..`,
//! symlinks and missing components in a temporary tree, the plan is refused exactly when the
//! two paths, as the kernel resolves them, are equal or one lies inside the other.

use outputs::Plan;
use proptest::prelude::*;
use std::os::unix::fs::symlink;
use std::path::{Path, PathBuf};

/// The tree: base = T/r/s/t/u (so up to four `..` stay inside T), with folders, a file and
/// symlinks (relative, absolute, upwards) under it.
fn build() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let top = t.path().canonicalize().unwrap();
    let base = top.join("r/s/t/u");
    std::fs::create_dir_all(base.join("a/b")).unwrap();
    std::fs::create_dir_all(top.join("r/s/c")).unwrap();
    std::fs::write(base.join("a/f"), "x").unwrap();
    symlink("a/b", base.join("l")).unwrap();
    symlink(top.join("r/s/c"), base.join("abs")).unwrap();
    symlink("..", base.join("a/up")).unwrap();
    (t, base)
}

const ALPHABET: [&str; 9] = ["a", "b", "c", "x", ".", "..", "l", "abs", "up"];

fn spelt(base: &Path, comps: &[usize]) -> PathBuf {
    let mut p = base.to_path_buf();
    for &c in comps {
        p.push(ALPHABET[c]);
    }
    p
}

/// The kernel's answer: create what is missing (as real folders, which is how a missing
/// component is taken), then canonicalize. `None` when the path cannot exist (through a file).
fn kernel(p: &Path) -> Option<PathBuf> {
    if let Ok(c) = p.canonicalize() {
        return Some(c);
    }
    std::fs::create_dir_all(p).ok()?;
    p.canonicalize().ok()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn check_refuses_exactly_equal_or_nested_paths(
        a in prop::collection::vec(0..ALPHABET.len(), 0..5),
        b in prop::collection::vec(0..ALPHABET.len(), 0..5),
        file in any::<bool>(),
    ) {
        let (_t, base) = build();
        let (input, output) = (spelt(&base, &a), spelt(&base, &b));
        let mut plan = Plan::new("cmd");
        plan.input(&input);
        if file {
            plan.file(&output);
        } else {
            plan.dir(&output, &[]);
        }
        let refused = plan.check().is_err();
        let (ri, ro) = (Plan::resolve(&input), Plan::resolve(&output));
        // Only now touch the tree: the kernel's own resolution, one path after the other
        // (a folder created for one is a real folder, as the other's missing component was).
        let (Some(ki), Some(ko)) = (kernel(&input), kernel(&output)) else {
            return Ok(());
        };
        prop_assert_eq!(&ri, &ki, "input {:?}", input);
        prop_assert_eq!(&ro, &ko, "output {:?}", output);
        let nested = ki == ko || ki.starts_with(&ko) || ko.starts_with(&ki);
        prop_assert_eq!(refused, nested, "{:?} vs {:?}: {:?}", input, output, plan.check());
    }
}
