//! `hil replay`: a recorded log's sensor frames into flight software (flags in
//! [`crate::replay::ReplayArgs`], the library's own argument type).

use super::{Command, Exit};
use crate::replay::ReplayArgs;

/// `hil replay`'s flags.
#[derive(clap::Args)]
pub(crate) struct ReplayCmd {
    #[command(flatten)]
    args: ReplayArgs,
}

impl Command for ReplayCmd {
    fn plan(&self) -> Result<outputs::Plan, String> {
        self.args.plan()
    }

    fn execute(self) -> Result<Exit, String> {
        crate::replay::run_replay(self.args)
    }
}
