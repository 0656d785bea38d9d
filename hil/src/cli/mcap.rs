//! `hil mcap`: a run folder as one MCAP file.

use super::{Command, Exit};
use plant::output;
use std::path::PathBuf;

/// The files of a run folder `hil mcap` reads (and the bus logs of `mcap_export::BUS_LOGS`).
const READS: [&str; 3] = ["truth.csv", "flight_status.csv", "summary.json"];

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
    /// The bus log (default: RUN_DIR's bus.log, or bus.asc, bus.blf, bus.trc, bus.csv).
    #[arg(long)]
    bus_log: Option<PathBuf>,
    /// The bus log's format (candump, asc, blf, trc, csv; default: from its extension).
    #[arg(long, value_parser = bus::formats::Format::from_name)]
    format: Option<bus::formats::Format>,
}

impl McapArgs {
    fn bus_log(&self) -> (PathBuf, bus::formats::Format) {
        match &self.bus_log {
            Some(p) => (p.clone(), crate::replay::log_format(self.format, p)),
            None => {
                let (p, f) = crate::mcap_export::bus_log_of(&self.run_dir);
                (p, self.format.unwrap_or(f))
            }
        }
    }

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
        for (f, _) in crate::mcap_export::BUS_LOGS {
            p.input(self.run_dir.join(f));
        }
        p.input(self.bus_log().0);
        p.file(self.out());
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let out = self.out();
        let r = crate::mcap_export::export_with(&self.run_dir, self.bus_log(), &out)?;
        println!("{}: {}", out.display(), r.describe());
        Ok(0)
    }
}
