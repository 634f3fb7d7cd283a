//! Ping-pong round trips with the loop's sample sizes (a 552 B
//! `StateSample` one way, a 112 B `CommandSample` back) over the transports
//! a loop could be built on: iceoryx2 (through the loop's own
//! `ctc_shared::transport::Link`, and through bare publisher/subscriber
//! ports), Unix datagram sockets and UDP on loopback.
//!
//! The ping end stamps a state, sends it and waits for the command that
//! answers it; the echo end (another process, see `loop_latency`) answers
//! each state with a command carrying its sequence number and nothing else.
//! The round trip is the same span the plant measures in the full loop:
//! from just before the state is sent to just after its answer arrived.

use std::fmt::Debug;
use std::io;
use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

use ctc_shared::latency::Latency;
use ctc_shared::rt::monotonic_ns;
use ctc_shared::sample::{CommandSample, PlantStatus, StateSample};
use ctc_shared::transport::{
    control_loop_service, ControllerLink, Endpoint, Ipc, LinkBuilder, LoopIdentity, PlantLink, Wait,
};

/// How long either end waits for the other's next sample before giving up.
pub const TIMEOUT: Duration = Duration::from_secs(5);
/// How long the ends wait for each other to connect.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);

/// A ping-pong transport and its way of waiting.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    /// `ctc_shared::transport::Link`, busy polling (the loop's `--wait spin`).
    LinkSpin,
    /// `ctc_shared::transport::Link`, iceoryx2 event wake-ups (`--wait event`).
    LinkEvent,
    /// Bare iceoryx2 publisher/subscriber ports, busy polling.
    RawSpin,
    UnixBlocking,
    UnixSpin,
    UdpBlocking,
    UdpSpin,
}

impl Transport {
    pub const ALL: [Transport; 7] = [
        Transport::LinkSpin,
        Transport::LinkEvent,
        Transport::RawSpin,
        Transport::UnixBlocking,
        Transport::UnixSpin,
        Transport::UdpBlocking,
        Transport::UdpSpin,
    ];

    /// The key on the echo process's command line.
    pub fn key(self) -> &'static str {
        match self {
            Transport::LinkSpin => "link-spin",
            Transport::LinkEvent => "link-event",
            Transport::RawSpin => "raw-spin",
            Transport::UnixBlocking => "unix-blocking",
            Transport::UnixSpin => "unix-spin",
            Transport::UdpBlocking => "udp-blocking",
            Transport::UdpSpin => "udp-spin",
        }
    }

    pub fn from_key(key: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.key() == key)
    }

    /// True for the busy-polling variants.
    pub fn spins(self) -> bool {
        matches!(
            self,
            Transport::LinkSpin | Transport::RawSpin | Transport::UnixSpin | Transport::UdpSpin
        )
    }
}

