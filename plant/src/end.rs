//! How a run ends: to its planned end, stopped early on request (a signal), because the
//! simulated state stopped being a number, or because the board on the other side went silent.
//!
//! [`StopFlag`] is shared between whoever wants a run to stop (a signal handler, a harness whose
//! other node failed) and the plant node, which checks it once per control step and then ends
//! the run the way a normal end does: last truth row, `Finished` heartbeat (so the flight node
//! ends too), logs flushed. Every log then stops at the same simulated time, in whole lines.

use crate::truth_log::TruthRow;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;

/// SIGINT (Ctrl-C).
pub const SIGINT: i32 = 2;
/// SIGTERM.
pub const SIGTERM: i32 = 15;

/// Exit code of a run that ended because the board went silent ([`RunEnd::BoardLost`]): its
/// own code, so that a script can tell a lost board from a diverged run (1) or a bad setting.
pub const EXIT_BOARD_LOST: u8 = 4;

/// Why a run ended (see [`RunEnd::status`] for the words written to the reports).
#[derive(Debug, Clone, PartialEq, Default)]
pub enum RunEnd {
    /// Ran to `sim.duration_s`.
    #[default]
    Complete,
    /// Stopped early on request: `signal` is the signal number, 0 for a request from the
    /// program itself (e.g. the other node failed).
    Interrupted {
        /// Signal number (2 SIGINT, 15 SIGTERM), 0 if none.
        signal: i32,
    },
    /// The state went non-finite at `t_s`; `quantity` names what (omega, quaternion, position).
    Diverged {
        /// Simulated time at which the non-finite state was found, s.
        t_s: f64,
        /// Which quantity.
        quantity: &'static str,
    },
    /// The flight side had sent frames, then none for longer than the plant's board-silence
    /// limit (`--board-silence-s`): the board is gone, and waiting out every remaining step
    /// would only add "no DipoleCommand" lines. Ended at simulated time `t_s`.
    BoardLost {
        /// Simulated time at which the run ended, s.
        t_s: f64,
        /// Wall time since the last frame from the flight side, s.
        silent_s: f64,
    },
}

impl RunEnd {
    /// "complete", "interrupted", "diverged" or "board_lost" (the `status` of summary.json
    /// and plant_report.json; the harness adds "failed" for a run that ended with an error).
    pub fn status(&self) -> &'static str {
        match self {
            RunEnd::Complete => "complete",
            RunEnd::Interrupted { .. } => "interrupted",
            RunEnd::Diverged { .. } => "diverged",
            RunEnd::BoardLost { .. } => "board_lost",
        }
    }

    /// One line for people: "interrupted by SIGTERM", "omega not finite at t = 11.2 s".
    pub fn describe(&self) -> Option<String> {
        match self {
            RunEnd::Complete => None,
            RunEnd::Interrupted { signal } => Some(match *signal {
                SIGINT => "interrupted by SIGINT".into(),
                SIGTERM => "interrupted by SIGTERM".into(),
                0 => "stopped early".into(),
                s => format!("interrupted by signal {s}"),
            }),
            RunEnd::Diverged { t_s, quantity } => Some(format!(
                "the simulation diverged: {quantity} not finite at t = {t_s} s"
            )),
            RunEnd::BoardLost { t_s, silent_s } => Some(format!(
                "no frame from the flight software for {silent_s:.1} s (wall): the board is gone; ending at t = {t_s} s"
            )),
        }
    }

    /// The conventional exit code: 0 complete, 128 + signal interrupted, 1 diverged,
    /// [`EXIT_BOARD_LOST`] when the board went silent.
    pub fn exit_code(&self) -> u8 {
        match self {
            RunEnd::Complete => 0,
            RunEnd::Interrupted { signal } if *signal > 0 => (128 + signal).min(255) as u8,
            RunEnd::Interrupted { .. } => 1,
            RunEnd::Diverged { .. } => 1,
            RunEnd::BoardLost { .. } => EXIT_BOARD_LOST,
        }
    }
}

/// The first of omega, quaternion and position that is not finite in `row`, if any.
pub fn non_finite(row: &TruthRow) -> Option<&'static str> {
    let bad = |v: &[f64]| v.iter().any(|x| !x.is_finite());
    if bad(&row.w_rad_s) {
        Some("omega (body rate)")
    } else if bad(&row.q_wxyz) {
        Some("quaternion (attitude)")
    } else if bad(&row.r_eci_km) {
        Some("position (r_eci)")
    } else {
        None
    }
}

