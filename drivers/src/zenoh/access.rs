//! Who may publish on a session's keys: zenoh's own access control (ACL), user / password
//! authentication, TLS, and the count of what the ACL refused.
//!
//! [`AccessControl`] names, per group of key expressions, the subjects that may publish
//! there; every other peer's `put` / `delete` on those keys is refused by zenoh before it
//! reaches a subscriber. Read-only keys (a status topic, the commands this node sends) may
//! be published by nobody but this node. Remote queries of the admin space are refused.
//!
//! It becomes zenoh's `access_control` config with the default permission `allow` and deny
//! rules only: a peer matches the wildcard subject, which is denied every protected key, and
//! the subjects it authenticates as, each denied the keys it is not listed for. zenoh allows
//! a message when any matching subject allows it, so a listed peer may publish on exactly
//! its own keys. (An `allow` rule under a `deny` default cannot express "everything but
//! these keys", which the rest of the traffic needs.)
//!
//! A subject is `user:NAME` (zenoh user / password authentication: the listener's
//! `users_file` holds `user:password` lines, and a peer that does not present a valid pair
//! cannot open a link at all), `cert:COMMON_NAME` (TLS with client certificates, the
//! `tls` cargo feature), `interface:NAME` (the network interface the link uses) or
//! `zid:HEX` (a zenoh id: claimed by the peer itself and authenticated by nothing, so only
//! for tests and prototypes, as zenoh's own documentation says).
//!
//! Refusals are counted by zenoh (its `stats` feature) and read back from the session's own
//! admin space ([`access_refusals`]), per remote peer, including peers that have left.
//! The ACL acts on the links of this session: behind a zenoh router (`client` mode) every
//! message arrives over the router's link, so the router must carry the rules
//! ([`AccessControl::to_json5`] prints them for its config file).

use std::collections::BTreeMap;
use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use std::time::Duration;

use ::zenoh::Wait as _;
use ::zenoh::key_expr::KeyExpr;
use ::zenoh::{Config, Session};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::session::ZenohError;

/// Who a rule lets publish: the identity zenoh established for a link.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Subject {
    /// A user that authenticated with zenoh's user / password exchange.
    User(String),
    /// The common name of a TLS client certificate (mutual TLS).
    Cert(String),
    /// The local network interface the link runs over (`lo`, `eth0`).
    Interface(String),
    /// A zenoh id (unauthenticated: tests and prototypes only).
    Zid(String),
}

impl Subject {
    fn kind(&self) -> &'static str {
        match self {
            Self::User(_) => "user",
            Self::Cert(_) => "cert",
            Self::Interface(_) => "interface",
            Self::Zid(_) => "zid",
        }
    }

    fn value(&self) -> &str {
        match self {
            Self::User(v) | Self::Cert(v) | Self::Interface(v) | Self::Zid(v) => v,
        }
    }

    /// The zenoh ACL subject entry (without its id).
    fn zenoh_fields(&self) -> (&'static str, &str) {
        let field = match self {
            Self::User(_) => "usernames",
            Self::Cert(_) => "cert_common_names",
            Self::Interface(_) => "interfaces",
            Self::Zid(_) => "zids",
        };
        (field, self.value())
    }
}

impl fmt::Display for Subject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind(), self.value())
    }
}

/// A subject string that is not `user:`, `cert:`, `interface:` or `zid:` followed by a name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{text}` is not a subject: write user:NAME, cert:COMMON_NAME, interface:NAME or zid:HEX ({why})"
)]
pub struct SubjectError {
    pub text: String,
    pub why: &'static str,
}

