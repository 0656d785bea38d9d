//! Run folders: `force` deletes exactly what a run recorded, and refuses (deleting nothing)
//! anything else.

use outputs::{claim, claim_for, claim_shared, Plan, LOCK, MARKER};
use std::collections::BTreeSet;
use std::io::Write;
use std::path::Path;

/// Everything below `d` (relative paths), to compare before and after a refusal.
fn tree(d: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![d.to_path_buf()];
    while let Some(p) = stack.pop() {
        for e in std::fs::read_dir(&p).unwrap() {
            let e = e.unwrap();
            let path = e.path();
            out.insert(path.strip_prefix(d).unwrap().display().to_string());
            if e.file_type().unwrap().is_dir() {
                stack.push(path);
            }
        }
    }
    out
}

#[test]
fn folders_are_never_silently_mixed() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("run");
    {
        let o = claim(&d, false, "test").expect("a new folder");
        assert!(d.join(LOCK).exists() && d.join(MARKER).exists());
        // A second run while the first holds the lock: refused, even with force.
        let e = claim(&d, true, "test").unwrap_err();
        assert!(e.contains("another run"), "{e}");
        drop(o);
    }
    assert!(!d.join(LOCK).exists(), "lock removed at the end");
    // A marker naming only the program (as older runs wrote): the known run files go.
    std::fs::write(d.join("residual.png"), "old").unwrap();
    std::fs::write(d.join("plant.stderr.log"), "old").unwrap();
    let e = claim(&d, false, "test").unwrap_err();
    assert!(e.contains("earlier run") && e.contains("--force"), "{e}");
    assert!(d.join("residual.png").exists(), "a refusal deletes nothing");
    let o = claim(&d, true, "test").unwrap();
    assert!(!d.join("residual.png").exists() && !d.join("plant.stderr.log").exists());
    drop(o);
    // Not a run folder: refused with or without force, nothing deleted.
    let f = t.path().join("foreign");
    std::fs::create_dir_all(&f).unwrap();
    std::fs::write(f.join("notes.txt"), "mine").unwrap();
    for force in [false, true] {
        let e = claim(&f, force, "test").unwrap_err();
        assert!(
            e.contains("not written by a run") && e.contains("notes.txt"),
            "{e}"
        );
        assert!(f.join("notes.txt").exists());
    }
    // A stale lock (a pid that cannot exist) is taken over.
    std::fs::remove_file(f.join("notes.txt")).unwrap();
    std::fs::write(f.join(LOCK), "2147483647 old\n").unwrap();
    let o = claim(&f, false, "test").expect("stale lock taken over");
    assert!(std::fs::read_to_string(f.join(LOCK))
        .unwrap()
        .starts_with(&std::process::id().to_string()));
    drop(o);
}

#[test]
fn force_deletes_exactly_the_recorded_files() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("run");
    {
        let o = claim(&d, false, "hil run").unwrap();
        writeln!(o.create_log("bus.log").unwrap(), "x").unwrap();
        writeln!(o.create_line_log("my-extra.csv").unwrap(), "x").unwrap();
        let mut a = o.atomic_file("summary.json").unwrap();
        a.write_all(b"{}\n").unwrap();
        a.commit().unwrap();
        o.record("never-created.txt").unwrap();
        assert!(o.record("../escape").is_err());
        assert!(o.record("a/b").is_err());
    }
    assert_eq!(
        std::fs::read_to_string(d.join(MARKER)).unwrap(),
        "hil run\nbus.log\nmy-extra.csv\nsummary.json\nnever-created.txt\n"
    );
    // A leftover of an interrupted atomic write of a recorded file goes too.
    std::fs::write(d.join(".summary.json.partial-99"), "half").unwrap();
    // A file the manifest does not name (a known run name, but not recorded): refused.
    std::fs::write(d.join("truth.csv"), "the user's").unwrap();
    let before = tree(&d);
    let e = claim(&d, true, "hil run").unwrap_err();
    assert!(
        e.contains("truth.csv") && e.contains("manifest") && e.contains("nothing was deleted"),
        "{e}"
    );
    assert_eq!(tree(&d), before, "nothing deleted");
    std::fs::rename(d.join("truth.csv"), t.path().join("truth.csv")).unwrap();
    let o = claim(&d, true, "hil run").unwrap();
    assert_eq!(tree(&d), BTreeSet::from([LOCK, MARKER].map(String::from)));
    assert_eq!(
        std::fs::read_to_string(d.join(MARKER)).unwrap(),
        "hil run\n"
    );
    drop(o);
}

