//! Bus load of the protocol, and the per-frame cost of the software bus path.
//!
//! `cargo bench -p bus --bench bus` (quick); `BENCH_MODE=full` for more samples;
//! `BENCH_BUS_LOG=out/mpc/bus.log` also measures the real frames of a run (their exact bit
//! stuffing and rates). Without `--bench` (`cargo test --benches`) it only smoke-runs.
//!
//! # Frame length (classic CAN, 11-bit id, DLC n)
//! SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 = 34 + 8n bits are subject
//! to bit stuffing; CRC delimiter 1 + ACK 2 + EOF 7 are not, and the intermission (IFS) adds 3:
//! unstuffed `47 + 8n` bits with IFS (`44 + 8n` without). In the worst case a stuff bit follows
//! the first 5 equal bits and then every 4 bits (the stuff bit starts the next run), so at most
//! `floor((34 + 8n - 1) / 4)` stuff bits:
//!
//! `bits(n) = 47 + 8n + floor((33 + 8n) / 4)`;  n = 8: 111 + 24 = **135 bits**.
//!
//! Load = sum over messages of rate x bits / bit rate. The exact stuffing of an actual frame
//! (CRC-15 computed, stuff bits counted) is also given, from encoded frames and, with
//! `BENCH_BUS_LOG`, from every frame of a recorded run.
//!
//! # Software path
//! Per frame: `protocol::encode` (E2E CRC-8 + counter) + `Checker::check` at the receiver; and
//! a virtual-bus hop (send on one node, recv on the other, current-thread tokio runtime).

use bus::virtual_bus::VirtualBus;
use bus::{CanBus, CanFrame};
use embedded_can::Frame;
use protocol::checker::Checker;
use protocol::{
    encode, ControllerKind, DipoleCommand, FlightHeartbeat, FlightMode, FlightStatus, Gyro,
    Heartbeat, Mag, Message, MpcStatus, NodeState, PlantHeartbeat, Sync,
};
use std::collections::BTreeMap;
use std::hint::black_box;
use std::time::Instant;

/// Worst-case bits on the wire of a standard data frame with `n` data bytes, IFS included.
fn worst_bits(n: u32) -> u32 {
    47 + 8 * n + (33 + 8 * n) / 4
}

/// Exact bits on the wire of this standard data frame (stuffing counted), IFS included.
fn exact_bits(id: u16, data: &[u8]) -> u32 {
    let mut bits: Vec<bool> = Vec::with_capacity(128);
    bits.push(false); // SOF
    for i in (0..11).rev() {
        bits.push(id >> i & 1 == 1);
    }
    bits.extend([false, false, false]); // RTR, IDE, r0
    for i in (0..4).rev() {
        bits.push((data.len() as u8) >> i & 1 == 1);
    }
    for b in data {
        for i in (0..8).rev() {
            bits.push(b >> i & 1 == 1);
        }
    }
    // CRC-15/CAN, polynomial 0x4599, over SOF..data.
    let mut crc: u16 = 0;
    for &b in &bits {
        let top = (crc >> 14) & 1 == 1;
        crc = (crc << 1) & 0x7FFF;
        if top != b {
            crc ^= 0x4599;
        }
    }
    for i in (0..15).rev() {
        bits.push(crc >> i & 1 == 1);
    }
    let mut stuffed = 0;
    let (mut last, mut run) = (bits[0], 0);
    for &b in &bits {
        if b == last {
            run += 1;
        } else {
            last = b;
            run = 1;
        }
        if run == 5 {
            stuffed += 1;
            last = !b;
            run = 1;
        }
    }
    bits.len() as u32 + stuffed + 13
}

