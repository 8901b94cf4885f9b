//! Topic names. A segment made from a name or a device id must not contain `/` (it would
//! split into levels), `+` or `#` (wildcards: a subscriber's filter, never a publisher's
//! topic) or NUL, so every character outside `[A-Za-z0-9._-]` becomes `_`.

/// The first levels of every topic: `accelcal/v1/<site>/<rig>/…`. The collector and `fleet`
/// subscribe to `accelcal/v1/+/+/…`.
pub const ROOT: &str = "accelcal/v1";

/// One topic level from any name: `usb:1a86:7523/A#1` → `usb_1a86_7523_A_1`.
pub fn segment(name: &str) -> String {
    let s: String = name
        .trim()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() {
        "_".into()
    } else {
        s
    }
}

/// The rig's four topics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    pub status: String,
    pub params: String,
    pub state: String,
    pub events: String,
}

impl Topics {
    pub fn new(prefix: &str) -> Topics {
        Topics {
            status: format!("{prefix}/status"),
            params: format!("{prefix}/params"),
            state: format!("{prefix}/state"),
            events: format!("{prefix}/events"),
        }
    }

    /// `accelcal/v1/<site>/<rig>`, each sanitised.
    pub fn default_prefix(site: &str, rig: &str) -> String {
        format!("{ROOT}/{}/{}", segment(site), segment(rig))
    }
}

/// The subscriptions of the collector and of `fleet`.
pub fn fleet_filter(leaf: &str) -> String {
    format!("{ROOT}/+/+/{leaf}")
}

/// `(site, rig, leaf)` of a topic under [`ROOT`].
pub fn split(topic: &str) -> Option<(&str, &str, &str)> {
    let rest = topic.strip_prefix(ROOT)?.strip_prefix('/')?;
    let mut it = rest.splitn(3, '/');
    Some((it.next()?, it.next()?, it.next()?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::mqtt::check_prefix;

    #[test]
    fn mqtt_topic_segments_are_sanitised() {
        assert_eq!(segment("usb:1a86:7523/A#1"), "usb_1a86_7523_A_1");
        assert_eq!(segment("rig-3.lab_B"), "rig-3.lab_B");
        assert_eq!(segment("a+b c"), "a_b_c");
        assert_eq!(segment(""), "_");
        assert_eq!(segment("é"), "_");
        let p = Topics::default_prefix("lab 2", "rig/1");
        assert_eq!(p, "accelcal/v1/lab_2/rig_1");
        assert!(check_prefix(&p).is_ok());
        assert_eq!(
            split(&Topics::new(&p).params),
            Some(("lab_2", "rig_1", "params"))
        );
        for bad in ["a/+/b", "a/#", "/a", "a//b", "a/", ""] {
            assert!(check_prefix(bad).is_err(), "{bad}");
        }
    }
}
