//! The three targets: the in-memory pull bus of `--bus none`, our flight node in-process on
//! the virtual bus, and a SocketCAN interface (the bus loop shared by the last two).

use super::compare::Core;
use super::options::Timing;
use super::source::{Played, Source};
use super::ReplayError;
use bus::virtual_bus::VirtualBus;
use bus::{BusError, CanBus, CanFrame};
use flight::{FlightConfig, FlightNode, FlightReport};
use std::collections::VecDeque;
use std::time::Duration;

/// The in-memory pull bus of [`Target::Direct`](super::Target::Direct): the flight node's `recv` reads the next
/// played frame of the log, its `send` is compared at once.
struct DirectBus<'a> {
    core: &'a mut Core,
    src: &'a mut Source,
    queue: VecDeque<Played>,
    exhausted: bool,
    finished_sent: bool,
    error: Option<ReplayError>,
}

impl CanBus for DirectBus<'_> {
    async fn send(&mut self, frame: &CanFrame) -> Result<(), BusError> {
        if let Err(e) = self.core.received(frame) {
            self.error.get_or_insert(e);
            return Err(BusError::Closed);
        }
        Ok(())
    }

    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            if let Some(p) = self.queue.pop_front() {
                self.core.note_played(&p);
                if let Err(e) = self.core.sending(&p) {
                    self.error.get_or_insert(e);
                    return Err(BusError::Closed);
                }
                return Ok(p.frame);
            }
            if self.exhausted {
                if !self.finished_sent {
                    self.finished_sent = true;
                    return Ok(self.core.finished_heartbeat());
                }
                return Err(BusError::Closed);
            }
            if !self.pull() {
                return Err(BusError::Closed);
            }
        }
    }

    fn interface(&self) -> &str {
        "direct"
    }
}

impl DirectBus<'_> {
    /// Reads the next step into the queue; false on a stopping error.
    fn pull(&mut self) -> bool {
        match self.core.next_step(self.src) {
            Ok(Some(step)) => {
                if let Err(e) = self.core.open_step(&step) {
                    self.error.get_or_insert(e);
                    return false;
                }
                self.queue.extend(step.frames);
                true
            }
            Ok(None) => {
                self.exhausted = true;
                true
            }
            Err(e) => {
                self.error.get_or_insert(e);
                false
            }
        }
    }
}

fn flight_node(cfg: &FlightConfig) -> FlightNode {
    FlightNode::new(cfg.clone())
        .quiet(true)
        .report_compute_time(false)
}

fn add_flight_report(core: &mut Core, f: &FlightReport) {
    core.report.flight_rejected += f.checker.rejected() as u64;
}

pub(super) async fn play_direct(
    core: &mut Core,
    src: &mut Source,
    cfg: &FlightConfig,
) -> Result<(), ReplayError> {
    let mut bus = DirectBus {
        core,
        src,
        queue: VecDeque::new(),
        exhausted: false,
        finished_sent: false,
        error: None,
    };
    loop {
        let mut node = flight_node(cfg);
        bus.core.report.flight_starts += 1;
        let r = node.run(&mut bus).await;
        if let Some(e) = bus.error.take() {
            return Err(e);
        }
        match r {
            Ok(f) => add_flight_report(bus.core, &f),
            Err(flight::node::FlightError::Bus(BusError::Closed)) => {
                add_flight_report(bus.core, &node.report());
            }
            Err(e) => return Err(ReplayError::Flight(e.to_string())),
        }
        // The node ended on a `last` sync: go on with a new one if the log holds more steps.
        while bus.queue.is_empty() && !bus.exhausted {
            if !bus.pull() {
                return Err(bus
                    .error
                    .take()
                    .unwrap_or(ReplayError::Bus("closed".into())));
            }
        }
        if bus.queue.is_empty() {
            return Ok(());
        }
    }
}

/// Our flight node in this process, restarted when it ends before the log does.
pub(super) struct InProcess {
    pub(super) bus: VirtualBus,
    pub(super) cfg: FlightConfig,
    pub(super) task: Option<tokio::task::JoinHandle<Result<FlightReport, String>>>,
}

impl InProcess {
    async fn collect(&mut self, core: &mut Core) -> Result<(), ReplayError> {
        if let Some(t) = self.task.take() {
            match t.await {
                Ok(Ok(f)) => add_flight_report(core, &f),
                Ok(Err(e)) => return Err(ReplayError::Flight(e)),
                Err(e) => return Err(ReplayError::Flight(e.to_string())),
            }
        }
        Ok(())
    }

    async fn ensure_running(&mut self, core: &mut Core) -> Result<(), ReplayError> {
        if self.task.as_ref().is_some_and(|t| !t.is_finished()) {
            return Ok(());
        }
        self.collect(core).await?;
        let mut node = self.bus.connect();
        let mut f = flight_node(&self.cfg);
        core.report.flight_starts += 1;
        self.task = Some(tokio::spawn(async move {
            f.run(&mut node).await.map_err(|e| e.to_string())
        }));
        Ok(())
    }
}

