//! The iceoryx2 transport: one state and one command publish/subscribe
//! service per loop (zero-copy), each with an event service for wake-ups,
//! configured for a control loop: latest value only, no history, one
//! publisher and one subscriber.
//!
//! The scenario identity (model, coordinates, n, m, l, h) travels as service
//! attributes: the second side to arrive is refused when it differs.

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};

use super::identity::{ALLOW_KEY, HASH_KEY, PARAMETERS_KEY};
use super::{ConnectError, Endpoint, LoopIdentity, Role, SendError};
use crate::rt::monotonic_ns;
use crate::sample::{CommandSample, StateSample};
use crate::wait::Wait;

pub type Ipc = ipc::Service;

/// Longest event wait, so that a stop request is seen promptly.
const MAX_EVENT_NAP_NS: u64 = 50_000_000;

impl LoopIdentity {
    fn verifier(&self) -> Result<AttributeVerifier, ConnectError> {
        let mut v = AttributeVerifier::new();
        for (key, value) in &self.entries {
            let (k, val) = attribute(key, value)?;
            v = v
                .require(&k, &val)
                .map_err(|e| ConnectError::iceoryx("attribute", e))?;
        }
        Ok(v)
    }

    /// The attributes a creator writes (see [`LoopIdentity::attributes`]).
    fn specifier(&self, role: Role) -> Result<AttributeSpecifier, ConnectError> {
        let mut s = AttributeSpecifier::new();
        for (key, value) in self.attributes(role) {
            let (k, val) = attribute(key, &value)?;
            s = s
                .define(&k, &val)
                .map_err(|e| ConnectError::iceoryx("attribute", e))?;
        }
        Ok(s)
    }
}

pub(super) fn attribute(
    key: &str,
    value: &str,
) -> Result<(AttributeKey, AttributeValue), ConnectError> {
    let k = key
        .try_into()
        .map_err(|e| ConnectError::iceoryx("attribute key", e))?;
    let v = value
        .try_into()
        .map_err(|e| ConnectError::iceoryx("attribute value", e))?;
    Ok((k, v))
}

/// A service, and what its creator said about its model when we opened it.
type Opened<T> = (PortFactory<Ipc, T, ()>, Option<PeerModel>);

/// What the creator of a loop's service said about its model.
struct PeerModel {
    /// The parameters that differ from ours.
    differences: Vec<String>,
    /// The creator is a controller started with `--allow-model-mismatch`.
    allows: bool,
}

/// The service names of a loop.
pub fn service_names(loop_name: &str) -> [String; 4] {
    [
        format!("ctc/{loop_name}/state"),
        format!("ctc/{loop_name}/command"),
        format!("ctc/{loop_name}/state-ready"),
        format!("ctc/{loop_name}/command-ready"),
    ]
}
/// One end of a loop: publishes `Tx`, receives `Rx`.
pub struct Link<Tx: ZeroCopySend + Debug + 'static, Rx: ZeroCopySend + Debug + 'static> {
    publisher: Publisher<Ipc, Tx, ()>,
    subscriber: Subscriber<Ipc, Rx, ()>,
    notifier: Notifier<Ipc>,
    /// Only when waiting on events; the peer notifies only when it exists.
    listener: Option<Listener<Ipc>>,
    wait: Wait,
    tx_event: iceoryx2::service::port_factory::event::PortFactory<Ipc>,
    tx_service: PortFactory<Ipc, Tx, ()>,
    rx_service: PortFactory<Ipc, Rx, ()>,
    /// Parameters in which the peer's model differs from ours (accepted with
    /// `--allow-model-mismatch`); empty when they agree or when we created the loop.
    model_differences: Vec<String>,
    // Dropped last: the ports above belong to it.
    _node: Node<Ipc>,
}

pub type PlantLink = Link<StateSample, CommandSample>;
pub type ControllerLink = Link<CommandSample, StateSample>;

/// Builds a `Link` (iceoryx2 style: options first, then `connect`).
pub struct LinkBuilder {
    loop_name: String,
    identity: LoopIdentity,
    wait: Wait,
}

impl LinkBuilder {
    pub fn new(loop_name: &str, identity: LoopIdentity) -> Self {
        LinkBuilder {
            loop_name: loop_name.to_string(),
            identity,
            wait: Wait::Event,
        }
    }

