//! IGRF spherical-harmonic main field: coefficient file parsing, time interpolation and
//! evaluation in geocentric spherical coordinates, plus the centred-dipole approximation.
//!
//! The model is the standard geocentric expansion with Schmidt semi-normalised associated
//! Legendre functions and reference radius 6371.2 km. Coefficients between two tabulated
//! epochs are interpolated linearly in time (the IGRF definition; the last interval holds the
//! predictive secular variation). Epochs are converted to instants the way `ppigrf` does
//! (decimal year -> date), so this crate and the reference script agree to the second.

use crate::error::Error;
use crate::time::unix_from_decimal_year;

// The coefficient table and the spherical-harmonic evaluation are the flight core's
// (`flight_core::estimator::igrf`): one table and one source for the plant's field and the
// flight software's on-board model.
use flight_core::estimator::igrf::{field_spherical, idx, N_COEF};
pub use flight_core::estimator::igrf::{IGRF14_SHC, MAX_DEGREE, REFERENCE_RADIUS_KM};

/// A parsed coefficient file: Gauss coefficients g, h (nT) at tabulated epochs.
#[derive(Debug, Clone)]
pub struct Igrf {
    nmax: usize,
    epochs_unix_s: Vec<f64>,
    /// `g[k][idx(n, m)]` at epoch k.
    g: Vec<[f64; N_COEF]>,
    h: Vec<[f64; N_COEF]>,
}

/// Gauss coefficients interpolated to one instant, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Coefficients {
    nmax: usize,
    g: [f64; N_COEF],
    h: [f64; N_COEF],
}

impl Igrf {
    /// The shipped IGRF-14 model (degree 13, 1900.0-2030.0); parsed once per process.
    pub fn igrf14() -> Igrf {
        static MODEL: std::sync::OnceLock<Igrf> = std::sync::OnceLock::new();
        MODEL
            .get_or_init(|| Igrf::parse_shc(IGRF14_SHC).expect("shipped IGRF-14 file parses"))
            .clone()
    }

    /// Parse a `.shc` file (header line `nmin nmax ntimes order steps [start end]`, a line of
    /// epochs in decimal years, then lines `n m value...` with m < 0 meaning h(n, |m|)).
    pub fn parse_shc(text: &str) -> Result<Igrf, Error> {
        let err = |line: usize, message: String| Error::Coefficients { line, message };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let nums = |ln: usize, l: &str| -> Result<Vec<f64>, Error> {
            l.split_whitespace()
                .map(|t| {
                    t.parse::<f64>()
                        .map_err(|_| err(ln, format!("not a number: {t:?}")))
                })
                .collect()
        };
        let (ln, header) = lines.next().ok_or_else(|| err(0, "empty file".into()))?;
        let header = nums(ln, header)?;
        if header.len() < 3 {
            return Err(err(ln, "header needs nmin nmax ntimes".into()));
        }
        let nmax = header[1] as usize;
        let ntimes = header[2] as usize;
        if nmax == 0 || nmax > MAX_DEGREE {
            return Err(err(ln, format!("nmax {nmax} not in 1..={MAX_DEGREE}")));
        }
        let (ln, epochs) = lines
            .next()
            .ok_or_else(|| err(ln, "missing epoch line".into()))?;
        let epochs = nums(ln, epochs)?;
        if epochs.len() != ntimes || ntimes == 0 || epochs.windows(2).any(|w| w[1] <= w[0]) {
            return Err(err(ln, format!("expected {ntimes} increasing epochs")));
        }
        let mut g = vec![[0.0; N_COEF]; ntimes];
        let mut h = vec![[0.0; N_COEF]; ntimes];
        let mut seen = [[false; 2]; N_COEF];
        for (ln, l) in lines {
            let v = nums(ln, l)?;
            if v.len() != ntimes + 2 {
                return Err(err(
                    ln,
                    format!("expected {} columns, got {}", ntimes + 2, v.len()),
                ));
            }
            let (n, m) = (v[0] as i64, v[1] as i64);
            if n < 1 || n as usize > nmax || m.unsigned_abs() as i64 > n {
                return Err(err(ln, format!("bad degree/order {n} {m}")));
            }
            let k = idx(n as usize, m.unsigned_abs() as usize);
            let (table, which) = if m >= 0 { (&mut g, 0) } else { (&mut h, 1) };
            seen[k][which] = true;
            for (t, val) in v[2..].iter().enumerate() {
                table[t][k] = *val;
            }
        }
        for n in 1..=nmax {
            for m in 0..=n {
                let k = idx(n, m);
                if !seen[k][0] || (m > 0 && !seen[k][1]) {
                    return Err(err(0, format!("missing coefficient n={n} m={m}")));
                }
            }
        }
        Ok(Igrf {
            nmax,
            epochs_unix_s: epochs.iter().map(|&y| unix_from_decimal_year(y)).collect(),
            g,
            h,
        })
    }

    /// Maximum degree in the file.
    pub fn nmax(&self) -> usize {
        self.nmax
    }

    /// First and last tabulated epochs, Unix seconds: the model's validity span.
    pub fn validity_unix_s(&self) -> (f64, f64) {
        (self.epochs_unix_s[0], *self.epochs_unix_s.last().unwrap())
    }