impl FromStr for Subject {
    type Err = SubjectError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let err = |why| SubjectError {
            text: text.to_owned(),
            why,
        };
        let (kind, value) = text.split_once(':').ok_or_else(|| err("no `kind:`"))?;
        if value.is_empty() {
            return Err(err("the name is empty"));
        }
        if value
            .chars()
            .any(|c| c.is_control() || c == '"' || c == '\\')
        {
            return Err(err(
                "the name holds a quote, a backslash or a control character",
            ));
        }
        match kind {
            "user" => Ok(Self::User(value.to_owned())),
            "cert" => Ok(Self::Cert(value.to_owned())),
            "interface" => Ok(Self::Interface(value.to_owned())),
            "zid" => {
                if value.len() > 32 || !value.chars().all(|c| c.is_ascii_hexdigit()) {
                    return Err(err("a zenoh id is 1 to 32 hexadecimal digits"));
                }
                Ok(Self::Zid(value.to_ascii_lowercase()))
            }
            _ => Err(err("unknown kind")),
        }
    }
}

impl TryFrom<String> for Subject {
    type Error = SubjectError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Subject> for String {
    fn from(s: Subject) -> Self {
        s.to_string()
    }
}

/// Keys only the listed subjects may publish on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AccessRule {
    /// What the keys carry (`partner`, `prompt`, `estop`): names the rule in zenoh's config
    /// and in errors.
    pub name: String,
    /// zenoh key expressions.
    pub key_exprs: Vec<String>,
    /// Who may `put` / `delete` there; empty: nobody.
    pub publishers: Vec<Subject>,
}

/// The access rules of one session.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccessControl {
    pub rules: Vec<AccessRule>,
    /// Keys no peer may publish on (this node's own output).
    pub read_only: Vec<String>,
}

const WILDCARD: &str = "everyone";
const READ_ONLY: &str = "read-only";
const ADMIN: &str = "admin-space";
const NOTHING: &str = "nothing-denied";

impl AccessControl {
    /// Static validation, naming the rule and the offending value.
    pub fn validate(&self) -> Result<(), ZenohError> {
        let mut names = std::collections::BTreeSet::new();
        for r in &self.rules {
            let key = format!("access.{}", r.name);
            if r.name.is_empty()
                || !r
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(ZenohError::Config {
                    key,
                    message: "a rule name is letters, digits, `_` and `-`".into(),
                });
            }
            if r.name == READ_ONLY || r.name == ADMIN || r.name == NOTHING {
                return Err(ZenohError::Config {
                    key,
                    message: "this rule name is reserved".into(),
                });
            }
            if !names.insert(r.name.as_str()) {
                return Err(ZenohError::Config {
                    key,
                    message: "two rules have this name".into(),
                });
            }
            if r.key_exprs.is_empty() {
                return Err(ZenohError::Config {
                    key,
                    message: "the rule names no key".into(),
                });
            }
            check_key_exprs(&key, &r.key_exprs)?;
        }
        check_key_exprs("access.read_only", &self.read_only)?;
        Ok(())
    }

    /// Every distinct subject any rule lists, in a stable order.
    fn subjects(&self) -> Vec<&Subject> {
        let mut all: Vec<&Subject> = self.rules.iter().flat_map(|r| &r.publishers).collect();
        all.sort();
        all.dedup();
        all
    }

    /// zenoh's `access_control` object.
    pub fn to_zenoh_value(&self) -> Value {
        let deny = |id: String, messages: &[&str], keys: &[String]| {
            json!({
                "id": id,
                "permission": "deny",
                "flows": ["ingress"],
                "messages": messages,
                "key_exprs": keys,
            })
        };
        let rule_id = |name: &str| {
            if name == ADMIN {
                format!("deny-query-{name}")
            } else {
                format!("deny-put-{name}")
            }
        };
        let mut rules: Vec<Value> = self
            .rules
            .iter()
            .map(|r| deny(rule_id(&r.name), &["put", "delete"], &r.key_exprs))
            .collect();
        // Every subject is denied the read-only keys and remote queries of the admin space
        // (its metrics and links are this node's own business).
        let mut always = vec![rule_id(ADMIN)];
        rules.push(deny(rule_id(ADMIN), &["query"], &["@/**".to_owned()]));
        if !self.read_only.is_empty() {
            rules.push(deny(
                rule_id(READ_ONLY),
                &["put", "delete"],
                &self.read_only,
            ));
            always.push(rule_id(READ_ONLY));
        }

        let mut subjects = vec![json!({ "id": WILDCARD })];
        let mut wildcard_rules: Vec<String> = self.rules.iter().map(|r| rule_id(&r.name)).collect();
        wildcard_rules.extend(always.iter().cloned());
        let mut policies = vec![json!({
            "id": format!("policy-{WILDCARD}"),
            "rules": wildcard_rules,
            "subjects": [WILDCARD],
        })];
        for s in self.subjects() {
            let id = s.to_string();
            let (field, value) = s.zenoh_fields();
            subjects.push(json!({ "id": id, field: [value] }));
            let mut denied: Vec<String> = self
                .rules
                .iter()
                .filter(|r| !r.publishers.contains(s))
                .map(|r| rule_id(&r.name))
                .collect();
            denied.extend(always.iter().cloned());
            policies.push(json!({
                "id": format!("policy-{id}"),
                "rules": denied,
                "subjects": [id],
            }));
        }
        json!({
            "enabled": true,
            "default_permission": "allow",
            "rules": rules,
            "subjects": subjects,
            "policies": policies,
        })
    }

    /// The `access_control` section as text for a zenoh router's config file.
    pub fn to_json5(&self) -> String {
        let v = json!({ "access_control": self.to_zenoh_value() });
        serde_json::to_string_pretty(&v).unwrap_or_default()
    }
}

