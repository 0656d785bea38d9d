//! `hil campaign`: the cases of a campaign file, their expectations judged, JUnit XML and a
//! Markdown summary (the work is in [`crate::campaign`]).

use super::{Command, Exit};
use crate::campaign::{self, junit, report, spec};
use plant::end::StopFlag;
use std::path::PathBuf;

/// `hil campaign`'s flags.
///
/// A campaign file (TOML) lists cases, each `[[case]]` with a unique `name` (its folder under
/// --out), a `command` (run, ensemble or replay), its `args` (any flags of that command, e.g.
/// `["--controller", "mpc", "--minutes", "90", "--drop", "0.05"]`; relative paths resolve
/// against the campaign file's folder, `{out}` is the campaign's --out), optional `needs`
/// (earlier cases whose outputs it reads) and `requires = "mcu"` (skipped, loudly, with
/// MCU_TESTS=0), and what must hold: `expect = ["detumble_all_s < 5400", "status ==
/// \"complete\""]` on summary.json (statistics.json of an ensemble, replay.json of a replay),
/// `series = [{ file = "truth.csv", column = "wx_deg_s", from_s = 3600, max_abs = 0.1 }]` and
/// `events = [{ file = "flight_status.csv", column = "mode", equals = "Safe", after_s = 30,
/// within_s = 1 }]`. Unknown fields and malformed expressions are refused before anything
/// runs. Exit status 0 all passed, 1 an expectation failed, 2 a case could not run (or the
/// file was refused), 130/143 interrupted. docs/CAMPAIGNS.md has the whole format.
#[derive(clap::Args)]
pub(crate) struct CampaignArgs {
    /// The campaign file (TOML), e.g. campaigns/acceptance.toml.
    file: PathBuf,
    /// Output folder: one folder per case, each case's log, summary.md.
    #[arg(long, default_value = "out/campaign")]
    out: PathBuf,
    /// Replace what an earlier campaign wrote (passed on to each case, which deletes only
    /// what its own earlier run recorded), and existing --junit/--markdown files.
    #[arg(long)]
    force: bool,
    /// Write the results as JUnit XML here (Jenkins/Ant layout).
    #[arg(long)]
    junit: Option<PathBuf>,
    /// Also write the Markdown summary here (it is always written to OUT/summary.md).
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Run only the cases whose name contains this.
    #[arg(long)]
    filter: Option<String>,
    /// Cases run at once (each is one process).
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Print the cases (after --filter) and exit.
    #[arg(long)]
    list: bool,
}

impl Command for CampaignArgs {
    fn validate(&self) -> Result<(), String> {
        if self.jobs == 0 {
            return Err("--jobs must be at least 1".into());
        }
        for f in self.junit.iter().chain(&self.markdown) {
            outputs::check_new_file(f, self.force)?;
        }
        Ok(())
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil campaign");
        p.input(&self.file);
        // The files the cases name (scenarios, settings, logs) are inputs too.
        if let Ok(c) = spec::load(&self.file) {
            for case in &c.cases {
                for a in &case.args {
                    let path = c.base.join(a);
                    if !a.starts_with('-') && path.is_file() {
                        p.input(path);
                    }
                }
            }
        }
        let own = match spec::load(&self.file) {
            Ok(c) => campaign::own_files(&c.cases),
            Err(_) => vec![report::FILE.to_string()],
        };
        p.dir(
            &self.out,
            &own.iter().map(String::as_str).collect::<Vec<_>>(),
        );
        for f in self.junit.iter().chain(&self.markdown) {
            p.file(f);
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let c = match spec::load(&self.file) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("hil: error: {e}");
                eprintln!("hil: the campaign was refused before any case ran (docs/CAMPAIGNS.md gives the format)");
                return Ok(2);
            }
        };
        let selected: Vec<spec::Case> = c
            .cases
            .iter()
            .filter(|k| {
                self.filter
                    .as_ref()
                    .is_none_or(|f| k.name.contains(f.as_str()))
            })
            .cloned()
            .collect();
        if selected.is_empty() {
            eprintln!(
                "hil: error: no case of {} matches --filter {:?}",
                self.file.display(),
                self.filter.as_deref().unwrap_or("")
            );
            return Ok(2);
        }
        if self.list {
            for k in &selected {
                println!("{}\t{}\t{}", k.name, k.kind.name(), k.description);
            }
            return Ok(0);
        }
        self.run(&c, &selected)
    }
}

impl CampaignArgs {
    /// Claims --out, runs the cases, writes the results.
    fn run(&self, c: &spec::Campaign, selected: &[spec::Case]) -> Result<Exit, String> {
        let own = campaign::own_files(selected);
        let own: Vec<&str> = own.iter().map(String::as_str).collect();
        let dir = outputs::claim_shared(&self.out, &own, self.force, "hil campaign")?;
        let s = campaign::Settings {
            out: self.out.clone(),
            force: self.force,
            jobs: self.jobs,
            hil: std::env::current_exe()
                .map_err(|e| format!("cannot find this hil binary: {e}"))?,
            skip_mcu: std::env::var("MCU_TESTS").is_ok_and(|v| v == "0"),
            stop: Some(
                StopFlag::on_signals().map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?,
            ),
        };
        eprintln!(
            "hil campaign: {} ({} cases, {} at a time) into {}",
            c.name,
            selected.len(),
            s.jobs,
            self.out.display()
        );
        let r = campaign::run(c, selected, &s);
        let md = report::to_markdown(&r);
        let mut f = dir.atomic_file(report::FILE)?;
        std::io::Write::write_all(&mut f, md.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", report::FILE))?;
        f.commit()?;
        if let Some(m) = &self.markdown {
            outputs::write_file(m, self.force, md.as_bytes())?;
        }
        if let Some(j) = &self.junit {
            outputs::write_file(j, self.force, junit::to_xml(&r).as_bytes())?;
        }
        let [passed, failed, errors, skipped] = r.counts();
        eprintln!(
            "hil campaign: {passed} passed, {failed} failed, {errors} could not run, {skipped} skipped in {:.1} s (exit status {}); summary: {}",
            r.wall.as_secs_f64(),
            r.exit_code(),
            self.out.join(report::FILE).display()
        );
        Ok(r.exit_code())
    }
}
