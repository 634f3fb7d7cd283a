//! The zenoh transport: the loop across machines. Peer to peer (no
//! router), the plant listening and the controller connecting; the same
//! samples as iceoryx2's, as bytes, on `ctc/<loop>/state` and
//! `ctc/<loop>/command`, each with an attachment naming its type, loop and
//! sender, a command's also its controller's secret (`wire`). The plant
//! answers the handshake (`handshake`) and thereby decides, as iceoryx2's
//! service attributes do, who its one controller is; a sample from anyone
//! else (another sender, a command without that secret) is dropped and
//! counted.
//!
//! Keys: `ctc/<loop>/state`, `ctc/<loop>/command`, `ctc/<loop>/handshake`
//! (the plant's queryable) and `ctc/<loop>/peer/<role>/<zid>` (liveliness).
//!
//! Unlike iceoryx2 a send allocates (zenoh's buffers), and arrival wakes a
//! waiting end through a condition variable that zenoh's receiving thread
//! signals.

pub mod config;
#[cfg(feature = "net-faults")]
pub mod faults;
pub mod handshake;
pub mod wire;

use std::collections::VecDeque;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, OnceLock};
use std::time::Duration;

use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Queryable;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait as _};

pub use config::{NetOptions, TlsFiles};
#[cfg(feature = "net-faults")]
pub use faults::Faults;

use self::handshake::{hex, judge, random_secret, Hello, Peer, Refusal, Welcome};
use self::wire::{Attachment, WireSample};
use super::{ConnectError, Endpoint, LoopIdentity, Role, SendError};
use crate::rt::{monotonic_ns, stop_requested};
use crate::sample::{CommandSample, StateSample};
use crate::wait::Wait;

/// Arrivals kept while the receiver has not read them (the newest wins;
/// with a test delay several are in flight).
const INBOX_CAPACITY: usize = 64;
/// Longest condition-variable wait, so that a stop request is seen promptly.
const MAX_NAP_NS: u64 = 50_000_000;
/// How long one handshake query waits for the plant's answer.
const HANDSHAKE_QUERY: Duration = Duration::from_millis(500);
/// A controller heard from this recently still holds the loop, whatever
/// the liveliness subscriber last said: the plant's own evidence is the
/// commands that keep arriving (zenoh has delivered token drops for
/// tokens still declared, eclipse-zenoh/zenoh#1320 and #1438).
const HEARD_WITHIN_NS: u64 = 500_000_000;

fn zenoh_error(what: &'static str, e: impl std::fmt::Display) -> ConnectError {
    ConnectError::Zenoh {
        what,
        detail: e.to_string(),
    }
}

/// The key expressions of a loop.
pub fn keys(loop_name: &str) -> [String; 4] {
    [
        format!("ctc/{loop_name}/state"),
        format!("ctc/{loop_name}/command"),
        format!("ctc/{loop_name}/handshake"),
        format!("ctc/{loop_name}/peer"),
    ]
}

struct Arrival<Rx> {
    release_ns: u64,
    /// The sender and key its attachment names.
    from: Peer,
    sample: Rx,
}

/// What zenoh's receiving thread and the loop share.
struct Inbox<Rx> {
    queue: Mutex<VecDeque<Arrival<Rx>>>,
    arrived: Condvar,
    /// Samples that were not the peer's (another sender or key, wrong
    /// size, type or loop).
    refused: AtomicU64,
    /// The peer's session id and the key its samples carry (the plant's
    /// states: zeros), once the handshake settled them. The plant's change
    /// when a controller whose predecessor is gone takes over.
    peer: Mutex<Option<Peer>>,
    /// Session ids of the other role whose liveliness tokens are alive.
    alive: Mutex<Vec<[u8; 16]>>,
    /// CLOCK_MONOTONIC time of the newest sample from the peer (0: none).
    heard_ns: AtomicU64,
}

impl<Rx: WireSample> Inbox<Rx> {
    fn new() -> Self {
        Inbox {
            queue: Mutex::new(VecDeque::with_capacity(INBOX_CAPACITY)),
            arrived: Condvar::new(),
            refused: AtomicU64::new(0),
            peer: Mutex::new(None),
            alive: Mutex::new(Vec::new()),
            heard_ns: AtomicU64::new(0),
        }
    }

