//! Sensor output stage shared by all sensors: range clipping, then exactly the protocol's
//! i16 quantisation, so a sample equals what the bus receiver decodes.

use protocol::scale::{quantize_i16, roundtrip_i16};

/// Clip each component to +-`range`, then quantise to `lsb` as the protocol encodes it.
/// Returns the decoded values and per-axis saturation (sensor range or bus code range).
pub fn quantise3(x: [f64; 3], range: f64, lsb: f64) -> ([f64; 3], [bool; 3]) {
    let mut out = [0.0; 3];
    let mut sat = [false; 3];
    for i in 0..3 {
        let v = x[i];
        let over = v.is_nan() || v.abs() > range;
        let v = if v.is_nan() {
            0.0
        } else {
            v.clamp(-range, range)
        };
        let bus_sat = match quantize_i16(v, lsb) {
            Ok((_, s)) => s,
            Err(_) => true,
        };
        out[i] = roundtrip_i16(v, lsb);
        sat[i] = over || bus_sat;
    }
    (out, sat)
}
