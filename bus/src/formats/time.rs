//! Calendar dates of the log headers (ASC's `date`, TRC's `$STARTTIME`, BLF's SYSTEMTIME),
//! all taken as UTC (the files carry no zone; python-can writes them in the machine's zone).

use std::time::Duration;

/// Days since 1970-01-01 of a proleptic Gregorian date (Howard Hinnant's algorithm).
pub(crate) fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m as i64 + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d as i64 - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date (year, month, day) of a day count since 1970-01-01.
pub(crate) fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (
        if m <= 2 {
            yoe + era * 400 + 1
        } else {
            yoe + era * 400
        },
        m,
        d,
    )
}

/// Broken-down UTC time of a Unix time: (year, month, day, hour, minute, second, weekday
/// with 0 = Sunday, nanoseconds).
pub(crate) fn broken(t: Duration) -> (i64, u32, u32, u32, u32, u32, u32, u32) {
    let secs = t.as_secs() as i64;
    let days = secs.div_euclid(86_400);
    let rem = secs.rem_euclid(86_400) as u32;
    let (y, m, d) = civil_from_days(days);
    let wd = (days + 4).rem_euclid(7) as u32;
    (
        y,
        m,
        d,
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
        wd,
        t.subsec_nanos(),
    )
}

/// `2026-12-18 04:34:14.123456`.
pub(crate) fn iso(t: Duration) -> String {
    let (y, mo, d, h, mi, s, _, ns) = broken(t);
    format!(
        "{y:04}-{mo:02}-{d:02} {h:02}:{mi:02}:{s:02}.{:06}",
        ns / 1000
    )
}

/// Years a header date may have: past 999,999 the seconds would overflow long before a
/// log could mean it (a fuzzed ASC header had a 19-digit year).
const YEARS: core::ops::RangeInclusive<i64> = 0..=999_999;

/// The Unix time of a date and time of day, if they are a valid date after 1970.
pub(crate) fn unix(
    y: i64,
    mo: u32,
    d: u32,
    h: u32,
    mi: u32,
    s: u32,
    nanos: u32,
) -> Option<Duration> {
    if !YEARS.contains(&y)
        || !(1..=12).contains(&mo)
        || !(1..=31).contains(&d)
        || h > 23
        || mi > 59
        || s > 60
    {
        return None;
    }
    let days = days_from_civil(y, mo, d);
    let secs = days * 86_400 + (h * 3600 + mi * 60 + s) as i64;
    u64::try_from(secs).ok().map(|s| Duration::new(s, nanos))
}

const MONTHS: [&str; 12] = [
    "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
];
const DAYS: [&str; 7] = ["Sun", "Mon", "Tue", "Wed", "Thu", "Fri", "Sat"];

/// An ASC header date, `Fri Dec 18 04:34:14.123 pm 2026` (the am/pm and the fraction
/// optional; German month abbreviations too, as CANoe writes them in a German locale).
pub(crate) fn parse_asc_date(s: &str) -> Option<Duration> {
    let t: Vec<&str> = s.split_ascii_whitespace().collect();
    let (mon, day, clock, rest) = match t.as_slice() {
        [_, mon, day, clock, rest @ ..] => (*mon, *day, *clock, rest),
        _ => return None,
    };
    let mo = match mon {
        "Mär" => 3,
        "Mai" => 5,
        "Okt" => 10,
        "Dez" => 12,
        m => MONTHS.iter().position(|x| x.eq_ignore_ascii_case(m))? as u32 + 1,
    };
    let d: u32 = day.parse().ok()?;
    let (ampm, year) = match rest {
        [y] => (None, *y),
        [p, y] => (Some(p.to_ascii_lowercase()), *y),
        _ => return None,
    };
    let y: i64 = year.parse().ok()?;
    let (hms, frac) = clock.split_once('.').unwrap_or((clock, ""));
    let mut it = hms.split(':');
    let mut h: u32 = it.next()?.parse().ok()?;
    let mi: u32 = it.next()?.parse().ok()?;
    let sec: u32 = it.next()?.parse().ok()?;
    if it.next().is_some() || frac.len() > 9 || !frac.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    let nanos: u32 = if frac.is_empty() {
        0
    } else {
        format!("{frac:0<9}").parse().ok()?
    };
    match ampm.as_deref() {
        None => {}
        Some("am") if (1..=12).contains(&h) => h %= 12,
        Some("pm") if (1..=12).contains(&h) => h = h % 12 + 12,
        Some(_) => return None,
    }
    unix(y, mo, d, h, mi, sec, nanos)
}

/// `Fri Dec 18 04:34:14.123 am 2026`, as python-can writes ASC dates (milliseconds).
pub(crate) fn format_asc_date(t: Duration) -> String {
    let (y, mo, d, h, mi, s, wd, ns) = broken(t);
    let (h12, p) = match h {
        0 => (12, "am"),
        1..=11 => (h, "am"),
        12 => (12, "pm"),
        _ => (h - 12, "pm"),
    };
    format!(
        "{} {} {d:02} {h12:02}:{mi:02}:{s:02}.{:03} {p} {y}",
        DAYS[wd as usize],
        MONTHS[mo as usize - 1],
        ns / 1_000_000
    )
}

