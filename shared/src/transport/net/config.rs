//! A zenoh session's configuration for one end of a loop: peer mode, no
//! router, no multicast scouting, the endpoints given, and either mutual TLS
//! with access control (only the peer's certificate name may publish or
//! subscribe on the loop's keys) or an explicit `--insecure`.

use std::path::PathBuf;

use zenoh::Config;

use super::super::ConnectError;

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
    /// The session configuration for the loop `loop_name`.
    pub fn session_config(&self, loop_name: &str) -> Result<Config, ConnectError> {
        let mut config = match &self.config_file {
            Some(path) => Config::from_file(path)
                .map_err(|e| bad("--zenoh-config", format!("{}: {e}", path.display())))?,
            None => Config::default(),
        };
        set(&mut config, "mode", "\"peer\"")?;
        // The two ends find each other by their endpoints only.
        set(&mut config, "scouting/multicast/enabled", "false")?;
        set(&mut config, "scouting/gossip/enabled", "false")?;
        // zenoh 1.10's open() can miss its start conditions and wait out
        // the whole scouting delay (500 ms) with the link already up.
        set(&mut config, "scouting/delay", "100")?;
        // Set even when empty (unless a configuration file gives them): a
        // peer's default is a plain TCP listener on every interface
        // (`tcp/[::]:0`), beside any TLS one.
        if self.config_file.is_none() || !self.listen.is_empty() {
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
                for endpoint in self.listen.iter().chain(&self.connect) {
                    if !endpoint.starts_with("tls/") {
                        return Err(bad(
                            "endpoint",
                            format!(
                                "`{endpoint}` is not a tls/ endpoint, but TLS is configured: \
                                 a plain endpoint would let anyone in"
                            ),
                        ));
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
                    &access_control(loop_name, &tls.peer_name),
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

/// Deny by default; the peer's certificate name may do everything on the
/// loop's keys, nothing else, and nobody else may do anything.
fn access_control(loop_name: &str, peer_name: &str) -> String {
    let keys = json_list(&[format!("ctc/{loop_name}/**")]);
    format!(
        r#"{{
  enabled: true,
  default_permission: "deny",
  rules: [{{
    id: "ctc-loop",
    messages: ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
               "liveliness_token", "liveliness_query", "declare_liveliness_subscriber"],
    flows: ["egress", "ingress"],
    permission: "allow",
    key_exprs: {keys},
  }}],
  subjects: [{{ id: "ctc-peer", cert_common_names: [{peer}] }}],
  policies: [{{ rules: ["ctc-loop"], subjects: ["ctc-peer"] }}],
}}"#,
        peer = json_string(peer_name)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_session_without_tls_needs_insecure_and_tls_needs_tls_endpoints() {
        let plain = NetOptions {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            ..NetOptions::default()
        };
        let e = plain
            .session_config("l")
            .expect_err("no TLS, no --insecure");
        assert!(e.to_string().contains("--insecure"), "{e}");
        let insecure = NetOptions {
            insecure: true,
            ..plain.clone()
        };
        assert!(insecure.session_config("l").is_ok());
        let tls = NetOptions {
            tls: Some(TlsFiles {
                ca: "/nonexistent/ca.pem".into(),
                cert: "c.pem".into(),
                key: "k.pem".into(),
                peer_name: "ctc-controller".into(),
            }),
            ..plain
        };
        let e = tls.session_config("l").expect_err("tcp endpoint with TLS");
        assert!(
            e.to_string()
                .contains("`tcp/127.0.0.1:7447` is not a tls/ endpoint"),
            "{e}"
        );
        let tls = NetOptions {
            listen: vec!["tls/127.0.0.1:7447".into()],
            ..tls
        };
        let e = tls.session_config("l").expect_err("missing CA file");
        assert!(
            e.to_string().contains("--tls-ca /nonexistent/ca.pem"),
            "{e}"
        );
        // The access control parses as zenoh configuration.
        let mut config = Config::default();
        assert!(config
            .insert_json5("access_control", &access_control("l", "ctc-controller"))
            .is_ok());
    }
}
