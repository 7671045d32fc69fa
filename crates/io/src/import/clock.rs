//! Absolute times at the edge: host-time prefixes, ISO 8601 and Unix seconds, dates.

use chrono::{DateTime, NaiveDate, NaiveDateTime, NaiveTime};

/// Unix seconds of a UTC date and a time of day in seconds.
pub(crate) fn unix_s(date: NaiveDate, seconds_of_day: f64) -> f64 {
    let midnight = date.and_time(NaiveTime::MIN).and_utc().timestamp();
    midnight as f64 + seconds_of_day
}

/// Seconds since midnight of a time of day (a leap second counts as 60.x).
pub(crate) fn seconds_of_day(t: NaiveTime) -> f64 {
    use chrono::Timelike;
    f64::from(t.num_seconds_from_midnight()) + f64::from(t.nanosecond()) * 1e-9
}

/// Parses an ISO 8601 / RFC 3339 UTC time (`2024-05-01T10:00:00.123Z`, or with an offset, or without a zone,
/// which is taken as UTC) into Unix seconds.
pub fn parse_iso8601(s: &str) -> Option<f64> {
    let to_unix = |dt: NaiveDateTime| {
        let u = dt.and_utc();
        u.timestamp() as f64 + f64::from(u.timestamp_subsec_nanos()) * 1e-9
    };
    if let Ok(dt) = DateTime::parse_from_rfc3339(s) {
        return Some(to_unix(dt.naive_utc()));
    }
    for fmt in ["%Y-%m-%dT%H:%M:%S%.f", "%Y-%m-%d %H:%M:%S%.f"] {
        if let Ok(dt) = NaiveDateTime::parse_from_str(s, fmt) {
            return Some(to_unix(dt));
        }
    }
    None
}

/// Parses Unix seconds written as plain decimal digits (`1714557600.123`); refuses signs, exponents, `nan`.
pub fn parse_unix_seconds(s: &str) -> Option<f64> {
    let digits = s.bytes().filter(u8::is_ascii_digit).count();
    let dots = s.bytes().filter(|&b| b == b'.').count();
    if digits == 0 || digits + dots != s.len() || dots > 1 {
        return None;
    }
    s.parse().ok()
}

/// Parses a host time in either form.
pub fn parse_host_time(s: &str) -> Option<f64> {
    if s.contains('-') {
        parse_iso8601(s)
    } else {
        parse_unix_seconds(s)
    }
}

/// Parses a UTC date `YYYY-MM-DD`.
pub fn parse_date(s: &str) -> Option<NaiveDate> {
    NaiveDate::parse_from_str(s.trim(), "%Y-%m-%d").ok()
}

/// Splits the optional host-time prefix off a capture line whose sentences start with `start`.
///
/// `Ok((None, line))` without a prefix; `Ok((Some(t), sentence))` with one; `Err(token)` when the line does
/// not start with `start` and its first word is no time either.
pub(crate) fn split_host_prefix(line: &str, start: char) -> Result<(Option<f64>, &str), &str> {
    if line.starts_with(start) {
        return Ok((None, line));
    }
    let (token, rest) = line.split_once(' ').unwrap_or((line, ""));
    match parse_host_time(token) {
        Some(t) => Ok((Some(t), rest.trim_start())),
        None => Err(token),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_and_unix_host_times_agree() {
        // 2024-05-01T10:00:00Z is 1714557600 (54 years of days since 1970 counted by chrono and by hand:
        // 19844 days × 86400 s + 10 h).
        assert_eq!(19844 * 86400 + 36000, 1_714_557_600);
        let iso = parse_host_time("2024-05-01T10:00:00.123Z").unwrap();
        let unix = parse_host_time("1714557600.123").unwrap();
        assert!((iso - 1_714_557_600.123).abs() < 1e-6);
        assert!((unix - iso).abs() < 1e-6);
        assert!((parse_iso8601("2024-05-01T12:00:00+02:00").unwrap() - 1_714_557_600.0).abs() < 1e-9);
        assert!(parse_host_time("nan").is_none());
        assert!(parse_host_time("1e9").is_none());
        assert!(parse_host_time("2024-13-01T00:00:00Z").is_none());
    }

    #[test]
    fn prefix_is_split_only_when_it_is_a_time() {
        assert_eq!(
            split_host_prefix("$GPHDT,1.0,T*00", '$'),
            Ok((None, "$GPHDT,1.0,T*00"))
        );
        let (t, rest) = split_host_prefix("1714557600.5 $GPHDT,1.0,T*00", '$').unwrap();
        assert_eq!((t, rest), (Some(1_714_557_600.5), "$GPHDT,1.0,T*00"));
        assert_eq!(split_host_prefix("junk $GPHDT", '$'), Err("junk"));
    }
}
