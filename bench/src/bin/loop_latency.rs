//! Loop latency benchmark: in one run and one report, on two pinned cores,
//! the round trip of
//!
//! - the full plant/controller loop (the real `plant` and `controller`
//!   binaries, lockstep mode, `--wait spin` and `--wait event`), read from
//!   the plant's report, with the controller's compute time from its report
//!   and the loop's step rate;
//! - an iceoryx2 ping-pong with the loop's sample sizes (552 B state, 112 B
//!   command) through the loop's own `Link` (spin and event): the transport
//!   floor; and through bare iceoryx2 publisher/subscriber ports (spin);
//! - the same ping-pong over a Unix datagram socket and over UDP on
//!   loopback, blocking and non-blocking-spin;
//! - with `--features zenoh`, the full loop over zenoh (TCP, event waits)
//!   on loopback and across a veth pair between two network namespaces
//!   (as root; the row says why when it cannot be made).
//!
//! Every ping-pong runs between this process (pinned to the first core) and
//! a second process, this binary re-executed as a hidden `echo` subcommand
//! (pinned to the second core).
//!
//! `cargo build --release --workspace && cargo run --release -p ctc-bench --bin loop_latency -- [--iterations N] [--cores A,B] [--out FILE]`

use std::fmt::Write as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Output, Stdio};
use std::time::Instant;

use clap::{Parser, Subcommand};
use ctc_bench::netns::{self, Hosts};
use ctc_bench::pingpong::{self, Transport};
use ctc_controller::serve::ControllerReport;
use ctc_plant::serve::PlantReport;
use ctc_shared::latency::{Latency, LatencySummary};
use ctc_shared::rt;
use ctc_shared::sample::{CommandSample, StateSample};
use ctc_shared::transport::{Endpoint, ZENOH_BUILT};

#[derive(Parser)]
#[command(
    about = "Round-trip latency of the plant/controller loop beside iceoryx2, Unix-socket and UDP ping-pongs",
    args_conflicts_with_subcommands = true
)]
struct Args {
    /// Recorded round trips per measurement (the full loop runs this many steps).
    #[arg(long, default_value_t = 100_000)]
    iterations: u64,
    /// Ping-pong round trips before recording starts.
    #[arg(long, default_value_t = 10_000)]
    warmup: u64,
    /// The two cores: plant / ping end first, controller / echo end second.
    #[arg(long, default_value = "0,1", value_parser = parse_cores)]
    cores: (usize, usize),
    /// Scenario for the full loop (made lockstep, horizon stretched to
    /// --iterations steps); default: scenarios/canonical.toml.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Keep the scenario's trajectory. By default the full loop follows a
    /// sine (0.1 m, 0.5 Hz) for its whole run, so that the controller works
    /// at every step as during a motion (a rest-to-rest move would leave
    /// the loop at rest, and backward Euler with 0 Newton iterations, for
    /// most of the run).
    #[arg(long)]
    keep_trajectory: bool,
    /// Also write the markdown report to this file.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write every histogram as an .hgrm file into this folder.
    #[arg(long)]
    hgrm_dir: Option<PathBuf>,
    #[command(subcommand)]
    command: Option<Hidden>,
}

#[derive(Subcommand)]
enum Hidden {
    /// The echo end of a ping-pong (started by the benchmark itself).
    #[command(hide = true)]
    Echo {
        #[arg(long)]
        transport: String,
        /// Loop name (iceoryx2), folder (Unix socket) or address (UDP).
        #[arg(long)]
        endpoint: String,
        #[arg(long)]
        core: Option<usize>,
    },
}

fn parse_cores(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected two cores as A,B"))?;
    let core = |x: &str| {
        x.trim()
            .parse::<usize>()
            .map_err(|e| format!("`{x}`: not a core number: {e}"))
    };
    let (a, b) = (core(a)?, core(b)?);
    if a == b {
        return Err(format!("`{s}`: the two ends need two different cores"));
    }
    Ok((a, b))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = match &args.command {
        Some(Hidden::Echo {
            transport,
            endpoint,
            core,
        }) => run_echo(transport, endpoint, *core),
        None => run_benchmark(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("loop_latency: error: {e}");
            ExitCode::FAILURE
        }
    }
}

// ---------------------------------------------------------------------------
// The echo process.

