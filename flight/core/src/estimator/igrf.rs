//! IGRF spherical-harmonic main field, `no_std`: the shipped IGRF-14 coefficient table, a
//! parser that interpolates it to one instant without allocating, and the evaluation of the
//! expansion, written once over [`Real`] and shared with the plant (`plant/src/igrf.rs` calls
//! [`field_spherical`] in f64 with its own sines and cosines, so its outputs are the bits they
//! were; the flight evaluates it in its own precision at the degree its settings choose).

use super::time::unix_from_decimal_year;
use crate::Real;

/// IGRF-14 coefficients as shipped by `ppigrf` 2.1.0 (MIT licence; data by IAGA V-MOD,
/// <https://doi.org/10.5281/zenodo.14012302>). See `flight/core/data/README.md`.
pub const IGRF14_SHC: &str = include_str!("../../data/IGRF14.shc");
/// IGRF reference radius, km.
pub const REFERENCE_RADIUS_KM: f64 = 6371.2;
/// Highest degree supported (IGRF is degree 13); fixes the array sizes.
pub const MAX_DEGREE: usize = 13;
/// Coefficients per table: (n, m) for 0 <= m <= n <= [`MAX_DEGREE`].
pub const N_COEF: usize = (MAX_DEGREE + 1) * (MAX_DEGREE + 2) / 2;
/// Most epochs a table may hold (IGRF-14 has 27).
const MAX_EPOCHS: usize = 64;

/// Index of (n, m) in a coefficient array.
#[inline]
pub fn idx(n: usize, m: usize) -> usize {
    n * (n + 1) / 2 + m
}

/// Gauss coefficients (nT) at one instant, truncated to degree `nmax`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldCoefficients<R> {
    /// Degree evaluated.
    pub nmax: usize,
    /// g(n, m) at [`idx`]`(n, m)`.
    pub g: [R; N_COEF],
    /// h(n, m) at [`idx`]`(n, m)`.
    pub h: [R; N_COEF],
}

/// Why a coefficient table could not be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShcError {
    /// The header or epoch line is missing or malformed.
    Header,
    /// A coefficient line is malformed (1-based line number).
    Line(usize),
    /// The instant lies outside the table's epochs.
    OutOfRange,
    /// The degree asked for is 0 or above the table's.
    Degree,
}

/// Numbers of one line into `out`; how many there were (more than `out` holds: `None`).
fn numbers(line: &str, out: &mut [f64]) -> Option<usize> {
    let mut n = 0;
    for t in line.split_ascii_whitespace() {
        *out.get_mut(n)? = t.parse::<f64>().ok()?;
        n += 1;
    }
    Some(n)
}

impl FieldCoefficients<f64> {
    /// The table `text` (`.shc`: header `nmin nmax ntimes ...`, a line of epochs in decimal
    /// years, lines `n m values...`, m < 0 meaning h(n, |m|)) linearly interpolated to
    /// `unix_s` and truncated to degree `nmax`. One pass over the text, no allocation.
    pub fn from_shc(text: &str, unix_s: f64, nmax: usize) -> Result<Self, ShcError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let mut buf = [0.0; MAX_EPOCHS + 2];
        let (_, header) = lines.next().ok_or(ShcError::Header)?;
        if numbers(header, &mut buf).is_none_or(|n| n < 3) {
            return Err(ShcError::Header);
        }
        let (table_nmax, ntimes) = (buf[1] as usize, buf[2] as usize);
        if nmax == 0 || nmax > table_nmax.min(MAX_DEGREE) {
            return Err(ShcError::Degree);
        }
        let (_, epochs) = lines.next().ok_or(ShcError::Header)?;
        if ntimes == 0 || ntimes > MAX_EPOCHS || numbers(epochs, &mut buf) != Some(ntimes) {
            return Err(ShcError::Header);
        }
        let mut ep = [0.0; MAX_EPOCHS];
        for k in 0..ntimes {
            ep[k] = unix_from_decimal_year(buf[k]);
        }
        if !(unix_s >= ep[0] && unix_s <= ep[ntimes - 1]) {
            return Err(ShcError::OutOfRange);
        }
        // Interval k with ep[k] <= t <= ep[k+1] (as the plant's parser picks it).
        let k = (0..ntimes).rev().find(|&k| ep[k] <= unix_s).unwrap_or(0);
        let k = if k + 1 < ntimes {
            k
        } else {
            k.saturating_sub(1)
        };
        let f = if ntimes > 1 {
            (unix_s - ep[k]) / (ep[k + 1] - ep[k])
        } else {
            0.0
        };
        let mut c = FieldCoefficients {
            nmax,
            g: [0.0; N_COEF],
            h: [0.0; N_COEF],
        };
        for (ln, l) in lines {
            if numbers(l, &mut buf) != Some(ntimes + 2) {
                return Err(ShcError::Line(ln));
            }
            let (n, m) = (buf[0] as i64, buf[1] as i64);
            if n < 1 || m.unsigned_abs() > n as u64 {
                return Err(ShcError::Line(ln));
            }
            if n as usize > nmax {
                continue;
            }
            let v0 = buf[2 + k];
            let v = if ntimes > 1 {
                v0 + f * (buf[3 + k] - v0)
            } else {
                v0
            };
            let i = idx(n as usize, m.unsigned_abs() as usize);
            if m >= 0 {
                c.g[i] = v;
            } else {
                c.h[i] = v;
            }
        }
        Ok(c)
    }

    /// The same coefficients in the scalar `R`.
    pub fn to_real<R: Real>(&self) -> FieldCoefficients<R> {
        FieldCoefficients {
            nmax: self.nmax,
            g: self.g.map(R::from_f64),
            h: self.h.map(R::from_f64),
        }
    }
}