/// One control step's frames plus both heartbeats, with plausible values.
fn step_messages(tick: u16) -> Vec<(Message, f64)> {
    let t = tick as f64 * 0.1;
    let hb = Heartbeat {
        state: NodeState::Running,
        faults: 0,
        rejected: 0,
        tick,
        version: protocol::PROTOCOL_VERSION,
    };
    // (message, frames per second at 10 Hz control)
    vec![
        (
            Message::Sync(Sync {
                tick,
                time_s: t,
                gyro_follows: true,
                mag_follows: true,
                last: false,
            }),
            10.0,
        ),
        (
            Message::Gyro(Gyro {
                rate_rad_s: [0.0123, -0.0871, 0.1932],
                saturated: [false; 3],
                fresh: true,
            }),
            10.0,
        ),
        (
            Message::Mag(Mag {
                field_t: [2.13e-5, -1.07e-5, 3.31e-5],
                saturated: [false; 3],
                fresh: true,
            }),
            10.0,
        ),
        (
            Message::DipoleCommand(DipoleCommand {
                tick,
                m_x_am2: -9.87,
                enable: true,
                saturated: false,
            }),
            10.0,
        ),
        (
            Message::FlightStatus(FlightStatus {
                tick,
                mode: FlightMode::MpcCondition1,
                controller: ControllerKind::Mpc,
                faults: 0,
                compute_time_s: 7e-6,
                compute_time_saturated: false,
                measuring: false,
                detumbled: false,
            }),
            10.0,
        ),
        (
            Message::MpcStatus(MpcStatus {
                f_norm: 0.37,
                v_am2: 1.52,
                switched: false,
                recovered: false,
                v_saturated: false,
            }),
            10.0,
        ),
        (Message::PlantHeartbeat(PlantHeartbeat(hb)), 1.0),
        (Message::FlightHeartbeat(FlightHeartbeat(hb)), 1.0),
    ]
}

fn frame(m: &Message, counter: u8) -> CanFrame {
    encode(m, counter).expect("encodable")
}

fn id_of(f: &CanFrame) -> u16 {
    f.standard_id().unwrap_or(0)
}

const RATES: [(u32, &str); 4] = [
    (125_000, "125k"),
    (250_000, "250k"),
    (500_000, "500k"),
    (1_000_000, "1M"),
];

fn load_table(msgs: &[(Message, f64)]) {
    let mut worst = 0.0;
    let mut exact = 0.0;
    let mut fps = 0.0;
    println!("per frame: name, id, DLC, rate at 10 Hz, worst-case bits, exact bits of this frame");
    for (m, hz) in msgs {
        let f = frame(m, 3);
        let (w, e) = (worst_bits(f.dlc() as u32), exact_bits(id_of(&f), f.data()));
        println!(
            "  {:<16} 0x{:03X} {} {:>4.0}/s {w:>4} {e:>4}",
            m.name(),
            id_of(&f),
            f.dlc(),
            hz
        );
        worst += hz * w as f64;
        exact += hz * e as f64;
        fps += hz;
    }
    println!("BENCH load.worst_bits_per_frame {}", worst_bits(8));
    println!("BENCH load.frames_per_s {fps}");
    println!("BENCH load.worst_bit_s {worst:.0}");
    println!("BENCH load.exact_bit_s {exact:.0}");
    // 100 Hz control: the six step frames at 100/s instead of 10/s, heartbeats still 1 Hz.
    let worst100 = worst + 6.0 * 90.0 * worst_bits(8) as f64;
    println!("BENCH load.worst100_bit_s {worst100:.0}");
    println!(
        "\nbus load, {fps} frames/s ({worst:.0} bit/s worst case, {exact:.0} bit/s these frames; \
         100 Hz control: {worst100:.0} bit/s worst case)"
    );
    println!(
        "{:>8} {:>12} {:>12} {:>14}",
        "bit/s", "worst 10 Hz", "exact 10 Hz", "worst 100 Hz"
    );
    for (r, name) in RATES {
        let r = r as f64;
        println!(
            "{name:>8} {:>11.2}% {:>11.2}% {:>13.2}%",
            100.0 * worst / r,
            100.0 * exact / r,
            100.0 * worst100 / r
        );
        println!("BENCH load.{name}.worst_pct {:.3}", 100.0 * worst / r);
        println!("BENCH load.{name}.exact_pct {:.3}", 100.0 * exact / r);
        println!("BENCH load.{name}.worst100_pct {:.3}", 100.0 * worst100 / r);
    }
}