fn check_key_exprs(key: &str, exprs: &[String]) -> Result<(), ZenohError> {
    for e in exprs {
        if let Err(err) = KeyExpr::try_from(e.as_str()) {
            return Err(ZenohError::Config {
                key: key.to_owned(),
                message: format!("`{e}` is not a zenoh key expression: {err}"),
            });
        }
    }
    Ok(())
}

/// This node's own name and password towards peers that require user / password
/// authentication.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UserPassword {
    pub user: String,
    #[serde(skip_serializing)]
    pub password: String,
}

impl fmt::Debug for UserPassword {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("UserPassword")
            .field("user", &self.user)
            .field("password", &"<hidden>")
            .finish()
    }
}

/// TLS for `tls/` endpoints: the certificate authority that signs the peers' certificates,
/// this node's certificate and key, and whether peers must present one (mutual TLS, which
/// makes `cert:` subjects possible). Needs the `tls` cargo feature.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSettings {
    pub ca_file: PathBuf,
    pub certificate_file: PathBuf,
    pub private_key_file: PathBuf,
    #[serde(default = "default_true")]
    pub mutual: bool,
}

fn default_true() -> bool {
    true
}

/// Whether this build links zenoh's TLS transport.
pub const TLS_BUILT: bool = cfg!(feature = "tls");

