//! The loop's transport: how one end of a loop sends its samples and
//! receives its peer's. The loops are written against [`Endpoint`]; iceoryx2
//! ([`ipc`], zero-copy shared memory on one machine) and zenoh (`net`, across
//! machines, with the `zenoh` feature) implement it.

use std::fmt::Debug;
use std::time::Duration;

mod identity;
pub mod ipc;
#[cfg(feature = "zenoh")]
pub mod net;
pub mod select;

pub use crate::wait::Wait;
pub use identity::LoopIdentity;
pub use ipc::{
    control_loop_service, sample_type_detail, service_names, ControllerLink, Ipc, Link,
    LinkBuilder, PlantLink,
};
pub use select::{TransportArgs, TransportKind, WithControllerEnd, WithPlantEnd, ZENOH_BUILT};

use crate::rt::monotonic_ns;

/// Which end of the loop a process is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Plant,
    Controller,
}

impl Role {
    pub fn key(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
        }
    }
}

/// Why a process could not join its loop.
#[derive(Debug, thiserror::Error)]
pub enum ConnectError {
    #[error("loop `{loop_name}`: the peer runs a different scenario: {differences}")]
    IdentityMismatch {
        loop_name: String,
        differences: String,
    },
    #[error(
        "loop `{loop_name}`: the peer's model has other parameters ({differences}); \
         start the controller with --allow-model-mismatch to run a plant that differs on purpose"
    )]
    ModelMismatch {
        loop_name: String,
        differences: String,
    },
    #[error(
        "loop `{loop_name}`: service `{service}` carries another sample type: {there} there, \
         {here} here (a driver's samples must have the layout and type name of \
         shared/src/sample.rs, see include/ctc_samples.h)"
    )]
    IncompatibleSample {
        loop_name: String,
        service: String,
        there: String,
        here: String,
    },
    #[error("loop `{loop_name}` already has a {role}")]
    AlreadyConnected {
        loop_name: String,
        role: &'static str,
    },
    #[error("loop `{loop_name}`: no {role} answered within {seconds} s")]
    NoPeer {
        loop_name: String,
        role: &'static str,
        seconds: f64,
    },
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
    #[error("zenoh: {what}: {detail}")]
    Zenoh { what: &'static str, detail: String },
}

impl ConnectError {
    pub(crate) fn iceoryx(what: &'static str, e: impl Debug) -> Self {
        ConnectError::Iceoryx {
            what,
            detail: format!("{e:?}"),
        }
    }
}

/// Why a sample could not be sent.
#[derive(Debug, thiserror::Error)]
#[error("{transport} send: {detail}")]
pub struct SendError {
    pub transport: &'static str,
    pub detail: String,
}

/// One end of a loop: sends `Tx` samples, receives the peer's `Rx`.
///
/// The plant and controller loops are generic over it, so each transport's
/// calls are direct (no dynamic dispatch in the loop).
pub trait Endpoint {
    type Tx: Copy;
    type Rx: Copy;

    /// The transport's name in reports (`iceoryx2`, `zenoh`).
    fn transport(&self) -> &'static str;

    /// How this end waits for its peer's samples.
    fn wait(&self) -> Wait;

    /// The peer's samples are delivered by threads of this process (zenoh's
    /// receive runtime), not written by the peer into shared memory: a
    /// waiting loop thread must leave them the CPU (`Waiter::for_endpoint`).
    fn delivered_by_own_threads(&self) -> bool {
        false
    }

    /// Parameters in which the peer's model differs (accepted on purpose
    /// with `--allow-model-mismatch`); empty when they agree.
    fn model_differences(&self) -> &[String];

    /// True while the peer is attached.
    fn peer_connected(&self) -> bool;

    /// Writes a sample from `empty` and `fill` and sends it to the peer.
    fn send(&self, empty: Self::Tx, fill: impl FnOnce(&mut Self::Tx)) -> Result<(), SendError>;

    /// The newest sample that arrived, if any (older ones are dropped).
    fn try_receive(&self) -> Option<Self::Rx>;

    /// Waits, without spinning, for the next sample until the absolute
    /// CLOCK_MONOTONIC time `deadline_ns`; None at the deadline or on a stop request.
    fn receive_until(&self, deadline_ns: u64) -> Option<Self::Rx>;

    /// Samples that reached this end but were not the peer's (another
    /// sender, a wrong size or type): dropped and counted. iceoryx2 refuses
    /// such peers when they connect, so it counts none.
    fn refused_samples(&self) -> u64 {
        0
    }

    /// Waits until the peer is attached, at most `timeout`. False on timeout or stop.
    fn wait_for_peer(&self, timeout: Duration) -> bool {
        let end = monotonic_ns() + timeout.as_nanos() as u64;
        while !self.peer_connected() {
            if monotonic_ns() > end || crate::rt::stop_requested() {
                return false;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        true
    }
}

use crate::sample::{CommandSample, StateSample};

/// The plant's end: sends states, receives commands.
pub trait PlantEndpoint: Endpoint<Tx = StateSample, Rx = CommandSample> {}
impl<T: Endpoint<Tx = StateSample, Rx = CommandSample>> PlantEndpoint for T {}

/// The controller's end: sends commands, receives states.
pub trait ControllerEndpoint: Endpoint<Tx = CommandSample, Rx = StateSample> {}
impl<T: Endpoint<Tx = CommandSample, Rx = StateSample>> ControllerEndpoint for T {}
