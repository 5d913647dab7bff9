//! `[access]`: who may connect to the daemon over zenoh and who may publish on its keys.
//!
//! Every zenoh session the daemon opens (status / prompt / e-stop, the partner stream, the
//! zenoh robot) carries the same rules, built by [`DaemonConfig::zenoh_session`]:
//! - `users_file`: the peers that may open a link at all (zenoh user / password
//!   authentication; a peer without a valid pair is refused at the handshake);
//! - `partner`, `prompt`, `estop`, `robot`: who may publish partner frames, prompts, e-stop
//!   messages and the zenoh robot's joint states (subjects `user:NAME`, `cert:COMMON_NAME`,
//!   `interface:NAME`, `zid:HEX`); anybody else's messages on those keys are refused by
//!   zenoh and counted (status `access.refused`);
//! - the status, the robot commands and their validity announcement are read-only: only
//!   the daemon publishes there;
//! - `user` / `password_file`: the daemon's own credentials for a router or a robot that
//!   requires them;
//! - `[access.tls]`: certificates for `tls/` endpoints (the `tls` cargo feature).
//!
//! `symoflow reset` is not a zenoh message at all: it is accepted only on the daemon's
//! local Unix socket.

use std::path::PathBuf;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use symoflow_drivers::zenoh::{
    AccessControl, AccessRule, Subject, TlsSettings, UserPassword, ZenohGroupConfig,
    ZenohSessionConfig, check_users_file,
};

use crate::config::{ConfigError, DaemonConfig, DriverSection, JointEncodingKey, ZenohSection};

/// Who may connect and publish over zenoh.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AccessSection {
    /// `user:password` lines: who may open a zenoh link to the daemon.
    #[serde(default)]
    pub users_file: Option<PathBuf>,
    /// The daemon's own user name towards a router or robot that requires one.
    #[serde(default)]
    pub user: Option<String>,
    /// A file whose first line is the daemon's password (with `user`).
    #[serde(default)]
    pub password_file: Option<PathBuf>,
    /// Who may publish partner frames (`partner.key`).
    #[serde(default)]
    pub partner: Vec<String>,
    /// Who may send prompts (`model.prompt_key`).
    #[serde(default)]
    pub prompt: Vec<String>,
    /// Who may press or release the e-stop over zenoh.
    #[serde(default)]
    pub estop: Vec<String>,
    /// Who may publish the zenoh robot's joint states (driver `zenoh`).
    #[serde(default)]
    pub robot: Vec<String>,
    /// Certificates for `tls/` endpoints.
    #[serde(default)]
    pub tls: Option<TlsSection>,
}

/// TLS certificates (PEM files).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TlsSection {
    /// The certificate authority that signs every peer's certificate.
    pub ca_file: PathBuf,
    /// The daemon's certificate.
    pub certificate_file: PathBuf,
    /// The daemon's private key.
    pub private_key_file: PathBuf,
    /// Peers must present a certificate signed by `ca_file` (needed for `cert:` subjects).
    #[serde(default = "default_true")]
    pub mutual: bool,
}

fn default_true() -> bool {
    true
}

fn subject_help(why: &str) -> String {
    format!("a subject is user:NAME, cert:COMMON_NAME, interface:NAME or zid:HEX ({why})")
}

