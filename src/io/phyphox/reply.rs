//! What the phone answers: `/config` (which buffers hold the accelerometer), `/meta` (who the
//! phone is) and `/get` (the samples), parsed without I/O so each reply can be tested as text.

use super::{protocol, PhoneError, EXPERIMENT_WITH_G};
use serde_json::Value;

/// The buffers of the accelerometer, as the experiment names them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Buffers {
    pub title: String,
    pub time: String,
    pub x: String,
    pub y: String,
    pub z: String,
}

/// The accelerometer's buffers from a `/config` reply. The experiment's `inputs` say which
/// sensor fills which buffer; an experiment whose only acceleration is a
/// `linear_acceleration` sensor (gravity removed) is refused with the experiment to open
/// instead. Apps that list no `inputs` are taken at their buffer names (`acc_time`, `accX`,
/// `accY`, `accZ` — those of "Acceleration with g").
pub fn parse_config(text: &str) -> Result<Buffers, PhoneError> {
    let v: Value = serde_json::from_str(text).map_err(|e| protocol("/config", e.to_string()))?;
    let title = ["localTitle", "title"]
        .iter()
        .find_map(|k| v.get(k).and_then(Value::as_str).filter(|s| !s.is_empty()))
        .unwrap_or("(untitled)")
        .to_string();
    let inputs = v.get("inputs").and_then(Value::as_array);
    let sources: Vec<&str> = inputs
        .into_iter()
        .flatten()
        .filter_map(|i| i.get("source").and_then(Value::as_str))
        .collect();
    for input in inputs.into_iter().flatten() {
        if input.get("source").and_then(Value::as_str) != Some("accelerometer") {
            continue;
        }
        let mut found: [Option<String>; 4] = Default::default();
        for o in input
            .get("outputs")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let Some(map) = o.as_object() else { continue };
            for (component, buffer) in map {
                let slot = match component.as_str() {
                    "t" => 0,
                    "x" => 1,
                    "y" => 2,
                    "z" => 3,
                    _ => continue,
                };
                if let Some(b) = buffer.as_str() {
                    found[slot] = Some(b.to_string());
                }
            }
        }
        if let [Some(t), Some(x), Some(y), Some(z)] = found {
            return Ok(Buffers {
                title,
                time: t,
                x,
                y,
                z,
            });
        }
    }
    let open = format!(
        "open the \"{EXPERIMENT_WITH_G}\" experiment in phyphox and allow remote access there"
    );
    if sources.iter().any(|s| s.contains("linear_acceleration")) {
        return Err(PhoneError::WrongExperiment(format!(
            "the phone runs \"{title}\", which removes gravity (linear acceleration) and cannot \
             calibrate: {open}"
        )));
    }
    let names: Vec<&str> = v
        .get("buffers")
        .and_then(Value::as_array)
        .into_iter()
        .flatten()
        .filter_map(|b| b.get("name").and_then(Value::as_str))
        .collect();
    let classic = ["acc_time", "accX", "accY", "accZ"];
    if sources.is_empty() && classic.iter().all(|n| names.contains(n)) {
        return Ok(Buffers {
            title,
            time: classic[0].into(),
            x: classic[1].into(),
            y: classic[2].into(),
            z: classic[3].into(),
        });
    }
    Err(PhoneError::WrongExperiment(format!(
        "the phone runs \"{title}\", which has no accelerometer with its time and three axes: {open}"
    )))
}

/// Who the phone is, from `/meta` (phyphox ≥ 1.1.8; older apps have none).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Identity {
    pub model: Option<String>,
    pub manufacturer: Option<String>,
    pub sensor_name: Option<String>,
    pub sensor_vendor: Option<String>,
}

impl Identity {
    /// A device identity for the rig: `phone-<manufacturer>-<model>`, or `None` when `/meta`
    /// names neither. Two phones of one model share it: phyphox reports no serial number.
    pub fn device_id(&self) -> Option<String> {
        let words: Vec<&str> = [&self.manufacturer, &self.model]
            .iter()
            .filter_map(|x| x.as_deref())
            .flat_map(str::split_whitespace)
            .collect();
        (!words.is_empty()).then(|| format!("phone-{}", words.join("-")))
    }