fn run_echo(transport: &str, endpoint: &str, core: Option<usize>) -> Result<(), String> {
    let transport =
        Transport::from_key(transport).ok_or_else(|| format!("unknown transport `{transport}`"))?;
    if let Some(core) = core {
        if let Err(e) = rt::pin_to_core(core) {
            eprintln!("loop_latency echo: warning: not pinned: {e}; continuing");
        }
    }
    let spin = transport.spins();
    match transport {
        Transport::LinkSpin | Transport::LinkEvent => {
            pingpong::echo(&mut pingpong::link_echo(endpoint, transport)?)?
        }
        Transport::RawSpin => pingpong::echo(&mut pingpong::raw_echo(endpoint)?)?,
        Transport::UnixBlocking | Transport::UnixSpin => {
            pingpong::echo(&mut pingpong::unix_echo(Path::new(endpoint), spin)?)?
        }
        Transport::UdpBlocking | Transport::UdpSpin => {
            pingpong::echo(&mut pingpong::udp_echo(endpoint, spin)?)?
        }
    };
    Ok(())
}

// ---------------------------------------------------------------------------
// Child processes.

/// The CPU affinity this process started with, which every child gets back
/// (a child inherits this process's pinning otherwise, and then cannot pin
/// itself to another core).
static START_AFFINITY: std::sync::OnceLock<libc::cpu_set_t> = std::sync::OnceLock::new();

fn save_start_affinity() -> Result<(), String> {
    // SAFETY: a zeroed cpu_set_t is valid; sched_getaffinity writes into the one we own.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::sched_getaffinity(0, size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(format!(
            "sched_getaffinity: {}",
            std::io::Error::last_os_error()
        ));
    }
    let _ = START_AFFINITY.set(set);
    Ok(())
}

/// A child process we started; killed (by its pid) if dropped while running.
struct Guard {
    what: String,
    child: Option<Child>,
}

