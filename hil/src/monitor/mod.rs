//! A live terminal dashboard of a run (`hil run --monitor`, `hil monitor --bus vcan0`).
//!
//! The monitor is a passive node on the bus: it only receives, so the run does exactly what it
//! would do without it (same frames, same logs). From the frames it shows the measured rates
//! (Gyro), the commanded m_x (DipoleCommand), the flight mode and faults (FlightStatus), ||F||
//! (MpcStatus), frames per id per simulated second, its own E2E checker's counters, the
//! commands missing or late at the next Sync, and the bus load; charts of the rates and m_x over
//! the last [`HISTORY_S`] simulated seconds; and the wall-clock timing a receiver sees (the
//! Sync period and its jitter, the flight answer's latency, in [`step_timing`]). `q` (or Esc)
//! asks the run to stop, as Ctrl-C does; the dashboard redraws at most every [`REDRAW`] of
//! wall time.

use bus::{CanBus, CanFrame};
use plant::end::StopFlag;
use protocol::checker::Checker;
use protocol::{fault, Message};
use ratatui::layout::{Constraint, Layout};
use ratatui::text::Line;
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph};
use std::collections::{BTreeMap, VecDeque};
use std::time::{Duration, Instant};

/// The longest wall time between two redraws (and key reads).
pub const REDRAW: Duration = Duration::from_millis(200);

/// Bits of a classic CAN frame with 8 data bytes and an 11-bit id, with the 3-bit interframe
/// space, without stuff bits (so the load shown is a lower bound, by up to ~20 %).
pub const BITS_PER_FRAME: f64 = 111.0;

/// The bitrate the load is given against, bit/s (the protocol's recommended 1 Mbit/s).
pub const BITRATE: f64 = 1e6;

mod step_timing;
pub use step_timing::WallTiming;

/// Simulated seconds of rates and m_x the charts show.
pub const HISTORY_S: f64 = 600.0;

/// One chart point per this many simulated seconds (at most `HISTORY_S / HISTORY_STEP_S`
/// points are kept).
pub const HISTORY_STEP_S: f64 = 1.0;

/// One chart point: simulated time s, gyro rates deg/s, m_x A m^2.
pub type ChartPoint = (f64, [f64; 3], f64);

/// Per-id frame counts.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IdCount {
    /// Since the start.
    pub total: u64,
    /// In the simulated second being counted.
    current: u64,
    /// In the last whole simulated second.
    pub per_s: u64,
}

/// What the monitor knows, from the frames seen so far.
#[derive(Debug, Clone, Default)]
pub struct Stats {
    /// Simulated time of the last Sync, s.
    pub t_s: f64,
    /// Tick of the last Sync.
    pub tick: Option<u16>,
    /// Rates of the last Gyro frame, deg/s.
    pub rates_deg_s: [f64; 3],
    /// m_x of the last DipoleCommand, A m^2, and its enable flag.
    pub m_x_am2: f64,
    /// The last DipoleCommand's enable flag.
    pub enabled: bool,
    /// Mode of the last FlightStatus.
    pub mode: Option<protocol::FlightMode>,
    /// Faults of the last FlightStatus.
    pub faults: u8,
    /// The last FlightStatus declared the spacecraft detumbled (the flight software's own
    /// decision).
    pub detumbled: bool,
    /// ||F|| of the last MpcStatus, and the largest seen.
    pub f_norm: Option<f32>,
    /// The largest ||F|| seen.
    pub max_f_norm: f32,
    /// Frames per id.
    pub ids: BTreeMap<u32, IdCount>,
    /// The monitor's own E2E checker.
    pub checker: Checker,
    /// Steps whose DipoleCommand had not come when the next Sync came.
    pub commands_missing: u64,
    /// DipoleCommands that came after the next Sync (also counted in `commands_missing`).
    pub commands_late: u64,
    /// The plant said it finished (its `Finished` heartbeat).
    pub finished: bool,
    /// Frames in the last whole simulated second (for the load).
    frames_last_s: u64,
    frames_this_s: u64,
    second: i64,
    answered: bool,
    /// (simulated time s, gyro rates deg/s, m_x A m^2), one per [`HISTORY_STEP_S`], the last
    /// [`HISTORY_S`].
    pub history: VecDeque<ChartPoint>,
    /// Wall-clock timing of the Syncs and answers as they arrive here.
    pub timing: WallTiming,
}

impl Stats {
    /// Counts `frame`, arrived now, and takes what it says.
    pub fn on_frame(&mut self, frame: &CanFrame) {
        self.on_frame_at(frame, Instant::now());
    }

