//! `hil merge`: the statistics of ensemble shards.

use super::{Command, Exit};
use crate::ensemble::{self, records};
use std::path::PathBuf;

/// `hil merge`'s flags.
#[derive(clap::Args)]
pub(crate) struct MergeArgs {
    /// Files written by `hil ensemble`.
    files: Vec<PathBuf>,
    /// Exit status 0 even when members failed or are missing (still reported).
    #[arg(long)]
    allow_incomplete: bool,
}

impl Command for MergeArgs {
    fn validate(&self) -> Result<(), String> {
        if self.files.is_empty() {
            return Err("merge: give the JSON-lines files of the shards".into());
        }
        Ok(())
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil merge");
        for f in &self.files {
            p.input(f);
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let m = records::merge(records::read_files(&self.files)?)?;
        println!(
            "{}",
            serde_json::to_string_pretty(&ensemble::stats(&m.results)).map_err(|e| e.to_string())?
        );
        match m.incomplete() {
            Some(why) if self.allow_incomplete => {
                eprintln!("hil: merge: incomplete ensemble: {why}");
                Ok(0)
            }
            Some(why) => Err(format!(
                "incomplete ensemble (the statistics above are over the {} members that ran): {why}",
                m.results.len()
            )),
            None => Ok(0),
        }
    }
}
