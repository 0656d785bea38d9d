//! Restarts and silence: the flight node follows a plant that restarts mid-run, a
//! fresh flight node joins a running plant, and a plant gone quiet ends the flight node with an
//! error instead of a hang.
mod common;
use bus::virtual_bus::VirtualBus;
use bus::{BusError, CanBus, CanFrame};
use common::{plant_with_truth, Shared};
use flight::{ControllerChoice, FlightConfig, FlightNode};
use protocol::{decode, encode, Message, NodeState};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// A plant's bus that hides the end of its run: the last Sync goes out without its `last` flag
/// and the Finished heartbeat not at all, so the flight node carries on into whatever follows.
struct HideEnd<B>(B);

impl<B: CanBus> CanBus for HideEnd<B> {
    async fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        match decode(f).map(|d| (d.counter, d.message)) {
            Ok((c, Message::Sync(mut s))) if s.last => {
                s.last = false;
                self.0.send(&encode(&Message::Sync(s), c).unwrap()).await
            }
            Ok((_, Message::PlantHeartbeat(h))) if h.0.state == NodeState::Finished => Ok(()),
            _ => self.0.send(f).await,
        }
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        self.0.recv().await
    }
    async fn recv_timeout(&mut self, t: Duration) -> Result<Option<CanFrame>, BusError> {
        self.0.recv_timeout(t).await
    }
    fn interface(&self) -> &str {
        "hide-end"
    }
}

/// Counts the FlightHeartbeat frames a node receives.
struct CountHeartbeats<B>(B, Arc<AtomicU64>);

impl<B: CanBus> CountHeartbeats<B> {
    fn seen(&self, f: &CanFrame) {
        if let Ok(Message::FlightHeartbeat(_)) = decode(f).map(|d| d.message) {
            self.1.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl<B: CanBus> CanBus for CountHeartbeats<B> {
    async fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        self.0.send(f).await
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        let f = self.0.recv().await?;
        self.seen(&f);
        Ok(f)
    }
    async fn recv_timeout(&mut self, t: Duration) -> Result<Option<CanFrame>, BusError> {
        let f = self.0.recv_timeout(t).await?;
        if let Some(f) = &f {
            self.seen(f);
        }
        Ok(f)
    }
    fn interface(&self) -> &str {
        "count-heartbeats"
    }
}

/// A node that is started at `from_s` of simulated time: it hears nothing before the first
/// Sync at or after it.
struct StartsAt<B> {
    inner: B,
    from_s: f64,
    started: bool,
}

impl<B: CanBus> StartsAt<B> {
    fn hears(&mut self, f: &CanFrame) -> bool {
        if !self.started {
            if let Ok(Message::Sync(s)) = decode(f).map(|d| d.message) {
                self.started = s.time_s >= self.from_s;
            }
        }
        self.started
    }
}

impl<B: CanBus> CanBus for StartsAt<B> {
    async fn send(&mut self, f: &CanFrame) -> Result<(), BusError> {
        self.inner.send(f).await
    }
    async fn recv(&mut self) -> Result<CanFrame, BusError> {
        loop {
            let f = self.inner.recv().await?;
            if self.hears(&f) {
                return Ok(f);
            }
        }
    }
    async fn recv_timeout(&mut self, t: Duration) -> Result<Option<CanFrame>, BusError> {
        loop {
            match self.inner.recv_timeout(t).await? {
                Some(f) if self.hears(&f) => return Ok(Some(f)),
                Some(_) => continue,
                None => return Ok(None),
            }
        }
    }
    fn interface(&self) -> &str {
        "starts-at"
    }
}

/// A row of flight_status.csv: (t, m_x, mode, faults).
fn rows(log: &Shared) -> Vec<(f64, f64, String, u8)> {
    String::from_utf8(log.bytes())
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            (
                c[1].parse().unwrap(),
                c[2].parse().unwrap(),
                c[5].to_string(),
                c[10].parse().unwrap(),
            )
        })
        .collect()
}

fn cfg(controller: ControllerChoice) -> FlightConfig {
    FlightConfig {
        controller,
        ..FlightConfig::default()
    }
}

