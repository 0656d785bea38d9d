//! Scratch: frozen-problem continuation trace.
use flight_core::mpc::{Mpc, MpcSettings};
fn go<const K: usize>(w: [f64; 3]) {
    let b = [2.0e-5, -1.5e-5, 3.0e-5];
    let mut s = MpcSettings::default();
    s.recovery_newton_iters = 0;
    let mut c = Mpc::<10, K>::new(s);
    c.recover(&w, &b, 100.0);
    let mut fs = vec![];
    for _ in 0..300 {
        let (f, _) = c.continuation_step(&w, &b, 100.0, 0.1, true);
        fs.push(f);
    }
    println!("K={K} w={w:?} F: {}", fs.iter().step_by(20).map(|f| format!("{f:.1e}")).collect::<Vec<_>>().join(" "));
    println!("{:?}", c.u());
}
fn main() {
    for w in [[0.05, -0.08, 0.1]] {
        go::<10>(w);
        go::<15>(w);
        go::<30>(w);
    }
}
