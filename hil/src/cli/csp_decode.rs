//! `hil csp-decode`: a candump log of a CSP run back into the native frames it carries.

use super::common::CspAddrArgs;
use super::{Command, Exit};
use std::path::PathBuf;

/// `hil csp-decode`'s flags.
#[derive(clap::Args)]
pub(crate) struct CspDecodeArgs {
    /// The candump log (`candump -l` or `-L` format).
    log: PathBuf,
    /// csp1 or csp2: the run's transport.
    #[arg(long)]
    transport: bus::csp::Transport,
    #[command(flatten)]
    csp: CspAddrArgs,
}

impl Command for CspDecodeArgs {
    fn validate(&self) -> Result<(), String> {
        match self.transport {
            bus::csp::Transport::Csp(_) => Ok(()),
            bus::csp::Transport::Native => {
                Err("csp-decode: --transport must be csp1 or csp2".into())
            }
        }
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil csp-decode");
        p.input(&self.log);
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let bus::csp::Transport::Csp(version) = self.transport else {
            return Err("csp-decode: --transport must be csp1 or csp2".into());
        };
        let log = &self.log;
        let file =
            std::fs::File::open(log).map_err(|e| format!("cannot open {}: {e}", log.display()))?;
        let stdout = std::io::stdout().lock();
        let counts = crate::csp_decode::decode(
            std::io::BufReader::new(file),
            std::io::BufWriter::new(stdout),
            version,
            self.csp.addrs(),
        )
        .map_err(|e| format!("{}: {e}", log.display()))?;
        eprintln!("{counts}");
        Ok(0)
    }
}
