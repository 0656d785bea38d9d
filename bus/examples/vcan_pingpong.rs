//! Bare SocketCAN ping-pong: the baseline for the lockstep round trip in `scripts/bench-vcan.sh`.
//!
//! ```text
//! vcan_pingpong echo IFACE              # answers every 0x7E0 frame with a 0x7E1 frame
//! vcan_pingpong ping IFACE COUNT BURST  # BURST frames out, waits for BURST answers, COUNT times
//! ```
//!
//! Run the echo and the ping as two processes, like the plant and the flight software. A burst of
//! 3 mirrors one control step (Sync, Gyro, Mag out; DipoleCommand, FlightStatus, MpcStatus back).
//! `ping` prints `BENCH vcan.ping_rtt_us <median>` and `BENCH vcan.ping_rtt_p99_us <p99>`.
//! Uses the same `SocketCanBus` as the nodes, on a current-thread tokio runtime.

#[cfg(target_os = "linux")]
fn main() {
    use bus::socketcan_bus::SocketCanBus;
    use bus::{CanBus, CanFrame};
    use embedded_can::Frame;
    use std::time::Instant;

    let a: Vec<String> = std::env::args().collect();
    let usage = "usage: vcan_pingpong echo IFACE | vcan_pingpong ping IFACE COUNT BURST";
    if a.len() < 3 {
        eprintln!("{usage}");
        std::process::exit(2);
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let r: Result<(), String> = rt.block_on(async {
        let iface = &a[2];
        match a[1].as_str() {
            "echo" => {
                let mut bus = SocketCanBus::open(iface, &[0x7E0]).map_err(|e| e.to_string())?;
                loop {
                    let f = bus.recv().await.map_err(|e| e.to_string())?;
                    if f.data().first() == Some(&0xFF) {
                        return Ok(());
                    }
                    let reply = CanFrame::standard(0x7E1, f.data()).expect("frame");
                    bus.send(&reply).await.map_err(|e| e.to_string())?;
                }
            }
            "ping" if a.len() >= 5 => {
                let count: usize = a[3].parse().map_err(|_| usage.to_string())?;
                let burst: usize = a[4].parse().map_err(|_| usage.to_string())?;
                let mut bus = SocketCanBus::open(iface, &[0x7E1]).map_err(|e| e.to_string())?;
                let mut rtt = Vec::with_capacity(count);
                for i in 0..count + 10 {
                    let t0 = Instant::now();
                    for j in 0..burst {
                        let d = [(i & 0x7F) as u8, j as u8, 0, 0, 0, 0, 0, 0];
                        bus.send(&CanFrame::standard(0x7E0, &d).expect("frame"))
                            .await
                            .map_err(|e| e.to_string())?;
                    }
                    for _ in 0..burst {
                        bus.recv().await.map_err(|e| e.to_string())?;
                    }
                    if i >= 10 {
                        rtt.push(t0.elapsed().as_secs_f64() * 1e6);
                    }
                }
                let stop = CanFrame::standard(0x7E0, &[0xFF; 8]).expect("frame");
                bus.send(&stop).await.map_err(|e| e.to_string())?;
                rtt.sort_by(f64::total_cmp);
                let p = |q: f64| rtt[((q * rtt.len() as f64) as usize).min(rtt.len() - 1)];
                println!("BENCH vcan.ping_rtt_us {:.2}", p(0.5));
                println!("BENCH vcan.ping_rtt_p99_us {:.2}", p(0.99));
                println!("BENCH vcan.ping_burst {burst}");
                Ok(())
            }
            _ => Err(usage.to_string()),
        }
    });
    if let Err(e) = r {
        eprintln!("vcan_pingpong: {e}");
        std::process::exit(1);
    }
}

#[cfg(not(target_os = "linux"))]
fn main() {
    eprintln!("vcan_pingpong: SocketCAN is Linux only");
}