#[test]
fn unknown_entries_are_named_five_at_most() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("run");
    drop(claim(&d, false, "p").unwrap());
    for k in 0..7 {
        std::fs::write(d.join(format!("mine{k}.txt")), "").unwrap();
    }
    std::fs::create_dir(d.join("sub")).unwrap();
    let e = claim(&d, true, "p").unwrap_err();
    assert!(
        e.contains("8 entries: mine0.txt, mine1.txt, mine2.txt, mine3.txt, mine4.txt, ..."),
        "{e}"
    );
    assert_eq!(tree(&d).len(), 9, "nothing deleted");
}

#[test]
fn a_git_repository_is_never_cleared() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("repo");
    std::fs::create_dir_all(d.join(".git/objects")).unwrap();
    std::fs::write(d.join(".git/HEAD"), "ref: refs/heads/main\n").unwrap();
    for k in 0..500 {
        std::fs::write(d.join(format!("src{k}.rs")), "fn main() {}\n").unwrap();
    }
    // Even with a marker that names every file (a tampered or mistaken one).
    let mut marker = String::from("hil run\n");
    for k in 0..500 {
        marker.push_str(&format!("src{k}.rs\n"));
    }
    std::fs::write(d.join(MARKER), marker).unwrap();
    let before = tree(&d);
    let e = claim(&d, true, "hil run").unwrap_err();
    println!("{e}");
    assert!(
        e.contains("git repository") && e.contains("nothing was deleted"),
        "{e}"
    );
    assert_eq!(tree(&d), before);
    assert!(
        !d.join(LOCK).exists(),
        "the lock taken meanwhile is gone again"
    );
}

#[test]
fn the_scenario_inside_the_folder_is_never_deleted() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("D");
    drop(claim(&d, false, "hil run").unwrap());
    let scen = d.join("my.toml");
    std::fs::write(&scen, "[sim]\n").unwrap();
    let mut plan = Plan::new("hil run");
    plan.input(&scen);
    for force in [false, true] {
        let e = claim_for(&d, force, "hil run", &plan).unwrap_err();
        assert!(
            e.contains("contains the input") && e.contains("my.toml"),
            "{e}"
        );
    }
    // Through another spelling of the same folder.
    let e = claim_for(&t.path().join("D/../D/."), true, "hil run", &plan).unwrap_err();
    assert!(e.contains("contains the input"), "{e}");
    // The input is the folder itself.
    let mut plan = Plan::new("hil mcap");
    plan.input(&d);
    assert!(claim_for(&d, true, "hil mcap", &plan)
        .unwrap_err()
        .contains(" is the input"));
    assert!(scen.exists());
    // An input elsewhere: fine.
    let mut plan = Plan::new("hil run");
    plan.input(t.path().join("elsewhere.toml"));
    std::fs::remove_file(&scen).unwrap();
    drop(claim_for(&d, true, "hil run", &plan).unwrap());
}

#[test]
fn a_live_lock_below_refuses_force() {
    let t = tempfile::tempdir().unwrap();
    let nest = t.path().join("NEST");
    std::fs::create_dir_all(nest.join("a")).unwrap();
    std::fs::write(nest.join(MARKER), "hil run\n").unwrap();
    // This test's own process: certainly running.
    std::fs::write(
        nest.join("a").join(LOCK),
        format!("{} hil run\n", std::process::id()),
    )
    .unwrap();
    let before = tree(&nest);
    let e = claim(&nest, true, "hil run").unwrap_err();
    assert!(
        e.contains("another run") && e.contains("NEST/a/.hil.lock"),
        "{e}"
    );
    assert_eq!(tree(&nest), before);
}