    /// [`Stats::on_frame`] for a frame that arrived at `at` (wall clock).
    pub fn on_frame_at(&mut self, frame: &CanFrame, at: Instant) {
        let checked = self.checker.check(frame);
        let decoded = checked.accepted().copied();
        // A Sync opens the next simulated second before it is counted in it.
        if let Some(Message::Sync(s)) = decoded.map(|d| d.message) {
            let second = s.time_s.floor() as i64;
            if second != self.second {
                self.second = second;
                self.frames_last_s = self.frames_this_s;
                self.frames_this_s = 0;
                for c in self.ids.values_mut() {
                    c.per_s = c.current;
                    c.current = 0;
                }
            }
        }
        let c = self.ids.entry(frame.raw_id()).or_default();
        c.total += 1;
        c.current += 1;
        self.frames_this_s += 1;
        let Some(d) = decoded else {
            return;
        };
        match d.message {
            Message::Sync(s) => {
                if self.tick.is_some() && !self.answered {
                    self.commands_missing += 1;
                }
                self.answered = false;
                self.tick = Some(s.tick);
                self.t_s = s.time_s;
                self.timing.sync(at);
            }
            Message::Gyro(g) => {
                self.rates_deg_s = g.rate_rad_s.map(f64::to_degrees);
                // At the step's own rates (its Gyro follows its Sync).
                self.remember(self.t_s);
            }
            Message::DipoleCommand(c) => {
                self.m_x_am2 = c.m_x_am2;
                self.enabled = c.enable;
                if Some(c.tick) == self.tick {
                    if !self.answered {
                        self.timing.answer(at);
                    }
                    self.answered = true;
                } else {
                    self.commands_late += 1;
                }
            }
            Message::FlightStatus(s) => {
                self.mode = Some(s.mode);
                self.faults = s.faults;
                self.detumbled = s.detumbled;
            }
            Message::MpcStatus(s) => {
                self.f_norm = Some(s.f_norm);
                self.max_f_norm = self.max_f_norm.max(s.f_norm);
            }
            Message::PlantHeartbeat(protocol::PlantHeartbeat(h)) => {
                self.finished = h.state == protocol::NodeState::Finished;
            }
            Message::Mag(_) | Message::FlightHeartbeat(_) => {}
        }
    }

    /// A chart point at simulated time `t` (at most one per [`HISTORY_STEP_S`]); points older
    /// than [`HISTORY_S`] go.
    fn remember(&mut self, t: f64) {
        if self
            .history
            .back()
            .is_some_and(|(last, ..)| t >= *last && t - last < HISTORY_STEP_S)
        {
            return;
        }
        if self.history.back().is_some_and(|(last, ..)| t < *last) {
            // Time went back (a restarted plant): a new history.
            self.history.clear();
        }
        self.history.push_back((t, self.rates_deg_s, self.m_x_am2));
        while self
            .history
            .front()
            .is_some_and(|(first, ..)| t - first > HISTORY_S)
        {
            self.history.pop_front();
        }
    }

    /// Bus load of the last whole simulated second at [`BITRATE`], percent (a lower bound:
    /// [`BITS_PER_FRAME`]).
    pub fn load_percent(&self) -> f64 {
        self.frames_last_s as f64 * BITS_PER_FRAME / BITRATE * 100.0
    }

