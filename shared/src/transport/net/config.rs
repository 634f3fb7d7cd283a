//! A zenoh session's configuration for one end of a loop: peer mode, no
//! router, no multicast scouting, the endpoints given (no zenoh default
//! listener), and either mutual TLS with access control by role (the peer's
//! certificate name may do what the peer's role does on the loop's keys,
//! nothing more; every endpoint, from the flags or a file, `tls/`) or an
//! explicit `--insecure`.

use std::path::PathBuf;
use std::str::FromStr as _;

use zenoh::config::EndPoint;
use zenoh::Config;

use super::super::{ConnectError, Role};

/// Certificates of one end: the CA both trust, its own certificate and key
/// (PEM), and the common name the peer's certificate must carry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TlsFiles {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
    pub peer_name: String,
}

/// How one end reaches the other across the network.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct NetOptions {
    /// A zenoh configuration file (JSON5) to start from.
    pub config_file: Option<PathBuf>,
    /// Endpoints to connect to (`tls/host:port`, `tcp/host:port`).
    pub connect: Vec<String>,
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    pub tls: Option<TlsFiles>,
    /// Run without TLS: anyone who reaches the port can command the plant.
    pub insecure: bool,
}

fn bad(what: &'static str, detail: impl std::fmt::Display) -> ConnectError {
    ConnectError::Zenoh {
        what,
        detail: detail.to_string(),
    }
}

fn json_string(text: &str) -> String {
    let escaped: String = text
        .chars()
        .flat_map(|c| match c {
            '"' => vec!['\\', '"'],
            '\\' => vec!['\\', '\\'],
            c => vec![c],
        })
        .collect();
    format!("\"{escaped}\"")
}

fn json_list(items: &[String]) -> String {
    let items: Vec<String> = items.iter().map(|s| json_string(s)).collect();
    format!("[{}]", items.join(","))
}

fn set(config: &mut Config, key: &'static str, json: &str) -> Result<(), ConnectError> {
    config
        .insert_json5(key, json)
        .map_err(|e| bad(key, format!("{json}: {e}")))
}

impl NetOptions {
    /// The session configuration of the `role` end of the loop `loop_name`.
    pub fn session_config(&self, loop_name: &str, role: Role) -> Result<Config, ConnectError> {
        let mut config = match &self.config_file {
            Some(path) => Config::from_file(path)
                .map_err(|e| bad("--zenoh-config", format!("{}: {e}", path.display())))?,
            None => Config::default(),
        };
        // zenoh's own listener (a peer's `tcp/[::]:0` on every interface) is
        // what `Config::default()` holds, so a file without listen endpoints
        // has it too: such a file listens on the flags' endpoints only.
        let file_listens = self.config_file.is_some()
            && endpoints_json(&config, "listen")? != endpoints_json(&Config::default(), "listen")?;
        set(&mut config, "mode", "\"peer\"")?;
        // The two ends find each other by their endpoints only.
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(&mut config, "scouting/gossip/enabled", "false")?;
        // zenoh 1.10's open() can miss its start conditions and wait out
        // the whole scouting delay (500 ms) with the link already up.
        set(&mut config, "scouting/delay", "100")?;
        // The flags' endpoints replace the file's when given.
        if !self.listen.is_empty() || !file_listens {
            set(&mut config, "listen/endpoints", &json_list(&self.listen))?;
        }
        if self.config_file.is_none() || !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", &json_list(&self.connect))?;
        }
        // Several pooled receive buffers instead of one (TCP loopback's MTU
        // is 64 KiB): a sample kept by the receiver would otherwise make the
        // next one allocate a fresh 64 KiB buffer.
        set(&mut config, "transport/link/rx/buffer_size", "524288")?;
        match (&self.tls, self.insecure) {
            (Some(tls), _) => {
                // What zenoh will open, read back from the configuration
                // (the flags' or the file's), not the flags alone.
                for (kind, flags) in [("listen", &self.listen), ("connect", &self.connect)] {
                    let source = match (&self.config_file, flags.is_empty()) {
                        (Some(path), true) => format!("from {}", path.display()),
                        _ => format!("from --{kind}"),
                    };
                    for endpoint in endpoints(&config, kind)? {
                        check_tls_endpoint(kind, &endpoint, &source)?;
                    }
                }
                for (flag, path) in [
                    ("--tls-ca", &tls.ca),
                    ("--tls-cert", &tls.cert),
                    ("--tls-key", &tls.key),
                ] {
                    if !path.is_file() {
                        return Err(bad(
                            "TLS",
                            format!("{flag} {}: no such file", path.display()),
                        ));
                    }
                }
                let path = |p: &PathBuf| json_string(&p.display().to_string());
                set(
                    &mut config,
                    "transport/link/tls/root_ca_certificate",
                    &path(&tls.ca),
                )?;
                set(
                    &mut config,
                    "transport/link/tls/listen_certificate",
                    &path(&tls.cert),
                )?;
                set(
                    &mut config,
                    "transport/link/tls/listen_private_key",
                    &path(&tls.key),
                )?;
                set(
                    &mut config,
                    "transport/link/tls/connect_certificate",
                    &path(&tls.cert),
                )?;
                set(
                    &mut config,
                    "transport/link/tls/connect_private_key",
                    &path(&tls.key),
                )?;
                set(&mut config, "transport/link/tls/enable_mtls", "true")?;
                set(
                    &mut config,
                    "access_control",
                    &access_control(loop_name, role, &tls.peer_name),
                )?;
            }
            (None, true) => {}
            (None, false) => {
                return Err(bad(
                    "security",
                    "no TLS configured: give --tls-ca, --tls-cert and --tls-key (mutual TLS, \
                     tls/ endpoints), or --insecure to run without (anyone who reaches the \
                     port could command the plant)",
                ))
            }
        }
        Ok(config)
    }
}

