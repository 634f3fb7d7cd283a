//! The loop's read-only mirror for monitors (`ctc monitor`).
//!
//! The loop's own services (state, command and their events) admit one
//! publisher and one subscriber each, which is what refuses a second plant
//! or controller. A monitor never opens a port on them: the plant publishes
//! a small `MonitorSample` to a service of its own, `ctc/<loop>/monitor`
//! (one publisher, up to `MAX_MONITORS` subscribers), every
//! `MIRROR_INTERVAL_S` of plant time and only while a monitor is attached.
//! The sample is written in place into iceoryx2's shared memory (zero-copy,
//! no allocation of ours; iceoryx2's loan allocates its small chunk state as
//! for every publish). A monitor that attaches, stops reading or leaves
//! changes nothing the plant waits for: the service overwrites the oldest
//! sample of a full buffer (safe overflow), so the publish never blocks.
//!
//! The monitor service carries its own attributes (the loop's services have
//! seven of iceoryx2's eight in use): the scenario's name, the mode, the
//! structure and the horizon, which `ctc monitor --list` shows.

use std::fmt::Debug;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::AttributeSpecifier;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

use crate::capacity::{MAX_L, MAX_N};
use crate::scenario::{LoopMode, Scenario};
use crate::transport::{service_names, Ipc, LoopIdentity};

/// Monitors one loop admits at once.
pub const MAX_MONITORS: usize = 4;
/// Plant time between two mirror samples (s): 20 per second of plant time.
pub const MIRROR_INTERVAL_S: f64 = 0.05;
/// Samples a monitor's subscriber holds between two reads (the newest win).
const MONITOR_BUFFER: usize = 16;
/// How long `MonitorLink::attach` waits for the plant's publisher on a
/// monitor service that has none (a plant that is just starting creates
/// the service, then its publisher).
pub const ATTACH_GRACE_S: f64 = 1.0;

/// Latency percentiles carried in a mirror sample: p50, p90, p99, p99.9,
/// p99.99 and the maximum, in nanoseconds (0 when nothing was recorded).
pub const MIRROR_PERCENTILES: [f64; 5] = crate::latency::PERCENTILES;

/// What the plant tells its monitors, every `MIRROR_INTERVAL_S`.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("ctc::MonitorSample.v1")]
pub struct MonitorSample {
    /// The period (state sequence number) and plant time (s).
    pub seq: u64,
    pub t: f64,
    /// CLOCK_MONOTONIC when the plant published it (ns).
    pub sent_ns: u64,
    /// sigma of the latest measurement (m or rad).
    pub sigma: f64,
    /// Periods served so far (by a command or a stand-in).
    pub steps: u64,
    /// Periods of the whole run (the scenario's horizon / h).
    pub total_steps: u64,
    /// Realtime: periods without a timely command, of which machine stalls;
    /// the longest run of consecutive misses; the outages so far.
    pub deadline_misses: u64,
    pub machine_stalls: u64,
    pub longest_miss_run: u64,
    pub outages: u64,
    /// Commands refused (non-finite, beyond the limit) or failed (status not ok).
    pub rejected_commands: u64,
    pub failed_commands: u64,
    /// Periods in which the safe command was applied.
    pub safe_applied: u64,
    /// The controller's compute time of the latest command received (ns).
    pub compute_ns: u64,
    /// Percentiles (`MIRROR_PERCENTILES`, then the maximum) of the round
    /// trip and of the tick lateness (realtime), in ns, and their counts.
    pub round_trip_ns: [u64; 6],
    pub tick_lateness_ns: [u64; 6],
    pub round_trip_count: u64,
    pub tick_lateness_count: u64,
    /// 1 realtime, 0 lockstep.
    pub realtime: u32,
    /// 1 while the controller is taken as gone (an outage).
    pub in_outage: u32,
    /// The latest command's `CommandStatus` code.
    pub command_status: u32,
    /// 0 while running; the letter's ASCII code (`A`, `B`, `C`) once the run is over.
    pub letter: u32,
    /// Valid entries of q and u.
    pub n: u32,
    pub l: u32,
    /// The force applied in the latest period.
    pub u: [f64; MAX_L],
    pub q: [f64; MAX_N],
}

// No implicit padding.
const _: () = assert!(
    std::mem::size_of::<MonitorSample>() == 8 * 14 + 8 * 12 + 8 * 2 + 4 * 6 + 8 * MAX_L + 8 * MAX_N
);