    /// The dashboard's lines, panel by panel (title, lines).
    // Long: the dashboard's layout, panel by panel, in screen order.
    pub fn panels(&self) -> Vec<(String, Vec<String>)> {
        let fault_names = [
            (fault::GYRO_STALE, "gyro stale"),
            (fault::MAG_STALE, "mag stale"),
            (fault::SENSOR_INVALID, "sensor invalid"),
            (fault::FRAMES_REJECTED, "frames rejected"),
            (fault::COMMAND_TIMEOUT, "command timeout"),
            (fault::SOLVER_RECOVERED, "solver recovered"),
            (fault::PEER_LOST, "peer lost"),
            (fault::BUS_ERROR, "bus error"),
        ];
        let faults: Vec<&str> = fault_names
            .iter()
            .filter(|(b, _)| self.faults & b != 0)
            .map(|(_, n)| *n)
            .collect();
        let r = self.rates_deg_s;
        let control = vec![
            format!(
                "rates (gyro)  x {:+9.4}  y {:+9.4}  z {:+9.4} deg/s",
                r[0], r[1], r[2]
            ),
            format!(
                "m_x           {:+9.4} A m^2{}",
                self.m_x_am2,
                if self.enabled { "" } else { " (torquer off)" }
            ),
            format!(
                "mode          {}{}",
                self.mode.map(|m| format!("{m:?}")).unwrap_or("-".into()),
                if self.detumbled {
                    " (flight declares: detumbled)"
                } else {
                    ""
                }
            ),
            format!(
                "||F||         {} (max {:.3})",
                self.f_norm
                    .map(|f| format!("{f:.4}"))
                    .unwrap_or_else(|| "- (no MPC status)".into()),
                self.max_f_norm
            ),
            format!(
                "faults        {}",
                if faults.is_empty() {
                    "none".to_string()
                } else {
                    faults.join(", ")
                }
            ),
        ];
        let mut frames: Vec<String> = self
            .ids
            .iter()
            .map(|(id, c)| {
                let name = u16::try_from(*id)
                    .ok()
                    .and_then(protocol::name_of)
                    .unwrap_or("?");
                format!(
                    "0x{id:03X} {name:<16} {:>5} /s {:>10} total",
                    c.per_s, c.total
                )
            })
            .collect();
        frames.push(format!(
            "bus load      {:.2} % of {} Mbit/s (no stuff bits)",
            self.load_percent(),
            BITRATE / 1e6
        ));
        let c = self.checker.counts();
        let checks = vec![
            format!("ok {}  lost {}  repeated {}", c.ok, c.lost, c.repeated),
            format!(
                "wrong sequence {}  crc error {}  wrong length {}",
                c.wrong_sequence, c.crc_error, c.wrong_length
            ),
            format!("unknown id {}  invalid {}", c.unknown_id, c.invalid),
            format!(
                "commands missing at the next Sync {}  late {}",
                self.commands_missing, self.commands_late
            ),
        ];
        let timing = self.timing.lines();
        vec![
            ("Control".into(), control),
            ("Frames per simulated second".into(), frames),
            ("E2E checker (monitor's) and commands".into(), checks),
            ("Wall-clock timing, as received here".into(), timing),
        ]
    }

    fn title(&self, source: &str) -> String {
        format!(
            " hil monitor: {source}  t = {:.1} min (tick {})  {}  q: stop the run ",
            self.t_s / 60.0,
            self.tick.map(|t| t.to_string()).unwrap_or("-".into()),
            if self.finished { "finished" } else { "running" }
        )
    }
}

/// Draws the dashboard of `stats` into `frame`: the panels, then the charts in what is left.
pub fn draw(frame: &mut ratatui::Frame, stats: &Stats, source: &str) {
    let panels = stats.panels();
    let outer = Block::bordered().title(stats.title(source));
    let inner = outer.inner(frame.area());
    frame.render_widget(outer, frame.area());
    let mut heights: Vec<Constraint> = panels
        .iter()
        .map(|(_, l)| Constraint::Length(l.len() as u16 + 2))
        .collect();
    heights.push(Constraint::Min(0));
    let areas = Layout::vertical(heights).split(inner);
    for ((title, lines), area) in panels.into_iter().zip(areas.iter()) {
        let text: Vec<Line> = lines.into_iter().map(Line::from).collect();
        frame.render_widget(
            Paragraph::new(text).block(Block::bordered().title(title)),
            *area,
        );
    }
    if let Some(area) = areas.last().filter(|a| a.height >= 6) {
        let halves = Layout::horizontal([Constraint::Percentage(60), Constraint::Percentage(40)])
            .split(*area);
        draw_charts(frame, stats, halves[0], halves[1]);
    }
}