impl AccessSection {
    fn lists(&self) -> [(&'static str, &Vec<String>); 4] {
        [
            ("partner", &self.partner),
            ("prompt", &self.prompt),
            ("estop", &self.estop),
            ("robot", &self.robot),
        ]
    }

    /// Static checks; files are resolved against the config's folder.
    pub fn validate(&self, config: &DaemonConfig) -> Result<(), ConfigError> {
        for (name, list) in self.lists() {
            for (i, s) in list.iter().enumerate() {
                let key = format!("access.{name}[{i}]");
                let subject: Subject =
                    s.parse()
                        .map_err(|e: symoflow_drivers::zenoh::SubjectError| {
                            ConfigError::new(&key, format!("{s:?}"), subject_help(e.why))
                        })?;
                match subject {
                    Subject::User(_) if self.users_file.is_none() => {
                        return Err(ConfigError::new(
                            &key,
                            format!("{s:?}"),
                            "a `user:` subject needs access.users_file (who may log in)",
                        ));
                    }
                    Subject::Cert(_) if !self.tls.as_ref().is_some_and(|t| t.mutual) => {
                        return Err(ConfigError::new(
                            &key,
                            format!("{s:?}"),
                            "a `cert:` subject needs [access.tls] with mutual = true",
                        ));
                    }
                    _ => {}
                }
            }
        }
        if let Some(f) = &self.users_file {
            check_users_file(&config.resolve(f)).map_err(|e| {
                ConfigError::new(
                    "access.users_file",
                    f.display(),
                    e.to_string().replace("zenoh config `users_file`: ", ""),
                )
            })?;
        }
        match (&self.user, &self.password_file) {
            (Some(_), None) => {
                return Err(ConfigError::new(
                    "access.password_file",
                    "(missing)",
                    "access.user needs a password file",
                ));
            }
            (None, Some(_)) => {
                return Err(ConfigError::new(
                    "access.user",
                    "(missing)",
                    "access.password_file needs a user name",
                ));
            }
            (Some(_), Some(_)) => {
                self.credentials(config)?;
            }
            (None, None) => {}
        }
        if let Some(t) = &self.tls {
            for (key, p) in [
                ("access.tls.ca_file", &t.ca_file),
                ("access.tls.certificate_file", &t.certificate_file),
                ("access.tls.private_key_file", &t.private_key_file),
            ] {
                if !config.resolve(p).is_file() {
                    return Err(ConfigError::new(key, p.display(), "a readable PEM file"));
                }
            }
            if !symoflow_drivers::zenoh::TLS_BUILT {
                return Err(ConfigError::new(
                    "access.tls",
                    "(set)",
                    "this build has no TLS transport: build symoflow with `--features tls`",
                ));
            }
        }
        self.rules(config)?.validate().map_err(|e| {
            let text = e.to_string();
            ConfigError::new("access", "(rules)", text)
        })?;
        Ok(())
    }

    fn credentials(&self, config: &DaemonConfig) -> Result<Option<UserPassword>, ConfigError> {
        let (Some(user), Some(file)) = (&self.user, &self.password_file) else {
            return Ok(None);
        };
        let path = config.resolve(file);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| ConfigError::new("access.password_file", path.display(), e.to_string()))?;
        let password = text.lines().next().unwrap_or("").trim_end().to_owned();
        if password.is_empty() {
            return Err(ConfigError::new(
                "access.password_file",
                path.display(),
                "its first line (the password) is empty",
            ));
        }
        Ok(Some(UserPassword {
            user: user.clone(),
            password,
        }))
    }

    /// The zenoh rules: the listed publishers per input key, and the daemon's outputs
    /// read-only.
    pub fn rules(&self, config: &DaemonConfig) -> Result<AccessControl, ConfigError> {
        let subjects = |key: &str, list: &[String]| -> Result<Vec<Subject>, ConfigError> {
            list.iter()
                .enumerate()
                .map(|(i, s)| {
                    s.parse()
                        .map_err(|e: symoflow_drivers::zenoh::SubjectError| {
                            ConfigError::new(
                                &format!("access.{key}[{i}]"),
                                format!("{s:?}"),
                                subject_help(e.why),
                            )
                        })
                })
                .collect()
        };
        let mut rules = vec![
            AccessRule {
                name: "partner".into(),
                key_exprs: vec![config.partner.key.clone()],
                publishers: subjects("partner", &self.partner)?,
            },
            AccessRule {
                name: "prompt".into(),
                key_exprs: vec![config.key_for(&config.model.prompt_key)],
                publishers: subjects("prompt", &self.prompt)?,
            },
            AccessRule {
                name: "estop".into(),
                key_exprs: vec![config.key_for(crate::safety::socket::ESTOP_KEY)],
                publishers: subjects("estop", &self.estop)?,
            },
        ];
        let mut read_only = vec![config.key_for(&config.telemetry.status_key)];
        if let Some(g) = zenoh_robot_keys(config) {
            let keys = |r: Result<String, _>| {
                r.map_err(|e: symoflow_drivers::zenoh::ZenohError| {
                    ConfigError::new("driver.namespace", "(keys)", e.to_string())
                })
            };
            rules.push(AccessRule {
                name: "robot".into(),
                key_exprs: vec![keys(g.feedback_key())?],
                publishers: subjects("robot", &self.robot)?,
            });
            read_only.push(keys(g.command_key())?);
            read_only.push(keys(g.validity_key())?);
        }
        Ok(AccessControl { rules, read_only })
    }

