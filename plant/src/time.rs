//! UTC calendar dates as Unix seconds, and Julian dates.
//!
//! Leap seconds are ignored: a day is always 86 400 s. The simulation clock is uniform and
//! only feeds Earth rotation (where UT1 = UTC is assumed anyway, see [`crate::earth_rotation`])
//! and the field model's slow secular variation, so the <= 37 s leap-second offset is harmless.

/// Unix time of the J2000.0 reference instant 2000-01-01T12:00:00 (taken as UT1 = UTC).
pub const J2000_UNIX_S: f64 = 946_728_000.0;
/// Seconds per day.
pub const SECONDS_PER_DAY: f64 = 86_400.0;

/// Days since 1970-01-01 of the proleptic Gregorian date `y-m-d` (H. Hinnant's algorithm).
pub fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = m as i64;
    let doy = (153 * (if m > 2 { m - 3 } else { m + 9 }) + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Whether `y` is a Gregorian leap year.
pub fn is_leap_year(y: i64) -> bool {
    (y % 4 == 0 && y % 100 != 0) || y % 400 == 0
}

/// Unix seconds of a UTC calendar instant.
pub fn unix_from_utc(y: i64, mo: u32, d: u32, h: u32, mi: u32, s: f64) -> f64 {
    days_from_civil(y, mo, d) as f64 * SECONDS_PER_DAY + (h * 3600 + mi * 60) as f64 + s
}

/// Unix seconds of a decimal year, with the fraction taken of that calendar year's length
/// (the convention of the `ppigrf` reference, so coefficient epochs agree to the second).
pub fn unix_from_decimal_year(year: f64) -> f64 {
    let y = year.floor();
    let days = if is_leap_year(y as i64) { 366.0 } else { 365.0 };
    unix_from_utc(y as i64, 1, 1, 0, 0, 0.0) + (year - y) * days * SECONDS_PER_DAY
}

/// Julian date (UTC scale) of a Unix time.
pub fn julian_date(unix_s: f64) -> f64 {
    unix_s / SECONDS_PER_DAY + 2_440_587.5
}

/// Parse an ISO 8601 UTC instant `YYYY-MM-DDTHH:MM:SS[.fff]Z` into Unix seconds.
///
/// Only this one strict form is accepted (a trailing `Z` is required) so that a scenario never
/// silently means local time.
pub fn parse_utc(text: &str) -> Result<f64, String> {
    let bad = || format!("expected YYYY-MM-DDTHH:MM:SS[.fff]Z, got {text:?}");
    let b = text.as_bytes();
    if b.len() < 20 || b[4] != b'-' || b[7] != b'-' || b[10] != b'T' || b[13] != b':' {
        return Err(bad());
    }
    if b[16] != b':' || *b.last().unwrap() != b'Z' {
        return Err(bad());
    }
    let num = |r: std::ops::Range<usize>| -> Result<u32, String> {
        let s = &text[r];
        if s.bytes().all(|c| c.is_ascii_digit()) {
            s.parse::<u32>().map_err(|_| bad())
        } else {
            Err(bad())
        }
    };
    let (y, mo, d, h, mi) = (
        num(0..4)?,
        num(5..7)?,
        num(8..10)?,
        num(11..13)?,
        num(14..16)?,
    );
    let sec_text = &text[17..text.len() - 1];
    if !sec_text.bytes().all(|c| c.is_ascii_digit() || c == b'.') || sec_text.len() < 2 {
        return Err(bad());
    }
    let s: f64 = sec_text.parse().map_err(|_| bad())?;
    let dim = [
        31,
        if is_leap_year(y as i64) { 29 } else { 28 },
        31,
        30,
        31,
        30,
        31,
        31,
        30,
        31,
        30,
        31,
    ];
    if !(1..=12).contains(&mo)
        || d == 0
        || d > dim[mo as usize - 1]
        || h > 23
        || mi > 59
        || s >= 60.0
    {
        return Err(format!("date or time out of range in {text:?}"));
    }
    Ok(unix_from_utc(y as i64, mo, d, h, mi, s))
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