impl Guard {
    fn spawn(what: impl Into<String>, command: &mut Command) -> Result<Self, String> {
        let what = what.into();
        if let Some(set) = START_AFFINITY.get().copied() {
            // SAFETY: between fork and exec the hook only makes one
            // async-signal-safe system call on a value it owns.
            unsafe {
                command.pre_exec(move || {
                    if libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set) == 0 {
                        Ok(())
                    } else {
                        Err(std::io::Error::last_os_error())
                    }
                });
            }
        }
        let child = command
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start {what}: {e}"))?;
        Ok(Guard {
            what,
            child: Some(child),
        })
    }

    /// True while the child runs.
    fn running(&mut self) -> bool {
        matches!(self.child.as_mut().map(|c| c.try_wait()), Some(Ok(None)))
    }

    /// Waits for the child; its output; an error (with its stderr) if it failed.
    fn finish(mut self) -> Result<Output, String> {
        let child = self
            .child
            .take()
            .ok_or_else(|| format!("{}: already waited for", self.what))?;
        let output = child
            .wait_with_output()
            .map_err(|e| format!("{}: {e}", self.what))?;
        if output.status.success() {
            Ok(output)
        } else {
            Err(format!(
                "{} failed ({}): {}",
                self.what,
                output.status,
                String::from_utf8_lossy(&output.stderr).trim()
            ))
        }
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Warnings a child printed (not pinned, ...), for the report.
fn warnings(output: &Output) -> Vec<String> {
    String::from_utf8_lossy(&output.stderr)
        .lines()
        .filter(|l| l.contains("warning"))
        .map(|l| l.trim().to_string())
        .collect()
}

// ---------------------------------------------------------------------------
// The benchmark.

struct Context {
    cores: (usize, usize),
    iterations: u64,
    warmup: u64,
    /// Scratch folder: scenario copies, reports, sockets.
    dir: PathBuf,
    hgrm_dir: Option<PathBuf>,
    exe: PathBuf,
    plant: PathBuf,
    controller: PathBuf,
    scenario: toml::Table,
    keep_trajectory: bool,
    counter: std::cell::Cell<u32>,
    warnings: std::cell::RefCell<Vec<String>>,
}

impl Context {
    /// A name no other run or measurement uses.
    fn unique(&self, what: &str) -> String {
        let k = self.counter.get();
        self.counter.set(k + 1);
        format!("bench-{}-{what}-{k}", std::process::id())
    }

    fn warn(&self, w: impl Into<String>) {
        let w = w.into();
        let mut all = self.warnings.borrow_mut();
        if !all.contains(&w) {
            all.push(w);
        }
    }

    fn echo(&self, transport: Transport, endpoint: &str) -> Result<Guard, String> {
        Guard::spawn(
            format!("echo process ({})", transport.key()),
            Command::new(&self.exe).args([
                "echo",
                "--transport",
                transport.key(),
                "--endpoint",
                endpoint,
                "--core",
                &self.cores.1.to_string(),
            ]),
        )
    }

    fn write_hgrm(&self, latency: &Latency, file: &str) -> Result<(), String> {
        if let Some(dir) = &self.hgrm_dir {
            let path = dir.join(file);
            latency
                .write_hgrm(&path)
                .map_err(|e| format!("{}: {e}", path.display()))?;
        }
        Ok(())
    }
}

/// One ping-pong measurement between this process and an echo process.
fn ping_pong(ctx: &Context, transport: Transport) -> Result<LatencySummary, String> {
    let mut latency = Latency::new("ping-pong round trip");
    let spin = transport.spins();
    let name = ctx.unique(transport.key());
    let (warmup, n) = (ctx.warmup, ctx.iterations);
    let lost = |guard: &mut Guard, e: String| {
        if guard.running() {
            e
        } else {
            format!("{e} (the echo process exited early)")
        }
    };
    let echo = match transport {
        Transport::LinkSpin | Transport::LinkEvent => {
            let mut end = pingpong::link_ping(&name, transport)?;
            let mut echo = ctx.echo(transport, &name)?;
            if !end.wait_for_peer(pingpong::CONNECT_TIMEOUT) {
                return Err(lost(&mut echo, "the echo process did not connect".into()));
            }
            pingpong::ping(&mut end, warmup, n, &mut latency).map_err(|e| lost(&mut echo, e))?;
            echo
        }
        Transport::RawSpin => {
            let mut end = pingpong::raw_ping(&name)?;
            let mut echo = ctx.echo(transport, &name)?;
            if !end.wait_for_peer(pingpong::CONNECT_TIMEOUT) {
                return Err(lost(&mut echo, "the echo process did not connect".into()));
            }
            pingpong::ping(&mut end, warmup, n, &mut latency).map_err(|e| lost(&mut echo, e))?;
            echo
        }
        Transport::UnixBlocking | Transport::UnixSpin => {
            let dir = ctx.dir.join(&name);
            std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
            let socket = pingpong::unix_ping_bind(&dir)?;
            let endpoint = dir
                .to_str()
                .ok_or_else(|| format!("{}: not UTF-8", dir.display()))?;
            let mut echo = ctx.echo(transport, endpoint)?;
            let mut end =
                pingpong::unix_ping_connect(socket, &dir, spin).map_err(|e| lost(&mut echo, e))?;
            pingpong::ping(&mut end, warmup, n, &mut latency).map_err(|e| lost(&mut echo, e))?;
            echo
        }
        Transport::UdpBlocking | Transport::UdpSpin => {
            let (socket, address) = pingpong::udp_ping_bind()?;
            let mut echo = ctx.echo(transport, &address)?;
            let mut end =
                pingpong::udp_ping_connect(socket, spin).map_err(|e| lost(&mut echo, e))?;
            pingpong::ping(&mut end, warmup, n, &mut latency).map_err(|e| lost(&mut echo, e))?;
            echo
        }
    };
    let output = echo.finish()?;
    for w in warnings(&output) {
        ctx.warn(w);
    }
    ctx.write_hgrm(&latency, &format!("pingpong_{}.hgrm", transport.key()))?;
    Ok(latency.summary())
}

/// What one full-loop run gave.
struct LoopRun {
    plant: PlantReport,
    controller: ControllerReport,
    /// From spawning the controller to the plant's exit.
    wall_s: f64,
}

/// The scenario with `steps` lockstep steps, written into the scratch folder.
fn scenario_file(ctx: &Context, steps: u64) -> Result<PathBuf, String> {
    let mut table = ctx.scenario.clone();
    let timing = table
        .entry("timing")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or("scenario: [timing] is not a table")?;
    let h = match timing.get("h") {
        Some(toml::Value::Float(h)) => *h,
        Some(toml::Value::Integer(h)) => *h as f64,
        Some(_) => return Err("scenario: timing.h is not a number".into()),
        None => 1e-3,
    };
    timing.insert("h".into(), toml::Value::Float(h));
    timing.insert("horizon".into(), toml::Value::Float(steps as f64 * h));
    table
        .entry("loop")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or("scenario: [loop] is not a table")?
        .insert("mode".into(), toml::Value::String("lockstep".into()));
    table.insert("name".into(), toml::Value::String("loop-latency".into()));
    if !ctx.keep_trajectory {
        table.insert("trajectory".into(), toml::Value::Table(sine_trajectory()));
    }
    let text = toml::to_string(&table).map_err(|e| format!("scenario: {e}"))?;
    let path = ctx.dir.join(format!("scenario-{steps}.toml"));
    std::fs::write(&path, text).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(path)
}

/// The full loop's default trajectory: a sine for the whole run.
fn sine_trajectory() -> toml::Table {
    let mut t = toml::Table::new();
    t.insert("kind".into(), toml::Value::String("sine".into()));
    t.insert("amplitude".into(), toml::Value::Float(0.1));
    t.insert("frequency".into(), toml::Value::Float(0.5));
    t
}

fn read_report<T: serde::de::DeserializeOwned>(path: &Path, who: &str) -> Result<T, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{who} report {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| format!("{who} report {}: {e}", path.display()))
}

