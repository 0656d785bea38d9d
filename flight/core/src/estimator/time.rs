//! UTC instants as Unix seconds and the Earth's rotation angle, `no_std`, in f64, computed on
//! board from the flight's own clock. Leap seconds are ignored (a day is always 86 400 s) and
//! UT1 = UTC, IAU-82 GMST, as the plant's `plant/src/earth_rotation.rs`. The plant's calendar
//! (`plant/src/time.rs`) is this one, so both sides count the same seconds.

use core::f64::consts::TAU;

/// Unix time of J2000.0, 2000-01-01T12:00:00.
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

/// Unix seconds of a decimal year (the fraction of that calendar year's length, as `ppigrf`
/// and the plant take the coefficient epochs).
pub fn unix_from_decimal_year(year: f64) -> f64 {
    let y = libm::floor(year);
    let days = if is_leap_year(y as i64) { 366.0 } else { 365.0 };
    unix_from_utc(y as i64, 1, 1, 0, 0, 0.0) + (year - y) * days * SECONDS_PER_DAY
}

/// `YYYY-MM-DDTHH:MM:SS[.fff]Z` as Unix seconds; `None` for any other text or an impossible
/// date (the strict form the plant's scenario reads).
pub fn parse_utc(text: &str) -> Option<f64> {
    let b = text.as_bytes();
    let shape = b.len() >= 20
        && b[4] == b'-'
        && b[7] == b'-'
        && b[10] == b'T'
        && b[13] == b':'
        && b[16] == b':'
        && b[b.len() - 1] == b'Z';
    if !shape {
        return None;
    }
    let num = |r: core::ops::Range<usize>| -> Option<u32> {
        let s = text.get(r)?;
        if s.bytes().all(|c| c.is_ascii_digit()) {
            s.parse().ok()
        } else {
            None
        }
    };
    let (y, mo, d, h, mi) = (
        num(0..4)?,
        num(5..7)?,
        num(8..10)?,
        num(11..13)?,
        num(14..16)?,
    );
    let sec = text.get(17..text.len() - 1)?;
    if sec.len() < 2 || !sec.bytes().all(|c| c.is_ascii_digit() || c == b'.') {
        return None;
    }
    let s: f64 = sec.parse().ok()?;
    let feb = if is_leap_year(y as i64) { 29 } else { 28 };
    let dim = [31, feb, 31, 30, 31, 30, 31, 31, 30, 31, 30, 31];
    if !(1..=12).contains(&mo) || d == 0 || d > dim[mo as usize - 1] || h > 23 || mi > 59 {
        return None;
    }
    (s < 60.0).then(|| unix_from_utc(y as i64, mo, d, h, mi, s))
}

/// `x` reduced to [0, 2 pi).
pub fn wrap_tau(x: f64) -> f64 {
    let r = libm::fmod(x, TAU);
    if r < 0.0 {
        r + TAU
    } else {
        r
    }
}

/// Greenwich Mean Sidereal Time, rad in [0, 2 pi), at Unix time `unix_s` (IAU-82, UT1 = UTC).
pub fn gmst_rad(unix_s: f64) -> f64 {
    let dt = unix_s - J2000_UNIX_S;
    let t = dt / SECONDS_PER_DAY / 36_525.0;
    // 876600 h T is 86400 s per elapsed day: reduce the elapsed seconds first.
    let mut day = libm::fmod(dt, SECONDS_PER_DAY);
    if day < 0.0 {
        day += SECONDS_PER_DAY;
    }
    let secs = 67_310.548_41 + day + 8_640_184.812_866 * t + 0.093_104 * t * t - 6.2e-6 * t * t * t;
    let mut secs = libm::fmod(secs, SECONDS_PER_DAY);
    if secs < 0.0 {
        secs += SECONDS_PER_DAY;
    }
    secs / SECONDS_PER_DAY * TAU
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gmst_matches_vallado_and_j2000() {
        // Vallado, Ex. 3-5: 1992-08-20 12:14:00 UT1 -> 152.578787886 deg.
        let t = unix_from_utc(1992, 8, 20, 12, 14, 0.0);
        assert!((gmst_rad(t).to_degrees() - 152.578_787_886).abs() < 1e-6);
        assert!((gmst_rad(J2000_UNIX_S).to_degrees() - 280.460_618_37).abs() < 1e-7);
    }

    #[test]
    fn utc_text() {
        assert_eq!(parse_utc("1970-01-01T00:00:00Z"), Some(0.0));
        assert_eq!(
            parse_utc("2025-01-01T00:00:00Z"),
            Some(unix_from_decimal_year(2025.0))
        );
        assert_eq!(parse_utc("2025-02-29T00:00:00Z"), None);
        assert_eq!(parse_utc("2025-01-01 00:00:00"), None);
        assert_eq!(parse_utc("2025-01-01T00:00:60Z"), None);
    }
}