/// `listen/endpoints` or `connect/endpoints` as zenoh holds them (JSON).
fn endpoints_json(config: &Config, kind: &'static str) -> Result<String, ConnectError> {
    config
        .get_json(&format!("{kind}/endpoints"))
        .map_err(|e| bad("configuration", format!("{kind}/endpoints: {e}")))
}

/// Every endpoint zenoh would listen on or connect to (`kind`), whatever
/// the shape: a list, a map per mode (`{peer: [...], router: [...]}`),
/// groups of locators (`{strategy, locators: [...]}`).
fn endpoints(config: &Config, kind: &'static str) -> Result<Vec<String>, ConnectError> {
    fn walk(value: &serde_json::Value, out: &mut Vec<String>) {
        match value {
            serde_json::Value::String(s) => out.push(s.clone()),
            serde_json::Value::Array(items) => items.iter().for_each(|v| walk(v, out)),
            serde_json::Value::Object(map) => match map.get("locators") {
                Some(locators) => walk(locators, out),
                None => map.values().for_each(|v| walk(v, out)),
            },
            _ => {}
        }
    }
    let text = endpoints_json(config, kind)?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| bad("configuration", format!("{kind}/endpoints {text}: {e}")))?;
    let mut out = Vec::new();
    walk(&value, &mut out);
    Ok(out)
}

/// Link options an endpoint may carry after `#` that would replace this
/// process's TLS settings (zenoh lets an endpoint's own options win).
const TLS_OVERRIDES: [&str; 7] = [
    "root_ca_certificate",
    "listen_private_key",
    "listen_certificate",
    "connect_private_key",
    "connect_certificate",
    "enable_mtls",
    "verify_name_on_connect",
];

/// With TLS configured: `endpoint` (from `source`) must be `tls/` and keep
/// the process's certificates and mutual TLS.
fn check_tls_endpoint(kind: &str, endpoint: &str, source: &str) -> Result<(), ConnectError> {
    let parsed = EndPoint::from_str(endpoint).map_err(|e| {
        bad(
            "endpoint",
            format!("{kind} endpoint `{endpoint}` ({source}): {e}"),
        )
    })?;
    if parsed.protocol().as_str() != "tls" {
        return Err(bad(
            "endpoint",
            format!(
                "{kind} endpoint `{endpoint}` ({source}) is not a tls/ endpoint, but TLS is \
                 configured: a plain endpoint would let anyone in"
            ),
        ));
    }
    let config = parsed.config();
    let overriding = config
        .iter()
        .find(|(key, _)| TLS_OVERRIDES.iter().any(|o| key.starts_with(o)));
    if let Some((key, _)) = overriding {
        return Err(bad(
            "endpoint",
            format!(
                "{kind} endpoint `{endpoint}` ({source}) sets `{key}` after `#`, which would \
                 replace this process's certificates or mutual TLS"
            ),
        ));
    }
    Ok(())
}

/// What one role's session sends on the loop's keys (below `ctc/<loop>/`):
/// messages and the keys they may carry.
fn role_acts(role: Role) -> [(&'static [&'static str], &'static str); 5] {
    match role {
        Role::Plant => [
            (&["put"], "state"),
            (&["declare_queryable", "reply"], "handshake"),
            (&["declare_subscriber"], "command"),
            (&["liveliness_token"], "peer/plant/*"),
            (
                &["declare_liveliness_subscriber", "liveliness_query"],
                "peer/controller/*",
            ),
        ],
        Role::Controller => [
            (&["put"], "command"),
            (&["query"], "handshake"),
            (&["declare_subscriber"], "state"),
            (&["liveliness_token"], "peer/controller/*"),
            (
                &["declare_liveliness_subscriber", "liveliness_query"],
                "peer/plant/*",
            ),
        ],
    }
}