impl MonitorSample {
    pub const EMPTY: MonitorSample = MonitorSample {
        seq: 0,
        t: 0.0,
        sent_ns: 0,
        sigma: 0.0,
        steps: 0,
        total_steps: 0,
        deadline_misses: 0,
        machine_stalls: 0,
        longest_miss_run: 0,
        outages: 0,
        rejected_commands: 0,
        failed_commands: 0,
        safe_applied: 0,
        compute_ns: 0,
        round_trip_ns: [0; 6],
        tick_lateness_ns: [0; 6],
        round_trip_count: 0,
        tick_lateness_count: 0,
        realtime: 0,
        in_outage: 0,
        command_status: 0,
        letter: 0,
        n: 0,
        l: 0,
        u: [0.0; MAX_L],
        q: [0.0; MAX_N],
    };

    /// The letter of a finished run.
    pub fn letter(&self) -> Option<char> {
        char::from_u32(self.letter).filter(|c| c.is_ascii_uppercase())
    }
}

/// The name of a loop's monitor service.
pub fn monitor_service_name(loop_name: &str) -> String {
    format!("ctc/{loop_name}/monitor")
}

/// Why a mirror or a monitor could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum MonitorError {
    #[error(
        "no loop `{0}` is running here (no service `ctc/{0}/monitor`); \
         `ctc monitor --list` lists the running loops"
    )]
    NoSuchLoop(String),
    #[error(
        "loop `{0}` is running but its plant publishes no monitor service \
         (`ctc/{0}/monitor`): only the ctc plant does (a driver in another \
         language does not)"
    )]
    NoMirror(String),
    #[error("loop `{0}` already has {MAX_MONITORS} monitors attached")]
    TooManyMonitors(String),
    #[error("loop `{0}` already has a plant publishing its monitor service")]
    MirrorTaken(String),
    #[error(
        "loop `{0}` has ended: its monitor service is still there (another \
         monitor holds it) but no live plant publishes on it"
    )]
    Ended(String),
    #[error("iceoryx2: {what}: {detail}")]
    Iceoryx { what: &'static str, detail: String },
}

fn iceoryx(what: &'static str, e: impl Debug) -> MonitorError {
    MonitorError::Iceoryx {
        what,
        detail: format!("{e:?}"),
    }
}

/// The attributes the plant writes on its monitor service (8 at most).
pub const MONITOR_ATTRIBUTES: [&str; 8] = [
    "scenario",
    "mode",
    "model",
    "coordinates",
    "sizes",
    "h",
    "horizon",
    "plant-wait",
];

fn monitor_service<'a>(
    node: &'a Node<Ipc>,
    name: &'a ServiceName,
) -> iceoryx2::service::builder::publish_subscribe::Builder<MonitorSample, (), Ipc> {
    node.service_builder(name)
        .publish_subscribe::<MonitorSample>()
        .subscriber_max_buffer_size(MONITOR_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_publishers(1)
        .max_subscribers(MAX_MONITORS)
}

fn node(name: &str) -> Result<Node<Ipc>, MonitorError> {
    set_log_level(LogLevel::Error);
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| iceoryx("node name", e))?)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| iceoryx("node", e))
}

/// The plant's end of the monitor service.
pub struct Mirror {
    publisher: Publisher<Ipc, MonitorSample, ()>,
    service: PortFactory<Ipc, MonitorSample, ()>,
    _node: Node<Ipc>,
}

impl Mirror {
    /// Creates (or, when a monitor still holds it from an earlier run,
    /// opens) `ctc/<loop>/monitor` and its one publisher.
    pub fn create(
        loop_name: &str,
        scenario: &Scenario,
        mode: LoopMode,
        plant_wait: &str,
    ) -> Result<Self, MonitorError> {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError as Create;
        let node = node(&format!("ctc-plant-mirror-{loop_name}"))?;
        let name = ServiceName::new(&monitor_service_name(loop_name))
            .map_err(|e| iceoryx("service name", e))?;
        let identity = LoopIdentity::of_plant(scenario);
        let structure = |key: &str| {
            identity
                .entries
                .iter()
                .find(|(k, _)| *k == key)
                .map(|(_, v)| v.clone())
                .unwrap_or_default()
        };
        let values = [
            scenario.name.clone(),
            mode.key().to_string(),
            structure("model"),
            structure("coordinates"),
            structure("sizes"),
            structure("h"),
            format!("{}", scenario.horizon),
            plant_wait.to_string(),
        ];
        let mut attributes = AttributeSpecifier::new();
        for (key, value) in MONITOR_ATTRIBUTES.iter().zip(&values) {
            let k = (*key).try_into().map_err(|e| iceoryx("attribute key", e))?;
            let v = value
                .as_str()
                .try_into()
                .map_err(|e| iceoryx("attribute value", e))?;
            attributes = attributes
                .define(&k, &v)
                .map_err(|e| iceoryx("attribute", e))?;
        }
        let mut service = None;
        for _ in 0..100 {
            match monitor_service(&node, &name).create_with_attributes(&attributes) {
                Ok(s) => {
                    service = Some(s);
                    break;
                }
                Err(Create::AlreadyExists | Create::IsBeingCreatedByAnotherInstance) => {
                    if let Ok(s) = monitor_service(&node, &name).open() {
                        service = Some(s);
                        break;
                    }
                    std::thread::sleep(std::time::Duration::from_millis(2));
                }
                Err(e) => return Err(iceoryx("create monitor service", e)),
            }
        }
        let service = service.ok_or_else(|| {
            iceoryx(
                "open or create monitor service",
                "gave up after 100 attempts",
            )
        })?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|_| MonitorError::MirrorTaken(loop_name.to_string()))?;
        Ok(Mirror {
            publisher,
            service,
            _node: node,
        })
    }

    /// True while at least one monitor is attached (one atomic read).
    #[inline]
    pub fn watched(&self) -> bool {
        self.service.dynamic_config().number_of_subscribers() > 0
    }

    /// Loans a sample, writes it in place and sends it. No notification:
    /// monitors poll at their own pace.
    #[inline]
    pub fn publish(&self, fill: impl FnOnce(&mut MonitorSample)) -> Result<(), String> {
        let sample = self.publisher.loan_uninit().map_err(|e| format!("{e:?}"))?;
        let mut sample = sample.write_payload(MonitorSample::EMPTY);
        fill(sample.payload_mut());
        sample.send().map(|_| ()).map_err(|e| format!("{e:?}"))
    }
}