/// The ping end: sends states, receives commands.
pub trait PingEnd {
    fn send_state(&mut self, state: &StateSample) -> Result<(), String>;
    /// The next command, or None at the absolute CLOCK_MONOTONIC `deadline_ns`.
    fn receive_command(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>, String>;
}

/// The echo end: receives states, sends commands.
pub trait EchoEnd {
    /// The next state, or None at the absolute CLOCK_MONOTONIC `deadline_ns`.
    fn receive_state(&mut self, deadline_ns: u64) -> Result<Option<StateSample>, String>;
    fn send_command(&mut self, command: &CommandSample) -> Result<(), String>;
}

/// `warmup + iterations` round trips; the last `iterations` are recorded
/// (ns). Then tells the echo end to exit.
pub fn ping<P: PingEnd>(
    end: &mut P,
    warmup: u64,
    iterations: u64,
    latency: &mut Latency,
) -> Result<(), String> {
    let timeout = TIMEOUT.as_nanos() as u64;
    let mut state = StateSample::EMPTY;
    state.n = 3;
    for seq in 0..warmup + iterations {
        let sent_ns = monotonic_ns();
        state.seq = seq;
        state.sent_ns = sent_ns;
        state.t = seq as f64 * 1e-3;
        end.send_state(&state)?;
        loop {
            match end.receive_command(sent_ns + timeout)? {
                Some(command) if command.seq == seq => break,
                Some(_) => continue,
                None => {
                    return Err(format!(
                        "no answer to round trip {seq} within {} s",
                        TIMEOUT.as_secs()
                    ))
                }
            }
        }
        let round_trip = monotonic_ns() - sent_ns;
        if seq >= warmup {
            latency.record(round_trip);
        }
    }
    let mut finished = StateSample::EMPTY;
    finished.seq = warmup + iterations;
    finished.status = PlantStatus::Finished as u32;
    end.send_state(&finished)
}

/// Answers states until the ping end says it is finished; returns the number answered.
pub fn echo<E: EchoEnd>(end: &mut E) -> Result<u64, String> {
    let timeout = TIMEOUT.as_nanos() as u64;
    let mut answered = 0;
    loop {
        let Some(state) = end.receive_state(monotonic_ns() + timeout)? else {
            return Err(format!(
                "no state for {} s after {answered} answers",
                TIMEOUT.as_secs()
            ));
        };
        if state.status == PlantStatus::Finished as u32 {
            return Ok(answered);
        }
        let mut command = CommandSample::EMPTY;
        command.seq = state.seq;
        command.l = 1;
        end.send_command(&command)?;
        answered += 1;
    }
}

// ---------------------------------------------------------------------------
// iceoryx2 through the loop's Link.

/// The identity both Link ends of a ping-pong carry (nothing to disagree on).
pub fn pingpong_identity() -> LoopIdentity {
    LoopIdentity {
        entries: vec![("kind", "ping-pong".to_string())],
        // iceoryx2 refuses empty attribute values: one placeholder each.
        parameters: vec![("ping-pong".to_string(), "1".to_string())],
        parameter_hash: "0".to_string(),
        allow_model_mismatch: false,
    }
}

fn wait_of(transport: Transport) -> Wait {
    if transport.spins() {
        Wait::Spin
    } else {
        Wait::Event
    }
}

/// The ping end of a Link ping-pong (the plant's side of a loop).
pub fn link_ping(loop_name: &str, transport: Transport) -> Result<PlantLink, String> {
    LinkBuilder::new(loop_name, pingpong_identity())
        .wait(wait_of(transport))
        .plant()
        .map_err(|e| format!("iceoryx2 ping end: {e}"))
}

/// The echo end of a Link ping-pong (the controller's side), connected to its peer.
pub fn link_echo(loop_name: &str, transport: Transport) -> Result<ControllerLink, String> {
    let link = LinkBuilder::new(loop_name, pingpong_identity())
        .wait(wait_of(transport))
        .controller()
        .map_err(|e| format!("iceoryx2 echo end: {e}"))?;
    if !link.wait_for_peer(CONNECT_TIMEOUT) {
        return Err(format!(
            "no ping end on `{loop_name}` within {CONNECT_TIMEOUT:?}"
        ));
    }
    Ok(link)
}

impl PingEnd for PlantLink {
    #[inline]
    fn send_state(&mut self, state: &StateSample) -> Result<(), String> {
        self.send(StateSample::EMPTY, |s| *s = *state)
            .map_err(|e| e.to_string())
    }

    #[inline]
    fn receive_command(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>, String> {
        Ok(self.receive_until(deadline_ns))
    }
}

impl EchoEnd for ControllerLink {
    #[inline]
    fn receive_state(&mut self, deadline_ns: u64) -> Result<Option<StateSample>, String> {
        Ok(self.receive_until(deadline_ns))
    }

