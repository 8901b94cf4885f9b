//! The HTTP side: one connection's worth of requests to a phone (`ureq`, plain HTTP,
//! `Connection: close`, a timeout and a size cap on every reply, no redirect followed).

use super::poll_state::{PollState, Polled};
use super::reply::{parse_config, parse_get, parse_meta, Buffers, Identity};
use super::{protocol, PhoneError, PhoneSpec, MAX_REPLY_BYTES};
use serde_json::Value;
use std::time::Duration;

/// A connection to one phone: the experiment's buffers and where the polling stands.
pub struct Phone {
    agent: ureq::Agent,
    base: String,
    pub buffers: Buffers,
    pub identity: Identity,
    pub state: PollState,
}

fn agent(timeout: Duration) -> ureq::Agent {
    ureq::Agent::config_builder()
        .timeout_global(Some(timeout))
        .http_status_as_error(false)
        // No pooling: phyphox closes every connection, and keep-alive is reported to break
        // some app versions.
        .max_idle_connections(0)
        .max_idle_connections_per_host(0)
        // A phone never redirects; whatever does (a captive portal, a proxy, another host on
        // the phone's address) is not the phone, and its samples must not be taken for it.
        .max_redirects(0)
        .build()
        .into()
}

impl Phone {
    /// Reads `/config` (and `/meta` when the app has it). `state` carries `T` over a
    /// reconnection, so the samples the phone recorded meanwhile are fetched, not lost.
    pub fn connect(spec: &PhoneSpec, state: PollState) -> Result<Phone, PhoneError> {
        let agent = agent(spec.timeout);
        let base = spec.url.trim_end_matches('/').to_string();
        let buffers = parse_config(&get(&agent, &base, "/config")?)?;
        let identity = get(&agent, &base, "/meta")
            .map(|t| parse_meta(&t))
            .unwrap_or_default();
        Ok(Phone {
            agent,
            base,
            buffers,
            identity,
            state,
        })
    }

    /// `phyphox at URL ("Acceleration with g"): Google Pixel 7, accelerometer …`.
    pub fn describe(&self) -> String {
        let id = self.identity.describe();
        format!(
            "phyphox at {} (\"{}\"){}",
            self.base,
            self.buffers.title,
            if id.is_empty() {
                String::new()
            } else {
                format!(": {id}")
            }
        )
    }

    /// One `/get`.
    pub fn poll(&mut self) -> Result<Polled, PhoneError> {
        let path = format!("/get?{}", self.state.query(&self.buffers));
        let text = get(&self.agent, &self.base, &path)?;
        let reply = parse_get(&text, &self.buffers)?;
        Ok(self.state.accept(reply))
    }

    /// `/control?cmd=start`: true if the phone said it started.
    pub fn start(&self) -> Result<bool, PhoneError> {
        let text = get(&self.agent, &self.base, "/control?cmd=start")?;
        let v: Value =
            serde_json::from_str(&text).map_err(|e| protocol("/control", e.to_string()))?;
        Ok(v.get("result").and_then(Value::as_bool).unwrap_or(false))
    }

    pub fn into_state(self) -> PollState {
        self.state
    }
}

fn get(agent: &ureq::Agent, base: &str, path: &str) -> Result<String, PhoneError> {
    let url = format!("{base}{path}");
    let mut resp = agent
        .get(&url)
        .header("Connection", "close")
        .call()
        .map_err(|e| PhoneError::Unreachable(format!("{url}: {e}")))?;
    let status = resp.status().as_u16();
    let body = resp
        .body_mut()
        .with_config()
        .limit(MAX_REPLY_BYTES)
        .read_to_string()
        .map_err(|e| match e {
            ureq::Error::BodyExceedsLimit(_) => PhoneError::TooLarge { url: url.clone() },
            e => PhoneError::Unreachable(format!("{url}: {e}")),
        })?;
    if status == 400 && path.starts_with("/get") {
        // "Invalid threshold.": the poller starts over from the full buffers.
        return Err(protocol("/get", body.trim().to_string()));
    }
    if (300..400).contains(&status) {
        let to = resp
            .headers()
            .get("location")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("?")
            .to_string();
        return Err(PhoneError::Unreachable(format!(
            "{url}: HTTP {status}, a redirect to {to}; phyphox never redirects, so this is not \
             the phone (a captive portal or proxy?): give the address the app shows, not \
             followed"
        )));
    }
    if !(200..300).contains(&status) {
        return Err(PhoneError::Unreachable(format!("{url}: HTTP {status}")));
    }
    Ok(body)
}