/// What a loop's monitor service says about it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoopInfo {
    pub loop_name: String,
    /// The attributes of `MONITOR_ATTRIBUTES` (empty values when absent).
    pub attributes: Vec<(String, String)>,
    /// Monitors attached now.
    pub monitors: usize,
    /// False for a loop whose plant publishes no monitor service (listed
    /// from its state service: scenario and mode are then unknown).
    pub mirrored: bool,
}

impl LoopInfo {
    pub fn get(&self, key: &str) -> &str {
        self.attributes
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
            .unwrap_or("")
    }
}

/// A monitor's read-only end of a loop.
pub struct MonitorLink {
    subscriber: Subscriber<Ipc, MonitorSample, ()>,
    service: PortFactory<Ipc, MonitorSample, ()>,
    info: LoopInfo,
    _node: Node<Ipc>,
}

impl MonitorLink {
    /// Attaches to `loop_name`'s monitor service. Opens no port on the
    /// loop's own services.
    pub fn attach(loop_name: &str) -> Result<Self, MonitorError> {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as Open;
        let name = ServiceName::new(&monitor_service_name(loop_name))
            .map_err(|_| MonitorError::NoSuchLoop(loop_name.to_string()))?;
        let node = node(&format!("ctc-monitor-{}", std::process::id()))?;
        let service = match monitor_service(&node, &name).open() {
            Ok(s) => s,
            Err(Open::DoesNotExist) => {
                let [state, ..] = service_names(loop_name);
                let exists = ServiceName::new(&state)
                    .ok()
                    .and_then(|s| {
                        Ipc::does_exist(&s, node.config(), MessagingPattern::PublishSubscribe).ok()
                    })
                    .unwrap_or(false);
                return Err(if exists {
                    MonitorError::NoMirror(loop_name.to_string())
                } else {
                    MonitorError::NoSuchLoop(loop_name.to_string())
                });
            }
            Err(Open::ExceedsMaxNumberOfNodes) => {
                return Err(MonitorError::TooManyMonitors(loop_name.to_string()))
            }
            Err(e) => return Err(iceoryx("open monitor service", e)),
        };
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|_| MonitorError::TooManyMonitors(loop_name.to_string()))?;
        let info = LoopInfo {
            loop_name: loop_name.to_string(),
            attributes: read_attributes(service.attributes()),
            monitors: service.dynamic_config().number_of_subscribers(),
            mirrored: true,
        };
        let link = MonitorLink {
            subscriber,
            service,
            info,
            _node: node,
        };
        // A service that a monitor outliving its run still holds: no plant
        // will publish on it again unless a new run takes the name.
        let asked = std::time::Instant::now();
        while !link.plant_alive() {
            if asked.elapsed().as_secs_f64() > ATTACH_GRACE_S {
                return Err(MonitorError::Ended(loop_name.to_string()));
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        Ok(link)
    }

    pub fn info(&self) -> &LoopInfo {
        &self.info
    }

    /// True while the plant's publisher is attached. A plant that was
    /// killed (SIGKILL, a crash) stays attached until some process removes
    /// its stale resources: `plant_alive` tells.
    pub fn plant_attached(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() > 0
    }

    /// True while the plant's publisher is attached and the process that
    /// holds it is alive (iceoryx2's node list; a node whose state cannot
    /// be read counts as alive). Reads the node folder: call it when the
    /// samples stop, not every period.
    pub fn plant_alive(&self) -> bool {
        use iceoryx2::node::{NodeState, NodeView};
        let mut publishers = Vec::new();
        self.service.dynamic_config().list_publishers(|p| {
            publishers.push(p.node_id);
            CallbackProgression::Continue
        });
        if publishers.is_empty() {
            return false;
        }
        let mut dead = 0;
        let listed = Node::<Ipc>::list(self._node.config(), |state| {
            if let NodeState::Dead(view) = &state {
                if publishers.contains(view.id()) {
                    dead += 1;
                }
            }
            CallbackProgression::Continue
        });
        listed.is_err() || dead < publishers.len()
    }

    /// Every sample that arrived since the last call, oldest first, into `out`.
    pub fn receive_all(&self, out: &mut Vec<MonitorSample>) -> Result<(), MonitorError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => out.push(*sample.payload()),
                Ok(None) => return Ok(()),
                Err(e) => return Err(iceoryx("receive", e)),
            }
        }
    }
}