/// Writes the authentication, TLS and access control settings into a zenoh config.
pub(crate) fn apply(
    c: &mut Config,
    auth: Option<&UserPassword>,
    users_file: Option<&PathBuf>,
    access: Option<&AccessControl>,
    tls: Option<&TlsSettings>,
) -> Result<(), ZenohError> {
    let mut settings: Vec<(&str, String)> = Vec::new();
    let quoted = |s: &str| serde_json::to_string(s).unwrap_or_default();
    let path = |p: &PathBuf| quoted(&p.to_string_lossy());
    if let Some(a) = auth {
        if a.user.is_empty() || a.user.contains(':') || a.user.chars().any(char::is_control) {
            return Err(ZenohError::Config {
                key: "auth.user".into(),
                message: "must be non-empty, with no `:` and no control character".into(),
            });
        }
        // The listener's users file trims each password: so must we.
        if a.password.trim().is_empty() || a.password.chars().any(char::is_control) {
            return Err(ZenohError::Config {
                key: "auth.password".into(),
                message: "must be non-empty, with no control character".into(),
            });
        }
        settings.push(("transport/auth/usrpwd/user", quoted(&a.user)));
        settings.push(("transport/auth/usrpwd/password", quoted(a.password.trim())));
    }
    if let Some(f) = users_file {
        check_users_file(f)?;
        settings.push(("transport/auth/usrpwd/dictionary_file", path(f)));
    }
    if let Some(t) = tls {
        if !TLS_BUILT {
            return Err(ZenohError::Config {
                key: "tls".into(),
                message: "this build has no TLS transport: build with `--features tls`".into(),
            });
        }
        for (key, p) in [
            ("tls.ca_file", &t.ca_file),
            ("tls.certificate_file", &t.certificate_file),
            ("tls.private_key_file", &t.private_key_file),
        ] {
            if !p.is_file() {
                return Err(ZenohError::Config {
                    key: key.into(),
                    message: format!("{} is not a readable file", p.display()),
                });
            }
        }
        settings.extend([
            ("transport/link/tls/root_ca_certificate", path(&t.ca_file)),
            (
                "transport/link/tls/listen_certificate",
                path(&t.certificate_file),
            ),
            (
                "transport/link/tls/listen_private_key",
                path(&t.private_key_file),
            ),
            (
                "transport/link/tls/connect_certificate",
                path(&t.certificate_file),
            ),
            (
                "transport/link/tls/connect_private_key",
                path(&t.private_key_file),
            ),
            ("transport/link/tls/enable_mtls", t.mutual.to_string()),
        ]);
    }
    if let Some(a) = access {
        a.validate()?;
        settings.push(("access_control", a.to_zenoh_value().to_string()));
        // The refusal counters are read back from the session's own admin space.
        settings.push(("adminspace/enabled", "true".into()));
    }
    for (key, value) in settings {
        c.insert_json5(key, &value)
            .map_err(|e| ZenohError::Config {
                key: key.into(),
                message: e.to_string(),
            })?;
    }
    Ok(())
}

/// A users file: `user:password` per line, blank lines ignored. zenoh's own message for a
/// bad file does not say which line.
pub fn check_users_file(path: &PathBuf) -> Result<(), ZenohError> {
    let err = |message: String| ZenohError::Config {
        key: "users_file".into(),
        message: format!("{}: {message}", path.display()),
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let mut users = 0;
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match line.split_once(':') {
            Some((u, p)) if !u.is_empty() && !p.is_empty() => users += 1,
            _ => {
                return Err(err(format!(
                    "line {}: not `user:password` (both non-empty)",
                    i + 1
                )));
            }
        }
    }
    if users == 0 {
        return Err(err("names no user".into()));
    }
    Ok(())
}

/// What the access control refused so far, per remote peer (its certificate's common name
/// where TLS gave one, else its zenoh id).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Refusals {
    pub total: u64,
    pub by_peer: BTreeMap<String, u64>,
}

/// Reads the access control's refusal counters from the session's admin space (needs the
/// access control set on the session, which enables its admin space).
pub fn access_refusals(session: &Session, timeout: Duration) -> Result<Refusals, ZenohError> {
    let selector = format!(
        "@/{}/**/metrics?per_key=false;per_link=false;disconnected=true;compression=false;descriptors=false",
        session.zid()
    );
    let replies = session
        .get(selector)
        .timeout(timeout)
        .wait()
        .map_err(|source| ZenohError::Session {
            operation: "query metrics",
            source,
        })?;
    let mut out = Refusals::default();
    let mut answered = false;
    while let Ok(reply) = replies.recv() {
        let Ok(sample) = reply.result() else { continue };
        answered = true;
        let text = sample.payload().to_bytes();
        let r = parse_refusals(&String::from_utf8_lossy(&text));
        out.total += r.total;
        for (peer, n) in r.by_peer {
            *out.by_peer.entry(peer).or_insert(0) += n;
        }
    }
    if !answered {
        return Err(ZenohError::Config {
            key: "access".into(),
            message: "the session's admin space did not answer (is access control set?)".into(),
        });
    }
    Ok(out)
}