async fn handle_recv(core: &mut Core, r: Result<CanFrame, BusError>) -> Result<(), ReplayError> {
    match r {
        Ok(f) => core.received(&f),
        Err(e) if e.is_transient() => {
            // Error frames and a full queue are the target's problem: go on.
            tokio::time::sleep(Duration::from_millis(1)).await;
            Ok(())
        }
        Err(e) => Err(ReplayError::Bus(e.to_string())),
    }
}

async fn send_frame<B: CanBus>(bus: &mut B, f: &CanFrame) -> Result<(), ReplayError> {
    match bus.send(f).await {
        Ok(()) => Ok(()),
        Err(e) if e.is_transient() => Ok(()),
        Err(e) => Err(ReplayError::Bus(e.to_string())),
    }
}

/// Handles the frames already waiting, without waiting (no timer: a timer in the past still
/// costs up to a millisecond tick of tokio's wheel).
async fn drain_ready<B: CanBus>(core: &mut Core, bus: &mut B) -> Result<(), ReplayError> {
    // Let an in-process flight node (same thread) answer what it already has.
    tokio::task::yield_now().await;
    loop {
        let r = tokio::select! {
            biased;
            r = bus.recv() => Some(r),
            _ = std::future::ready(()) => None,
        };
        match r {
            Some(r) => handle_recv(core, r).await?,
            None => return Ok(()),
        }
    }
}

/// Receives (and compares) until `deadline`, or until the newest step is answered if
/// `until_answered`.
async fn recv_until<B: CanBus>(
    core: &mut Core,
    bus: &mut B,
    deadline: tokio::time::Instant,
    until_answered: bool,
) -> Result<(), ReplayError> {
    loop {
        if until_answered && core.answered() {
            return Ok(());
        }
        if tokio::time::Instant::now() >= deadline {
            return drain_ready(core, bus).await;
        }
        match tokio::time::timeout_at(deadline, bus.recv()).await {
            Err(_) => return Ok(()),
            Ok(r) => handle_recv(core, r).await?,
        }
    }
}

/// One iteration over a bus (virtual or SocketCAN).
pub(super) async fn play_bus<B: CanBus>(
    core: &mut Core,
    src: &mut Source,
    bus: &mut B,
    mut flight: Option<&mut InProcess>,
) -> Result<(), ReplayError> {
    let start = tokio::time::Instant::now();
    let mut t0: Option<Duration> = None;
    while let Some(step) = core.next_step(src)? {
        if let Some(f) = flight.as_deref_mut() {
            f.ensure_running(core).await?;
        }
        core.open_step(&step)?;
        match core.o.timing {
            Timing::Lockstep { timeout } => {
                // Status frames of the previous step are taken during this step's wait.
                for p in &step.frames {
                    core.note_played(p);
                    core.sending(p)?;
                    send_frame(bus, &p.frame).await?;
                }
                if step.sync.is_some() {
                    let deadline = tokio::time::Instant::now() + timeout;
                    recv_until(core, bus, deadline, true).await?;
                    core.close_all();
                }
            }
            Timing::Original { speed } => {
                for p in &step.frames {
                    let t0 = *t0.get_or_insert(p.time);
                    let due = start + p.time.saturating_sub(t0).div_f64(speed);
                    recv_until(core, bus, due, false).await?;
                    core.note_played(p);
                    core.sending(p)?;
                    send_frame(bus, &p.frame).await?;
                }
            }
        }
    }
    // The last answers (and status frames).
    let last_wait = match core.o.timing {
        Timing::Lockstep { .. } => Duration::from_millis(20),
        Timing::Original { .. } => Duration::from_millis(500),
    };
    let deadline = tokio::time::Instant::now() + last_wait;
    recv_until(core, bus, deadline, false).await?;
    Ok(())
}

pub(super) async fn end_session<B: CanBus>(
    core: &mut Core,
    bus: &mut B,
    flight: Option<&mut InProcess>,
) -> Result<(), ReplayError> {
    let hb = core.finished_heartbeat();
    send_frame(bus, &hb).await?;
    if let Some(f) = flight {
        let wait_until = tokio::time::Instant::now() + Duration::from_secs(2);
        let running = |f: &InProcess| f.task.as_ref().is_some_and(|t| !t.is_finished());
        while running(f) && tokio::time::Instant::now() < wait_until {
            recv_until(
                core,
                bus,
                tokio::time::Instant::now() + Duration::from_millis(5),
                false,
            )
            .await?;
        }
        if running(f) {
            // It did not take the end of the session: stop it (its report is lost).
            if let Some(t) = f.task.take() {
                t.abort();
            }
        }
        f.collect(core).await?;
    }
    // Anything still in flight.
    recv_until(
        core,
        bus,
        tokio::time::Instant::now() + Duration::from_millis(10),
        false,
    )
    .await
}