    #[inline]
    fn send_command(&mut self, command: &CommandSample) -> Result<(), String> {
        self.send(CommandSample::EMPTY, |c| *c = *command)
            .map_err(|e| e.to_string())
    }
}

// ---------------------------------------------------------------------------
// Bare iceoryx2 publisher/subscriber ports, busy polling.

/// One end of a bare iceoryx2 ping-pong: no events, no identity attributes,
/// the same service configuration as the loop (latest value only).
pub struct RawEnd<
    Tx: ZeroCopySend + Debug + Copy + 'static,
    Rx: ZeroCopySend + Debug + Copy + 'static,
> {
    publisher: Publisher<Ipc, Tx, ()>,
    subscriber: Subscriber<Ipc, Rx, ()>,
    tx_service: PortFactory<Ipc, Tx, ()>,
    rx_service: PortFactory<Ipc, Rx, ()>,
    _node: Node<Ipc>,
}

fn raw_service<T: ZeroCopySend + Debug + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<PortFactory<Ipc, T, ()>, String> {
    let service_name = ServiceName::new(name).map_err(|e| format!("service name: {e:?}"))?;
    control_loop_service::<T>(node, &service_name)
        .open_or_create()
        .map_err(|e| format!("iceoryx2 service {name}: {e:?}"))
}

impl<Tx: ZeroCopySend + Debug + Copy + 'static, Rx: ZeroCopySend + Debug + Copy + 'static>
    RawEnd<Tx, Rx>
{
    fn connect(node_name: &str, tx_name: &str, rx_name: &str) -> Result<Self, String> {
        set_log_level(LogLevel::Error);
        let node = NodeBuilder::new()
            .name(&NodeName::new(node_name).map_err(|e| format!("node name: {e:?}"))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| format!("iceoryx2 node: {e:?}"))?;
        let tx_service = raw_service::<Tx>(&node, tx_name)?;
        let rx_service = raw_service::<Rx>(&node, rx_name)?;
        let publisher = tx_service
            .publisher_builder()
            .create()
            .map_err(|e| format!("iceoryx2 publisher: {e:?}"))?;
        let subscriber = rx_service
            .subscriber_builder()
            .create()
            .map_err(|e| format!("iceoryx2 subscriber: {e:?}"))?;
        Ok(RawEnd {
            publisher,
            subscriber,
            tx_service,
            rx_service,
            _node: node,
        })
    }

    /// Waits until the peer's ports are attached, at most `timeout`.
    pub fn wait_for_peer(&self, timeout: Duration) -> bool {
        let end = monotonic_ns() + timeout.as_nanos() as u64;
        while self.tx_service.dynamic_config().number_of_subscribers() == 0
            || self.rx_service.dynamic_config().number_of_publishers() == 0
        {
            if monotonic_ns() > end {
                return false;
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        true
    }

    #[inline]
    fn send(&self, value: &Tx) -> Result<(), String> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| format!("iceoryx2 loan: {e:?}"))?;
        sample
            .write_payload(*value)
            .send()
            .map_err(|e| format!("iceoryx2 send: {e:?}"))?;
        Ok(())
    }

    #[inline]
    fn receive_until(&self, deadline_ns: u64) -> Result<Option<Rx>, String> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => return Ok(Some(*sample.payload())),
                Ok(None) => {}
                Err(e) => return Err(format!("iceoryx2 receive: {e:?}")),
            }
            if monotonic_ns() >= deadline_ns {
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }
}

fn raw_names(name: &str) -> (String, String) {
    (
        format!("ctc-bench/{name}/ping"),
        format!("ctc-bench/{name}/pong"),
    )
}

/// The ping end of a bare iceoryx2 ping-pong.
pub fn raw_ping(name: &str) -> Result<RawEnd<StateSample, CommandSample>, String> {
    let (ping, pong) = raw_names(name);
    RawEnd::connect(&format!("ctc-bench-ping-{name}"), &ping, &pong)
}

/// The echo end of a bare iceoryx2 ping-pong, connected to its peer.
pub fn raw_echo(name: &str) -> Result<RawEnd<CommandSample, StateSample>, String> {
    let (ping, pong) = raw_names(name);
    let end = RawEnd::connect(&format!("ctc-bench-echo-{name}"), &pong, &ping)?;
    if !end.wait_for_peer(CONNECT_TIMEOUT) {
        return Err(format!(
            "no ping end on `{name}` within {CONNECT_TIMEOUT:?}"
        ));
    }
    Ok(end)
}

impl PingEnd for RawEnd<StateSample, CommandSample> {
    #[inline]
    fn send_state(&mut self, state: &StateSample) -> Result<(), String> {
        self.send(state)
    }