/// Days from 1899-12-30 to 1970-01-01 (the OLE automation date of TRC's `$STARTTIME`).
const OLE_EPOCH_DAYS: f64 = 25_569.0;

/// The Unix time of a TRC `$STARTTIME` (fractional days since 1899-12-30).
pub(crate) fn from_ole_days(days: f64) -> Option<Duration> {
    let secs = (days - OLE_EPOCH_DAYS) * 86_400.0;
    (secs.is_finite() && (0.0..1e12).contains(&secs)).then(|| Duration::from_secs_f64(secs))
}

/// A Unix time as TRC's `$STARTTIME`.
pub(crate) fn to_ole_days(t: Duration) -> f64 {
    t.as_secs_f64() / 86_400.0 + OLE_EPOCH_DAYS
}

/// A Windows SYSTEMTIME (year, month, weekday, day, hour, minute, second, milliseconds) of
/// a Unix time.
pub(crate) fn to_systemtime(t: Duration) -> [u16; 8] {
    let (y, mo, d, h, mi, s, wd, ns) = broken(t);
    [
        y.clamp(0, u16::MAX as i64) as u16,
        mo as u16,
        wd as u16,
        d as u16,
        h as u16,
        mi as u16,
        s as u16,
        (ns / 1_000_000) as u16,
    ]
}

/// The Unix time of a SYSTEMTIME (`None` if it is zero or not a date).
pub(crate) fn from_systemtime(st: [u16; 8]) -> Option<Duration> {
    if st[7] > 999 {
        return None;
    }
    unix(
        st[0] as i64,
        st[1] as u32,
        st[3] as u32,
        st[4] as u32,
        st[5] as u32,
        st[6] as u32,
        st[7] as u32 * 1_000_000,
    )
}

/// A decimal number of seconds (`1797568454.123456`, `0.001000`) exactly to the nanosecond,
/// or rounded to it from other float notations (`1e-05`); `None` if negative, not finite or
/// 1e15 or more (TRC gives milliseconds: 1e15 ms is 31,700 years from its start time; a log
/// whose records jump from 0 to Unix times needs 13 digits).
pub(crate) fn decimal_secs(s: &str) -> Option<Duration> {
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if !int.is_empty()
        && int.len() <= 15
        && int.bytes().all(|b| b.is_ascii_digit())
        && frac.bytes().all(|b| b.is_ascii_digit())
        && frac.len() <= 18
    {
        let mut nanos: String = frac.chars().take(9).collect();
        while nanos.len() < 9 {
            nanos.push('0');
        }
        return Some(Duration::new(int.parse().ok()?, nanos.parse().ok()?));
    }
    let x: f64 = s.parse().ok()?;
    (x.is_finite() && (0.0..1e15).contains(&x)).then(|| Duration::from_secs_f64(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_round_trip() {
        // 2026-12-18 04:34:14.123 UTC is a Friday.
        let t = Duration::new(1_797_568_454, 123_000_000);
        assert_eq!(iso(t), "2026-12-18 04:34:14.123000");
        let s = format_asc_date(t);
        assert_eq!(s, "Fri Dec 18 04:34:14.123 am 2026");
        assert_eq!(parse_asc_date(&s), Some(t));
        assert_eq!(
            parse_asc_date("Fri Dec 18 04:34:14 pm 2026"),
            Some(t - Duration::from_millis(123) + Duration::from_secs(12 * 3600))
        );
        assert_eq!(
            parse_asc_date("Fri Dez 18 16:34:14.123 2026"),
            Some(t + Duration::from_secs(12 * 3600))
        );
        assert_eq!(parse_asc_date("Fri Foo 18 04:34:14 2026"), None);
        assert_eq!(from_systemtime(to_systemtime(t)), Some(t));
        let back = from_ole_days(to_ole_days(t)).unwrap();
        assert!((back.as_secs_f64() - t.as_secs_f64()).abs() < 1e-5);
        assert_eq!(from_ole_days(-1.0), None);
    }

    #[test]
    fn absurd_years_are_refused_not_overflowed() {
        // The fuzzer's find: a year this large overflowed days * 86400.
        assert_eq!(
            parse_asc_date("Fri Dec 18 04:34:14 9223372036854775807"),
            None
        );
        assert_eq!(
            parse_asc_date("Fri Dec 18 04:34:14 -9223372036854775808"),
            None
        );
        assert_eq!(unix(1_000_000, 1, 1, 0, 0, 0, 0), None);
        assert!(unix(999_999, 12, 31, 23, 59, 60, 0).is_some());
        assert_eq!(unix(1969, 12, 31, 23, 59, 59, 0), None);
    }
}