#[test]
fn a_symlink_is_removed_as_a_link() {
    let t = tempfile::tempdir().unwrap();
    let outside = t.path().join("precious.csv");
    std::fs::write(&outside, "keep me").unwrap();
    let d = t.path().join("run");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join(MARKER), "hil run\n").unwrap();
    std::os::unix::fs::symlink(&outside, d.join("truth.csv")).unwrap();
    // A link to a folder under a run file's name: removed as a link, its folder kept.
    let folder = t.path().join("data");
    std::fs::create_dir(&folder).unwrap();
    std::fs::write(folder.join("x"), "").unwrap();
    std::os::unix::fs::symlink(&folder, d.join("bus.log")).unwrap();
    drop(claim(&d, true, "hil run").unwrap());
    assert!(
        std::fs::symlink_metadata(d.join("truth.csv")).is_err(),
        "the link is gone"
    );
    assert!(std::fs::symlink_metadata(d.join("bus.log")).is_err());
    assert_eq!(std::fs::read_to_string(&outside).unwrap(), "keep me");
    assert!(folder.join("x").exists());
    // A real folder under a run file's name is not a run's: refused.
    std::fs::create_dir(d.join("summary.json")).unwrap();
    let e = claim(&d, true, "hil run").unwrap_err();
    assert!(e.contains("is a folder"), "{e}");
}

#[test]
fn a_folder_with_only_an_old_summary_counts_as_a_run() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("old");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join("summary.json"), "{}").unwrap();
    std::fs::write(d.join("truth.csv"), "").unwrap();
    assert!(claim(&d, false, "hil run")
        .unwrap_err()
        .contains("earlier run"));
    drop(claim(&d, true, "hil run").unwrap());
    assert_eq!(tree(&d), BTreeSet::from([MARKER.to_string()]));
}

#[test]
fn shared_folders_lose_only_their_own_files() {
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("shared");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join("flight_status.csv"), "the flight's").unwrap();
    let own = ["truth.csv", "bus.log"];
    drop(claim_shared(&d, &own, false, "plant").unwrap());
    assert_eq!(
        std::fs::read_to_string(d.join(MARKER)).unwrap(),
        "plant\ntruth.csv\nbus.log\n"
    );
    std::fs::write(d.join("truth.csv"), "old").unwrap();
    let e = claim_shared(&d, &own, false, "plant").unwrap_err();
    assert!(e.contains("truth.csv") && e.contains(MARKER), "{e}");
    drop(claim_shared(&d, &own, true, "plant").unwrap());
    assert!(!d.join("truth.csv").exists());
    assert!(d.join("flight_status.csv").exists());
    assert!(claim_shared(&d, &["../x"], true, "plant").is_err());
}

#[test]
fn a_child_records_into_its_parents_manifest() {
    // The child's view: the lock is held by its parent, so `claim` hands the folder over
    // as it is. Simulated here by a lock naming this process's parent.
    let t = tempfile::tempdir().unwrap();
    let d = t.path().join("run");
    std::fs::create_dir(&d).unwrap();
    std::fs::write(d.join(MARKER), "hil run\nflight_status.csv\n").unwrap();
    std::fs::write(d.join("flight_status.csv"), "").unwrap();
    let parent = std::os::unix::process::parent_id();
    std::fs::write(d.join(LOCK), format!("{parent} hil run\n")).unwrap();
    let o = claim(&d, false, "plant").unwrap();
    o.record("truth.csv").unwrap();
    drop(o);
    assert!(d.join(LOCK).exists(), "the parent's lock stays");
    assert_eq!(
        std::fs::read_to_string(d.join(MARKER)).unwrap(),
        "hil run\nflight_status.csv\ntruth.csv\n"
    );
}
