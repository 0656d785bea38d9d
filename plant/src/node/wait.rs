//! The two timing modes, as the wait for one step's command: in lockstep until the command of
//! this step's tick arrives (or the command timeout runs out), in real time until the period
//! ends, with the newest fitting command applied. Both also watch how long the flight side
//! has been silent ([`BoardWatch`]).

use super::{PlantError, PlantNode};
use bus::{CanBus, CanFrame};
use std::time::{Duration, Instant};

/// How long the flight side has been silent, against the limit after which the board counts
/// as gone. Armed by the first frame from the flight side: a board that has not started yet
/// is waited for as before (a person may start the plant first), one that stops is not.
#[derive(Debug, Clone, Copy)]
pub(super) struct BoardWatch {
    limit: Option<Duration>,
    last_heard: Option<Instant>,
}

impl BoardWatch {
    /// A watch giving up after `limit` of silence (`None`: never).
    pub(super) fn new(limit: Option<Duration>) -> Self {
        Self {
            limit,
            last_heard: None,
        }
    }

    /// A frame from the flight side came now.
    pub(super) fn heard(&mut self) {
        self.last_heard = Some(Instant::now());
    }

    /// The silence so far, if it has lasted the limit.
    pub(super) fn lost(&self) -> Option<Duration> {
        let (limit, heard) = (self.limit?, self.last_heard?);
        let silent = heard.elapsed();
        (silent >= limit).then_some(silent)
    }
}

/// Which step an accepted DipoleCommand's tick echo belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum CommandTick {
    /// The current step's: applied.
    Current,
    /// The previous step's, late: applied in real time only while the current one is missing.
    Previous,
    /// Any other tick: never applied.
    Foreign,
}

impl CommandTick {
    /// The class of tick echo `t` for step `k` (tick `tick`).
    pub(super) fn of(t: u16, tick: u16, k: u64) -> Self {
        if t == tick {
            CommandTick::Current
        } else if k > 0 && t == tick.wrapping_sub(1) {
            CommandTick::Previous
        } else {
            CommandTick::Foreign
        }
    }
}

impl PlantNode {
    /// Lockstep: waits up to `command_timeout` for the command of step `k` (tick `tick`) and
    /// applies it; returns whether it came. Only this step's own command counts: a late one is
    /// not applied.
    pub(super) async fn wait_lockstep<B: CanBus>(
        &mut self,
        bus: &mut B,
        tick: u16,
        k: u64,
        command_timeout: Duration,
    ) -> Result<bool, PlantError> {
        let deadline = Instant::now() + command_timeout;
        while let Some(f) = self.next_frame(bus, deadline).await? {
            if let Some((t, m)) = self.receive(&f, tick, k)? {
                if self.command_tick(t, tick, k) == CommandTick::Current {
                    self.command(m);
                    self.report.commands_on_time += 1;
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }

    /// Real time: receives until `next_tick_at`, one period (`period`) further on than at the
    /// last call, and returns whether step `k`'s own command came. The newest command of this
    /// step is applied, or the previous step's answer arriving late while this step's has not
    /// come yet; anything else (counted in `command_tick`) is not.
    pub(super) async fn wait_realtime<B: CanBus>(
        &mut self,
        bus: &mut B,
        tick: u16,
        k: u64,
        next_tick_at: &mut Instant,
        period: Duration,
    ) -> Result<bool, PlantError> {
        *next_tick_at += period;
        let mut answered = false;
        while let Some(f) = self.next_frame(bus, *next_tick_at).await? {
            if let Some((t, m)) = self.receive(&f, tick, k)? {
                match self.command_tick(t, tick, k) {
                    CommandTick::Current => {
                        self.command(m);
                        if !answered {
                            self.report.commands_on_time += 1;
                        }
                        answered = true;
                    }
                    CommandTick::Previous if !answered => self.command(m),
                    CommandTick::Previous | CommandTick::Foreign => {}
                }
            }
        }
        if Instant::now() > *next_tick_at + period {
            // Fell more than a period behind (machine too slow for this speed): do not try to
            // catch up in a burst.
            *next_tick_at = Instant::now();
        }
        Ok(answered)
    }

    /// Classifies the tick echo `t` of an accepted command received in step `k` (tick `tick`)
    /// and counts it if it is not the current one.
    fn command_tick(&mut self, t: u16, tick: u16, k: u64) -> CommandTick {
        let class = CommandTick::of(t, tick, k);
        if class != CommandTick::Current {
            self.answers.other_tick = Some(t);
        }
        match class {
            CommandTick::Current => {}
            CommandTick::Previous => self.report.commands_late += 1,
            CommandTick::Foreign => self.report.commands_foreign_tick += 1,
        }
        class
    }

    /// The next frame before `deadline`, as [`PlantNode::recv_until`]; but when the wait ends
    /// with the board silent past its limit, one more look at the bus: a plant that was held
    /// up itself (a loaded machine, a debugger) past the deadline may find the answer queued,
    /// and must not call that board gone.
    async fn next_frame<B: CanBus>(
        &mut self,
        bus: &mut B,
        deadline: Instant,
    ) -> Result<Option<CanFrame>, PlantError> {
        if let Some(f) = self.recv_until(bus, deadline).await? {
            return Ok(Some(f));
        }
        if self.board.lost().is_none() {
            return Ok(None);
        }
        match bus.recv_timeout(Duration::ZERO).await {
            Ok(f) => Ok(f),
            Err(e) if e.is_transient() => {
                self.report.bus_errors += 1;
                self.log(&format!("{e} (continuing)"));
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// The next frame before `deadline`, if one comes; transient bus errors are counted,
    /// logged and waited out.
    pub(super) async fn recv_until<B: CanBus>(
        &mut self,
        bus: &mut B,
        deadline: Instant,
    ) -> Result<Option<CanFrame>, PlantError> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match bus.recv_timeout(left).await {
                Ok(None) => return Ok(None),
                Ok(Some(f)) => return Ok(Some(f)),
                Err(e) if e.is_transient() => {
                    self.report.bus_errors += 1;
                    self.log(&format!("{e} (continuing)"));
                    tokio::time::sleep(Duration::from_millis(50).min(left)).await;
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}