    pub fn wait(mut self, wait: Wait) -> Self {
        self.wait = wait;
        self
    }

    pub fn plant(self) -> Result<PlantLink, ConnectError> {
        let [state, command, state_ev, command_ev] = service_names(&self.loop_name);
        self.connect(Role::Plant, &state, &command, &state_ev, &command_ev)
    }

    pub fn controller(self) -> Result<ControllerLink, ConnectError> {
        let [state, command, state_ev, command_ev] = service_names(&self.loop_name);
        self.connect(Role::Controller, &command, &state, &command_ev, &state_ev)
    }

    fn connect<Tx, Rx>(
        &self,
        role: Role,
        tx_name: &str,
        rx_name: &str,
        tx_event: &str,
        rx_event: &str,
    ) -> Result<Link<Tx, Rx>, ConnectError>
    where
        Tx: ZeroCopySend + Debug + 'static,
        Rx: ZeroCopySend + Debug + 'static,
    {
        set_log_level(LogLevel::Error);
        let node_name = format!("ctc-{}-{}", role.key(), self.loop_name);
        let node = NodeBuilder::new()
            .name(&NodeName::new(&node_name).map_err(|e| ConnectError::iceoryx("node name", e))?)
            // Our own SIGINT/SIGTERM handler decides when to stop (crate::rt).
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| ConnectError::iceoryx("node", e))?;
        let (tx_service, peer) = self.pubsub::<Tx>(&node, tx_name, role)?;
        let (rx_service, _) = self.pubsub::<Rx>(&node, rx_name, role)?;
        let model_differences = match peer {
            None => Vec::new(),
            Some(PeerModel { differences, .. }) if differences.is_empty() => differences,
            Some(PeerModel {
                differences,
                allows: peer_allows,
            }) => {
                let accepted = match role {
                    Role::Controller => self.identity.allow_model_mismatch,
                    Role::Plant => peer_allows,
                };
                if !accepted {
                    return Err(ConnectError::ModelMismatch {
                        loop_name: self.loop_name.clone(),
                        differences: differences.join(", "),
                    });
                }
                differences
            }
        };
        let taken = || ConnectError::AlreadyConnected {
            loop_name: self.loop_name.clone(),
            role: role.key(),
        };
        let publisher = tx_service
            .publisher_builder()
            .create()
            .map_err(|_| taken())?;
        let subscriber = rx_service
            .subscriber_builder()
            .create()
            .map_err(|_| taken())?;
        let tx_event = event(&node, tx_event)?;
        let notifier = tx_event.notifier_builder().create().map_err(|_| taken())?;
        let listener = if self.wait.uses_events() {
            Some(
                event(&node, rx_event)?
                    .listener_builder()
                    .create()
                    .map_err(|_| taken())?,
            )
        } else {
            None
        };
        Ok(Link {
            publisher,
            subscriber,
            notifier,
            listener,
            wait: self.wait,
            tx_event,
            tx_service,
            rx_service,
            model_differences,
            _node: node,
        })
    }

    /// Opens the loop's service (verifying the structure) or creates it
    /// with our attributes. When opened, also returns how the creator's model
    /// parameters differ from ours and whether the creator accepts that.
    fn pubsub<T: ZeroCopySend + Debug + 'static>(
        &self,
        node: &Node<Ipc>,
        name: &str,
        role: Role,
    ) -> Result<Opened<T>, ConnectError> {
        use iceoryx2::service::builder::publish_subscribe::{
            PublishSubscribeCreateError as Create, PublishSubscribeOpenError as Open,
        };
        let service_name =
            ServiceName::new(name).map_err(|e| ConnectError::iceoryx("service name", e))?;
        let builder = || control_loop_service::<T>(node, &service_name);
        // Both ends may arrive at once: whoever loses the creation race opens.
        for _ in 0..100 {
            match builder().open_with_attributes(&self.identity.verifier()?) {
                Ok(service) => {
                    let attributes = service.attributes();
                    let value = |key: &str| -> Option<String> {
                        let k = key.try_into().ok()?;
                        attributes.key_value(&k, 0).map(|v| v.to_string())
                    };
                    let theirs = value(PARAMETERS_KEY).unwrap_or_default();
                    let their_hash = value(HASH_KEY);
                    let differences = self.identity.differences(&theirs, their_hash.as_deref());
                    let allows = value(ALLOW_KEY).as_deref() == Some("true");
                    return Ok((
                        service,
                        Some(PeerModel {
                            differences,
                            allows,
                        }),
                    ));
                }
                Err(Open::DoesNotExist) => {
                    match builder().create_with_attributes(&self.identity.specifier(role)?) {
                        Ok(service) => return Ok((service, None)),
                        Err(Create::AlreadyExists | Create::IsBeingCreatedByAnotherInstance) => {
                            std::thread::sleep(Duration::from_millis(2));
                        }
                        Err(e) => return Err(ConnectError::iceoryx("create service", e)),
                    }
                }
                Err(Open::IncompatibleAttributes) => {
                    let theirs = builder()
                        .open()
                        .map_err(|e| ConnectError::iceoryx("open service", e))?;
                    let mut values = Vec::new();
                    for (key, _) in &self.identity.entries {
                        let k = (*key)
                            .try_into()
                            .map_err(|e| ConnectError::iceoryx("attribute key", e))?;
                        let value = theirs.attributes().key_value(&k, 0).map(|v| v.to_string());
                        values.push((*key, value));
                    }
                    let differences = self.identity.structure_differences(|key| {
                        values
                            .iter()
                            .find(|(k, _)| *k == key)
                            .and_then(|(_, v)| v.as_deref())
                    });
                    return Err(ConnectError::IdentityMismatch {
                        loop_name: self.loop_name.clone(),
                        differences: differences.join(", "),
                    });
                }
                Err(Open::IncompatibleTypes) => {
                    let there = Ipc::details(
                        &service_name,
                        node.config(),
                        MessagingPattern::PublishSubscribe,
                    )
                    .ok()
                    .flatten()
                    .map(|d| {
                        let details = d.static_details.publish_subscribe().message_type_details();
                        describe_type(&details.payload, &details.user_header)
                    })
                    .unwrap_or_else(|| "(unreadable)".to_string());
                    return Err(ConnectError::IncompatibleSample {
                        loop_name: self.loop_name.clone(),
                        service: name.to_string(),
                        there,
                        here: describe_type(
                            &sample_type_detail::<T>(),
                            &sample_type_detail::<()>(),
                        ),
                    });
                }
                Err(Open::InternalFailure | Open::ServiceInCorruptedState) => {
                    // A service another instance is still creating reads as corrupt briefly.
                    std::thread::sleep(Duration::from_millis(2));
                }
                Err(e) => return Err(ConnectError::iceoryx("open service", e)),
            }
        }
        Err(ConnectError::iceoryx(
            "open or create service",
            "gave up after 100 attempts",
        ))
    }
}

