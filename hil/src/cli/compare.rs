//! `hil compare`: the comparison figure of two run folders.

use super::common::figures_line;
use super::{Command, Exit};
use plant::output;
use std::path::PathBuf;

/// The figure's files in `--out`.
const FIGURES: [&str; 2] = ["comparison.png", "comparison.svg"];

/// `hil compare`'s flags.
#[derive(clap::Args)]
pub(crate) struct CompareArgs {
    /// Output folder of one run.
    a: PathBuf,
    /// Output folder of the other run.
    b: PathBuf,
    /// Where to write comparison.png/.svg (existing ones only with --force).
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Overwrite an existing comparison.png/.svg.
    #[arg(long)]
    force: bool,
}

impl Command for CompareArgs {
    fn validate(&self) -> Result<(), String> {
        FIGURES
            .iter()
            .try_for_each(|f| output::check_new_file(&self.out.join(f), self.force))
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil compare");
        for run in [&self.a, &self.b] {
            for f in ["truth.csv", "flight_status.csv", "summary.json"] {
                p.input(run.join(f));
            }
        }
        for f in FIGURES {
            p.file(self.out.join(f));
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let files = crate::compare::compare_runs(&self.a, &self.b, &self.out)?;
        println!("{}", figures_line(&files));
        Ok(0)
    }
}
