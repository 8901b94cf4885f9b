//! The timestamps accelcal writes: UTC, `Z`, whole seconds in documents and statuses
//! (`2026-12-13T12:43:56Z`), milliseconds on event lines and MQTT envelopes
//! (`2026-12-15T09:12:03.042Z`). A clock set before 1970 is written as it reads; one beyond
//! jiff's range (year 9999) as the epoch.

use std::time::SystemTime;

fn timestamp(t: SystemTime) -> jiff::Timestamp {
    jiff::Timestamp::try_from(t).unwrap_or(jiff::Timestamp::UNIX_EPOCH)
}

/// `2026-12-13T12:43:56Z`.
pub fn utc(t: SystemTime) -> String {
    timestamp(t).strftime("%Y-%m-%dT%H:%M:%SZ").to_string()
}

/// `2026-12-15T09:12:03.042Z`.
pub fn utc_ms(t: SystemTime) -> String {
    timestamp(t).strftime("%Y-%m-%dT%H:%M:%S%.3fZ").to_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn seconds_and_milliseconds_in_utc() {
        let t = SystemTime::UNIX_EPOCH + Duration::from_millis(1_797_165_836_042);
        assert_eq!(utc(t), "2026-12-13T12:43:56Z");
        assert_eq!(utc_ms(t), "2026-12-13T12:43:56.042Z");
        let whole = SystemTime::UNIX_EPOCH + Duration::from_secs(1_797_165_836);
        assert_eq!(utc_ms(whole), "2026-12-13T12:43:56.000Z");
        assert_eq!(utc(SystemTime::UNIX_EPOCH), "1970-01-01T00:00:00Z");
        let before = SystemTime::UNIX_EPOCH - Duration::from_secs(5);
        assert_eq!(utc(before), "1969-12-31T23:59:55Z");
    }
}