/// The field of the expansion to degree `nmax` at geocentric radius `r_km`, for a colatitude
/// given by its sine and cosine `(st, ct)` and an east longitude by `(sp, cp)`: (B_r, B_theta,
/// B_phi) in nT (radial out, south, east). Schmidt semi-normalised Legendre functions by the
/// standard recursions, on the stack. The caller computes the sines and cosines (the plant
/// with std's, the flight from its position's ratios), which keeps this one source bit for
/// bit what the plant computed before it moved here.
// Long: the Legendre recursion and the sum over (n, m) share their arrays; split, they
// would pass four arrays between two halves of one formula.
pub fn field_spherical<R: Real>(
    g: &[R; N_COEF],
    h: &[R; N_COEF],
    nmax: usize,
    r_km: R,
    (st, ct): (R, R),
    (s1, c1): (R, R),
) -> [R; 3] {
    let nmax = nmax.min(MAX_DEGREE);
    let mut p = [R::ZERO; N_COEF];
    let mut dp = [R::ZERO; N_COEF];
    p[0] = R::ONE;
    for n in 1..=nmax {
        // Sectoral m = n.
        let k = idx(n, n);
        let kp = idx(n - 1, n - 1);
        let f = if n == 1 {
            R::ONE
        } else {
            (R::from_usize(2 * n - 1) / R::from_usize(2 * n)).sqrt()
        };
        p[k] = f * st * p[kp];
        dp[k] = f * (ct * p[kp] + st * dp[kp]);
        for m in 0..n {
            let k = idx(n, m);
            let k1 = idx(n - 1, m);
            let a = R::from_usize(2 * n - 1);
            let d = R::from_usize(n * n - m * m).sqrt();
            let (p2, dp2, b) = if n >= m + 2 {
                let k2 = idx(n - 2, m);
                (
                    p[k2],
                    dp[k2],
                    R::from_usize((n - 1) * (n - 1) - m * m).sqrt(),
                )
            } else {
                (R::ZERO, R::ZERO, R::ZERO)
            };
            p[k] = (a * ct * p[k1] - b * p2) / d;
            dp[k] = (a * (ct * dp[k1] - st * p[k1]) - b * dp2) / d;
        }
    }
    let mut cos_m = [R::ZERO; MAX_DEGREE + 1];
    let mut sin_m = [R::ZERO; MAX_DEGREE + 1];
    cos_m[0] = R::ONE;
    for m in 1..=nmax {
        // Angle-addition recursion: cheaper than nmax sin/cos calls, error ~1e-15 in f64.
        cos_m[m] = cos_m[m - 1] * c1 - sin_m[m - 1] * s1;
        sin_m[m] = sin_m[m - 1] * c1 + cos_m[m - 1] * s1;
    }
    let ratio = R::from_f64(REFERENCE_RADIUS_KM) / r_km;
    let mut rn = ratio * ratio; // (a/r)^(n+2) starting at n = 0
    let (mut br, mut bt, mut bp) = (R::ZERO, R::ZERO, R::ZERO);
    for n in 1..=nmax {
        rn *= ratio;
        let (mut sr, mut st_, mut sp) = (R::ZERO, R::ZERO, R::ZERO);
        for m in 0..=n {
            let k = idx(n, m);
            let gc = g[k] * cos_m[m] + h[k] * sin_m[m];
            let gs = -g[k] * sin_m[m] + h[k] * cos_m[m];
            sr += gc * p[k];
            st_ += gc * dp[k];
            sp += R::from_usize(m) * gs * p[k];
        }
        br += R::from_usize(n + 1) * rn * sr;
        bt -= rn * st_;
        bp -= rn * sp;
    }
    // The pole is a coordinate singularity only: clamp the east component's 1/sin.
    let min_sin = R::lit(1e-12, 1e-12);
    let st_safe = if st.abs() < min_sin {
        min_sin.copysign(st)
    } else {
        st
    };
    [br, bt, bp / st_safe]
}

