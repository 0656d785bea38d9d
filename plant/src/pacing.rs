//! How the plant paces its steps, as command-line flags shared by `plant` and `hil run`.

use crate::node::Timing;
use std::time::Duration;

/// Longest lockstep wait for one step's command that the flags accept, ms (10 min: a longer
/// one would look like a hang).
pub const MAX_COMMAND_TIMEOUT_MS: u64 = 600_000;

/// Default of `--board-silence-s`, s of wall time: 2.5 default command timeouts, far above
/// any answer time of a live board (milliseconds) and far below the minutes a dead one would
/// cost.
pub const DEFAULT_BOARD_SILENCE_S: f64 = 5.0;

/// Largest `--board-silence-s` the flags accept, s (1 h: longer is "never", which is 0).
pub const MAX_BOARD_SILENCE_S: f64 = 3600.0;

/// `--realtime`, `--speed`, `--command-timeout-ms`, `--board-silence-s`.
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
    /// End the run (status board_lost, exit code 4) once the flight side, having sent
    /// frames, sends none for this many seconds of wall time; 0 = never.
    #[arg(long, default_value_t = DEFAULT_BOARD_SILENCE_S)]
    pub board_silence_s: f64,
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
        self.board_silence()?;
        Ok(if self.realtime {
            Timing::Realtime { speed: self.speed }
        } else {
            Timing::Lockstep {
                command_timeout: Duration::from_millis(self.command_timeout_ms),
            }
        })
    }

    /// The board-silence limit of `--board-silence-s` (`None`: never give up), or a message
    /// naming the flag.
    pub fn board_silence(&self) -> Result<Option<Duration>, String> {
        let s = self.board_silence_s;
        if !(s.is_finite() && (0.0..=MAX_BOARD_SILENCE_S).contains(&s)) {
            return Err(format!(
                "--board-silence-s must be in 0..={MAX_BOARD_SILENCE_S} (0 = never), got {s}"
            ));
        }
        Ok((s > 0.0).then(|| Duration::from_secs_f64(s)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        pacing: PacingArgs,
    }

    fn parse(args: &[&str]) -> PacingArgs {
        Cli::parse_from(std::iter::once("x").chain(args.iter().copied())).pacing
    }

    #[test]
    fn board_silence_defaults_to_5_s_and_0_means_never() {
        assert_eq!(parse(&[]).board_silence(), Ok(Some(Duration::from_secs(5))));
        assert_eq!(parse(&["--board-silence-s", "0"]).board_silence(), Ok(None));
        assert_eq!(
            parse(&["--board-silence-s", "0.25"]).board_silence(),
            Ok(Some(Duration::from_millis(250)))
        );
    }

    #[test]
    fn a_bad_board_silence_is_refused_naming_the_flag() {
        for bad in ["-1", "NaN", "inf", "3601"] {
            let flag = format!("--board-silence-s={bad}");
            let p = parse(&[&flag]);
            let e = p.board_silence().unwrap_err();
            assert!(
                e.starts_with("--board-silence-s must be in 0..=3600"),
                "{bad}: {e}"
            );
            assert_eq!(p.timing().unwrap_err(), e, "timing() checks it too");
        }
    }
}
