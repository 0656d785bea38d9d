//! `hil csp-decode`: a candump log of a CSP run back into the native frames it carries.

use super::common::CspAddrArgs;
use super::{Command, Exit};
use std::path::PathBuf;

/// `hil csp-decode`'s flags.
#[derive(clap::Args)]
pub(crate) struct CspDecodeArgs {
    /// The log: candump (`-l` or `-L`), Vector ASC or BLF, PEAK TRC, python-can CSV.
    log: PathBuf,
    /// The log's format (candump, asc, blf, trc, csv; default: from its extension).
    #[arg(long, value_parser = bus::formats::Format::from_name)]
    format: Option<bus::formats::Format>,
    /// Only this channel of a log with several (the interface or channel number).
    #[arg(long)]
    channel: Option<String>,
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
        let counts = crate::csp_decode::decode_log(
            std::io::BufReader::new(file),
            crate::replay::log_format(self.format, log),
            self.channel.as_deref(),
            std::io::BufWriter::new(stdout),
            version,
            self.csp.addrs(),
        )
        .map_err(|e| format!("{}: {e}", log.display()))?;
        eprintln!("{counts}");
        Ok(0)
    }
}