    fn peer(&self) -> Option<Peer> {
        self.peer.lock().ok().and_then(|p| *p)
    }

    fn is_alive(&self, id: &[u8; 16]) -> bool {
        self.alive.lock().map(|a| a.contains(id)).unwrap_or(false)
    }

    /// The peer still holds the loop: its liveliness token is alive, or
    /// one of its samples arrived within `HEARD_WITHIN_NS` of `now`.
    fn holds(&self, peer: &Peer, now: u64) -> bool {
        let heard = self.heard_ns.load(Ordering::Relaxed);
        self.is_alive(&peer.zid) || (heard != 0 && now.saturating_sub(heard) < HEARD_WITHIN_NS)
    }

    fn refuse(&self) {
        self.refused.fetch_add(1, Ordering::Relaxed);
    }

    /// Takes the released arrivals; the newest of the peer's, if any.
    fn drain(&self, queue: &mut VecDeque<Arrival<Rx>>, now: u64) -> Option<Rx> {
        let peer = self.peer()?;
        let mut newest = None;
        while queue.front().is_some_and(|a| a.release_ns <= now) {
            let Some(arrival) = queue.pop_front() else {
                break;
            };
            if arrival.from == peer {
                self.heard_ns.store(arrival.release_ns, Ordering::Relaxed);
                newest = Some(arrival.sample);
            } else {
                self.refuse();
            }
        }
        newest
    }
}

/// One end of a loop over zenoh.
pub struct NetLink<Tx: WireSample, Rx: WireSample> {
    publisher: Publisher<'static>,
    _subscriber: Subscriber<()>,
    _peer_watch: Subscriber<()>,
    _token: LivelinessToken,
    _handshake: Option<Queryable<()>>,
    inbox: Arc<Inbox<Rx>>,
    /// The plant's: set when it takes a controller whose model differs.
    model_differences: Arc<OnceLock<Vec<String>>>,
    attachment: [u8; wire::ATTACHMENT_BYTES],
    wait: Wait,
    _tx: PhantomData<Tx>,
    // Dropped last: the declarations above belong to it.
    _session: Session,
}

pub type PlantNetLink = NetLink<StateSample, CommandSample>;
pub type ControllerNetLink = NetLink<CommandSample, StateSample>;

/// Builds a `NetLink` (options first, then `plant` or `controller`).
pub struct NetLinkBuilder {
    loop_name: String,
    identity: LoopIdentity,
    wait: Wait,
    options: NetOptions,
    timeout: Duration,
    #[cfg(feature = "net-faults")]
    faults: Option<Faults>,
}

impl NetLinkBuilder {
    pub fn new(loop_name: &str, identity: LoopIdentity, options: NetOptions) -> Self {
        NetLinkBuilder {
            loop_name: loop_name.to_string(),
            identity,
            wait: Wait::Event,
            options,
            timeout: Duration::from_secs(10),
            #[cfg(feature = "net-faults")]
            faults: None,
        }
    }

    /// The test fault layer on this end's received samples.
    #[cfg(feature = "net-faults")]
    pub fn faults(mut self, faults: Option<Faults>) -> Self {
        self.faults = faults;
        self
    }

    pub fn wait(mut self, wait: Wait) -> Self {
        self.wait = wait;
        self
    }