    /// `Google Pixel 7, accelerometer LSM6DSO (STMicro)`, or "" when nothing is known.
    pub fn describe(&self) -> String {
        let mut s = [&self.manufacturer, &self.model]
            .iter()
            .filter_map(|x| x.as_deref())
            .collect::<Vec<_>>()
            .join(" ");
        if let Some(n) = &self.sensor_name {
            if !s.is_empty() {
                s.push_str(", ");
            }
            s.push_str("accelerometer ");
            s.push_str(n);
            if let Some(v) = &self.sensor_vendor {
                s.push_str(&format!(" ({v})"));
            }
        }
        s
    }
}

/// The device fields of a `/meta` reply. Key names differ between app versions (unverified
/// against every one), so any string field whose key names a model or a manufacturer/brand
/// is taken, and the accelerometer's `Name` and `Vendor`.
pub fn parse_meta(text: &str) -> Identity {
    let Ok(v) = serde_json::from_str::<Value>(text) else {
        return Identity::default();
    };
    let mut id = Identity::default();
    // The first non-empty string field whose key contains one of `words`, in that order of
    // preference ("Google" the manufacturer before "google" the brand).
    let field = |words: &[&str]| {
        let m = v.as_object()?;
        words.iter().find_map(|w| {
            m.iter().find_map(|(k, val)| {
                let s = val.as_str().filter(|s| !s.is_empty())?;
                k.to_ascii_lowercase().contains(w).then(|| s.to_string())
            })
        })
    };
    id.model = field(&["model"]);
    id.manufacturer = field(&["manufacturer", "brand"]);
    if let Some(acc) = v.pointer("/sensors/accelerometer") {
        let field = |k: &str| {
            acc.get(k)
                .or_else(|| acc.get(k.to_ascii_lowercase()))
                .and_then(Value::as_str)
                .map(String::from)
        };
        id.sensor_name = field("Name");
        id.sensor_vendor = field("Vendor");
    }
    id
}

/// The part of a `/get` reply the poller uses: the four columns (`None` where phyphox wrote
/// `null`, a non-finite value) and the status.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GetReply {
    pub time: Vec<Option<f64>>,
    pub xyz: [Vec<Option<f64>>; 3],
    pub session: Option<String>,
    pub measuring: Option<bool>,
}

pub fn parse_get(text: &str, b: &Buffers) -> Result<GetReply, PhoneError> {
    let v: Value = serde_json::from_str(text).map_err(|e| protocol("/get", e.to_string()))?;
    if let Some(e) = v.get("error").and_then(Value::as_str) {
        return Err(protocol("/get", e.to_string()));
    }
    let column = |name: &str| -> Result<Vec<Option<f64>>, PhoneError> {
        // Unknown buffers are left out of the reply: an empty column, not an error (the
        // experiment may have been swapped; the next `/config` says so).
        let Some(buf) = v.pointer(&format!("/buffer/{}/buffer", pointer_escape(name))) else {
            return Ok(Vec::new());
        };
        let arr = buf
            .as_array()
            .ok_or_else(|| protocol("/get", format!("buffer {name} is not an array")))?;
        Ok(arr
            .iter()
            .map(|x| x.as_f64().filter(|f| f.is_finite()))
            .collect())
    };
    let status = v.get("status");
    Ok(GetReply {
        time: column(&b.time)?,
        xyz: [column(&b.x)?, column(&b.y)?, column(&b.z)?],
        session: status.and_then(|s| s.get("session")).and_then(|s| match s {
            Value::String(s) => Some(s.clone()),
            Value::Null => None,
            other => Some(other.to_string()),
        }),
        measuring: status
            .and_then(|s| s.get("measuring"))
            .and_then(Value::as_bool),
    })
}

fn pointer_escape(s: &str) -> String {
    s.replace('~', "~0").replace('/', "~1")
}
