//! The transport a process chose on its command line (`--transport`), and
//! the one place that turns that choice into an [`Endpoint`]: the processes
//! hand it what to do with their end ([`WithPlantEnd`], [`WithControllerEnd`]),
//! so that their loops are compiled once per transport and never see which.

use std::path::PathBuf;
use std::time::Duration;

use super::{ConnectError, ControllerEndpoint, LinkBuilder, LoopIdentity, PlantEndpoint, Wait};

/// Which transport carries the loop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum TransportKind {
    /// iceoryx2 zero-copy shared memory: both processes on this machine.
    #[default]
    Iceoryx2,
    /// zenoh over TCP or TLS: the processes on two machines.
    Zenoh,
}

impl TransportKind {
    pub fn key(self) -> &'static str {
        match self {
            TransportKind::Iceoryx2 => "iceoryx2",
            TransportKind::Zenoh => "zenoh",
        }
    }
}

/// Whether this build has the zenoh transport (the `zenoh` cargo feature).
pub const ZENOH_BUILT: bool = cfg!(feature = "zenoh");

/// The transport options of the plant and controller processes.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct TransportArgs {
    /// iceoryx2 (shared memory, both processes on this machine) or zenoh
    /// (across machines; builds with `--features zenoh`).
    #[arg(long, value_enum, default_value = "iceoryx2")]
    pub transport: TransportKind,
    /// zenoh: a zenoh configuration file (JSON5) to start from.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
    /// zenoh: an endpoint to connect to (`tls/host:7447`; repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// zenoh: an endpoint to listen on (`tls/0.0.0.0:7447`; repeatable).
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// zenoh, mutual TLS: the CA certificate both ends trust (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_ca: Option<PathBuf>,
    /// zenoh, mutual TLS: this end's certificate (PEM), signed by the CA.
    #[arg(long, value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// zenoh, mutual TLS: this end's private key (PEM).
    #[arg(long, value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// zenoh, mutual TLS: the common name the peer's certificate must carry
    /// (default `ctc-controller` for the plant, `ctc-plant` for the controller).
    #[arg(long, value_name = "NAME")]
    pub peer_name: Option<String>,
    /// zenoh: run without TLS. Anyone who reaches the port can then publish
    /// commands to the plant.
    #[arg(long)]
    pub insecure: bool,
    /// The test fault layer (`net-faults` builds only): never a flag; the
    /// tests' wrappers of the plant and controller set it.
    #[cfg(feature = "net-faults")]
    #[arg(skip)]
    pub faults: Option<super::net::Faults>,
}

/// What the plant process does with its end of the loop.
pub trait WithPlantEnd {
    type Output;
    fn with<L: PlantEndpoint>(self, link: &L) -> Self::Output;
}

/// What the controller process does with its end of the loop.
pub trait WithControllerEnd {
    type Output;
    fn with<L: ControllerEndpoint>(self, link: &L) -> Self::Output;
}

impl TransportArgs {
    /// Warnings to print at start: no TLS, the test fault layer.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.transport != TransportKind::Zenoh {
            return out;
        }
        if self.insecure && self.tls_ca.is_none() {
            out.push(
                "--insecure: the loop runs over zenoh without TLS; anyone who reaches its \
                 endpoints can publish commands to the plant"
                    .to_string(),
            );
        }
        #[cfg(feature = "net-faults")]
        if let Some(faults) = &self.faults {
            out.push(faults.describe());
        }
        out
    }

    /// Connects the plant's end and runs `then` on it.
    pub fn plant<W: WithPlantEnd>(
        &self,
        loop_name: &str,
        identity: LoopIdentity,
        wait: Wait,
        then: W,
    ) -> Result<W::Output, ConnectError> {
        match self.transport {
            TransportKind::Iceoryx2 => {
                let link = LinkBuilder::new(loop_name, identity).wait(wait).plant()?;
                Ok(then.with(&link))
            }
            #[cfg(feature = "zenoh")]
            TransportKind::Zenoh => {
                let builder = super::net::NetLinkBuilder::new(
                    loop_name,
                    identity,
                    self.net_options("ctc-controller")?,
                )
                .wait(wait);
                #[cfg(feature = "net-faults")]
                let builder = builder.faults(self.faults);
                let link = builder.plant()?;
                Ok(then.with(&link))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(not_built()),
        }
    }

    /// Connects the controller's end and runs `then` on it; the zenoh
    /// handshake waits up to `timeout` for the plant.
    pub fn controller<W: WithControllerEnd>(
        &self,
        loop_name: &str,
        identity: LoopIdentity,
        wait: Wait,
        timeout: Duration,
        then: W,
    ) -> Result<W::Output, ConnectError> {
        // iceoryx2 connects at once; the process then waits for its peer.
        #[cfg(not(feature = "zenoh"))]
        let _ = timeout;
        match self.transport {
            TransportKind::Iceoryx2 => {
                let link = LinkBuilder::new(loop_name, identity)
                    .wait(wait)
                    .controller()?;
                Ok(then.with(&link))
            }
            #[cfg(feature = "zenoh")]
            TransportKind::Zenoh => {
                let builder = super::net::NetLinkBuilder::new(
                    loop_name,
                    identity,
                    self.net_options("ctc-plant")?,
                )
                .wait(wait)
                .timeout(timeout);
                #[cfg(feature = "net-faults")]
                let builder = builder.faults(self.faults);
                let link = builder.controller()?;
                Ok(then.with(&link))
            }
            #[cfg(not(feature = "zenoh"))]
            TransportKind::Zenoh => Err(not_built()),
        }
    }

    /// The zenoh options; `peer_name`: the peer certificate's default name.
    #[cfg(feature = "zenoh")]
    pub fn net_options(&self, peer_name: &str) -> Result<super::net::NetOptions, ConnectError> {
        let tls = match (&self.tls_ca, &self.tls_cert, &self.tls_key) {
            (Some(ca), Some(cert), Some(key)) => Some(super::net::TlsFiles {
                ca: ca.clone(),
                cert: cert.clone(),
                key: key.clone(),
                peer_name: self
                    .peer_name
                    .clone()
                    .unwrap_or_else(|| peer_name.to_string()),
            }),
            (None, None, None) => None,
            _ => {
                return Err(ConnectError::Zenoh {
                    what: "TLS",
                    detail: "give all three of --tls-ca, --tls-cert and --tls-key".to_string(),
                })
            }
        };
        Ok(super::net::NetOptions {
            config_file: self.zenoh_config.clone(),
            connect: self.connect.clone(),
            listen: self.listen.clone(),
            tls,
            insecure: self.insecure,
        })
    }
}

#[cfg(not(feature = "zenoh"))]
fn not_built() -> ConnectError {
    ConnectError::Zenoh {
        what: "--transport zenoh",
        detail:
            "this build has no zenoh transport; build with `cargo build --release --features zenoh`"
                .to_string(),
    }
}