    /// How long the controller's handshake waits for the plant.
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = timeout;
        self
    }

    /// The plant's end: listens, answers the handshake, takes one controller.
    pub fn plant(self) -> Result<PlantNetLink, ConnectError> {
        let [state, command, handshake, _] = keys(&self.loop_name);
        // The plant's states carry no key: their receiver knows its plant
        // by the endpoint it connected to.
        let parts =
            self.open::<StateSample, CommandSample>(Role::Plant, &state, &command, [0; 16])?;
        let ours = self.identity.clone();
        let inbox = parts.inbox.clone();
        let accepted = Arc::new(OnceLock::new());
        let differences = accepted.clone();
        let zid = parts.zid;
        let queryable = parts
            .session
            .declare_queryable(handshake)
            .callback(move |query| {
                let text = query
                    .payload()
                    .map(|p| String::from_utf8_lossy(&p.to_bytes()).into_owned())
                    .unwrap_or_default();
                let verdict = Hello::parse(&text).and_then(|hello| {
                    let mut peer = inbox
                        .peer
                        .lock()
                        .map_err(|_| Refusal::Malformed("poisoned".into()))?;
                    // A controller whose liveliness token is gone (killed,
                    // exited) no longer holds the loop: the next one takes
                    // over, as over iceoryx2.
                    let serving = (*peer).filter(|p| inbox.holds(p, monotonic_ns()));
                    let model = judge(&ours, &hello, serving)?;
                    let taken = Peer {
                        zid: hello.sender,
                        key: hello.secret,
                    };
                    if *peer != Some(taken) {
                        // What was heard was the predecessor's.
                        inbox.heard_ns.store(0, Ordering::Relaxed);
                    }
                    *peer = Some(taken);
                    let _ = differences.set(model);
                    Ok(())
                });
                let key = query.key_expr().clone();
                let _ = match verdict {
                    Ok(()) => query
                        .reply(key, Welcome::of(&ours, zid).to_text().into_bytes())
                        .wait(),
                    Err(refusal) => query.reply_err(refusal.to_text().into_bytes()).wait(),
                };
            })
            .wait()
            .map_err(|e| zenoh_error("handshake queryable", e))?;
        Ok(parts.into_link(self.wait, Some(queryable), accepted))
    }

    /// The controller's end: connects and asks the plant to take it.
    pub fn controller(self) -> Result<ControllerNetLink, ConnectError> {
        let [state, command, handshake, _] = keys(&self.loop_name);
        let secret = random_secret().map_err(|e| zenoh_error("secret (/dev/urandom)", e))?;
        let parts =
            self.open::<CommandSample, StateSample>(Role::Controller, &command, &state, secret)?;
        let hello = Hello::of(&self.identity, parts.zid, secret).to_text();
        let end = monotonic_ns() + self.timeout.as_nanos() as u64;
        let mut differences = None;
        // "Taken" is asked again until the timeout: the controller before
        // this one may be going away (its liveliness token not yet gone).
        let mut taken = false;
        while differences.is_none() {
            if monotonic_ns() > end || stop_requested() {
                if taken {
                    return Err(self.refused(Refusal::Taken));
                }
                return Err(ConnectError::NoPeer {
                    loop_name: self.loop_name.clone(),
                    role: "plant",
                    seconds: self.timeout.as_secs_f64(),
                });
            }
            let replies = parts
                .session
                .get(handshake.as_str())
                .payload(hello.clone().into_bytes())
                .timeout(HANDSHAKE_QUERY)
                .wait()
                .map_err(|e| zenoh_error("handshake query", e))?;
            let asked = monotonic_ns();
            while let Ok(reply) = replies.recv() {
                match reply.result() {
                    Ok(sample) => {
                        let text =
                            String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned();
                        if let Some(welcome) = Welcome::parse(&text) {
                            if let Ok(mut peer) = parts.inbox.peer.lock() {
                                *peer = Some(Peer {
                                    zid: welcome.sender,
                                    key: [0; 16],
                                });
                            }
                            differences = Some(
                                self.identity
                                    .differences(&welcome.parameters, Some(&welcome.hash)),
                            );
                            break;
                        }
                    }
                    Err(error) => {
                        let text =
                            String::from_utf8_lossy(&error.payload().to_bytes()).into_owned();
                        match Refusal::parse(&text) {
                            Refusal::Taken => taken = true,
                            refusal => return Err(self.refused(refusal)),
                        }
                    }
                }
            }
            // No plant yet (or the link is still coming up): ask again.
            let waited = monotonic_ns() - asked;
            if differences.is_none() && waited < 100_000_000 {
                std::thread::sleep(Duration::from_nanos(100_000_000 - waited));
            }
        }
        let model = Arc::new(OnceLock::new());
        let _ = model.set(differences.unwrap_or_default());
        Ok(parts.into_link(self.wait, None, model))
    }

    fn refused(&self, refusal: Refusal) -> ConnectError {
        let loop_name = self.loop_name.clone();
        match refusal {
            Refusal::Identity(differences) => ConnectError::IdentityMismatch {
                loop_name,
                differences,
            },
            Refusal::Model(differences) => ConnectError::ModelMismatch {
                loop_name,
                differences,
            },
            Refusal::Taken => ConnectError::AlreadyConnected {
                loop_name,
                role: Role::Controller.key(),
            },
            Refusal::Malformed(text) => {
                zenoh_error("handshake", format!("the plant answered {text:?}"))
            }
        }
    }

    /// The session, the publisher, the subscriber and the liveliness of one end.
    fn open<Tx: WireSample, Rx: WireSample>(
        &self,
        role: Role,
        tx_key: &str,
        rx_key: &str,
        key: [u8; 16],
    ) -> Result<Parts<Rx>, ConnectError> {
        let config = self.options.session_config(&self.loop_name, role)?;
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| zenoh_error("open session", e))?;
        let zid = session.zid().to_le_bytes();
        let loop_tag = wire::fnv1a(self.loop_name.as_bytes());
        let publisher = session
            .declare_publisher(tx_key.to_string())
            // The newest value matters: drop rather than block the loop when congested.
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| zenoh_error("publisher", e))?;
        let inbox = Arc::new(Inbox::<Rx>::new());
        let receiver = inbox.clone();
        let expected_type = wire::fnv1a(Rx::TYPE_NAME.as_bytes());
        #[cfg(feature = "net-faults")]
        let fault_layer = self.faults.as_ref().map(faults::FaultLayer::new);
        let subscriber = session
            .declare_subscriber(rx_key.to_string())
            .callback(move |sample: Sample| {
                let from = sample
                    .attachment()
                    .and_then(|a| Attachment::parse(&a.to_bytes()))
                    .filter(|a| a.type_tag == expected_type && a.loop_tag == loop_tag);
                let value = wire::sample_from_bytes::<Rx>(&sample.payload().to_bytes());
                let (Some(from), Some(value)) = (from, value) else {
                    receiver.refuse();
                    return;
                };
                let now = monotonic_ns();
                #[cfg(feature = "net-faults")]
                let Some(release_ns) = fault_layer.as_ref().map_or(Some(now), |l| l.admit(now))
                else {
                    return;
                };
                #[cfg(not(feature = "net-faults"))]
                let release_ns = now;
                if let Ok(mut queue) = receiver.queue.lock() {
                    if queue.len() == INBOX_CAPACITY {
                        queue.pop_front();
                    }
                    queue.push_back(Arrival {
                        release_ns,
                        from: Peer {
                            zid: from.sender,
                            key: from.key,
                        },
                        sample: value,
                    });
                    receiver.arrived.notify_one();
                }
            })
            .wait()
            .map_err(|e| zenoh_error("subscriber", e))?;
        let [_, _, _, peer] = keys(&self.loop_name);
        let other = match role {
            Role::Plant => Role::Controller,
            Role::Controller => Role::Plant,
        };
        let watched = inbox.clone();
        let peer_watch = session
            .liveliness()
            .declare_subscriber(format!("{peer}/{}/*", other.key()))
            .history(true)
            .callback(move |sample: Sample| {
                let id = sample
                    .key_expr()
                    .as_str()
                    .rsplit('/')
                    .next()
                    .and_then(handshake::unhex);
                if let (Some(id), Ok(mut alive)) = (id, watched.alive.lock()) {
                    alive.retain(|a| *a != id);
                    if sample.kind() == SampleKind::Put {
                        alive.push(id);
                    }
                }
            })
            .wait()
            .map_err(|e| zenoh_error("liveliness subscriber", e))?;
        let token = session
            .liveliness()
            .declare_token(format!("{peer}/{}/{}", role.key(), hex(&zid)))
            .wait()
            .map_err(|e| zenoh_error("liveliness token", e))?;
        Ok(Parts {
            session,
            zid,
            publisher,
            subscriber,
            peer_watch,
            token,
            inbox,
            attachment: Attachment::new::<Tx>(loop_tag, zid, key).to_bytes(),
        })
    }
}