/// What carries a full loop.
#[derive(Clone, Copy)]
enum Via<'a> {
    Iceoryx2,
    /// zenoh over TCP on 127.0.0.1 (without TLS).
    ZenohLoopback,
    /// zenoh over TCP across a veth pair: the plant in host A, the controller in B.
    ZenohVeth(&'a Hosts),
}

impl Via<'_> {
    fn key(self) -> &'static str {
        match self {
            Via::Iceoryx2 => "iceoryx2",
            Via::ZenohLoopback => "zenoh-loopback",
            Via::ZenohVeth(_) => "zenoh-veth",
        }
    }
}

/// One run of the real plant and controller processes for `steps` lockstep steps.
fn full_loop(
    ctx: &Context,
    wait: &str,
    steps: u64,
    hgrm: bool,
    via: Via,
) -> Result<LoopRun, String> {
    let scenario = scenario_file(ctx, steps)?;
    let name = ctx.unique(&format!("loop-{wait}-{}", via.key()));
    let plant_report = ctx.dir.join(format!("{name}-plant.toml"));
    let controller_report = ctx.dir.join(format!("{name}-controller.toml"));
    let hgrm_dir = match (&ctx.hgrm_dir, hgrm) {
        (Some(dir), true) => {
            let d = dir.join(format!("loop_{wait}_{}", via.key()));
            std::fs::create_dir_all(&d).map_err(|e| format!("{}: {e}", d.display()))?;
            Some(d)
        }
        _ => None,
    };
    let common = |c: &mut Command, core: usize, report: &Path| {
        c.arg(&scenario)
            .args([
                "--loop-name",
                &name,
                "--wait",
                wait,
                "--core",
                &core.to_string(),
            ])
            .arg("--report")
            .arg(report);
        if let Some(d) = &hgrm_dir {
            c.arg("--hgrm-dir").arg(d);
        }
    };
    let (mut controller_command, mut plant_command, endpoint) = match via {
        Via::Iceoryx2 => (
            Command::new(&ctx.controller),
            Command::new(&ctx.plant),
            None,
        ),
        Via::ZenohLoopback => {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .and_then(|l| l.local_addr())
                .map(|a| a.port())
                .map_err(|e| format!("a free port for zenoh: {e}"))?;
            (
                Command::new(&ctx.controller),
                Command::new(&ctx.plant),
                Some(format!("tcp/127.0.0.1:{port}")),
            )
        }
        Via::ZenohVeth(hosts) => (
            Hosts::command(&hosts.b, &ctx.controller),
            Hosts::command(&hosts.a, &ctx.plant),
            Some(format!("tcp/{}:7447", netns::ADDRESS_A)),
        ),
    };
    if let Some(endpoint) = &endpoint {
        let zenoh = ["--transport", "zenoh", "--insecure"];
        plant_command.args(zenoh).args(["--listen", endpoint]);
        controller_command.args(zenoh).args(["--connect", endpoint]);
    }
    let start = Instant::now();
    let mut command = controller_command;
    common(&mut command, ctx.cores.1, &controller_report);
    command.args(["--state-timeout", "10"]);
    let controller = Guard::spawn(
        format!("controller --wait {wait} ({})", via.key()),
        &mut command,
    )?;
    let mut command = plant_command;
    common(&mut command, ctx.cores.0, &plant_report);
    command.args(["--mode", "lockstep"]);
    let plant = Guard::spawn(format!("plant --wait {wait} ({})", via.key()), &mut command)?;
    let plant_output = plant.finish()?;
    let wall_s = start.elapsed().as_secs_f64();
    let controller_output = controller.finish()?;
    for w in warnings(&plant_output)
        .into_iter()
        .chain(warnings(&controller_output))
    {
        ctx.warn(w);
    }
    let plant: PlantReport = read_report(&plant_report, "plant")?;
    let controller: ControllerReport = read_report(&controller_report, "controller")?;
    if plant.steps < steps {
        return Err(format!(
            "the full loop ({wait}) ran {} of {steps} steps: {}",
            plant.steps, plant.ending
        ));
    }
    Ok(LoopRun {
        plant,
        controller,
        wall_s,
    })
}