/// (B_r, B_theta, B_phi) at the colatitude of `(st, ct)` and longitude of `(sp, cp)` as
/// Cartesian components along the same Earth-fixed axes.
pub fn spherical_to_cartesian<R: Real>(
    (st, ct): (R, R),
    (sp, cp): (R, R),
    [br, bt, bp]: [R; 3],
) -> [R; 3] {
    [
        br * st * cp + bt * ct * cp - bp * sp,
        br * st * sp + bt * ct * sp + bp * cp,
        br * ct - bt * st,
    ]
}

/// The field (nT, ECEF axes) at an ECEF position (km), from the position's own ratios: no
/// trigonometric call. `None` at the centre of the Earth or for a non-finite position.
pub fn field_ecef<R: Real>(c: &FieldCoefficients<R>, r: [R; 3]) -> Option<[R; 3]> {
    let rho = (r[0] * r[0] + r[1] * r[1]).sqrt();
    let rr = (rho * rho + r[2] * r[2]).sqrt();
    if !(rr.is_finite() && rr > R::ONE) {
        return None;
    }
    let theta = (rho / rr, r[2] / rr);
    // On the axis the longitude is arbitrary: take 0.
    let phi = if rho > R::ZERO {
        (r[1] / rho, r[0] / rho)
    } else {
        (R::ZERO, R::ONE)
    };
    let b = field_spherical(&c.g, &c.h, c.nmax, rr, theta, phi);
    Some(spherical_to_cartesian(theta, phi, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unix_2025() -> f64 {
        unix_from_decimal_year(2025.0)
    }

    #[test]
    fn shipped_table_parses_at_2025() {
        let c = FieldCoefficients::from_shc(IGRF14_SHC, unix_2025(), 13).unwrap();
        assert_eq!(c.g[idx(1, 0)], -29350.0);
        assert_eq!(c.h[idx(1, 1)], 4545.5);
        // Truncation drops the higher degrees.
        let c8 = FieldCoefficients::from_shc(IGRF14_SHC, unix_2025(), 8).unwrap();
        assert_eq!(c8.g[idx(9, 0)], 0.0);
        assert_eq!(c8.g[idx(8, 0)], c.g[idx(8, 0)]);
        assert_eq!(
            FieldCoefficients::from_shc(IGRF14_SHC, 0.0, 0),
            Err(ShcError::Degree)
        );
        assert_eq!(
            FieldCoefficients::from_shc(IGRF14_SHC, 1e12, 8),
            Err(ShcError::OutOfRange)
        );
        assert_eq!(
            FieldCoefficients::from_shc("1 2", 0.0, 1),
            Err(ShcError::Header)
        );
    }

    #[test]
    fn degree_one_is_the_closed_form_dipole_and_f32_is_close_to_f64() {
        let mut c = FieldCoefficients::from_shc(IGRF14_SHC, unix_2025(), 13).unwrap();
        c.nmax = 1;
        let d = [c.g[idx(1, 1)], c.h[idx(1, 1)], c.g[idx(1, 0)]];
        for r in [[7000.0, 0.0, 0.0], [1000.0, -3000.0, 6000.0]] {
            let b = field_ecef(&c, r).unwrap();
            let n = libm::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            let u = r.map(|x| x / n);
            let du = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
            let s = libm::pow(REFERENCE_RADIUS_KM / n, 3.0);
            for i in 0..3 {
                let want = s * (3.0 * du * u[i] - d[i]);
                assert!((b[i] - want).abs() < 1e-9, "{b:?}");
            }
        }
        let c = FieldCoefficients::from_shc(IGRF14_SHC, unix_2025(), 8).unwrap();
        let r = [4000.0, -2000.0, 5000.0];
        let b64 = field_ecef(&c, r).unwrap();
        let b32 = field_ecef(&c.to_real::<f32>(), r.map(|x| x as f32)).unwrap();
        for i in 0..3 {
            assert!((b64[i] - b32[i] as f64).abs() < 0.5, "{b64:?} {b32:?}");
        }
        assert!(field_ecef(&c, [0.0; 3]).is_none());
        assert!(field_ecef(&c, [f64::NAN, 0.0, 7000.0]).is_none());
    }
}