fn read_attributes(
    attributes: &iceoryx2::service::attribute::AttributeSet,
) -> Vec<(String, String)> {
    MONITOR_ATTRIBUTES
        .iter()
        .map(|key| {
            let value = (*key)
                .try_into()
                .ok()
                .and_then(|k| attributes.key_value(&k, 0).map(|v| v.to_string()))
                .unwrap_or_default();
            (key.to_string(), value)
        })
        .collect()
}

/// The loops running on this machine (iceoryx2 service discovery): every
/// `ctc/<loop>/monitor` service, and every `ctc/<loop>/state` service
/// without one (a plant in another language), that a live process holds.
/// Sorted by loop name.
pub fn list_loops() -> Result<Vec<LoopInfo>, MonitorError> {
    use iceoryx2::node::NodeState;
    set_log_level(LogLevel::Error);
    let mut mirrored: Vec<LoopInfo> = Vec::new();
    let mut plain: Vec<LoopInfo> = Vec::new();
    Ipc::list(iceoryx2::config::Config::global_config(), |service| {
        let alive = service
            .dynamic_details
            .as_ref()
            .map(|d| d.nodes.iter().any(|n| matches!(n, NodeState::Alive(_))))
            .unwrap_or(false);
        let config = &service.static_details;
        let name = config.name().as_str();
        if alive && matches!(config.messaging_pattern(), iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_)) {
            if let Some(loop_name) = loop_of(name, "monitor") {
                mirrored.push(LoopInfo {
                    loop_name: loop_name.to_string(),
                    attributes: read_attributes(config.attributes()),
                    monitors: 0,
                    mirrored: true,
                });
            } else if let Some(loop_name) = loop_of(name, "state") {
                let attributes = config.attributes();
                let value = |key: &str| -> String {
                    key.try_into()
                        .ok()
                        .and_then(|k| attributes.key_value(&k, 0).map(|v| v.to_string()))
                        .unwrap_or_default()
                };
                plain.push(LoopInfo {
                    loop_name: loop_name.to_string(),
                    attributes: MONITOR_ATTRIBUTES
                        .iter()
                        .map(|key| (key.to_string(), value(key)))
                        .collect(),
                    monitors: 0,
                    mirrored: false,
                });
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| iceoryx("service list", e))?;
    for info in plain {
        if !mirrored.iter().any(|m| m.loop_name == info.loop_name) {
            mirrored.push(info);
        }
    }
    mirrored.sort_by(|a, b| a.loop_name.cmp(&b.loop_name));
    Ok(mirrored)
}

/// `ctc/<loop>/<tail>` -> `<loop>`.
fn loop_of<'a>(service: &'a str, tail: &str) -> Option<&'a str> {
    service
        .strip_prefix("ctc/")?
        .strip_suffix(tail)?
        .strip_suffix('/')
        .filter(|name| !name.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loop_names_come_out_of_service_names() {
        assert_eq!(loop_of("ctc/cell7/monitor", "monitor"), Some("cell7"));
        assert_eq!(loop_of("ctc/a/b/state", "state"), Some("a/b"));
        assert_eq!(loop_of("ctc/cell7/state-ready", "state"), None);
        assert_eq!(loop_of("ctc//monitor", "monitor"), None);
        assert_eq!(loop_of("other/cell7/monitor", "monitor"), None);
    }

    #[test]
    fn letters_are_read_only_when_set() {
        let mut s = MonitorSample::EMPTY;
        assert_eq!(s.letter(), None);
        s.letter = 'A' as u32;
        assert_eq!(s.letter(), Some('A'));
        s.letter = 7;
        assert_eq!(s.letter(), None);
    }
}