/// The plant runs 20 s, restarts (tick 0, t = 0) and runs 20 s more while the flight node
/// keeps running. Before the fix the MPC refused every sample after the restart (dt < 0) and
/// the node sent m_x = 0 with `enable` set and a normal mode on every step (198/198).
fn plant_restart_mid_run(controller: ControllerChoice) {
    let mut sc = plant::Scenario::default();
    sc.sim.duration_s = 20.0;
    let (mut first, _) = plant_with_truth(&sc, 1.0);
    let (mut second, _) = plant_with_truth(&sc, 1.0);
    let log = Shared::default();
    let mut node = FlightNode::new(cfg(controller))
        .quiet(true)
        .with_step_log(Box::new(log.clone()))
        .unwrap();
    let heartbeats = Arc::new(AtomicU64::new(0));
    let (f, second_report) = rt().block_on(async {
        let bus = VirtualBus::with_virtual_time();
        let mut fb = bus.connect();
        // Connected before the flight node waits (see below).
        let mut pa = HideEnd(bus.connect());
        let plant = async {
            first.run(&mut pa).await.unwrap();
            // The restarted plant joins as the old one leaves, with no await in between: a
            // flight node alone on a virtual-time bus would see its timeout fire at once.
            drop(pa);
            let mut pb = CountHeartbeats(bus.connect(), heartbeats.clone());
            second.run(&mut pb).await.unwrap()
        };
        tokio::join!(node.run(&mut fb), plant)
    });
    let f = f.unwrap();
    assert_eq!(f.plant_restarts, 1, "{f:?}");
    let rows = rows(&log);
    let cut = (1..rows.len())
        .find(|&i| rows[i].0 < rows[i - 1].0)
        .expect("the restart in the step log");
    let (before, after) = rows.split_at(cut);
    let nonzero = |r: &[(f64, f64, String, u8)]| r.iter().filter(|x| x.1 != 0.0).count();
    eprintln!(
        "{controller:?}: non-zero dipoles {}/{} before the restart, {}/{} after (first step after: t = {} s)",
        nonzero(before),
        before.len(),
        nonzero(after),
        after.len(),
        after[0].0
    );
    // The restarted plant's first Sync does not fit the old sequence and is dropped; the second
    // continues it and the node follows from there: at most 2 steps lost.
    assert!(after[0].0 <= 0.2 + 1e-9, "{:?}", after[0]);
    assert!(
        (196..=200).contains(&after.len()),
        "{} steps after",
        after.len()
    );
    assert!(second_report.commands_missed <= 3, "{second_report:?}");
    // The loop recovers: non-zero dipoles again within 2 steps, then as often as before.
    let first_nonzero = after.iter().position(|x| x.1 != 0.0).unwrap();
    assert!(
        first_nonzero <= 1,
        "first non-zero dipole {first_nonzero} steps after"
    );
    assert!(
        nonzero(after) + 2 >= nonzero(before),
        "{} vs {}",
        nonzero(after),
        nonzero(before)
    );
    // No step after the restart is reported as controlled when it is not: a zero dipole in a
    // normal mode is only the controller's priming first step (as at the start of a run).
    for (k, (t, mx, mode, faults)) in after.iter().enumerate() {
        if mode == "Safe" {
            assert_ne!(*faults, 0, "t = {t}: Safe without a fault bit");
        } else if *mx == 0.0 && controller == ControllerChoice::Mpc {
            assert_eq!(k, 0, "t = {t}: m_x = 0 in mode {mode}");
        }
    }
    // The heartbeat schedule restarted with the plant: one a second of the new run.
    let hb = heartbeats.load(Ordering::Relaxed);
    assert!((19..=21).contains(&hb), "{hb} heartbeats in the 20 s after");
}

#[test]
fn mpc_follows_a_plant_restart() {
    plant_restart_mid_run(ControllerChoice::Mpc);
}

#[test]
fn bdot_follows_a_plant_restart() {
    plant_restart_mid_run(ControllerChoice::Bdot);
}

/// A fresh flight node joins a plant 10 s into its run: it controls from its first steps, in a
/// normal mode, and takes the running plant's sequence for no restart.
#[test]
fn a_fresh_flight_node_joins_a_running_plant() {
    let mut sc = plant::Scenario::default();
    sc.sim.duration_s = 20.0;
    let (mut plant, _) = plant_with_truth(&sc, 1.0);
    let log = Shared::default();
    let mut node = FlightNode::new(cfg(ControllerChoice::Mpc))
        .quiet(true)
        .with_step_log(Box::new(log.clone()))
        .unwrap();
    let (p, f) = rt().block_on(async {
        let bus = VirtualBus::with_virtual_time();
        let mut fb = StartsAt {
            inner: bus.connect(),
            from_s: 10.0,
            started: false,
        };
        let mut pb = bus.connect();
        tokio::join!(plant.run(&mut pb), node.run(&mut fb))
    });
    let (p, f) = (p.unwrap(), f.unwrap());
    assert_eq!(f.plant_restarts, 0, "{f:?}");
    assert_eq!(p.commands_missed, 100, "0..10 s unanswered: {p:?}");
    let rows = rows(&log);
    assert!((rows[0].0 - 10.0).abs() < 1e-9, "{:?}", rows[0]);
    assert_eq!(rows.len(), 100);
    assert!(rows.iter().all(|r| r.2 != "Safe"), "no safe mode");
    assert!(
        rows.iter().skip(1).all(|r| r.1 != 0.0),
        "non-zero dipoles from the second step on"
    );
}