/// The refused-message counts in zenoh's OpenMetrics text: the `_count` of the ingress
/// dropped-payload histograms with `reason="access-control"`, in all (summed over message
/// kinds and priorities) and per remote transport (its certificate's common name where it
/// has one, else its zenoh id; connected and disconnected alike).
pub fn parse_refusals(metrics: &str) -> Refusals {
    const TOTAL: &str = "zenoh_rx_network_message_dropped_payload_bytes_count{";
    const PER_PEER: &str = "zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{";
    let mut out = Refusals::default();
    for line in metrics.lines() {
        let (per_peer, rest) = if let Some(r) = line.strip_prefix(TOTAL) {
            (false, r)
        } else if let Some(r) = line.strip_prefix(PER_PEER) {
            (true, r)
        } else {
            continue;
        };
        let Some((labels, value)) = rest.rsplit_once('}') else {
            continue;
        };
        if label(labels, "reason") != Some("access-control") {
            continue;
        }
        let Ok(n) = value.trim().parse::<u64>() else {
            continue;
        };
        if per_peer {
            let peer = label(labels, "remote_cn")
                .filter(|cn| !cn.is_empty())
                .or_else(|| label(labels, "remote_zid"))
                .unwrap_or("unknown");
            *out.by_peer.entry(peer.to_owned()).or_insert(0) += n;
        } else {
            out.total += n;
        }
    }
    out
}

