//! The two timing modes, as the wait for one step's command: in lockstep until the command of
//! this step's tick arrives (or the command timeout runs out), in real time until the period
//! ends, with the newest fitting command applied. Both also watch how long the flight side
//! has been silent ([`BoardWatch`]).

use super::{PlantError, PlantNode};
use bus::{CanBus, CanFrame};
use std::future::Future;
use std::task::{Context, Poll, Waker};
use std::time::{Duration, Instant};

/// How long before a real-time deadline the wait leaves the runtime's timers (which fire up to
/// a couple of milliseconds late) for [`PlantNode::wait_fine`].
pub(super) const FINE_WAIT: Duration = Duration::from_millis(3);

/// The longest thread sleep of the fine wait: the bus is looked at this often.
const FINE_SLICE: Duration = Duration::from_micros(100);

/// The last stretch before a deadline the fine wait spins instead of sleeping (a sleep
/// overshoots by the kernel's timer slack, 50 us by default).
const SPIN: Duration = Duration::from_micros(60);

/// `fut`'s output if it is ready at its first poll; `None` (and `fut` dropped) otherwise.
/// For receives, which are cancel-safe: a dropped receive loses no frame (as with
/// `tokio::time::timeout` around them).
fn poll_once<F: Future>(fut: F) -> Option<F::Output> {
    let mut fut = std::pin::pin!(fut);
    match fut.as_mut().poll(&mut Context::from_waker(Waker::noop())) {
        Poll::Ready(v) => Some(v),
        Poll::Pending => None,
    }
}

/// How long the flight side has been silent, against the limit after which the board counts
/// as gone. Armed by the first frame from the flight side: a board that has not started yet
/// is waited for as before (a person may start the plant first), one that stops is not.
///
/// A frame is stamped when the watch is next asked ([`BoardWatch::lost`], once a step), not
/// as it comes: a clock read for every frame cost more than the step's B-dot law. The silence
/// is so measured short by at most one step's wait.
#[derive(Debug, Clone, Copy)]
pub(super) struct BoardWatch {
    limit: Option<Duration>,
    last_heard: Option<Instant>,
    heard_unstamped: bool,
}

impl BoardWatch {
    /// A watch giving up after `limit` of silence (`None`: never).
    pub(super) fn new(limit: Option<Duration>) -> Self {
        Self {
            limit,
            last_heard: None,
            heard_unstamped: false,
        }
    }

    /// A frame from the flight side came.
    pub(super) fn heard(&mut self) {
        self.heard_unstamped = true;
    }

    /// The silence so far, if it has lasted the limit.
    pub(super) fn lost(&mut self) -> Option<Duration> {
        let limit = self.limit?;
        let now = Instant::now();
        if std::mem::take(&mut self.heard_unstamped) {
            self.last_heard = Some(now);
        }
        let silent = now.saturating_duration_since(self.last_heard?);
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
                    self.report.timing.answered();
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
    ///
    /// The runtime's timers fire on a whole-millisecond wheel, up to a millisecond or two
    /// late; waiting on them alone made every Sync 1-2 ms late. So they wait only until
    /// [`FINE_WAIT`] before the deadline, and the rest is [`PlantNode::wait_fine`].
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
        let coarse = next_tick_at.checked_sub(FINE_WAIT).unwrap_or(*next_tick_at);
        while let Some(f) = self.next_frame(bus, coarse).await? {
            self.realtime_frame(&f, tick, k, &mut answered)?;
        }
        while let Some(f) = self.wait_fine(bus, *next_tick_at).await? {
            self.realtime_frame(&f, tick, k, &mut answered)?;
        }
        if Instant::now() > *next_tick_at + period {
            // Fell more than a period behind (machine too slow for this speed): do not try to
            // catch up in a burst.
            *next_tick_at = Instant::now();
        }
        Ok(answered)
    }

    /// One frame received in a real-time period: a command of this step is applied (the
    /// newest wins), the previous step's only while this step's has not come.
    fn realtime_frame(
        &mut self,
        f: &CanFrame,
        tick: u16,
        k: u64,
        answered: &mut bool,
    ) -> Result<(), PlantError> {
        if let Some((t, m)) = self.receive(f, tick, k)? {
            match self.command_tick(t, tick, k) {
                CommandTick::Current => {
                    self.command(m);
                    if !*answered {
                        self.report.commands_on_time += 1;
                        self.report.timing.answered();
                    }
                    *answered = true;
                }
                CommandTick::Previous if !*answered => self.command(m),
                CommandTick::Previous | CommandTick::Foreign => {}
            }
        }
        Ok(())
    }

    /// The next frame before `deadline` (at most [`FINE_WAIT`] away) without the runtime's
    /// timers: looks at the bus, lets the other tasks run, and sleeps the thread in short
    /// slices, spinning the last [`SPIN`]. Bounded: it returns by `deadline` plus one slice.
    async fn wait_fine<B: CanBus>(
        &mut self,
        bus: &mut B,
        deadline: Instant,
    ) -> Result<Option<CanFrame>, PlantError> {
        loop {
            match poll_once(bus.recv()) {
                Some(Ok(f)) => return Ok(Some(f)),
                Some(Err(e)) if e.is_transient() => {
                    self.report.bus_errors += 1;
                    self.log(&format!("{e} (continuing)"));
                }
                Some(Err(e)) => return Err(e.into()),
                None => {}
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            // The flight node may share this thread (in-process runs): it answers here.
            tokio::task::yield_now().await;
            if left > SPIN {
                std::thread::sleep((left - SPIN).min(FINE_SLICE));
            } else {
                std::hint::spin_loop();
            }
        }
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

    /// The next frame before `deadline`, if one comes (one already waiting is taken whatever
    /// the time); transient bus errors are counted, logged and waited out.
    pub(super) async fn recv_until<B: CanBus>(
        &mut self,
        bus: &mut B,
        deadline: Instant,
    ) -> Result<Option<CanFrame>, PlantError> {
        loop {
            match bus.recv_until(deadline).await {
                Ok(None) => return Ok(None),
                Ok(Some(f)) => return Ok(Some(f)),
                Err(e) if e.is_transient() => {
                    self.report.bus_errors += 1;
                    self.log(&format!("{e} (continuing)"));
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Ok(None);
                    }
                    tokio::time::sleep(Duration::from_millis(50).min(left)).await;
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
}