/// The payload type a loop's service of `T` registers with iceoryx2 (type
/// name, size, alignment): a peer's must equal it for the service to open.
pub fn sample_type_detail<T: ZeroCopySend>() -> TypeDetail {
    TypeDetail::new::<T>(TypeVariant::FixedSize)
}

/// `ctc::StateSample.v2` (552 bytes, alignment 8, user header `()` of 0 bytes).
fn describe_type(p: &TypeDetail, u: &TypeDetail) -> String {
    format!(
        "`{}` ({} bytes, alignment {}, user header `{}` of {} bytes)",
        p.type_name(),
        p.size(),
        p.alignment(),
        u.type_name(),
        u.size()
    )
}

/// A publish-subscribe service configured for a control loop: the latest
/// value only (buffer 1, no history, the oldest sample overwritten), one
/// publisher and one subscriber.
pub fn control_loop_service<T: ZeroCopySend + Debug + 'static>(
    node: &Node<Ipc>,
    name: &ServiceName,
) -> iceoryx2::service::builder::publish_subscribe::Builder<T, (), Ipc> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(1)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(1)
}

fn event(
    node: &Node<Ipc>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<Ipc>, ConnectError> {
    node.service_builder(
        &ServiceName::new(name).map_err(|e| ConnectError::iceoryx("service name", e))?,
    )
    .event()
    .max_notifiers(1)
    .max_listeners(1)
    .open_or_create()
    .map_err(|e| ConnectError::iceoryx("event service", e))
}

impl<Tx: ZeroCopySend + Debug + Copy + 'static, Rx: ZeroCopySend + Debug + Copy + 'static> Endpoint
    for Link<Tx, Rx>
{
    type Tx = Tx;
    type Rx = Rx;

    fn transport(&self) -> &'static str {
        "iceoryx2"
    }

    fn model_differences(&self) -> &[String] {
        &self.model_differences
    }

    /// The link has a listener for event and hybrid waits.
    fn wait(&self) -> Wait {
        self.wait
    }

    /// The peer's publisher and subscriber are attached.
    fn peer_connected(&self) -> bool {
        self.tx_service.dynamic_config().number_of_subscribers() > 0
            && self.rx_service.dynamic_config().number_of_publishers() > 0
    }

    /// Loans a sample, writes it in place, sends it and notifies.
    #[inline]
    fn send(&self, empty: Tx, fill: impl FnOnce(&mut Tx)) -> Result<(), SendError> {
        let failed = |e: &dyn Debug| SendError {
            transport: "iceoryx2",
            detail: format!("{e:?}"),
        };
        let sample = self.publisher.loan_uninit().map_err(|e| failed(&e))?;
        let mut sample = sample.write_payload(empty);
        fill(sample.payload_mut());
        sample.send().map_err(|e| failed(&e))?;
        if self.tx_event.dynamic_config().number_of_listeners() > 0 {
            self.notifier.notify().map_err(|e| failed(&e))?;
        }
        Ok(())
    }

    #[inline]
    fn try_receive(&self) -> Option<Rx> {
        let mut newest = None;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            newest = Some(*sample.payload());
        }
        newest
    }

    #[inline]
    fn receive_until(&self, deadline_ns: u64) -> Option<Rx> {
        loop {
            if let Some(sample) = self.try_receive() {
                return Some(sample);
            }
            let now = monotonic_ns();
            if now >= deadline_ns || crate::rt::stop_requested() {
                return None;
            }
            match &self.listener {
                Some(listener) => {
                    // Bounded naps so that a stop request is seen promptly.
                    let nap = (deadline_ns - now).min(MAX_EVENT_NAP_NS);
                    wait_readable(listener, nap);
                    // Consume the notifications (non-blocking); the sample is read above.
                    let _ = listener.try_wait(|_| {});
                }
                _ => std::hint::spin_loop(),
            }
        }
    }
}