/// Deny by default; the one subject is the peer's certificate name, which
/// may send (ingress) what the peer's role sends and receive (egress) what
/// this role sends, on this loop's keys; nothing else, and a certificate of
/// any other name nothing at all.
fn access_control(loop_name: &str, role: Role, peer_name: &str) -> String {
    let peer_role = match role {
        Role::Plant => Role::Controller,
        Role::Controller => Role::Plant,
    };
    let mut rules = Vec::new();
    let mut ids = Vec::new();
    for (who, flow) in [(role, "egress"), (peer_role, "ingress")] {
        for (i, (messages, key)) in role_acts(who).iter().enumerate() {
            let id = format!("{}-{i}", who.key());
            let messages: Vec<String> = messages.iter().map(|m| m.to_string()).collect();
            rules.push(format!(
                r#"{{ id: "{id}", messages: {}, flows: ["{flow}"], permission: "allow", key_exprs: {} }}"#,
                json_list(&messages),
                json_list(&[format!("ctc/{loop_name}/{key}")]),
            ));
            ids.push(id);
        }
    }
    format!(
        r#"{{
  enabled: true,
  default_permission: "deny",
  rules: [{rules}],
  subjects: [{{ id: "ctc-peer", cert_common_names: [{peer}] }}],
  policies: [{{ rules: {ids}, subjects: ["ctc-peer"] }}],
}}"#,
        rules = rules.join(",\n    "),
        ids = json_list(&ids),
        peer = json_string(peer_name)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh temp folder with `files` written into it, removed when dropped.
    struct Dir(PathBuf);

    impl Dir {
        fn new(tag: &str, files: &[(&str, &str)]) -> Self {
            static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
            let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let dir =
                std::env::temp_dir().join(format!("ctc-net-{tag}-{}-{n}", std::process::id()));
            std::fs::create_dir_all(&dir).expect("temp dir is writable");
            for (name, text) in files {
                std::fs::write(dir.join(name), text).expect("temp dir is writable");
            }
            Dir(dir)
        }
    }

    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    /// TLS options with certificate files that exist (their contents are
    /// read when the session opens, not here) and `zenoh.json5` as the file.
    fn tls_with_file(dir: &Dir) -> NetOptions {
        NetOptions {
            config_file: Some(dir.0.join("zenoh.json5")),
            tls: Some(TlsFiles {
                ca: dir.0.join("ca.pem"),
                cert: dir.0.join("plant.pem"),
                key: dir.0.join("plant-key.pem"),
                peer_name: "ctc-controller".into(),
            }),
            ..NetOptions::default()
        }
    }

    fn with_file(tag: &str, file: &str) -> Dir {
        Dir::new(
            tag,
            &[
                ("zenoh.json5", file),
                ("ca.pem", ""),
                ("plant.pem", ""),
                ("plant-key.pem", ""),
            ],
        )
    }

    #[test]
    fn a_session_without_tls_needs_insecure_and_tls_needs_tls_endpoints() {
        let plain = NetOptions {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            ..NetOptions::default()
        };
        let e = plain
            .session_config("l", Role::Plant)
            .expect_err("no TLS, no --insecure");
        assert!(e.to_string().contains("--insecure"), "{e}");
        let insecure = NetOptions {
            insecure: true,
            ..plain.clone()
        };
        assert!(insecure.session_config("l", Role::Plant).is_ok());
        let tls = NetOptions {
            tls: Some(TlsFiles {
                ca: "/nonexistent/ca.pem".into(),
                cert: "c.pem".into(),
                key: "k.pem".into(),
                peer_name: "ctc-controller".into(),
            }),
            ..plain
        };
        let e = tls
            .session_config("l", Role::Plant)
            .expect_err("tcp endpoint with TLS");
        assert!(
            e.to_string().contains(
                "listen endpoint `tcp/127.0.0.1:7447` (from --listen) is not a tls/ endpoint"
            ),
            "{e}"
        );
        // An endpoint's own options after `#` would win over the process's TLS.
        let weakened = NetOptions {
            listen: vec!["tls/127.0.0.1:7447#enable_mtls=false".into()],
            ..tls.clone()
        };
        let e = weakened
            .session_config("l", Role::Plant)
            .expect_err("mutual TLS switched off by the endpoint");
        assert!(
            e.to_string().contains("sets `enable_mtls` after `#`"),
            "{e}"
        );
        let tls = NetOptions {
            listen: vec!["tls/127.0.0.1:7447".into()],
            ..tls
        };
        let e = tls
            .session_config("l", Role::Plant)
            .expect_err("missing CA file");
        assert!(
            e.to_string().contains("--tls-ca /nonexistent/ca.pem"),
            "{e}"
        );
    }

    #[test]
    fn with_tls_a_plain_endpoint_in_the_config_file_is_refused_and_named() {
        // A tcp listener in the file, no --listen.
        let dir = with_file(
            "tcp-listen",
            r#"{ listen: { endpoints: ["tcp/0.0.0.0:7447"] } }"#,
        );
        let e = tls_with_file(&dir)
            .session_config("l", Role::Plant)
            .expect_err("a plain listener from the file");
        let file = dir.0.join("zenoh.json5");
        let expected = format!(
            "listen endpoint `tcp/0.0.0.0:7447` (from {}) is not a tls/ endpoint",
            file.display()
        );
        assert!(e.to_string().contains(&expected), "{e}");

        // zenoh's map per mode: the router's entry counts too.
        let dir = with_file(
            "mode-map",
            r#"{ listen: { endpoints: { peer: ["tls/0.0.0.0:7447"], router: ["tcp/0.0.0.0:7448"] } } }"#,
        );
        let e = tls_with_file(&dir)
            .session_config("l", Role::Plant)
            .expect_err("a plain listener in the file's mode map");
        assert!(e.to_string().contains("`tcp/0.0.0.0:7448`"), "{e}");

        // Connect endpoints of the file are checked as well.
        let dir = with_file(
            "tcp-connect",
            r#"{ connect: { endpoints: ["tcp/plant-host:7447"] } }"#,
        );
        let e = tls_with_file(&dir)
            .session_config("l", Role::Controller)
            .expect_err("a plain connect endpoint from the file");
        assert!(
            e.to_string()
                .contains("connect endpoint `tcp/plant-host:7447` (from "),
            "{e}"
        );

        // --listen replaces the file's endpoints: its tcp one is not opened.
        let dir = with_file(
            "replaced",
            r#"{ listen: { endpoints: ["tcp/0.0.0.0:7447"] } }"#,
        );
        let options = NetOptions {
            listen: vec!["tls/0.0.0.0:7447".into()],
            ..tls_with_file(&dir)
        };
        let config = options
            .session_config("l", Role::Plant)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            endpoints(&config, "listen").expect("readable"),
            ["tls/0.0.0.0:7447"]
        );
    }

    #[test]
    fn tls_endpoints_in_the_config_file_are_accepted_and_kept() {
        let dir = with_file(
            "tls",
            r#"{ listen: { endpoints: ["tls/0.0.0.0:7447"] },
                 connect: { endpoints: ["tls/other-host:7447"] } }"#,
        );
        let config = tls_with_file(&dir)
            .session_config("l", Role::Plant)
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            endpoints(&config, "listen").expect("readable"),
            ["tls/0.0.0.0:7447"]
        );
        assert_eq!(
            endpoints(&config, "connect").expect("readable"),
            ["tls/other-host:7447"]
        );
    }

    #[test]
    fn a_config_file_without_listen_endpoints_listens_on_nothing() {
        // zenoh's default for a peer is a plain TCP listener on every interface.
        assert!(endpoints(&Config::default(), "listen")
            .expect("readable")
            .contains(&"tcp/[::]:0".to_string()));
        let dir = with_file("no-listen", "{}");
        let insecure = NetOptions {
            config_file: Some(dir.0.join("zenoh.json5")),
            insecure: true,
            ..NetOptions::default()
        };
        let config = insecure
            .session_config("l", Role::Controller)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(endpoints(&config, "listen").expect("readable").is_empty());
        // With TLS as well (there is nothing plain to refuse).
        let config = tls_with_file(&dir)
            .session_config("l", Role::Plant)
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(endpoints(&config, "listen").expect("readable").is_empty());
        // An unreadable file is named.
        let missing = NetOptions {
            config_file: Some(dir.0.join("missing.json5")),
            insecure: true,
            ..NetOptions::default()
        };
        let e = missing
            .session_config("l", Role::Plant)
            .expect_err("no such file");
        assert!(e.to_string().contains("missing.json5"), "{e}");
    }

    #[test]
    fn the_access_control_of_each_role_parses_as_zenoh_configuration() {
        // zenoh checks the message names and key expressions here; what the
        // rules let through is tests/tests/zenoh.rs's to show.
        for role in [Role::Plant, Role::Controller] {
            let acl = access_control("l", role, "peer");
            let mut config = Config::default();
            if let Err(e) = config.insert_json5("access_control", &acl) {
                panic!("{e}: {acl}");
            }
        }
    }
}
