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

/// `--realtime`, `--speed`, `--command-timeout-ms`, `--board-silence-s`, `--rt-priority`,
/// `--lock-memory`.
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
    /// With --realtime: run the stepping thread under SCHED_FIFO at this priority (1-99) so
    /// other processes cannot delay a Sync (Linux; needs root, CAP_SYS_NICE or an
    /// RLIMIT_RTPRIO of at least this: the run refuses to start otherwise).
    #[arg(long, requires = "realtime", value_parser = clap::value_parser!(u8).range(1..=99))]
    pub rt_priority: Option<u8>,
    /// With --realtime: lock the process's memory (mlockall) so no page fault stalls a step
    /// (Linux; needs root, CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK).
    #[arg(long, requires = "realtime")]
    pub lock_memory: bool,
}

/// Operating-system help for real time: a SCHED_FIFO priority and locked memory.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OsRealtime {
    /// SCHED_FIFO priority of the calling thread (`None`: the default scheduler).
    pub priority: Option<u8>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub lock_memory: bool,
}

impl OsRealtime {
    /// Applies what is asked to the calling thread and process, or says why it could not
    /// (naming the permission to grant). Nothing asked: nothing done.
    pub fn apply(&self) -> Result<(), String> {
        if let Some(p) = self.priority {
            set_fifo(p)?;
        }
        if self.lock_memory {
            lock_memory()?;
        }
        Ok(())
    }
}

#[cfg(target_os = "linux")]
fn set_fifo(priority: u8) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pid 0 is the calling thread; `param` is a valid sched_param for the call.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        let e = std::io::Error::last_os_error();
        return Err(format!(
            "--rt-priority {priority}: SCHED_FIFO not permitted ({e}): run as root, grant \
             CAP_SYS_NICE (setcap cap_sys_nice+ep on the binary) or raise RLIMIT_RTPRIO \
             (ulimit -r {priority})"
        ));
    }
    Ok(())
}

#[cfg(target_os = "linux")]
fn lock_memory() -> Result<(), String> {
    // SAFETY: plain flags; the call has no memory arguments.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        let e = std::io::Error::last_os_error();
        return Err(format!(
            "--lock-memory: mlockall not permitted ({e}): run as root, grant CAP_IPC_LOCK or \
             raise RLIMIT_MEMLOCK (ulimit -l unlimited)"
        ));
    }
    Ok(())
}

#[cfg(not(target_os = "linux"))]
fn set_fifo(priority: u8) -> Result<(), String> {
    Err(format!(
        "--rt-priority {priority}: SCHED_FIFO is set on Linux only"
    ))
}

#[cfg(not(target_os = "linux"))]
fn lock_memory() -> Result<(), String> {
    Err("--lock-memory: mlockall is used on Linux only".into())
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

    /// What `--rt-priority` and `--lock-memory` ask of the operating system.
    pub fn os_realtime(&self) -> OsRealtime {
        OsRealtime {
            priority: self.rt_priority,
            lock_memory: self.lock_memory,
        }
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