    #[inline]
    fn receive_command(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>, String> {
        self.receive_until(deadline_ns)
    }
}

impl EchoEnd for RawEnd<CommandSample, StateSample> {
    #[inline]
    fn receive_state(&mut self, deadline_ns: u64) -> Result<Option<StateSample>, String> {
        self.receive_until(deadline_ns)
    }

    #[inline]
    fn send_command(&mut self, command: &CommandSample) -> Result<(), String> {
        self.send(command)
    }
}

// ---------------------------------------------------------------------------
// Sockets: the samples as raw bytes in one datagram each.

/// The two sample types, which are `#[repr(C)]`, `Copy`, without padding
/// (checked at compile time in `ctc_shared::sample`) and made only of
/// integers and floats, so any byte pattern of the right length is a value.
pub trait Plain: Copy {}
impl Plain for StateSample {}
impl Plain for CommandSample {}

fn as_bytes<T: Plain>(value: &T) -> &[u8] {
    // SAFETY: `T: Plain` has no padding, so all its bytes are initialized.
    unsafe { std::slice::from_raw_parts((value as *const T).cast::<u8>(), size_of::<T>()) }
}

fn from_bytes<T: Plain>(bytes: &[u8]) -> Option<T> {
    // SAFETY: the length is checked; every bit pattern is a valid `T: Plain`.
    (bytes.len() == size_of::<T>()).then(|| unsafe { bytes.as_ptr().cast::<T>().read_unaligned() })
}

/// What the two socket kinds have in common.
pub trait Datagram {
    fn send(&self, buf: &[u8]) -> io::Result<usize>;
    fn recv(&self, buf: &mut [u8]) -> io::Result<usize>;
    fn set_nonblocking(&self, nonblocking: bool) -> io::Result<()>;
    fn set_read_timeout(&self, timeout: Option<Duration>) -> io::Result<()>;
}

macro_rules! datagram {
    ($t:ty) => {
        impl Datagram for $t {
            fn send(&self, buf: &[u8]) -> io::Result<usize> {
                <$t>::send(self, buf)
            }
            fn recv(&self, buf: &mut [u8]) -> io::Result<usize> {
                <$t>::recv(self, buf)
            }
            fn set_nonblocking(&self, nonblocking: bool) -> io::Result<()> {
                <$t>::set_nonblocking(self, nonblocking)
            }
            fn set_read_timeout(&self, timeout: Option<Duration>) -> io::Result<()> {
                <$t>::set_read_timeout(self, timeout)
            }
        }
    };
}
datagram!(UnixDatagram);
datagram!(UdpSocket);

/// One end of a socket ping-pong: a connected datagram socket, blocking
/// (the kernel wakes the receiver) or non-blocking with a busy poll.
pub struct SocketEnd<S: Datagram> {
    socket: S,
    spin: bool,
    /// Room for the larger sample and one byte more (a longer datagram is
    /// then reported by its length, not truncated to the right size).
    buffer: [u8; DATAGRAM_BUFFER],
}

/// Receive buffer: one byte more than the larger of the two samples.
const DATAGRAM_BUFFER: usize = 1 + if size_of::<StateSample>() > size_of::<CommandSample>() {
    size_of::<StateSample>()
} else {
    size_of::<CommandSample>()
};

impl<S: Datagram> SocketEnd<S> {
    /// `socket` must be connected to its peer.
    pub fn new(socket: S, spin: bool) -> io::Result<Self> {
        if spin {
            socket.set_nonblocking(true)?;
        } else {
            socket.set_nonblocking(false)?;
            socket.set_read_timeout(Some(TIMEOUT))?;
        }
        Ok(SocketEnd {
            socket,
            spin,
            buffer: [0; DATAGRAM_BUFFER],
        })
    }

    fn send_value<T: Plain>(&self, value: &T) -> Result<(), String> {
        let bytes = as_bytes(value);
        loop {
            match self.socket.send(bytes) {
                Ok(n) if n == bytes.len() => return Ok(()),
                Ok(n) => return Err(format!("sent {n} of {} bytes", bytes.len())),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::hint::spin_loop(),
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(format!("send: {e}")),
            }
        }
    }