    fn apply(&self, config: &DaemonConfig, s: &mut ZenohSessionConfig) -> Result<(), ConfigError> {
        s.users_file = self.users_file.as_ref().map(|f| config.resolve(f));
        s.auth = self.credentials(config)?;
        s.access = Some(self.rules(config)?);
        s.tls = self.tls.as_ref().map(|t| TlsSettings {
            ca_file: config.resolve(&t.ca_file),
            certificate_file: config.resolve(&t.certificate_file),
            private_key_file: config.resolve(&t.private_key_file),
            mutual: t.mutual,
        });
        Ok(())
    }
}

/// The zenoh robot's key layout, when the driver is `zenoh`.
fn zenoh_robot_keys(config: &DaemonConfig) -> Option<ZenohGroupConfig> {
    let DriverSection::Zenoh {
        namespace,
        encoding,
        ..
    } = &config.driver
    else {
        return None;
    };
    let mut g = ZenohGroupConfig::new(vec![], ZenohSessionConfig::default());
    g.namespace = namespace.clone();
    g.encoding = match encoding {
        JointEncodingKey::Cdr => symoflow_drivers::zenoh::JointStateEncoding::Cdr,
        JointEncodingKey::Compact => symoflow_drivers::zenoh::JointStateEncoding::Compact,
    };
    Some(g)
}

impl DaemonConfig {
    /// The session settings for one of the daemon's zenoh sections, with `[access]`'s
    /// authentication, rules and TLS.
    pub fn zenoh_session(&self, section: &ZenohSection) -> Result<ZenohSessionConfig, ConfigError> {
        let mut s = section.session();
        if let Some(a) = &self.access {
            a.apply(self, &mut s)?;
        }
        Ok(s)
    }

    /// Endpoints that accept links from beyond this machine while nothing says who may
    /// publish: a warning for the log and `check-config`.
    pub fn open_endpoints(&self) -> Vec<String> {
        if self.access.is_some() {
            return Vec::new();
        }
        let mut sections = vec![&self.telemetry.zenoh, &self.partner.zenoh];
        if let DriverSection::Zenoh { session, .. } = &self.driver {
            sections.push(session);
        }
        let mut out: Vec<String> = sections
            .into_iter()
            .flat_map(|s| s.listen.iter())
            .filter(|e| !is_loopback_endpoint(e))
            .cloned()
            .collect();
        out.sort();
        out.dedup();
        out
    }
}

/// `tcp/127.0.0.1:7447`, `tcp/[::1]:7447`, `tcp/localhost:7447`.
fn is_loopback_endpoint(e: &str) -> bool {
    let Some((_, addr)) = e.split_once('/') else {
        return false;
    };
    let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host == "localhost"
        || host
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_endpoints_are_told_apart() {
        assert!(is_loopback_endpoint("tcp/127.0.0.1:7447"));
        assert!(is_loopback_endpoint("tcp/[::1]:7447"));
        assert!(is_loopback_endpoint("tcp/localhost:7447"));
        assert!(!is_loopback_endpoint("tcp/0.0.0.0:7447"));
        assert!(!is_loopback_endpoint("tcp/192.168.1.5:7447"));
    }
}