    /// Coefficients linearly interpolated in time to `unix_s` (error outside the validity).
    pub fn coefficients_at(&self, unix_s: f64) -> Result<Coefficients, Error> {
        let (start_s, end_s) = self.validity_unix_s();
        if !(unix_s >= start_s && unix_s <= end_s) {
            return Err(Error::OutOfRange {
                unix_s,
                start_s,
                end_s,
            });
        }
        let ep = &self.epochs_unix_s;
        // Interval k with ep[k] <= t <= ep[k+1]; a single-epoch file is just constant.
        let k = match ep.iter().rposition(|&e| e <= unix_s) {
            Some(k) if k + 1 < ep.len() => k,
            Some(k) => k.saturating_sub(1),
            None => 0,
        };
        let mut c = Coefficients {
            nmax: self.nmax,
            g: self.g[k],
            h: self.h[k],
        };
        if ep.len() > 1 {
            let f = (unix_s - ep[k]) / (ep[k + 1] - ep[k]);
            for i in 0..N_COEF {
                c.g[i] += f * (self.g[k + 1][i] - self.g[k][i]);
                c.h[i] += f * (self.h[k + 1][i] - self.h[k][i]);
            }
        }
        Ok(c)
    }
}

impl Coefficients {
    /// Gauss coefficient g(n, m), nT.
    pub fn g(&self, n: usize, m: usize) -> f64 {
        self.g[idx(n, m)]
    }

    /// Gauss coefficient h(n, m), nT.
    pub fn h(&self, n: usize, m: usize) -> f64 {
        self.h[idx(n, m)]
    }

    /// Full-degree field at geocentric radius `r_km`, colatitude `theta_rad` and east
    /// longitude `phi_rad`: returns (B_r, B_theta, B_phi) in nT (radial out, south, east).
    pub fn field_spherical_nt(&self, r_km: f64, theta_rad: f64, phi_rad: f64) -> [f64; 3] {
        field_spherical(
            &self.g,
            &self.h,
            self.nmax,
            r_km,
            theta_rad.sin_cos(),
            phi_rad.sin_cos(),
        )
    }

    /// Full-degree field at an Earth-fixed (ECEF, geocentric) position in km; nT, ECEF axes.
    pub fn field_ecef_nt(&self, r_ecef_km: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = r_ecef_km;
        let rho = x.hypot(y);
        let r = rho.hypot(z);
        let theta = rho.atan2(z);
        let phi = y.atan2(x);
        let [br, bt, bp] = self.field_spherical_nt(r, theta, phi);
        spherical_to_cartesian(theta, phi, br, bt, bp)
    }

    /// Centred-dipole field (degree 1 only, from g10, g11, h11) at an ECEF position; nT.
    ///
    /// Written in closed vector form, B = (a/r)^3 [3 (d.r^) r^ - d] with d = (g11, h11, g10),
    /// independently of the harmonic evaluator so the two can check each other.
    pub fn dipole_ecef_nt(&self, r_ecef_km: [f64; 3]) -> [f64; 3] {
        let d = [self.g(1, 1), self.h(1, 1), self.g(1, 0)];
        let r = (r_ecef_km[0].powi(2) + r_ecef_km[1].powi(2) + r_ecef_km[2].powi(2)).sqrt();
        let u = [r_ecef_km[0] / r, r_ecef_km[1] / r, r_ecef_km[2] / r];
        let du = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
        let s = (REFERENCE_RADIUS_KM / r).powi(3);
        [0, 1, 2].map(|i| s * (3.0 * du * u[i] - d[i]))
    }
}

/// Convert (B_r, B_theta, B_phi) at colatitude `theta` / longitude `phi` into Cartesian
/// components along the same Earth-fixed axes.
pub fn spherical_to_cartesian(theta: f64, phi: f64, br: f64, bt: f64, bp: f64) -> [f64; 3] {
    flight_core::estimator::igrf::spherical_to_cartesian(
        theta.sin_cos(),
        phi.sin_cos(),
        [br, bt, bp],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_parses_with_expected_shape() {
        let m = Igrf::igrf14();
        assert_eq!(m.nmax(), 13);
        let c = m
            .coefficients_at(crate::time::unix_from_decimal_year(2025.0))
            .unwrap();
        assert_eq!(c.g(1, 0), -29350.0);
        assert_eq!(c.h(1, 1), 4545.5);
        let (a, b) = m.validity_unix_s();
        assert_eq!(a, crate::time::unix_from_utc(1900, 1, 1, 0, 0, 0.0));
        assert_eq!(b, crate::time::unix_from_utc(2030, 1, 1, 0, 0, 0.0));
        assert!(m.coefficients_at(b + 1.0).is_err());
    }

    #[test]
    fn harmonic_degree_one_equals_closed_form_dipole() {
        let m = Igrf::igrf14();
        let mut c = m.coefficients_at(0.0).unwrap();
        c.nmax = 1;
        for r in [
            [7000.0, 0.0, 0.0],
            [1000.0, -3000.0, 6000.0],
            [-4000.0, 2000.0, -5000.0],
        ] {
            let a = c.field_ecef_nt(r);
            let b = c.dipole_ecef_nt(r);
            for i in 0..3 {
                assert!((a[i] - b[i]).abs() < 1e-9, "{a:?} {b:?}");
            }
        }
    }
}