/// The rates chart (three axes) and the m_x chart over the history.
fn draw_charts(
    frame: &mut ratatui::Frame,
    stats: &Stats,
    rates_area: ratatui::layout::Rect,
    mx_area: ratatui::layout::Rect,
) {
    use ratatui::style::Color;
    let h = &stats.history;
    let series = |f: &dyn Fn(&ChartPoint) -> f64| -> Vec<(f64, f64)> {
        h.iter().map(|p| (p.0 / 60.0, f(p))).collect()
    };
    let (x, y, z) = (
        series(&|p| p.1[0]),
        series(&|p| p.1[1]),
        series(&|p| p.1[2]),
    );
    let mx = series(&|p| p.2);
    let t0 = h.front().map_or(0.0, |p| p.0 / 60.0);
    let t1 = h.back().map_or(1.0, |p| p.0 / 60.0).max(t0 + 1e-3);
    let span = |v: &[&[(f64, f64)]]| {
        let m = v
            .iter()
            .flat_map(|s| s.iter().map(|p| p.1.abs()))
            .fold(0.0f64, f64::max);
        if m > 0.0 && m.is_finite() {
            m * 1.05
        } else {
            1.0
        }
    };
    let time_axis = || {
        Axis::default()
            .bounds([t0, t1])
            .labels([format!("{t0:.1}"), format!("{t1:.1} min")])
    };
    let value_axis = |m: f64, unit: &str| {
        Axis::default().bounds([-m, m]).labels([
            format!("{:+.3}", -m),
            "0".into(),
            format!("{m:+.3} {unit}"),
        ])
    };
    let m = span(&[&x, &y, &z]);
    let rates = Chart::new(vec![
        line_ref("w_x", &x, Color::Red),
        line_ref("w_y", &y, Color::Green),
        line_ref("w_z", &z, Color::Blue),
    ])
    .block(Block::bordered().title("Rates (gyro), deg/s"))
    .x_axis(time_axis())
    .y_axis(value_axis(m, "deg/s"));
    frame.render_widget(rates, rates_area);
    let mm = span(&[&mx]);
    let mx_chart = Chart::new(vec![line_ref("m_x", &mx, Color::Yellow)])
        .block(Block::bordered().title("m_x, A m^2"))
        .x_axis(time_axis())
        .y_axis(value_axis(mm, "A m^2"));
    frame.render_widget(mx_chart, mx_area);
}

/// A line dataset over `data`.
fn line_ref<'a>(
    name: &'static str,
    data: &'a [(f64, f64)],
    c: ratatui::style::Color,
) -> Dataset<'a> {
    Dataset::default()
        .name(name)
        .graph_type(GraphType::Line)
        .style(ratatui::style::Style::default().fg(c))
        .data(data)
}

/// Whether a key asking to stop (q, Esc, Ctrl-C in raw mode) is waiting.
fn stop_key() -> bool {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    while event::poll(Duration::ZERO).unwrap_or(false) {
        if let Ok(Event::Key(k)) = event::read() {
            let ctrl_c =
                k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
            if matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c {
                return true;
            }
        }
    }
    false
}

/// Restores the terminal however the monitor ends.
struct Screen(ratatui::DefaultTerminal);

impl Drop for Screen {
    fn drop(&mut self) {
        ratatui::restore();
    }
}

/// The sniffer `watch` takes for a run of `transport` between the nodes at `addrs`: none for
/// native frames.
pub fn sniffer(
    transport: bus::csp::Transport,
    addrs: bus::csp::CspAddrs,
) -> Result<Option<bus::csp::CspSniffer>, String> {
    match transport {
        bus::csp::Transport::Native => Ok(None),
        bus::csp::Transport::Csp(v) => bus::csp::CspSniffer::new(v, addrs).map(Some),
    }
}

