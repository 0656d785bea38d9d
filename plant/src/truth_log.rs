//! Truth rows and their CSV writer.
//!
//! Floats are written with Rust's `{}` Display of f64, which is the shortest text that parses
//! back to the same bits, so two logs can be compared bit for bit.

use std::io::{self, Write};

/// Column names, in order.
pub const HEADER: [&str; 24] = [
    "t_s",
    "wx_rad_s",
    "wy_rad_s",
    "wz_rad_s",
    "wx_deg_s",
    "wy_deg_s",
    "wz_deg_s",
    "qw",
    "qx",
    "qy",
    "qz",
    "r_eci_x_km",
    "r_eci_y_km",
    "r_eci_z_km",
    "b_eci_x_nt",
    "b_eci_y_nt",
    "b_eci_z_nt",
    "b_body_x_nt",
    "b_body_y_nt",
    "b_body_z_nt",
    "mx_am2",
    "gyro_bias_x_deg_s",
    "gyro_bias_y_deg_s",
    "gyro_bias_z_deg_s",
];

/// The true state at one instant (one CSV row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    /// Sim time since the epoch, s.
    pub t_s: f64,
    /// Body rate, rad/s.
    pub w_rad_s: [f64; 3],
    /// Body rate, deg/s.
    pub w_deg_s: [f64; 3],
    /// Attitude quaternion [w, x, y, z], body -> ECI.
    pub q_wxyz: [f64; 4],
    /// ECI position, km (exact Kepler solution at `t_s`).
    pub r_eci_km: [f64; 3],
    /// Field in ECI, nT, exactly as the dynamics use it (interpolated between the
    /// `field.eval_interval_s` evaluations).
    pub b_eci_nt: [f64; 3],
    /// Field in body axes, nT (no sensor errors).
    pub b_body_nt: [f64; 3],
    /// Dipole actually applied, A m^2.
    pub mx_am2: f64,
    /// The gyro's true bias (constant part + random walk; 0 in ideal mode), deg/s: what
    /// the flight's estimator should find.
    pub gyro_bias_deg_s: [f64; 3],
}

impl TruthRow {
    /// All values in [`HEADER`] order.
    pub fn values(&self) -> [f64; 24] {
        let mut v = [0.0; 24];
        v[0] = self.t_s;
        v[1..4].copy_from_slice(&self.w_rad_s);
        v[4..7].copy_from_slice(&self.w_deg_s);
        v[7..11].copy_from_slice(&self.q_wxyz);
        v[11..14].copy_from_slice(&self.r_eci_km);
        v[14..17].copy_from_slice(&self.b_eci_nt);
        v[17..20].copy_from_slice(&self.b_body_nt);
        v[20] = self.mx_am2;
        v[21..24].copy_from_slice(&self.gyro_bias_deg_s);
        v
    }
}

/// CSV writer of truth rows at a fixed interval.
#[derive(Debug)]
pub struct TruthLog<W: Write> {
    out: W,
    interval_s: f64,
    next_k: u64,
}

impl<W: Write> TruthLog<W> {
    /// Start a log on `out` (writes the header) keeping one row every `interval_s`.
    pub fn new(mut out: W, interval_s: f64) -> io::Result<Self> {
        writeln!(out, "{}", HEADER.join(","))?;
        Ok(TruthLog {
            out,
            interval_s,
            next_k: 0,
        })
    }

    /// Write `row` unconditionally.
    pub fn write_row(&mut self, row: &TruthRow) -> io::Result<()> {
        let v = row.values();
        let mut line = String::with_capacity(512);
        for (i, x) in v.iter().enumerate() {
            if i > 0 {
                line.push(',');
            }
            line.push_str(&x.to_string());
        }
        line.push('\n');
        self.out.write_all(line.as_bytes())
    }

    /// Write `row` if its time has reached the next multiple of the interval; returns
    /// whether it was written. Call it after every step with the current truth.
    pub fn log_if_due(&mut self, row: &TruthRow) -> io::Result<bool> {
        let tol = 1e-9 * self.interval_s;
        if row.t_s + tol < self.next_k as f64 * self.interval_s {
            return Ok(false);
        }
        self.write_row(row)?;
        self.next_k = ((row.t_s + tol) / self.interval_s).floor() as u64 + 1;
        Ok(true)
    }

    /// Flush the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// Give back the writer.
    pub fn into_inner(self) -> W {
        self.out
    }
}