/// One label's value in an OpenMetrics label set `a="x",b="y"` (values here hold no quotes).
fn label<'a>(labels: &'a str, name: &str) -> Option<&'a str> {
    labels.split(',').find_map(|kv| {
        let (k, v) = kv.split_once('=')?;
        (k.trim() == name).then(|| v.trim().trim_matches('"'))
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn subjects_parse_and_print() {
        for s in ["user:mocap", "cert:robot.lab", "interface:lo", "zid:a1b2"] {
            let p: Subject = s.parse().unwrap();
            assert_eq!(p.to_string(), s);
        }
        assert_eq!(
            "zid:A1B2".parse::<Subject>().unwrap(),
            Subject::Zid("a1b2".into())
        );
        for bad in ["mocap", "user:", "group:x", "zid:xyz", "user:a\"b"] {
            let e = bad.parse::<Subject>().unwrap_err();
            assert!(e.to_string().contains(bad), "{e}");
        }
    }

    fn sample() -> AccessControl {
        AccessControl {
            rules: vec![
                AccessRule {
                    name: "partner".into(),
                    key_exprs: vec!["symoflow/partner/skeleton".into()],
                    publishers: vec!["user:mocap".parse().unwrap()],
                },
                AccessRule {
                    name: "estop".into(),
                    key_exprs: vec!["symoflow/g1/estop".into()],
                    publishers: vec![
                        "user:mocap".parse().unwrap(),
                        "user:operator".parse().unwrap(),
                    ],
                },
            ],
            read_only: vec!["symoflow/g1/status".into()],
        }
    }

    #[test]
    fn each_subject_is_denied_exactly_the_rules_it_is_not_listed_for() {
        let v = sample().to_zenoh_value();
        let policies = v["policies"].as_array().unwrap();
        let rules_of = |subject_field: &str, name: &str| -> Vec<String> {
            let id = v["subjects"]
                .as_array()
                .unwrap()
                .iter()
                .find(|s| s[subject_field][0] == name)
                .map(|s| s["id"].as_str().unwrap().to_owned())
                .unwrap();
            let p = policies
                .iter()
                .find(|p| p["subjects"][0] == id.as_str())
                .unwrap();
            p["rules"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r.as_str().unwrap().to_owned())
                .collect()
        };
        let mocap = rules_of("usernames", "mocap");
        assert!(!mocap.iter().any(|r| r == "deny-put-partner"));
        assert!(!mocap.iter().any(|r| r == "deny-put-estop"));
        assert!(mocap.iter().any(|r| r == "deny-put-read-only"));
        let operator = rules_of("usernames", "operator");
        assert!(operator.iter().any(|r| r == "deny-put-partner"));
        assert!(!operator.iter().any(|r| r == "deny-put-estop"));
        let everyone = &policies[0];
        assert_eq!(everyone["subjects"][0], WILDCARD);
        assert_eq!(everyone["rules"].as_array().unwrap().len(), 4);
        assert_eq!(v["default_permission"], "allow");
    }

    #[test]
    fn the_generated_acl_is_accepted_by_zenoh() {
        let mut c = Config::default();
        apply(&mut c, None, None, Some(&sample()), None).unwrap();
        assert!(
            c.get_json("access_control/enabled")
                .unwrap()
                .contains("true")
        );
    }

    #[test]
    fn bad_rules_name_the_rule() {
        let mut a = sample();
        a.rules[1].key_exprs = vec!["a//b".into()];
        let e = a.validate().unwrap_err().to_string();
        assert!(e.contains("access.estop") && e.contains("a//b"), "{e}");
        let mut a = sample();
        a.rules[1].name = "partner".into();
        assert!(a.validate().unwrap_err().to_string().contains("two rules"));
    }

    #[test]
    fn refusals_are_read_from_openmetrics_text() {
        // Lines as zenoh 1.10.2 writes them (labels shortened).
        let text = r#"zenoh_rx_network_message_dropped_payload_bytes_sum{local_id="aa",priority="data",message="put",protocol="",reason="access-control"} 188.0
zenoh_rx_network_message_dropped_payload_bytes_count{local_id="aa",priority="data",message="put",protocol="",reason="access-control"} 16
zenoh_rx_network_message_dropped_payload_bytes_count{local_id="aa",priority="data",message="query",protocol="",reason="access-control"} 1
zenoh_rx_network_message_dropped_payload_bytes_count{local_id="aa",priority="data",message="put",protocol="",reason="congestion"} 9
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="aa",message="put",reason="access-control",remote_zid="bb",remote_cn="",disconnected="false"} 13
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="aa",message="put",reason="access-control",remote_zid="bb",remote_cn="",disconnected="true"} 1
zenoh_rx_network_message_dropped_payload_per_transport_bytes_bucket{local_id="aa",le="32.0",reason="access-control",remote_zid="bb",remote_cn=""} 13
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="aa",message="put",reason="access-control",remote_zid="dd",remote_cn="mocap-pc",disconnected="false"} 3
zenoh_rx_network_message_dropped_payload_per_transport_bytes_count{local_id="aa",message="put",reason="congestion",remote_zid="ee",remote_cn="",disconnected="false"} 4
"#;
        let r = parse_refusals(text);
        assert_eq!(r.total, 17);
        assert_eq!(
            r.by_peer.into_iter().collect::<Vec<_>>(),
            vec![("bb".to_owned(), 14), ("mocap-pc".to_owned(), 3)]
        );
    }

    #[test]
    fn users_files_name_the_bad_line() {
        let dir = std::env::temp_dir().join(format!("symoflow-users-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("users");
        std::fs::write(&f, "mocap:secret\n\nbroken\n").unwrap();
        let e = check_users_file(&f).unwrap_err().to_string();
        assert!(e.contains("line 3"), "{e}");
        std::fs::write(&f, "mocap:secret\n").unwrap();
        check_users_file(&f).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_password_never_reaches_debug_output() {
        let a = UserPassword {
            user: "mocap".into(),
            password: "hunter2".into(),
        };
        assert!(!format!("{a:?}").contains("hunter2"));
    }
}
