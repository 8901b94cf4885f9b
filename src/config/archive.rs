//! `[archive]`: where the calibration archive is — an SQLite file (`path`) or a PostgreSQL
//! server (`url`) — and the rig's name in its rows. The URL is a configuration value, so its
//! parsing and its redaction live here with the table; the engines that read it are the
//! archive module's.

use crate::key_error::KeyError;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

/// A connection attempt that takes longer fails (and is retried by the caller).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// `[archive]` in the daemon's configuration: `path` (SQLite) or `url` (PostgreSQL).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArchiveConfig {
    /// The SQLite file (created with its directory's permissions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<PathBuf>,
    /// A PostgreSQL server: `postgres://USER@HOST:PORT/DATABASE`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub url: Option<PgUrl>,
    /// A file whose first line is the PostgreSQL password (`$CREDENTIALS_DIRECTORY/NAME`
    /// reads a systemd credential), so the URL in the file carries none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub password_file: Option<PathBuf>,
    /// This rig's name in every row (default: the host name).
    #[serde(default)]
    pub rig: Option<String>,
}

impl ArchiveConfig {
    /// The key path and what is wrong, for the configuration's error with file:line:column.
    pub fn check(&self) -> Result<(), KeyError> {
        match (&self.path, &self.url) {
            (Some(_), Some(_)) => Err(KeyError::new(
                "archive.url",
                "give either `path` (an SQLite file) or `url` (a PostgreSQL server), not both",
            )),
            (None, None) => Err(KeyError::new(
                "archive.path",
                "missing: give `path` (an SQLite file) or `url` (postgres://USER@HOST/DATABASE)",
            )),
            (Some(_), None) if self.password_file.is_some() => Err(KeyError::new(
                "archive.password_file",
                "only for `url` (a PostgreSQL server); an SQLite file has no password",
            )),
            (None, Some(u)) => u.check().map_err(|e| KeyError::new("archive.url", e)),
            _ => Ok(()),
        }
    }
}

/// A PostgreSQL connection URL. Compared and stored whole; shown without its password.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PgUrl {
    text: String,
    /// From `[archive] password_file`, read at start.
    #[serde(skip)]
    password: Option<String>,
}

impl PgUrl {
    /// `postgres://` or `postgresql://`.
    pub fn looks_like(s: &str) -> bool {
        s.starts_with("postgres://") || s.starts_with("postgresql://")
    }

    pub fn parse(s: &str) -> Result<PgUrl, String> {
        let u = PgUrl {
            text: s.to_string(),
            password: None,
        };
        u.check()?;
        Ok(u)
    }

    /// Why the URL cannot be used, in words that never repeat its password.
    pub fn check(&self) -> Result<(), String> {
        if !Self::looks_like(&self.text) {
            return Err(format!(
                "{self}: not a PostgreSQL URL; give postgres://USER@HOST[:PORT]/DATABASE"
            ));
        }
        let c = postgres::Config::from_str(&self.text).map_err(|e| {
            let cause = std::error::Error::source(&e)
                .map(|s| format!(" ({s})"))
                .unwrap_or_default();
            format!("{self}: {e}{cause}; give postgres://USER[:PASSWORD]@HOST[:PORT]/DATABASE")
        })?;
        if c.get_hosts().is_empty() {
            return Err(format!(
                "{self}: no host; give postgres://USER@HOST/DATABASE"
            ));
        }
        if c.get_user().is_none() {
            return Err(format!(
                "{self}: no user; give postgres://USER@HOST/DATABASE"
            ));
        }
        if c.get_ssl_mode() == postgres::config::SslMode::Require {
            return Err(format!(
                "{self}: sslmode=require, but this accelcal connects without TLS; reach the \
                 server over loopback or a tunnel, and leave sslmode out"
            ));
        }
        Ok(())
    }

    pub(crate) fn set_password(&mut self, pw: String) {
        self.password = Some(pw);
    }

    pub(crate) fn config(&self) -> Result<postgres::Config, String> {
        let mut c = postgres::Config::from_str(&self.text).map_err(|e| format!("{self}: {e}"))?;
        if let Some(p) = &self.password {
            c.password(p);
        }
        if c.get_connect_timeout().is_none() {
            c.connect_timeout(CONNECT_TIMEOUT);
        }
        if c.get_application_name().is_none() {
            c.application_name("accelcal");
        }
        Ok(c)
    }

    /// The URL with `***` for the password, in the userinfo and in a `password=` parameter.
    fn redacted(&self) -> String {
        let t = &self.text;
        let (scheme, rest) = t.split_once("://").unwrap_or(("", t));
        let (authority, tail) = match rest.find(['/', '?']) {
            Some(i) => rest.split_at(i),
            None => (rest, ""),
        };
        let authority = match authority.rsplit_once('@') {
            Some((userinfo, hosts)) => match userinfo.split_once(':') {
                Some((user, _)) => format!("{user}:***@{hosts}"),
                None => format!("{userinfo}@{hosts}"),
            },
            None => authority.to_string(),
        };
        let tail = match tail.split_once('?') {
            Some((path, query)) => {
                let q: Vec<String> = query
                    .split('&')
                    .map(|kv| match kv.split_once('=') {
                        Some((k, _)) if k == "password" => format!("{k}=***"),
                        _ => kv.to_string(),
                    })
                    .collect();
                format!("{path}?{}", q.join("&"))
            }
            None => tail.to_string(),
        };
        format!("{scheme}://{authority}{tail}")
    }
}

impl std::fmt::Display for PgUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.redacted())
    }
}

impl std::fmt::Debug for PgUrl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "PgUrl({})", self.redacted())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn archive_postgres_url_never_shows_its_password() {
        let u = PgUrl::parse("postgres://lab:s3cret@db.lab:5433/accelcal?password=s3cret")
            .expect("url");
        for shown in [u.to_string(), format!("{u:?}")] {
            assert!(!shown.contains("s3cret"), "{shown}");
            assert!(shown.contains("lab:***@db.lab:5433/accelcal"), "{shown}");
        }
        let e = PgUrl::parse("postgres://lab:s3cret@db.lab:notaport/x").expect_err("port");
        assert!(!e.contains("s3cret") && e.contains("port"), "{e}");
        let e = PgUrl::parse("postgres://lab:s3cret@h/x?sslmode=require").expect_err("tls");
        assert!(!e.contains("s3cret") && e.contains("sslmode"), "{e}");
        assert!(PgUrl::parse("postgres://h/x").is_err(), "no user");
        assert!(PgUrl::parse("postgresql://lab@[::1]:5432/x").is_ok());
    }
}
