//! UTC calendar dates as Unix seconds, and Julian dates.
//!
//! Leap seconds are ignored: a day is always 86 400 s. The simulation clock is uniform and
//! only feeds Earth rotation (where UT1 = UTC is assumed anyway, see [`crate::earth_rotation`])
//! and the field model's slow secular variation, so the <= 37 s leap-second offset is harmless.

// The calendar is the flight core's (no_std, the on-board estimator's): one implementation,
// so that plant and flight count the same seconds.
pub use flight_core::estimator::time::{
    days_from_civil, is_leap_year, unix_from_decimal_year, unix_from_utc, J2000_UNIX_S,
    SECONDS_PER_DAY,
};

/// Julian date (UTC scale) of a Unix time.
pub fn julian_date(unix_s: f64) -> f64 {
    unix_s / SECONDS_PER_DAY + 2_440_587.5
}

/// Parse an ISO 8601 UTC instant `YYYY-MM-DDTHH:MM:SS[.fff]Z` into Unix seconds.
///
/// Only this one strict form is accepted (a trailing `Z` is required) so that a scenario never
/// silently means local time.
pub fn parse_utc(text: &str) -> Result<f64, String> {
    flight_core::estimator::time::parse_utc(text).ok_or_else(|| {
        format!("expected YYYY-MM-DDTHH:MM:SS[.fff]Z, a UTC instant that exists, got {text:?}")
    })
}

/// Unix seconds as `YYYY-MM-DDTHH:MM:SS.ffffffZ` (the form [`parse_utc`] reads).
pub fn format_utc(unix_s: f64) -> String {
    let us = (unix_s * 1e6).round() as i64;
    match sgp4::chrono::DateTime::from_timestamp_micros(us) {
        Some(t) => t.format("%Y-%m-%dT%H:%M:%S%.6fZ").to_string(),
        None => format!("{unix_s} s Unix time"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_instants() {
        assert_eq!(parse_utc("1970-01-01T00:00:00Z").unwrap(), 0.0);
        assert_eq!(parse_utc("2000-01-01T12:00:00Z").unwrap(), J2000_UNIX_S);
        assert_eq!(parse_utc("2025-01-01T00:00:00Z").unwrap(), 1_735_689_600.0);
        assert_eq!(parse_utc("1900-01-01T00:00:00Z").unwrap(), -2_208_988_800.0);
        assert_eq!(
            parse_utc("2024-02-29T23:59:59.5Z").unwrap(),
            1_709_251_199.5
        );
        assert!(parse_utc("2023-02-29T00:00:00Z").is_err());
        assert!(parse_utc("2025-01-01T00:00:00").is_err());
        assert!(parse_utc("2025-01-01 00:00:00Z").is_err());
        assert_eq!(julian_date(J2000_UNIX_S), 2_451_545.0);
        assert_eq!(unix_from_decimal_year(2025.0), 1_735_689_600.0);
    }
}