/// Sleeps until the listener has a notification or `nap_ns` have passed.
///
/// Not `Listener::timed_wait`: iceoryx2 0.10 puts that timeout on the
/// socket as SO_RCVTIMEO, which the kernel rounds up to a scheduler tick
/// (milliseconds late at a 1 ms period) and which, below 1 us, truncates to
/// zero, meaning "no timeout": the wait then lasts until the next event, for
/// ever when the peer is dead. ppoll on the same descriptor has a
/// nanosecond hrtimer timeout and 0 returns at once.
fn wait_readable(listener: &Listener<Ipc>, nap_ns: u64) {
    // SAFETY: the descriptor stays owned by the listener, which outlives this call.
    let fd = unsafe { listener.file_descriptor().native_handle() };
    let mut poll = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let timeout = libc::timespec {
        tv_sec: (nap_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (nap_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: one pollfd and a timespec we own; no signal mask change.
    unsafe { libc::ppoll(&mut poll, 1, &timeout, std::ptr::null()) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    /// With nobody sending, waits that end within a microsecond or two must
    /// return at their deadline: through iceoryx2's timed_wait a
    /// sub-microsecond timeout blocked until the next event (for ever when
    /// the peer was dead), and a short one slept a whole scheduler tick.
    #[test]
    fn event_waits_with_sub_microsecond_deadlines_return() {
        let (done, finished) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let scenario = Scenario::from_toml(
                include_str!("../../../scenarios/canonical.toml"),
                "canonical.toml",
            )
            .expect("canonical scenario");
            let name = format!("transport-short-naps-{}", std::process::id());
            let identity = LoopIdentity::of(&scenario);
            let plant = LinkBuilder::new(&name, identity.clone())
                .wait(Wait::Event)
                .plant()
                .expect("plant link");
            let _controller = LinkBuilder::new(&name, identity)
                .wait(Wait::Event)
                .controller()
                .expect("controller link");
            for k in 0..2000u64 {
                let deadline = monotonic_ns() + k % 2500;
                assert!(plant.receive_until(deadline).is_none());
            }
            let _ = done.send(());
        });
        assert!(
            finished.recv_timeout(Duration::from_secs(20)).is_ok(),
            "an event wait outlived its deadline"
        );
    }
}