struct Parts<Rx> {
    session: Session,
    zid: [u8; 16],
    publisher: Publisher<'static>,
    subscriber: Subscriber<()>,
    peer_watch: Subscriber<()>,
    token: LivelinessToken,
    inbox: Arc<Inbox<Rx>>,
    attachment: [u8; wire::ATTACHMENT_BYTES],
}

impl<Rx: WireSample> Parts<Rx> {
    fn into_link<Tx: WireSample>(
        self,
        wait: Wait,
        handshake: Option<Queryable<()>>,
        model_differences: Arc<OnceLock<Vec<String>>>,
    ) -> NetLink<Tx, Rx> {
        NetLink {
            publisher: self.publisher,
            _subscriber: self.subscriber,
            _peer_watch: self.peer_watch,
            _token: self.token,
            _handshake: handshake,
            inbox: self.inbox,
            model_differences,
            attachment: self.attachment,
            wait,
            _tx: PhantomData,
            _session: self.session,
        }
    }
}

impl<Tx: WireSample, Rx: WireSample> Endpoint for NetLink<Tx, Rx> {
    type Tx = Tx;
    type Rx = Rx;

    fn transport(&self) -> &'static str {
        "zenoh"
    }

    fn wait(&self) -> Wait {
        self.wait
    }

    fn delivered_by_own_threads(&self) -> bool {
        true
    }

    fn model_differences(&self) -> &[String] {
        self.model_differences.get().map_or(&[], Vec::as_slice)
    }

    /// The handshake settled the peer and its liveliness token is alive.
    fn peer_connected(&self) -> bool {
        self.inbox
            .peer()
            .is_some_and(|peer| self.inbox.is_alive(&peer.zid))
    }

    fn send(&self, empty: Tx, fill: impl FnOnce(&mut Tx)) -> Result<(), SendError> {
        let mut sample = empty;
        fill(&mut sample);
        self.publisher
            .put(wire::sample_bytes(&sample).to_vec())
            .attachment(self.attachment.to_vec())
            .wait()
            .map_err(|e| SendError {
                transport: "zenoh",
                detail: e.to_string(),
            })
    }

    fn try_receive(&self) -> Option<Rx> {
        let mut queue = self.inbox.queue.lock().ok()?;
        self.inbox.drain(&mut queue, monotonic_ns())
    }

    fn receive_until(&self, deadline_ns: u64) -> Option<Rx> {
        let mut queue = self.inbox.queue.lock().ok()?;
        loop {
            let now = monotonic_ns();
            if let Some(sample) = self.inbox.drain(&mut queue, now) {
                return Some(sample);
            }
            if now >= deadline_ns || stop_requested() {
                return None;
            }
            // Until the deadline, the next delayed arrival, or a nap's end.
            let mut until = deadline_ns.min(now + MAX_NAP_NS);
            if let Some(front) = queue.front() {
                until = until.min(front.release_ns.max(now + 1_000));
            }
            queue = match self
                .inbox
                .arrived
                .wait_timeout(queue, Duration::from_nanos(until - now))
            {
                Ok((queue, _)) => queue,
                Err(_) => return None,
            };
        }
    }

    fn refused_samples(&self) -> u64 {
        self.inbox.refused.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_controller_heard_recently_holds_the_loop_without_its_liveliness_token() {
        let inbox = Inbox::<CommandSample>::new();
        let peer = Peer {
            zid: [3; 16],
            key: [9; 16],
        };
        let t = 10_000_000_000;
        // Neither a token nor a sample: gone.
        assert!(!inbox.holds(&peer, t));
        *inbox.peer.lock().expect("unpoisoned") = Some(peer);
        let mut queue = VecDeque::new();
        queue.push_back(Arrival {
            release_ns: t,
            from: peer,
            sample: CommandSample::EMPTY,
        });
        assert!(inbox.drain(&mut queue, t).is_some());
        // Its token dropped (or never seen), but its command just arrived.
        assert!(inbox.holds(&peer, t + HEARD_WITHIN_NS - 1));
        assert!(!inbox.holds(&peer, t + HEARD_WITHIN_NS));
        // Its token alive, nothing heard for long: still holds.
        inbox.alive.lock().expect("unpoisoned").push(peer.zid);
        assert!(inbox.holds(&peer, t + 10 * HEARD_WITHIN_NS));
    }
}