/// A request to stop a run early, shared by clones.
#[derive(Debug, Clone, Default)]
pub struct StopFlag(Arc<AtomicU32>);

impl StopFlag {
    /// Not requested.
    pub fn new() -> Self {
        Self::default()
    }

    /// Asks the run to stop; `signal` as in [`RunEnd::Interrupted`]. The first request wins.
    pub fn request(&self, signal: i32) {
        let v = signal.max(0) as u32 + 1;
        let _ = self
            .0
            .compare_exchange(0, v, Ordering::SeqCst, Ordering::SeqCst);
    }

    /// The signal of the request, if one was made.
    pub fn requested(&self) -> Option<i32> {
        match self.0.load(Ordering::SeqCst) {
            0 => None,
            v => Some(v as i32 - 1),
        }
    }

    /// A flag set by SIGINT or SIGTERM (handled from now on, by a thread of its own). A second
    /// signal ends the process at once, with 128 + the signal.
    pub fn on_signals() -> std::io::Result<Self> {
        let flag = Self::new();
        let f = flag.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = tx.send(Err(e));
                        return;
                    }
                };
                rt.block_on(async move {
                    use tokio::signal::unix::{signal, SignalKind};
                    let (mut int, mut term) = match (
                        signal(SignalKind::interrupt()),
                        signal(SignalKind::terminate()),
                    ) {
                        (Ok(i), Ok(t)) => (i, t),
                        (Err(e), _) | (_, Err(e)) => {
                            let _ = tx.send(Err(e));
                            return;
                        }
                    };
                    let _ = tx.send(Ok(()));
                    loop {
                        let s = tokio::select! {
                            _ = int.recv() => SIGINT,
                            _ = term.recv() => SIGTERM,
                        };
                        if f.requested().is_some() {
                            eprintln!("second signal: stopping at once, the logs are not flushed");
                            std::process::exit(128 + s);
                        }
                        f.request(s);
                    }
                });
            })?;
        rx.recv()
            .map_err(|_| std::io::Error::other("the signal thread ended"))??;
        Ok(flag)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_request_wins_and_codes_follow_the_convention() {
        let f = StopFlag::new();
        assert_eq!(f.requested(), None);
        f.clone().request(SIGTERM);
        f.request(SIGINT);
        assert_eq!(f.requested(), Some(SIGTERM));
        assert_eq!(RunEnd::Interrupted { signal: SIGTERM }.exit_code(), 143);
        assert_eq!(RunEnd::Interrupted { signal: SIGINT }.exit_code(), 130);
        let d = RunEnd::Diverged {
            t_s: 11.0,
            quantity: "omega (body rate)",
        };
        assert_eq!((d.status(), d.exit_code()), ("diverged", 1));
        assert!(d.describe().unwrap().contains("t = 11 s"));
        let b = RunEnd::BoardLost {
            t_s: 12.3,
            silent_s: 5.04,
        };
        assert_eq!((b.status(), b.exit_code()), ("board_lost", 4));
        assert_eq!(
            b.describe().unwrap(),
            "no frame from the flight software for 5.0 s (wall): the board is gone; ending at t = 12.3 s"
        );
    }

    #[test]
    fn non_finite_names_the_quantity() {
        let mut row = TruthRow {
            t_s: 1.0,
            w_rad_s: [0.1; 3],
            w_deg_s: [0.0; 3],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            r_eci_km: [7000.0, 0.0, 0.0],
            b_eci_nt: [0.0; 3],
            b_body_nt: [0.0; 3],
            mx_am2: 0.0,
            gyro_bias_deg_s: [0.0; 3],
        };
        assert_eq!(non_finite(&row), None);
        row.r_eci_km[2] = f64::INFINITY;
        assert_eq!(non_finite(&row), Some("position (r_eci)"));
        row.q_wxyz[1] = f64::NAN;
        assert_eq!(non_finite(&row), Some("quaternion (attitude)"));
        row.w_rad_s[0] = f64::NAN;
        assert_eq!(non_finite(&row), Some("omega (body rate)"));
    }
}