/// Watches `bus` on the terminal until the plant's `Finished` heartbeat (then one last
/// redraw, kept on screen for `linger`) or a bus error. A stop key requests `stop` as SIGINT
/// would, and the monitor goes on until the run's end; without `stop` it ends the monitor.
/// Returns the last stats.
///
/// With `csp` (a run with `--transport csp1|csp2`) the wire carries CFP frames: each goes
/// through the sniffer, and the monitor counts and shows the native frames of the packets
/// they complete (the bus load then counts native frames, not the CFP ones).
pub async fn watch<B: CanBus>(
    bus: &mut B,
    source: &str,
    stop: Option<StopFlag>,
    linger: Duration,
    mut csp: Option<bus::csp::CspSniffer>,
) -> Result<Stats, String> {
    let mut screen = Screen(
        ratatui::try_init().map_err(|e| format!("monitor: cannot set up the terminal: {e}"))?,
    );
    let mut stats = Stats::default();
    let mut last_draw = Instant::now() - REDRAW;
    let started = Instant::now();
    loop {
        let wait = REDRAW.saturating_sub(last_draw.elapsed());
        match tokio::time::timeout(wait, bus.recv()).await {
            Ok(Ok(f)) => match csp.as_mut() {
                None => stats.on_frame(&f),
                Some(sniffer) => {
                    // The reassembly timeout runs on a wrapping millisecond clock.
                    let now_ms = started.elapsed().as_millis() as u32;
                    for native in sniffer.take(now_ms, &f).iter().flatten() {
                        stats.on_frame(native);
                    }
                }
            },
            Ok(Err(e)) => return Err(format!("monitor: the bus failed: {e}")),
            Err(_) => {}
        }
        if last_draw.elapsed() >= REDRAW || stats.finished {
            if stop_key() {
                match &stop {
                    Some(s) => s.request(plant::end::SIGINT),
                    None => return Ok(stats),
                }
            }
            screen
                .0
                .draw(|f| draw(f, &stats, source))
                .map_err(|e| format!("monitor: cannot draw: {e}"))?;
            last_draw = Instant::now();
            if stats.finished {
                tokio::time::sleep(linger).await;
                return Ok(stats);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::{DipoleCommand, FlightMode, FlightStatus, Gyro, MpcStatus, Sync};

    fn frame(m: Message, counter: u8) -> CanFrame {
        protocol::encode(&m, counter).unwrap()
    }

    fn sync(tick: u16) -> CanFrame {
        frame(
            Message::Sync(Sync {
                tick,
                time_s: tick as f64 * 0.1,
                gyro_follows: true,
                mag_follows: false,
                last: false,
            }),
            (tick % 16) as u8,
        )
    }

    fn command(tick: u16, counter: u8) -> CanFrame {
        frame(
            Message::DipoleCommand(DipoleCommand {
                tick,
                m_x_am2: 1.25,
                enable: true,
                saturated: false,
            }),
            counter,
        )
    }

    /// Counts per id and second, missing and late commands, and the dashboard's text.
    #[test]
    fn frames_make_the_numbers_on_the_dashboard() {
        let mut s = Stats::default();
        for tick in 0..25u16 {
            s.on_frame(&sync(tick));
            s.on_frame(&frame(
                Message::Gyro(Gyro {
                    rate_rad_s: [0.1, -0.2, 0.0],
                    saturated: [false; 3],
                    fresh: true,
                }),
                (tick % 16) as u8,
            ));
            // Tick 7 unanswered; the answer to tick 12 comes after Sync 13.
            match tick {
                7 | 12 => {}
                13 => {
                    s.on_frame(&command(12, 12));
                    s.on_frame(&command(13, 13));
                }
                _ => s.on_frame(&command(tick, (tick % 16) as u8)),
            }
            s.on_frame(&frame(
                Message::FlightStatus(FlightStatus {
                    tick,
                    mode: FlightMode::MpcCondition1,
                    controller: protocol::ControllerKind::Mpc,
                    faults: fault::GYRO_STALE,
                    compute_time_s: 0.0,
                    compute_time_saturated: false,
                    measuring: false,
                    detumbled: false,
                }),
                (tick % 16) as u8,
            ));
            s.on_frame(&frame(
                Message::MpcStatus(MpcStatus {
                    f_norm: 0.5,
                    v_am2: 2.0,
                    switched: false,
                    recovered: false,
                    v_saturated: false,
                }),
                (tick % 16) as u8,
            ));
        }
        assert_eq!((s.commands_missing, s.commands_late), (2, 1));
        assert_eq!(s.ids[&(protocol::id::SYNC as u32)].total, 25);
        // The second from t = 1 s to 2 s (ticks 10..19) is the last whole one.
        assert_eq!(s.ids[&(protocol::id::SYNC as u32)].per_s, 10);
        assert_eq!(s.ids[&(protocol::id::DIPOLE_COMMAND as u32)].per_s, 10);
        assert!(
            (s.load_percent() - 50.0 * 111.0 / 1e4).abs() < 1e-9,
            "{}",
            s.load_percent()
        );
        assert_eq!(s.checker.counts().ok, 25 * 4 + 24);
        // One chart point per simulated second: ticks 0, 10, 20 (t = 0, 1, 2 s).
        let times: Vec<f64> = s.history.iter().map(|p| p.0).collect();
        assert_eq!(times, [0.0, 1.0, 2.0]);
        assert_eq!(s.timing.latency().map(|l| l.0 < 1_000_000), Some(true));
        let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(90, 48)).unwrap();
        t.draw(|f| draw(f, &s, "test")).unwrap();
        let screen: String = t
            .backend()
            .buffer()
            .content()
            .iter()
            .map(|c| c.symbol())
            .collect();
        for want in [
            "MpcCondition1",
            "+1.2500 A m^2",
            "-11.4600",
            "0.5000",
            "gyro stale",
            "0x020 Sync",
            "missing at the next Sync 2  late 1",
            "t = 0.0 min (tick 24)",
            "Sync period",
            "Rates (gyro), deg/s",
            "m_x, A m^2",
        ] {
            assert!(
                screen.contains(want),
                "{want:?} not on the screen:\n{screen}"
            );
        }
    }
}