/// The full loop's figures: the long run, and its step rate from the
/// difference to a short run (which removes process start and connection).
struct LoopFigures {
    run: LoopRun,
    steps_per_s: f64,
}

/// Steps of the short run: 2 000, or a tenth of a shorter long run.
fn short_run_steps(iterations: u64) -> u64 {
    (iterations / 10).clamp(1, 2_000)
}

fn full_loop_figures(ctx: &Context, wait: &str, via: Via) -> Result<LoopFigures, String> {
    let short = full_loop(ctx, wait, short_run_steps(ctx.iterations), false, via)?;
    let run = full_loop(ctx, wait, ctx.iterations, true, via)?;
    let d_steps = run.plant.steps as f64 - short.plant.steps as f64;
    let d_time = run.wall_s - short.wall_s;
    let steps_per_s = if d_steps > 0.0 && d_time > 0.0 {
        d_steps / d_time
    } else {
        ctx.warn(format!(
            "full loop ({wait}): the step rate is steps / wall time including start-up"
        ));
        run.plant.steps as f64 / run.wall_s
    };
    Ok(LoopFigures { run, steps_per_s })
}

/// The machine, as in lscpu and uname.
fn machine() -> String {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, m)| m.trim().to_string())
        .unwrap_or_else(|| "unknown CPU".into());
    let cpus = cpuinfo
        .lines()
        .filter(|l| l.starts_with("processor"))
        .count();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    format!("{model}, {cpus} logical CPUs, Linux {kernel}")
}

fn locate_binaries() -> Result<(PathBuf, PathBuf, PathBuf), String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot locate this binary: {e}"))?;
    let dir = exe
        .parent()
        .ok_or_else(|| format!("{}: no parent folder", exe.display()))?;
    let plant = dir.join("plant");
    let controller = dir.join("controller");
    for p in [&plant, &controller] {
        if !p.is_file() {
            return Err(format!(
                "{} not found: build the loop's binaries first with `cargo build --release --workspace`",
                p.display()
            ));
        }
    }
    Ok((exe, plant, controller))
}

