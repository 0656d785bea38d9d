//! How the plant paces its steps, as command-line flags shared by `plant` and `hil run`.

use crate::node::Timing;
use std::time::Duration;

/// Longest lockstep wait for one step's command that the flags accept, ms (10 min: a longer
/// one would look like a hang).
pub const MAX_COMMAND_TIMEOUT_MS: u64 = 600_000;

/// `--realtime`, `--speed`, `--command-timeout-ms`.
#[derive(clap::Args, Clone, Debug)]
pub struct PacingArgs {
    /// Pace on the wall clock instead of lockstep.
    #[arg(long)]
    pub realtime: bool,
    /// Speed factor of --realtime.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Lockstep: longest wait for each step's command, ms.
    #[arg(long, default_value_t = 2000)]
    pub command_timeout_ms: u64,
}

impl PacingArgs {
    /// The plant's timing, or a message naming the bad flag.
    pub fn timing(&self) -> Result<Timing, String> {
        if self.realtime && !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 1e6) {
            return Err(format!("--speed must be in (0, 1e6], got {}", self.speed));
        }
        if self.command_timeout_ms == 0 || self.command_timeout_ms > MAX_COMMAND_TIMEOUT_MS {
            return Err(format!(
                "--command-timeout-ms must be in 1..={MAX_COMMAND_TIMEOUT_MS}, got {}",
                self.command_timeout_ms
            ));
        }
        Ok(if self.realtime {
            Timing::Realtime { speed: self.speed }
        } else {
            Timing::Lockstep {
                command_timeout: Duration::from_millis(self.command_timeout_ms),
            }
        })
    }
}
