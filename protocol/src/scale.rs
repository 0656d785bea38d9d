//! Scaled-integer encodings of the physical signals, and their quantisers.
//!
//! Every analogue value crosses the bus as a little-endian signed integer times a fixed LSB.
//! The LSBs are chosen so that range and resolution never limit the control (see PROTOCOL.md):
//!
//! | signal | type | LSB | range | requirement |
//! |---|---|---|---|---|
//! | body rate | i16 | 0.002 deg/s | +-65.534 deg/s | +-50 deg/s, step <= 0.002 deg/s |
//! | magnetic field | i16 | 2 nT | +-65 534 nT | +-65 000 nT, step <= 5 nT |
//! | dipole | i32 | 1e-6 A m^2 | +-2147 A m^2 | +-m_max, step <= 1e-3 m_max |
//! | dummy input v | i16 | 1e-3 A m^2 | +-32.767 A m^2 | +-m_max (m_max = 10) |
//!
//! The extreme codes (`i16::MIN`, `i16::MAX`, ...) are the clamp targets: an out-of-range
//! value is sent as the nearest representable code *and* the frame's saturation flag is set,
//! so a receiver never mistakes a clipped value for a real one.

/// One LSB of a body-rate signal, in deg/s.
pub const RATE_LSB_DEG_S: f64 = 0.002;
/// One LSB of a body-rate signal, in rad/s.
pub const RATE_LSB_RAD_S: f64 = RATE_LSB_DEG_S * core::f64::consts::PI / 180.0;
/// One LSB of a magnetic-field signal, in nT.
pub const FIELD_LSB_NT: f64 = 2.0;
/// One LSB of a magnetic-field signal, in tesla.
pub const FIELD_LSB_T: f64 = FIELD_LSB_NT * 1e-9;
/// One LSB of the commanded dipole, in A m^2.
pub const DIPOLE_LSB_AM2: f64 = 1e-6;
/// One LSB of the MPC dummy input v, in A m^2.
pub const DUMMY_LSB_AM2: f64 = 1e-3;
/// One LSB of simulated time in the sync frame, in seconds (100 us).
pub const TIME_LSB_S: f64 = 1e-4;

/// Largest representable body rate, rad/s (`i16::MAX` codes).
pub const RATE_MAX_RAD_S: f64 = i16::MAX as f64 * RATE_LSB_RAD_S;
/// Largest representable field component, tesla (`i16::MAX` codes).
pub const FIELD_MAX_T: f64 = i16::MAX as f64 * FIELD_LSB_T;

/// Why a value could not be quantised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotFinite;

/// Quantise `x` to a signed 16-bit code of step `lsb`, rounding to nearest.
///
/// Returns the code and whether it was clamped to the range. NaN and infinities are errors:
/// they must never reach the bus disguised as a number.
pub fn quantize_i16(x: f64, lsb: f64) -> Result<(i16, bool), NotFinite> {
    let (code, sat) = quantize(x, lsb, i16::MIN as f64, i16::MAX as f64)?;
    Ok((code as i16, sat))
}

/// Quantise `x` to a signed 32-bit code of step `lsb`, rounding to nearest (see [`quantize_i16`]).
pub fn quantize_i32(x: f64, lsb: f64) -> Result<(i32, bool), NotFinite> {
    let (code, sat) = quantize(x, lsb, i32::MIN as f64, i32::MAX as f64)?;
    Ok((code as i32, sat))
}

/// Quantise `x` to an unsigned code in `0..=max`, rounding to nearest.
pub fn quantize_unsigned(x: f64, lsb: f64, max: f64) -> Result<(u64, bool), NotFinite> {
    let (code, sat) = quantize(x, lsb, 0.0, max)?;
    Ok((code as u64, sat))
}

fn quantize(x: f64, lsb: f64, lo: f64, hi: f64) -> Result<(f64, bool), NotFinite> {
    if !x.is_finite() {
        return Err(NotFinite);
    }
    let code = libm::round(x / lsb);
    if code > hi {
        Ok((hi, true))
    } else if code < lo {
        Ok((lo, true))
    } else {
        Ok((code, false))
    }
}

/// The value a receiver decodes for `x` after it crossed the bus: what a sensor model should
/// report so that the plant's truth and the bus agree to the bit. Non-finite input gives 0.
pub fn roundtrip_i16(x: f64, lsb: f64) -> f64 {
    match quantize_i16(x, lsb) {
        Ok((code, _)) => code as f64 * lsb,
        Err(NotFinite) => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_to_nearest_and_flags_saturation() {
        assert_eq!(quantize_i16(0.0029, 0.002), Ok((1, false)));
        assert_eq!(quantize_i16(0.0031, 0.002), Ok((2, false)));
        assert_eq!(quantize_i16(-0.0031, 0.002), Ok((-2, false)));
        assert_eq!(quantize_i16(1e9, 0.002), Ok((i16::MAX, true)));
        assert_eq!(quantize_i16(-1e9, 0.002), Ok((i16::MIN, true)));
        assert_eq!(quantize_i16(f64::NAN, 0.002), Err(NotFinite));
        assert_eq!(quantize_i16(f64::INFINITY, 0.002), Err(NotFinite));
        assert_eq!(quantize_unsigned(-3.0, 1.0, 10.0), Ok((0, true)));
    }

    // The requirements on range and resolution, checked at compile time.
    const _: () = {
        assert!(RATE_MAX_RAD_S * 180.0 / core::f64::consts::PI >= 50.0);
        assert!(RATE_LSB_DEG_S <= 0.002);
        assert!(FIELD_MAX_T * 1e9 >= 65_000.0);
        assert!(FIELD_LSB_NT <= 5.0);
        assert!(i32::MAX as f64 * DIPOLE_LSB_AM2 >= 10.0);
        assert!(DIPOLE_LSB_AM2 <= 1e-3 * 10.0);
    };
}