fn run_benchmark(args: &Args) -> Result<(), String> {
    if args.iterations < 100 {
        return Err("--iterations: at least 100".into());
    }
    let (exe, plant, controller) = locate_binaries()?;
    // This process is the ping end of every ping-pong; its children get
    // the affinity it started with.
    save_start_affinity()?;
    let available: Vec<usize> = core_affinity::get_core_ids()
        .ok_or("cannot list the cores this process may run on")?
        .into_iter()
        .map(|c| c.id)
        .collect();
    for core in [args.cores.0, args.cores.1] {
        if !available.contains(&core) {
            return Err(format!(
                "--cores: core {core} is not available (this process may run on {available:?})"
            ));
        }
    }
    let scenario_path = args
        .scenario
        .clone()
        .unwrap_or_else(|| ctc_bench::scenarios_dir().join("canonical.toml"));
    let scenario_text = std::fs::read_to_string(&scenario_path)
        .map_err(|e| format!("{}: {e}", scenario_path.display()))?;
    let scenario: toml::Table =
        toml::from_str(&scenario_text).map_err(|e| format!("{}: {e}", scenario_path.display()))?;
    let dir = std::env::temp_dir().join(format!("ctc-loop-latency-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    if let Some(d) = &args.hgrm_dir {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    let ctx = Context {
        cores: args.cores,
        iterations: args.iterations,
        warmup: args.warmup,
        dir: dir.clone(),
        hgrm_dir: args.hgrm_dir.clone(),
        exe,
        plant,
        controller,
        scenario,
        keep_trajectory: args.keep_trajectory,
        counter: Default::default(),
        warnings: Default::default(),
    };
    if let Err(e) = rt::pin_to_core(args.cores.0) {
        ctx.warn(format!("loop_latency: warning: not pinned: {e}"));
    }
    let started = Instant::now();
    let result = measure(&ctx, &scenario_path);
    let _ = std::fs::remove_dir_all(&dir);
    let report = result?;
    print!("{report}");
    eprintln!(
        "loop_latency: done in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    if let Some(out) = &args.out {
        std::fs::write(out, &report).map_err(|e| format!("{}: {e}", out.display()))?;
    }
    Ok(())
}

fn measure(ctx: &Context, scenario_path: &Path) -> Result<String, String> {
    let progress = |what: &str| eprintln!("loop_latency: {what}");
    progress("iceoryx2 ping-pong (Link, spin)");
    let floor_spin = ping_pong(ctx, Transport::LinkSpin)?;
    progress("full loop, --wait spin");
    let loop_spin = full_loop_figures(ctx, "spin", Via::Iceoryx2)?;
    progress("iceoryx2 ping-pong (Link, event)");
    let floor_event = ping_pong(ctx, Transport::LinkEvent)?;
    progress("full loop, --wait event");
    let loop_event = full_loop_figures(ctx, "event", Via::Iceoryx2)?;
    // The loop across machines: zenoh (event waits: its arrivals wake a
    // condition variable), on loopback and across a veth pair.
    let zenoh_rows: Vec<(&str, Result<LoopFigures, String>)> = if ZENOH_BUILT {
        progress("full loop over zenoh, loopback");
        let loopback = full_loop_figures(ctx, "event", Via::ZenohLoopback);
        progress("full loop over zenoh, veth pair between two network namespaces");
        let veth =
            Hosts::new().and_then(|hosts| full_loop_figures(ctx, "event", Via::ZenohVeth(&hosts)));
        vec![
            ("full loop over zenoh, TCP on loopback", loopback),
            ("full loop over zenoh, TCP across a veth pair", veth),
        ]
    } else {
        Vec::new()
    };
    let mut others = Vec::new();
    for t in [
        Transport::RawSpin,
        Transport::UnixBlocking,
        Transport::UnixSpin,
        Transport::UdpBlocking,
        Transport::UdpSpin,
    ] {
        progress(&format!("ping-pong {}", t.key()));
        others.push((t, ping_pong(ctx, t)?));
    }

    let mut r = String::new();
    let (a, b) = ctx.cores;
    let _ = writeln!(
        r,
        "### Loop latency: round trips on pinned cores {a} and {b}\n"
    );
    let _ = writeln!(r, "Machine: {}\n", machine());
    let _ = writeln!(
        r,
        "{} recorded round trips per row (ping-pongs after {} unrecorded ones; the full loop \
         records all its steps). Full loop: `plant` on core {a}, `controller` on core {b}, \
         lockstep, scenario {} (method {}, {}) stretched to {} steps. Ping-pongs: this process \
         (core {a}) and an echo process (core {b}), {} B state out, {} B command back. \
         Times in µs.\n",
        ctx.iterations,
        ctx.warmup,
        std::fs::canonicalize(scenario_path)
            .unwrap_or_else(|_| scenario_path.to_path_buf())
            .display(),
        ctx.scenario
            .get("controller")
            .and_then(|c| c.get("method"))
            .and_then(|m| m.as_str())
            .unwrap_or("?"),
        if ctx.keep_trajectory {
            "its own trajectory"
        } else {
            "trajectory replaced by a 0.1 m, 0.5 Hz sine"
        },
        ctx.iterations,
        size_of::<StateSample>(),
        size_of::<CommandSample>(),
    );
    let _ = writeln!(
        r,
        "| round trip | waiting | p50 | p99 | p99.9 | max | count | p50 / iceoryx2 floor (same waiting) | p50 / iceoryx2 spin floor |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|---|");
    let row =
        |r: &mut String, what: &str, waiting: &str, s: &LatencySummary, same: &LatencySummary| {
            let _ = writeln!(
                r,
                "| {what} | {waiting} | {:.2} | {:.2} | {:.2} | {:.1} | {} | {:.2} | {:.2} |",
                s.p50_us,
                s.p99_us,
                s.p999_us,
                s.max_us,
                s.count,
                s.p50_us / same.p50_us,
                s.p50_us / floor_spin.p50_us
            );
        };
    row(
        &mut r,
        "full loop (plant + controller)",
        "spin",
        &loop_spin.run.plant.round_trip,
        &floor_spin,
    );
    row(
        &mut r,
        "full loop (plant + controller)",
        "event",
        &loop_event.run.plant.round_trip,
        &floor_event,
    );
    row(
        &mut r,
        "iceoryx2 ping-pong via Link (floor)",
        "spin",
        &floor_spin,
        &floor_spin,
    );
    row(
        &mut r,
        "iceoryx2 ping-pong via Link (floor)",
        "event",
        &floor_event,
        &floor_event,
    );
    for (what, figures) in &zenoh_rows {
        match figures {
            Ok(f) => row(&mut r, what, "event", &f.run.plant.round_trip, &floor_event),
            Err(e) => {
                let _ = writeln!(r, "| {what} | event | not measured: {e} | | | | | | |");
            }
        }
    }
    if !ZENOH_BUILT {
        let _ = writeln!(
            r,
            "| full loop over zenoh | | not built: run with `--features zenoh` | | | | | | |"
        );
    }
    for (t, s) in &others {
        let (what, waiting) = match t {
            Transport::RawSpin => ("iceoryx2 ping-pong, bare ports", "spin"),
            Transport::UnixBlocking => ("Unix datagram socket", "blocking"),
            Transport::UnixSpin => ("Unix datagram socket", "non-blocking spin"),
            Transport::UdpBlocking => ("UDP on loopback", "blocking"),
            Transport::UdpSpin => ("UDP on loopback", "non-blocking spin"),
            _ => ("?", "?"),
        };
        let same = if t.spins() { &floor_spin } else { &floor_event };
        row(&mut r, what, waiting, s, same);
    }

    let _ = writeln!(
        r,
        "\nFull loop against its target (p50 <= 1.2 x (floor p50 + controller compute p50)):\n"
    );
    let _ = writeln!(
        r,
        "| waiting | steps/s | controller compute p50 | controller wake-up p50 | floor p50 + compute p50 | 1.2 x that | full loop p50 | target |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|");
    for (wait, figures, floor) in [
        ("spin", &loop_spin, &floor_spin),
        ("event", &loop_event, &floor_event),
    ] {
        let compute = figures.run.controller.compute.p50_us;
        let sum = floor.p50_us + compute;
        let p50 = figures.run.plant.round_trip.p50_us;
        let _ = writeln!(
            r,
            "| {wait} | {:.0} | {compute:.2} | {:.2} | {sum:.2} | {:.2} | {p50:.2} | {} ({:.2} x) |",
            figures.steps_per_s,
            figures.run.controller.wake_up.p50_us,
            1.2 * sum,
            if p50 <= 1.2 * sum { "met" } else { "missed" },
            p50 / sum
        );
    }
    let _ = writeln!(
        r,
        "\nSteps/s: (long run steps - {}-step run steps) / difference of their wall times \
         (process start and connection cancel out).",
        short_run_steps(ctx.iterations)
    );
    let warnings = ctx.warnings.borrow();
    if !warnings.is_empty() {
        let _ = writeln!(r, "\nWarnings:\n");
        for w in warnings.iter() {
            let _ = writeln!(r, "- {w}");
        }
    }
    Ok(r)
}
