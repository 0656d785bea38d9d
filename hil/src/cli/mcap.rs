//! `hil mcap`: a run folder as one MCAP file.

use super::{Command, Exit};
use plant::output;
use std::path::PathBuf;

/// The files of a run folder `hil mcap` reads.
const READS: [&str; 4] = ["truth.csv", "bus.log", "flight_status.csv", "summary.json"];

/// `hil mcap`'s flags.
#[derive(clap::Args)]
pub(crate) struct McapArgs {
    /// The run folder (of `hil run` or `plant`).
    run_dir: PathBuf,
    /// The MCAP file (default: RUN_DIR/run.mcap); an existing one only with --force.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Overwrite an existing --out file.
    #[arg(long)]
    force: bool,
}

impl McapArgs {
    fn out(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| self.run_dir.join("run.mcap"))
    }
}

impl Command for McapArgs {
    fn validate(&self) -> Result<(), String> {
        output::check_new_file(&self.out(), self.force)
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil mcap");
        for f in READS {
            p.input(self.run_dir.join(f));
        }
        p.file(self.out());
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let out = self.out();
        let r = crate::mcap_export::export(&self.run_dir, &out)?;
        println!("{}: {}", out.display(), r.describe());
        Ok(0)
    }
}
