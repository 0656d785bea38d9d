//! Prints pseudo-random frames encoded by this crate, one JSON object a line, with the
//! physical value of every DBC signal as the Rust side means it. `protocol/tests/test_dbc.py`
//! decodes the frames with cantools and the DBC and compares: the two definitions must agree.
//!
//! `cargo run -p protocol --example dbc_vectors -- [count] [seed]`
use protocol::*;
use rand::{Rng as _, RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;

/// The bench's one seeded generator (ChaCha20, as the plant's noise and the bus faults), with
/// the three draws the vectors need.
struct Rng(ChaCha20Rng);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.gen_range(lo..hi)
    }
    fn bit(&mut self) -> bool {
        self.0.gen()
    }
}

fn b(x: bool) -> u8 {
    x as u8
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let mut r = Rng(ChaCha20Rng::seed_from_u64(
        args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1),
    ));
    for i in 0..count {
        let counter = (r.next() % 16) as u8;
        let (msg, signals) = match i % 8 {
            0 => {
                let rate = [0, 1, 2].map(|_| r.uniform(-1.2, 1.2));
                let g = Gyro {
                    rate_rad_s: rate,
                    saturated: [false; 3],
                    fresh: r.bit(),
                };
                let d = decode_raw(id::GYRO, &encode_bytes(&Message::Gyro(g), 0).unwrap()).unwrap();
                let Message::Gyro(q) = d.message else {
                    unreachable!()
                };
                let s = format!(
                    r#""RateX":{},"RateY":{},"RateZ":{},"SatX":{},"SatY":{},"SatZ":{},"Fresh":{}"#,
                    q.rate_rad_s[0].to_degrees(),
                    q.rate_rad_s[1].to_degrees(),
                    q.rate_rad_s[2].to_degrees(),
                    b(q.saturated[0]),
                    b(q.saturated[1]),
                    b(q.saturated[2]),
                    b(q.fresh)
                );
                (Message::Gyro(g), s)
            }
            1 => {
                let f = [0, 1, 2].map(|_| r.uniform(-7e-5, 7e-5));
                let m = Mag {
                    field_t: f,
                    saturated: [false; 3],
                    fresh: r.bit(),
                };
                let d = decode_raw(id::MAG, &encode_bytes(&Message::Mag(m), 0).unwrap()).unwrap();
                let Message::Mag(q) = d.message else {
                    unreachable!()
                };
                let s = format!(
                    r#""FieldX":{},"FieldY":{},"FieldZ":{},"SatX":{},"SatY":{},"SatZ":{},"Fresh":{}"#,
                    q.field_t[0] * 1e9,
                    q.field_t[1] * 1e9,
                    q.field_t[2] * 1e9,
                    b(q.saturated[0]),
                    b(q.saturated[1]),
                    b(q.saturated[2]),
                    b(q.fresh)
                );
                (Message::Mag(m), s)
            }
            2 => {
                let en = r.bit();
                let c = DipoleCommand {
                    tick: r.next() as u16,
                    m_x_am2: r.uniform(-12.0, 12.0),
                    enable: en,
                    saturated: r.bit(),
                };
                let mx = if en {
                    (c.m_x_am2 / scale::DIPOLE_LSB_AM2).round() * scale::DIPOLE_LSB_AM2
                } else {
                    0.0
                };
                let s = format!(
                    r#""Tick":{},"MxCmd":{},"Enable":{},"Saturated":{}"#,
                    c.tick,
                    mx,
                    b(en),
                    b(c.saturated)
                );
                (Message::DipoleCommand(c), s)
            }
            3 => {
                let sy = Sync {
                    tick: r.next() as u16,
                    time_s: r.uniform(0.0, 400_000.0),
                    gyro_follows: r.bit(),
                    mag_follows: r.bit(),
                    last: r.bit(),
                };
                let t = (sy.time_s / scale::TIME_LSB_S).round() * scale::TIME_LSB_S;
                let s = format!(
                    r#""Tick":{},"Time":{},"GyroFollows":{},"MagFollows":{},"Last":{}"#,
                    sy.tick,
                    t,
                    b(sy.gyro_follows),
                    b(sy.mag_follows),
                    b(sy.last)
                );
                (Message::Sync(sy), s)
            }
            4 => {
                // The measuring and detumbled flags come from the tick, not new draws: the
                // vectors of the other frames stay as they were.
                let tick = r.next() as u16;
                let fs = FlightStatus {
                    tick,
                    mode: [
                        FlightMode::Init,
                        FlightMode::Safe,
                        FlightMode::Detumble,
                        FlightMode::MpcCondition1,
                        FlightMode::MpcCondition2,
                    ][(r.next() % 5) as usize],
                    controller: [
                        ControllerKind::None,
                        ControllerKind::Bdot,
                        ControllerKind::Mpc,
                        ControllerKind::Other,
                    ][(r.next() % 4) as usize],
                    faults: r.next() as u8,
                    compute_time_s: r.uniform(0.0, 0.07),
                    compute_time_saturated: false,
                    measuring: tick & 1 == 1,
                    detumbled: tick & 2 == 2,
                };
                let us = (fs.compute_time_s * 1e6).round().min(65535.0);
                let s = format!(
                    r#""Tick":{},"Mode":{},"Controller":{},"Faults":{},"ComputeTime":{},"ComputeSaturated":{},"Measuring":{},"Detumbled":{}"#,
                    fs.tick,
                    fs.mode as u8,
                    fs.controller as u8,
                    fs.faults,
                    us,
                    b(fs.compute_time_s * 1e6 > 65535.5),
                    b(fs.measuring),
                    b(fs.detumbled)
                );
                (Message::FlightStatus(fs), s)
            }
            5 => {
                let ms = MpcStatus {
                    f_norm: r.uniform(0.0, 100.0) as f32,
                    v_am2: r.uniform(-10.0, 10.0),
                    switched: r.bit(),
                    recovered: r.bit(),
                    v_saturated: false,
                };
                let v = (ms.v_am2 / scale::DUMMY_LSB_AM2).round() * scale::DUMMY_LSB_AM2;
                let s = format!(
                    r#""FNorm":{},"V":{},"Switched":{},"Recovered":{},"VSaturated":0"#,
                    ms.f_norm as f64,
                    v,
                    b(ms.switched),
                    b(ms.recovered)
                );
                (Message::MpcStatus(ms), s)
            }
            k => {
                let hb = Heartbeat {
                    state: [
                        NodeState::Init,
                        NodeState::Running,
                        NodeState::Waiting,
                        NodeState::Finished,
                        NodeState::Fault,
                        NodeState::Safe,
                    ][(r.next() % 6) as usize],
                    faults: r.next() as u8,
                    // Counts above the 12-bit field too: they are sent saturated.
                    rejected: (r.next() % 6000) as u16,
                    tick: r.next() as u16,
                    version: (r.next() % 16) as u8,
                };
                let s = format!(
                    r#""State":{},"Faults":{},"Rejected":{},"ProtocolVersion":{},"Tick":{}"#,
                    hb.state as u8,
                    hb.faults,
                    hb.rejected.min(HEARTBEAT_REJECTED_MAX),
                    hb.version,
                    hb.tick
                );
                let m = if k == 6 {
                    Message::PlantHeartbeat(PlantHeartbeat(hb))
                } else {
                    Message::FlightHeartbeat(FlightHeartbeat(hb))
                };
                (m, s)
            }
        };
        let bytes = encode_bytes(&msg, counter).unwrap();
        let hex: String = bytes.iter().map(|x| format!("{x:02X}")).collect();
        println!(
            r#"{{"id":{},"name":"{}","data":"{}","signals":{{"Crc":{},"Counter":{},{}}}}}"#,
            msg.id(),
            msg.name(),
            hex,
            bytes[0],
            counter,
            signals
        );
    }
}