/// Exact stuffing and rates of every frame of a recorded run (candump -l log).
fn log_stats(path: &str) {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) => {
            println!("bus log {path}: {e} (skipped)");
            return;
        }
    };
    let mut by_id: BTreeMap<u16, (u64, u64, u32)> = BTreeMap::new();
    let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
    for rec in bus::candump::Reader::new(std::io::BufReader::new(file)).flatten() {
        let t = rec.time.as_secs_f64();
        t0 = t0.min(t);
        t1 = t1.max(t);
        let f = &rec.frame;
        let b = exact_bits(id_of(f), f.data());
        let e = by_id.entry(id_of(f)).or_default();
        e.0 += 1;
        e.1 += b as u64;
        e.2 = e.2.max(b);
    }
    let span = t1 - t0;
    if by_id.is_empty() || span <= 0.0 {
        println!("bus log {path}: no frames (skipped)");
        return;
    }
    let (mut n, mut bits, mut maxb) = (0u64, 0u64, 0u32);
    println!("\nrecorded run {path}: {span:.1} s");
    for (id, (c, b, m)) in &by_id {
        println!(
            "  0x{id:03X} {:<16} {:>8.2}/s  mean {:>6.1} bits  max {m}",
            protocol::name_of(*id).unwrap_or("?"),
            *c as f64 / span,
            *b as f64 / *c as f64
        );
        n += c;
        bits += b;
        maxb = maxb.max(*m);
    }
    let bit_s = bits as f64 / span;
    println!(
        "  all: {:.2} frames/s, mean {:.1} bits/frame (max {maxb}), {bit_s:.0} bit/s = {:.2}% of 125k, {:.2}% of 1M",
        n as f64 / span,
        bits as f64 / n as f64,
        100.0 * bit_s / 125e3,
        100.0 * bit_s / 1e6
    );
    println!("BENCH log.frames_per_s {:.3}", n as f64 / span);
    println!("BENCH log.mean_bits {:.2}", bits as f64 / n as f64);
    println!("BENCH log.max_bits {maxb}");
    println!("BENCH log.bit_s {bit_s:.0}");
    for (r, name) in RATES {
        println!("BENCH log.{name}.pct {:.3}", 100.0 * bit_s / r as f64);
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn software_path(batches: usize, per_batch: usize) {
    let msgs = step_messages(7);
    // encode + check, per frame.
    let mut ns = Vec::with_capacity(batches);
    let mut checker = Checker::default();
    let mut counter = 0u8;
    for _ in 0..batches {
        let t0 = Instant::now();
        for _ in 0..per_batch {
            for (m, _) in &msgs {
                let f = frame(black_box(m), counter);
                black_box(checker.check(&f));
            }
            counter = (counter + 1) & 0x0F;
        }
        ns.push(t0.elapsed().as_secs_f64() * 1e9 / (per_batch * msgs.len()) as f64);
    }
    let enc = median(ns);
    // Virtual bus hop: node a sends, node b receives.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let f = frame(&msgs[0].0, 0);
    let hop = rt.block_on(async {
        let bus = VirtualBus::new();
        let mut a = bus.connect();
        let mut b = bus.connect();
        let mut ns = Vec::with_capacity(batches);
        for _ in 0..batches {
            let t0 = Instant::now();
            for _ in 0..per_batch {
                a.send(&f).await.expect("send");
                black_box(b.recv().await.expect("recv"));
            }
            ns.push(t0.elapsed().as_secs_f64() * 1e9 / per_batch as f64);
        }
        median(ns)
    });
    println!(
        "\nsoftware path per frame: encode + E2E check {enc:.0} ns; virtual-bus hop (send + recv) {hop:.0} ns"
    );
    println!("BENCH sw.encode_check_ns {enc:.1}");
    println!("BENCH sw.virtual_hop_ns {hop:.1}");
}

fn main() {
    let bench = std::env::args().any(|a| a == "--bench");
    let full = std::env::var("BENCH_MODE").is_ok_and(|m| m == "full");
    let (batches, per_batch) = match (bench, full) {
        (false, _) => (2, 10),
        (true, false) => (50, 2000),
        (true, true) => (300, 2000),
    };
    assert_eq!(worst_bits(8), 135);
    assert_eq!(worst_bits(0), 55); // the textbook 55 + 10n bound at n = 0 (IFS included)
    load_table(&step_messages(1234));
    if let Ok(p) = std::env::var("BENCH_BUS_LOG") {
        log_stats(&p);
    }
    software_path(batches, per_batch);
}