    fn receive_value<T: Plain>(&mut self, deadline_ns: u64) -> Result<Option<T>, String> {
        loop {
            match self.socket.recv(&mut self.buffer) {
                Ok(n) => {
                    return from_bytes(&self.buffer[..n]).map(Some).ok_or_else(|| {
                        format!(
                            "received a datagram of {n} bytes, expected {}",
                            size_of::<T>()
                        )
                    })
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock && self.spin => {
                    if monotonic_ns() >= deadline_ns {
                        return Ok(None);
                    }
                    std::hint::spin_loop();
                }
                // A blocking read timed out (Linux reports EAGAIN).
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                    ) =>
                {
                    if monotonic_ns() >= deadline_ns {
                        return Ok(None);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(format!("receive: {e}")),
            }
        }
    }
}

impl<S: Datagram> PingEnd for SocketEnd<S> {
    #[inline]
    fn send_state(&mut self, state: &StateSample) -> Result<(), String> {
        self.send_value(state)
    }

    #[inline]
    fn receive_command(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>, String> {
        self.receive_value(deadline_ns)
    }
}

impl<S: Datagram> EchoEnd for SocketEnd<S> {
    #[inline]
    fn receive_state(&mut self, deadline_ns: u64) -> Result<Option<StateSample>, String> {
        self.receive_value(deadline_ns)
    }

    #[inline]
    fn send_command(&mut self, command: &CommandSample) -> Result<(), String> {
        self.send_value(command)
    }
}

/// The hello datagram an echo end sends once it is bound and connected.
const HELLO: &[u8] = b"hello";

/// Ping side, before the echo process starts: a Unix datagram socket bound
/// at `dir/ping.sock`. The echo end binds `dir/echo.sock`.
pub fn unix_ping_bind(dir: &Path) -> Result<UnixDatagram, String> {
    let path = dir.join("ping.sock");
    let _ = std::fs::remove_file(&path);
    UnixDatagram::bind(&path).map_err(|e| format!("bind {}: {e}", path.display()))
}

/// Ping side, after the echo process started: waits for its hello and connects to it.
pub fn unix_ping_connect(
    socket: UnixDatagram,
    dir: &Path,
    spin: bool,
) -> Result<SocketEnd<UnixDatagram>, String> {
    socket
        .set_read_timeout(Some(CONNECT_TIMEOUT))
        .map_err(|e| format!("set timeout: {e}"))?;
    let mut buf = [0u8; 64];
    let n = socket
        .recv(&mut buf)
        .map_err(|e| format!("no hello from the echo process: {e}"))?;
    if &buf[..n] != HELLO {
        return Err(format!("unexpected first datagram of {n} bytes"));
    }
    let path = dir.join("echo.sock");
    socket
        .connect(&path)
        .map_err(|e| format!("connect {}: {e}", path.display()))?;
    SocketEnd::new(socket, spin).map_err(|e| format!("socket options: {e}"))
}

/// Echo side: binds `dir/echo.sock`, connects to the ping end, says hello.
pub fn unix_echo(dir: &Path, spin: bool) -> Result<SocketEnd<UnixDatagram>, String> {
    let path = dir.join("echo.sock");
    let _ = std::fs::remove_file(&path);
    let socket = UnixDatagram::bind(&path).map_err(|e| format!("bind {}: {e}", path.display()))?;
    let ping = dir.join("ping.sock");
    socket
        .connect(&ping)
        .map_err(|e| format!("connect {}: {e}", ping.display()))?;
    socket.send(HELLO).map_err(|e| format!("hello: {e}"))?;
    SocketEnd::new(socket, spin).map_err(|e| format!("socket options: {e}"))
}

/// Ping side, before the echo process starts: a UDP socket on loopback;
/// the echo process gets its address.
pub fn udp_ping_bind() -> Result<(UdpSocket, String), String> {
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("bind UDP: {e}"))?;
    let address = socket
        .local_addr()
        .map_err(|e| format!("UDP address: {e}"))?
        .to_string();
    Ok((socket, address))
}

/// Ping side, after the echo process started: waits for its hello and connects to it.
pub fn udp_ping_connect(socket: UdpSocket, spin: bool) -> Result<SocketEnd<UdpSocket>, String> {
    socket
        .set_read_timeout(Some(CONNECT_TIMEOUT))
        .map_err(|e| format!("set timeout: {e}"))?;
    let mut buf = [0u8; 64];
    let (n, from) = socket
        .recv_from(&mut buf)
        .map_err(|e| format!("no hello from the echo process: {e}"))?;
    if &buf[..n] != HELLO {
        return Err(format!("unexpected first datagram of {n} bytes"));
    }
    socket
        .connect(from)
        .map_err(|e| format!("connect {from}: {e}"))?;
    SocketEnd::new(socket, spin).map_err(|e| format!("socket options: {e}"))
}

/// Echo side: a UDP socket on loopback connected to the ping end at `address`, says hello.
pub fn udp_echo(address: &str, spin: bool) -> Result<SocketEnd<UdpSocket>, String> {
    let socket = UdpSocket::bind("127.0.0.1:0").map_err(|e| format!("bind UDP: {e}"))?;
    socket
        .connect(address)
        .map_err(|e| format!("connect {address}: {e}"))?;
    socket.send(HELLO).map_err(|e| format!("hello: {e}"))?;
    SocketEnd::new(socket, spin).map_err(|e| format!("socket options: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_round_trip_through_bytes() {
        let mut s = StateSample::EMPTY;
        s.seq = 42;
        s.q[2] = 1.5;
        let back: StateSample = from_bytes(as_bytes(&s)).expect("right length");
        assert_eq!(back.seq, 42);
        assert_eq!(back.q[2], 1.5);
        assert_eq!(as_bytes(&s).len(), std::mem::size_of::<StateSample>());
        assert_eq!(
            as_bytes(&CommandSample::EMPTY).len(),
            std::mem::size_of::<CommandSample>()
        );
        assert!(from_bytes::<CommandSample>(&[0u8; 79]).is_none());
        assert!(DATAGRAM_BUFFER > size_of::<StateSample>());
    }

    /// Both ends in threads of this process, over each socket kind and Link.
    #[test]
    fn ping_pong_in_threads() {
        let dir = std::env::temp_dir().join(format!("ctc-bench-pp-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        for spin in [false, true] {
            let socket = unix_ping_bind(&dir).expect("bind");
            let d = dir.clone();
            let echoer = std::thread::spawn(move || echo(&mut unix_echo(&d, spin)?));
            let mut end = unix_ping_connect(socket, &dir, spin).expect("connect");
            let mut latency = Latency::new("test");
            ping(&mut end, 10, 100, &mut latency).expect("ping");
            assert_eq!(echoer.join().expect("thread"), Ok(110));
            assert_eq!(latency.count(), 100);

            let (socket, address) = udp_ping_bind().expect("bind");
            let echoer = std::thread::spawn(move || echo(&mut udp_echo(&address, spin)?));
            let mut end = udp_ping_connect(socket, spin).expect("connect");
            let mut latency = Latency::new("test");
            ping(&mut end, 10, 100, &mut latency).expect("ping");
            assert_eq!(echoer.join().expect("thread"), Ok(110));
        }
        let _ = std::fs::remove_dir_all(&dir);
        for transport in [Transport::LinkSpin, Transport::LinkEvent] {
            let name = format!("pp-test-{}-{}", std::process::id(), transport.key());
            let mut end = link_ping(&name, transport).expect("ping end");
            let n = name.clone();
            let echoer = std::thread::spawn(move || echo(&mut link_echo(&n, transport)?));
            assert!(end.wait_for_peer(CONNECT_TIMEOUT));
            let mut latency = Latency::new("test");
            ping(&mut end, 10, 100, &mut latency).expect("ping");
            assert_eq!(echoer.join().expect("thread"), Ok(110));
        }
        let name = format!("pp-test-{}-raw", std::process::id());
        let mut end = raw_ping(&name).expect("ping end");
        let n = name.clone();
        let echoer = std::thread::spawn(move || echo(&mut raw_echo(&n)?));
        assert!(end.wait_for_peer(CONNECT_TIMEOUT));
        let mut latency = Latency::new("test");
        ping(&mut end, 10, 100, &mut latency).expect("ping");
        assert_eq!(echoer.join().expect("thread"), Ok(110));
    }
}
