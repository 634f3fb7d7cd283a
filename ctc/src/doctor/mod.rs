//! `ctc doctor`: is this machine ready for a real-time run? The kernel, RT
//! throttling, the CPU frequency governor, isolated cores, SMT siblings,
//! memlock and rtprio limits, timer slack, the clocksource and the CPU
//! idle states, each with
//! what to change and how; then a cyclictest-style measurement of timer
//! wake-up lateness on the chosen cores (the floor the plant's tick can
//! reach), the stalls of a thread spinning on each and the cost of an
//! event wake-up from one to the other (`stalls`).

use std::time::Duration;

use ctc_shared::latency::Latency;
use ctc_shared::rt::{monotonic_ns, sleep_until_ns};
use ctc_shared::throttling::RtThrottling;

pub mod reference;
pub mod stalls;
pub use stalls::{measure_stalls, measure_wake_ups, Stalls, WakeUps};

/// How a finding reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// As a real-time run wants it.
    Ok,
    /// Worth knowing; nothing to change for ctc.
    Note,
    /// Costs latency or determinism; the advice says what to change.
    Warn,
}

impl Level {
    fn tag(self) -> &'static str {
        match self {
            Level::Ok => "ok",
            Level::Note => "note",
            Level::Warn => "WARN",
        }
    }
}

/// One thing the doctor looked at.
#[derive(Clone, Debug, PartialEq)]
pub struct Finding {
    pub topic: &'static str,
    pub level: Level,
    /// What was found.
    pub found: String,
    /// What to change and how (empty when nothing needs to change).
    pub advice: String,
}

impl Finding {
    fn new(topic: &'static str, level: Level, found: String, advice: impl Into<String>) -> Self {
        Finding {
            topic,
            level,
            found,
            advice: advice.into(),
        }
    }
}

/// Where the doctor reads the machine (the real root, or a fake one in tests).
#[derive(Clone, Debug)]
pub struct Machine {
    /// Prefix of /proc and /sys paths ("" for the real machine).
    pub root: std::path::PathBuf,
    /// `uname -v`.
    pub kernel_version: String,
    pub euid: u32,
    /// (soft, hard) RLIMIT_MEMLOCK and RLIMIT_RTPRIO; None = unlimited.
    pub memlock: (Option<u64>, Option<u64>),
    pub rtprio: (Option<u64>, Option<u64>),
    /// PR_GET_TIMERSLACK of this process (ns).
    pub timer_slack_ns: Option<u64>,
}

fn rlimit(resource: libc::__rlimit_resource_t) -> (Option<u64>, Option<u64>) {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit fills the struct we own.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return (Some(0), Some(0));
    }
    let value = |v: libc::rlim_t| (v != libc::RLIM_INFINITY).then_some(v);
    (value(r.rlim_cur), value(r.rlim_max))
}

fn uname_version() -> String {
    // SAFETY: uname fills the zeroed struct we own.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    if unsafe { libc::uname(&mut u) } != 0 {
        return String::new();
    }
    let bytes: Vec<u8> = u
        .version
        .iter()
        .take_while(|c| **c != 0)
        .map(|c| *c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

impl Machine {
    /// This machine.
    pub fn this() -> Self {
        // SAFETY: plain prctl query; the slack is the return value.
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
        Machine {
            root: std::path::PathBuf::from("/"),
            kernel_version: uname_version(),
            // SAFETY: plain query.
            euid: unsafe { libc::geteuid() },
            memlock: rlimit(libc::RLIMIT_MEMLOCK),
            rtprio: rlimit(libc::RLIMIT_RTPRIO),
            timer_slack_ns: (slack >= 0).then_some(slack as u64),
        }
    }

    fn read(&self, path: &str) -> Option<String> {
        let path = self.root.join(path.trim_start_matches('/'));
        std::fs::read_to_string(path)
            .ok()
            .map(|s| s.trim().to_string())
    }
}

/// Parses a kernel CPU list ("0-2,5" -> [0, 1, 2, 5]).
pub fn parse_cpu_list(text: &str) -> Vec<usize> {
    let mut cpus = Vec::new();
    for part in text.trim().split(',').filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.trim().parse::<usize>(), b.trim().parse::<usize>()) {
                    cpus.extend(a..=b);
                }
            }
            None => {
                if let Ok(c) = part.trim().parse() {
                    cpus.push(c);
                }
            }
        }
    }
    cpus
}

/// The value of `name=` on the kernel command line.
fn cmdline_value(cmdline: &str, name: &str) -> Option<String> {
    cmdline.split_whitespace().find_map(|arg| {
        arg.strip_prefix(name)
            .and_then(|rest| rest.strip_prefix('='))
            .map(str::to_string)
    })
}

fn list(cores: &[usize]) -> String {
    cores
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// Every configuration finding for the chosen cores.
pub fn inspect(machine: &Machine, cores: &[usize]) -> Vec<Finding> {
    vec![
        kernel(machine),
        throttling(machine),
        governor(machine, cores),
        isolation(machine, cores),
        siblings(machine, cores),
        memlock(machine),
        rtprio(machine),
        timer_slack(machine),
        clocksource(machine),
        cpu_idle(machine, cores),
    ]
}

fn kernel(m: &Machine) -> Finding {
    let realtime_flag = m.read("/sys/kernel/realtime").is_some_and(|v| v == "1");
    let version = &m.kernel_version;
    if realtime_flag || version.contains("PREEMPT_RT") {
        return Finding::new("kernel", Level::Ok, format!("PREEMPT_RT (`{version}`)"), "");
    }
    let model = if version.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if version.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "no preemption model named"
    };
    Finding::new(
        "kernel",
        Level::Warn,
        format!("not PREEMPT_RT ({model}: `{version}`): interrupt handlers and kernel sections are not preemptible, which sets the worst wake-ups"),
        "boot a PREEMPT_RT kernel (Debian: `apt-get install linux-image-rt-amd64`, then reboot into it; /sys/kernel/realtime reads 1 there). In a VM the host's scheduling bounds the tails as well",
    )
}

fn throttling(m: &Machine) -> Finding {
    let read = |p: &str| m.read(p).and_then(|v| v.parse::<i64>().ok());
    let t = RtThrottling {
        runtime_us: read(ctc_shared::throttling::RUNTIME_FILE),
        period_us: read(ctc_shared::throttling::PERIOD_FILE),
    };
    match (t.runtime_us, t.period_us, t.limit()) {
        (Some(r), Some(p), Some(limit)) => Finding::new(
            "RT throttling",
            Level::Note,
            format!(
                "on: SCHED_FIFO tasks may use {r} of every {p} us ({:.0} %) of a core; a real-time task that never sleeps is stopped for the rest of each period",
                100.0 * limit
            ),
            "nothing to change for ctc: hybrid and event waits sleep every period and spin waits under SCHED_FIFO sleep often enough to stay below the limit. Keep it on (it is what saves the machine from a runaway real-time task); `sysctl -w kernel.sched_rt_runtime_us=-1` lifts it",
        ),
        (Some(r), Some(p), None) => Finding::new(
            "RT throttling",
            Level::Warn,
            format!("off (sched_rt_runtime_us = {r} of {p}): a SCHED_FIFO task that never sleeps starves its core"),
            "`sysctl -w kernel.sched_rt_runtime_us=950000` restores the default; ctc's spin waits do not guard themselves when there is no limit",
        ),
        _ => Finding::new(
            "RT throttling",
            Level::Note,
            format!("{} unreadable: assuming the kernel default (95 %)", ctc_shared::throttling::RUNTIME_FILE),
            "",
        ),
    }
}

fn governor(m: &Machine, cores: &[usize]) -> Finding {
    let mut found = Vec::new();
    let mut slow = Vec::new();
    for &c in cores {
        match m.read(&format!(
            "/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor"
        )) {
            Some(g) => {
                if g != "performance" {
                    slow.push(c);
                }
                found.push(format!("cpu{c}: {g}"));
            }
            None => found.push(format!("cpu{c}: no cpufreq interface")),
        }
    }
    if !slow.is_empty() {
        let cs = list(&slow);
        Finding::new(
            "CPU frequency governor",
            Level::Warn,
            found.join(", "),
            format!("switch to `performance` so that a waking core does not first ramp its clock: `cpupower -c {cs} frequency-set -g performance` (Debian package linux-cpupower), or write `performance` to /sys/devices/system/cpu/cpuN/cpufreq/scaling_governor"),
        )
    } else if found.iter().all(|f| f.contains("no cpufreq")) {
        Finding::new(
            "CPU frequency governor",
            Level::Note,
            format!("{} (usual in a VM: the host sets the frequency)", found.join(", ")),
            "on bare metal, make sure the BIOS does not scale the frequency behind the OS's back (disable C-states deeper than C1 and turbo for the steadiest timing)",
        )
    } else {
        Finding::new("CPU frequency governor", Level::Ok, found.join(", "), "")
    }
}

fn isolation(m: &Machine, cores: &[usize]) -> Finding {
    let isolated = m
        .read("/sys/devices/system/cpu/isolated")
        .map(|s| parse_cpu_list(&s))
        .unwrap_or_default();
    let nohz = m
        .read("/sys/devices/system/cpu/nohz_full")
        .filter(|s| s != "(null)")
        .map(|s| parse_cpu_list(&s))
        .unwrap_or_default();
    let cmdline = m.read("/proc/cmdline").unwrap_or_default();
    let on_cmdline: Vec<String> = ["isolcpus", "nohz_full", "rcu_nocbs", "irqaffinity"]
        .iter()
        .filter_map(|k| cmdline_value(&cmdline, k).map(|v| format!("{k}={v}")))
        .collect();
    let found = format!(
        "isolated: [{}], nohz_full: [{}], kernel command line: {}",
        list(&isolated),
        list(&nohz),
        if on_cmdline.is_empty() {
            "no isolcpus/nohz_full/rcu_nocbs".to_string()
        } else {
            on_cmdline.join(" ")
        }
    );
    let missing: Vec<usize> = cores
        .iter()
        .copied()
        .filter(|c| !isolated.contains(c) || !nohz.contains(c))
        .collect();
    if missing.is_empty() {
        return Finding::new("isolated cores", Level::Ok, found, "");
    }
    let cs = list(&missing);
    Finding::new(
        "isolated cores",
        Level::Warn,
        found,
        format!("keep other work and the scheduler tick off the loop's cores: add `isolcpus={cs} nohz_full={cs} rcu_nocbs={cs}` to the kernel command line (Debian: GRUB_CMDLINE_LINUX in /etc/default/grub, `update-grub`, reboot), then pin with `--cores`. Leave at least one core unisolated for the rest of the system (on a 2-core machine isolate only the controller's core)"),
    )
}

fn siblings(m: &Machine, cores: &[usize]) -> Finding {
    let mut found = Vec::new();
    let mut shared = Vec::new();
    for &c in cores {
        let Some(text) = m.read(&format!(
            "/sys/devices/system/cpu/cpu{c}/topology/thread_siblings_list"
        )) else {
            found.push(format!("cpu{c}: unknown"));
            continue;
        };
        let others: Vec<usize> = parse_cpu_list(&text)
            .into_iter()
            .filter(|s| *s != c)
            .collect();
        if others.is_empty() {
            found.push(format!("cpu{c}: no SMT sibling"));
        } else {
            found.push(format!("cpu{c}: sibling {}", list(&others)));
            shared.push((c, others));
        }
    }
    if shared.is_empty() {
        return Finding::new("SMT siblings", Level::Ok, found.join(", "), "");
    }
    let pair_shares = shared
        .iter()
        .any(|(c, others)| others.iter().any(|o| cores.contains(o) && o != c));
    let advice = format!(
        "a hyper-thread sibling shares the core's execution units and caches: keep other work off {} {}, or switch SMT off (`echo off > /sys/devices/system/cpu/smt/control`, or `nosmt` on the kernel command line)",
        shared
            .iter()
            .flat_map(|(_, o)| o.iter().map(|s| format!("cpu{s}")))
            .collect::<Vec<_>>()
            .join(", "),
        if pair_shares {
            "(the chosen cores are siblings of each other: pick cores on different physical cores)"
        } else {
            "(isolate the siblings too)"
        }
    );
    Finding::new("SMT siblings", Level::Warn, found.join(", "), advice)
}

fn limit_text(l: Option<u64>) -> String {
    l.map_or("unlimited".to_string(), |v| v.to_string())
}

fn memlock(m: &Machine) -> Finding {
    let (soft, hard) = m.memlock;
    let found = format!(
        "RLIMIT_MEMLOCK soft {} hard {} (bytes)",
        limit_text(soft),
        limit_text(hard)
    );
    if soft.is_none() {
        Finding::new("memlock limit", Level::Ok, found, "")
    } else if m.euid == 0 {
        Finding::new(
            "memlock limit",
            Level::Ok,
            format!("{found}; running as root (CAP_IPC_LOCK), so mlockall is not bound by it"),
            "",
        )
    } else {
        Finding::new(
            "memlock limit",
            Level::Warn,
            found,
            "`--rt-priority` locks all memory (mlockall), which this limit refuses: `ulimit -l unlimited` in the shell that starts the loop, or a line `youruser - memlock unlimited` in /etc/security/limits.conf (log in again), or `setcap cap_ipc_lock,cap_sys_nice+ep target/release/plant target/release/controller`",
        )
    }
}

fn rtprio(m: &Machine) -> Finding {
    let (soft, hard) = m.rtprio;
    let found = format!(
        "RLIMIT_RTPRIO soft {} hard {}",
        limit_text(soft),
        limit_text(hard)
    );
    if m.euid == 0 {
        Finding::new(
            "rtprio limit",
            Level::Ok,
            format!(
                "{found}; running as root (CAP_SYS_NICE): SCHED_FIFO at any priority is granted"
            ),
            "",
        )
    } else if soft.is_none_or(|s| s >= 80) {
        Finding::new("rtprio limit", Level::Ok, found, "")
    } else {
        Finding::new(
            "rtprio limit",
            Level::Warn,
            found,
            "`--rt-priority 80` will be refused (the processes then say so and run without it): a line `youruser - rtprio 95` in /etc/security/limits.conf (log in again), or `setcap cap_sys_nice,cap_ipc_lock+ep` on the two binaries",
        )
    }
}

/// Whether this process may open `path` for writing.
fn writable(path: &std::path::Path) -> bool {
    use std::os::unix::ffi::OsStrExt as _;
    std::ffi::CString::new(path.as_os_str().as_bytes())
        // SAFETY: access() reads the NUL-terminated path we own.
        .is_ok_and(|p| unsafe { libc::access(p.as_ptr(), libc::W_OK) } == 0)
}

fn cpu_idle(m: &Machine, cores: &[usize]) -> Finding {
    const TOPIC: &str = "CPU idle states";
    let mut found = Vec::new();
    let mut halting = false;
    let mut without_states = false;
    for &c in cores {
        let mut states = Vec::new();
        for i in 0.. {
            let dir = format!("/sys/devices/system/cpu/cpu{c}/cpuidle/state{i}");
            let Some(name) = m.read(&format!("{dir}/name")) else {
                break;
            };
            match m
                .read(&format!("{dir}/latency"))
                .and_then(|v| v.parse::<u64>().ok())
            {
                Some(0) => states.push(format!("{name} 0 us")),
                Some(us) => {
                    halting = true;
                    states.push(format!("{name} {us} us"));
                }
                None => {
                    halting = true;
                    states.push(format!("{name} (exit latency unknown)"));
                }
            }
        }
        if states.is_empty() {
            without_states = true;
            found.push(format!("cpu{c}: none"));
        } else {
            found.push(format!("cpu{c}: {}", states.join(", ")));
        }
    }
    let driver = m
        .read("/sys/devices/system/cpu/cpuidle/current_driver")
        .map_or("no cpuidle driver".to_string(), |d| format!("driver {d}"));
    let found = format!("{} (exit latencies; {driver})", found.join("; "));
    if without_states {
        return Finding::new(
            TOPIC,
            Level::Note,
            format!("{found}: an idle CPU runs the kernel's default idle, which halts; no exit-latency request changes that"),
            "to keep idle CPUs polling without a cpuidle driver, boot with `idle=poll` (it costs a core's power while idle)",
        );
    }
    if !halting {
        return Finding::new(TOPIC, Level::Ok, found, "");
    }
    let request = m
        .root
        .join(ctc_shared::rt::CPU_LATENCY_FILE.trim_start_matches('/'));
    if writable(&request) {
        Finding::new(
            TOPIC,
            Level::Ok,
            format!("{found}: an idle CPU may halt and wake late (a halted vCPU waits for its host); runs with `--rt-priority` and the doctor's SCHED_FIFO measurements hold {} at 0, so idle CPUs poll instead", ctc_shared::rt::CPU_LATENCY_FILE),
            "",
        )
    } else {
        Finding::new(
            TOPIC,
            Level::Warn,
            format!("{found}: an idle CPU may halt and wake late, and this user cannot write {}, so `--rt-priority` cannot keep idle CPUs polling", ctc_shared::rt::CPU_LATENCY_FILE),
            format!("run as root, or let the loop's user write {} (a udev rule: `KERNEL==\"cpu_dma_latency\", GROUP=\"realtime\", MODE=\"0660\"`)", ctc_shared::rt::CPU_LATENCY_FILE),
        )
    }
}

fn timer_slack(m: &Machine) -> Finding {
    match m.timer_slack_ns {
        Some(ns) if ns <= 1_000 => {
            Finding::new("timer slack", Level::Ok, format!("{ns} ns"), "")
        }
        Some(ns) => Finding::new(
            "timer slack",
            Level::Note,
            format!("{ns} ns for this shell's processes: the kernel may add that much to every sleep"),
            "nothing to change for ctc: the plant and the controller set 1 ns for themselves (prctl PR_SET_TIMERSLACK); for other programs, `prctl(PR_SET_TIMERSLACK, 1)` or SCHED_FIFO (real-time tasks get no slack)",
        ),
        None => Finding::new("timer slack", Level::Note, "unreadable".into(), ""),
    }
}

fn clocksource(m: &Machine) -> Finding {
    let current = m
        .read("/sys/devices/system/clocksource/clocksource0/current_clocksource")
        .unwrap_or_else(|| "unknown".into());
    let available = m
        .read("/sys/devices/system/clocksource/clocksource0/available_clocksource")
        .unwrap_or_default();
    let found = format!("{current} (available: {available})");
    match current.as_str() {
        "tsc" => Finding::new("clocksource", Level::Ok, found, ""),
        "kvm-clock" | "arch_sys_counter" => Finding::new(
            "clocksource",
            Level::Note,
            found,
            "fast enough (read in user space through the vDSO); `tsc` is the fastest where the host offers a stable one",
        ),
        _ => Finding::new(
            "clocksource",
            Level::Warn,
            found,
            if available.split_whitespace().any(|c| c == "tsc") {
                "every clock read is a slow device access or a system call: `echo tsc > /sys/devices/system/clocksource/clocksource0/current_clocksource` (or boot with `clocksource=tsc tsc=reliable`)"
            } else {
                "every clock read is a slow device access or a system call; a machine with an invariant TSC (`constant_tsc nonstop_tsc` in /proc/cpuinfo) keeps time cheaply"
            },
        ),
    }
}

/// How the floor measurement runs.
#[derive(Clone, Copy, Debug)]
pub struct FloorOptions {
    pub interval: Duration,
    pub duration: Duration,
    /// SCHED_FIFO priority of the measuring threads (with mlockall), if any.
    pub rt_priority: Option<i32>,
}

/// Timer wake-up lateness on one core (cyclictest-style), in microseconds.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Floor {
    pub core: usize,
    /// SCHED_FIFO was asked for and granted.
    pub rt_scheduled: bool,
    pub samples: u64,
    pub min_us: f64,
    pub avg_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
    /// Why pinning or SCHED_FIFO was refused, if it was.
    pub refused: Option<String>,
}

/// One thread per core, pinned, each sleeping with an absolute
/// clock_nanosleep to the next multiple of `interval` and recording how
/// late it woke up, for `duration`; all cores at once.
pub fn measure_floor(cores: &[usize], options: FloorOptions) -> Result<Vec<Floor>, String> {
    if cores.is_empty() {
        return Err("no core to measure on".into());
    }
    let _polling = stalls::hold_polling_idle(&options);
    let interval_ns = options.interval.as_nanos() as u64;
    if interval_ns == 0 {
        return Err("the interval must be positive".into());
    }
    if options.rt_priority.is_some() {
        // SAFETY: plain syscall on this process; failure is reported per thread below.
        unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    }
    let start = monotonic_ns() + 50_000_000;
    let end = start + options.duration.as_nanos() as u64;
    let threads: Vec<_> = cores
        .iter()
        .map(|&core| {
            std::thread::Builder::new()
                .name(format!("floor-{core}"))
                .spawn(move || floor_thread(core, options.rt_priority, start, end, interval_ns))
                .map_err(|e| format!("cannot start the thread for core {core}: {e}"))
        })
        .collect();
    let mut floors = Vec::with_capacity(cores.len());
    for (thread, &core) in threads.into_iter().zip(cores) {
        let floor = thread?
            .join()
            .map_err(|_| format!("the measuring thread of core {core} panicked"))??;
        floors.push(floor);
    }
    Ok(floors)
}

fn floor_thread(
    core: usize,
    rt_priority: Option<i32>,
    start: u64,
    end: u64,
    interval_ns: u64,
) -> Result<Floor, String> {
    let (rt_scheduled, refused) = stalls::prepare(core, rt_priority)?;
    // SAFETY: plain prctl on the calling thread.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    let mut latency = Latency::new("timer wake-up");
    let mut next = start;
    while next < end {
        sleep_until_ns(next);
        let now = monotonic_ns();
        latency.record(now.saturating_sub(next));
        next += interval_ns;
        // A wake-up later than whole intervals skips them, as cyclictest does.
        while next <= now {
            next += interval_ns;
        }
    }
    let s = latency.summary();
    Ok(Floor {
        core,
        rt_scheduled,
        samples: s.count,
        min_us: latency.min_ns() as f64 / 1000.0,
        avg_us: latency.mean_ns() / 1000.0,
        p99_us: s.p99_us,
        p999_us: s.p999_us,
        max_us: s.max_us,
        refused,
    })
}

/// The doctor's whole answer.
pub struct Diagnosis {
    pub cores: Vec<usize>,
    pub findings: Vec<Finding>,
    pub options: FloorOptions,
    pub floors: Result<Vec<Floor>, String>,
    pub stalls: Result<Vec<Stalls>, String>,
    pub wake_ups: Result<WakeUps, String>,
    /// `--rate`: the reference loop at that rate (hybrid waits, as `ctc run`
    /// by default) on the first two cores (one core: both threads on it).
    pub reference: Option<(u32, Result<reference::ReferenceRun, String>)>,
}

/// Inspects this machine and measures on `cores`, one after the other for
/// `options.duration` each: the timer floor, the stalls of a spinning
/// thread, the event wake-ups from the first core to the second; with a
/// `rate`, then the reference loop at that rate for as long.
pub fn diagnose(cores: &[usize], options: FloorOptions, rate: Option<u32>) -> Diagnosis {
    Diagnosis {
        cores: cores.to_vec(),
        findings: inspect(&Machine::this(), cores),
        options,
        floors: measure_floor(cores, options),
        stalls: measure_stalls(cores, options),
        wake_ups: measure_wake_ups(cores, options),
        reference: rate.map(|rate_hz| (rate_hz, measure_reference(cores, options, rate_hz))),
    }
}

/// The reference loop (`reference`) at `rate_hz` on `cores`, hybrid waits.
pub fn measure_reference(
    cores: &[usize],
    options: FloorOptions,
    rate_hz: u32,
) -> Result<reference::ReferenceRun, String> {
    let pair = match cores {
        [] => return Err("no core to measure on".into()),
        [one] => [*one, *one],
        [plant, controller, ..] => [*plant, *controller],
    };
    if let Some(bad) = pair.iter().find(|c| !core_exists(**c)) {
        return Err(format!("core {bad} does not exist"));
    }
    reference::run_reference(&reference::ReferenceOptions {
        rate_hz,
        seconds: options.duration.as_secs_f64(),
        wait: reference::ReferenceWait::Hybrid,
        cores: Some(pair),
        rt_priority: options.rt_priority,
        margin_ns: 100_000,
    })
}

fn core_exists(core: usize) -> bool {
    std::path::Path::new(&format!("/sys/devices/system/cpu/cpu{core}")).exists()
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "[{:>4}] {}: {}",
            self.level.tag(),
            self.topic,
            self.found
        )?;
        if !self.advice.is_empty() {
            write!(f, "\n       -> {}", self.advice)?;
        }
        Ok(())
    }
}

impl std::fmt::Display for Floor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "core {}{}: min {:.1}  avg {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1} us  ({} wake-ups)",
            self.core,
            if self.rt_scheduled { " SCHED_FIFO" } else { "" },
            self.min_us,
            self.avg_us,
            self.p99_us,
            self.p999_us,
            self.max_us,
            self.samples
        )?;
        if let Some(r) = &self.refused {
            write!(f, "  (refused: {r})")?;
        }
        Ok(())
    }
}

impl std::fmt::Display for Diagnosis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "ctc doctor: cores {}", list(&self.cores))?;
        for finding in &self.findings {
            writeln!(f, "{finding}")?;
        }
        let o = &self.options;
        writeln!(
            f,
            "timer wake-up lateness (clock_nanosleep absolute every {} us for {:.1} s, {}): the floor the plant's tick can reach",
            o.interval.as_micros(),
            o.duration.as_secs_f64(),
            match o.rt_priority {
                Some(p) => format!("SCHED_FIFO {p}"),
                None => "normal scheduling".into(),
            }
        )?;
        match &self.floors {
            Ok(floors) => {
                for floor in floors {
                    writeln!(f, "  {floor}")?;
                }
            }
            Err(e) => writeln!(f, "  not measured: {e}")?,
        }
        writeln!(
            f,
            "stalls of a thread spinning on each core ({:.1} s, resting 12 ms every 100 ms): what the machine takes from a spinning wait; \
             a stall the CPU clock ran on through is one the loop's wall-against-CPU test cannot see inside its work",
            o.duration.as_secs_f64()
        )?;
        match &self.stalls {
            Ok(all) => {
                for s in all {
                    writeln!(f, "  {s}")?;
                }
            }
            Err(e) => writeln!(f, "  not measured: {e}")?,
        }
        writeln!(
            f,
            "event wake-ups (an eventfd written every {} us, a thread blocked in ppoll on it): what an event wait costs here",
            o.interval.as_micros()
        )?;
        match &self.wake_ups {
            Ok(w) => writeln!(f, "  {w}")?,
            Err(e) => writeln!(f, "  not measured: {e}")?,
        }
        if let Some((rate, run)) = &self.reference {
            writeln!(
                f,
                "reference loop at {rate} Hz ({:.1} s, hybrid waits, {}; std, libc and iceoryx2 only): the floor a loop at that rate can reach here",
                o.duration.as_secs_f64(),
                match o.rt_priority {
                    Some(p) => format!("SCHED_FIFO {p}"),
                    None => "normal scheduling".into(),
                }
            )?;
            match run {
                Ok(r) => writeln!(f, "  {r}")?,
                Err(e) => writeln!(f, "  not measured: {e}")?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// A machine read from a fake root under `dir`.
    fn fake_machine(dir: &Path, kernel_version: &str) -> Machine {
        Machine {
            root: dir.to_path_buf(),
            kernel_version: kernel_version.to_string(),
            euid: 1000,
            memlock: (Some(8 << 20), Some(8 << 20)),
            rtprio: (Some(0), Some(0)),
            timer_slack_ns: Some(50_000),
        }
    }

    #[test]
    fn cpu_lists_parse() {
        assert_eq!(parse_cpu_list("0-2,5"), [0, 1, 2, 5]);
        assert_eq!(parse_cpu_list(""), Vec::<usize>::new());
        assert_eq!(parse_cpu_list("3\n"), [3]);
        assert_eq!(
            cmdline_value("quiet isolcpus=1 nohz_full=1", "isolcpus"),
            Some("1".into())
        );
    }

    fn write(root: &Path, path: &str, text: &str) {
        let p = root.join(path.trim_start_matches('/'));
        std::fs::create_dir_all(p.parent().expect("a parent")).expect("temp dir is writable");
        std::fs::write(p, text).expect("temp dir is writable");
    }

    #[test]
    fn an_unprepared_machine_gets_advice_a_prepared_one_does_not() {
        let dir = std::env::temp_dir().join(format!("doctor-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        write(&dir, "/proc/sys/kernel/sched_rt_runtime_us", "950000\n");
        write(&dir, "/proc/sys/kernel/sched_rt_period_us", "1000000\n");
        write(&dir, "/proc/cmdline", "quiet\n");
        write(&dir, "/sys/devices/system/cpu/isolated", "\n");
        for c in 0..2 {
            write(
                &dir,
                &format!("/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor"),
                "powersave\n",
            );
            write(
                &dir,
                &format!("/sys/devices/system/cpu/cpu{c}/topology/thread_siblings_list"),
                "0-1\n",
            );
        }
        write(
            &dir,
            "/sys/devices/system/clocksource/clocksource0/current_clocksource",
            "hpet\n",
        );
        write(
            &dir,
            "/sys/devices/system/clocksource/clocksource0/available_clocksource",
            "tsc hpet acpi_pm\n",
        );
        write(
            &dir,
            "/sys/devices/system/cpuidle/current_driver",
            "haltpoll\n",
        );
        for c in 0..2 {
            for (i, (name, latency)) in [("POLL", "0"), ("haltpoll idle", "1")].iter().enumerate() {
                let state = format!("/sys/devices/system/cpu/cpu{c}/cpuidle/state{i}");
                write(&dir, &format!("{state}/name"), &format!("{name}\n"));
                write(&dir, &format!("{state}/latency"), &format!("{latency}\n"));
            }
        }
        let m = fake_machine(&dir, "#1 SMP PREEMPT_DYNAMIC");
        let findings = inspect(&m, &[0, 1]);
        let by = |topic: &str| {
            findings
                .iter()
                .find(|f| f.topic == topic)
                .unwrap_or_else(|| panic!("no {topic} finding"))
                .clone()
        };
        for topic in [
            "kernel",
            "CPU frequency governor",
            "isolated cores",
            "SMT siblings",
            "memlock limit",
            "rtprio limit",
            "clocksource",
            "CPU idle states",
        ] {
            let f = by(topic);
            assert_eq!(f.level, Level::Warn, "{f}");
            assert!(!f.advice.is_empty(), "{f}");
        }
        assert!(by("isolated cores").advice.contains("isolcpus=0,1"));
        assert!(by("SMT siblings").advice.contains("siblings of each other"));
        assert!(by("clocksource").advice.contains("echo tsc"));
        assert!(by("CPU idle states").found.contains("haltpoll idle 1 us"));
        assert!(by("CPU idle states").advice.contains("cpu_dma_latency"));
        assert!(by("RT throttling").found.contains("95 %"));

        // The same machine prepared.
        write(&dir, "/sys/kernel/realtime", "1\n");
        write(&dir, "/sys/devices/system/cpu/isolated", "1\n");
        write(&dir, "/sys/devices/system/cpu/nohz_full", "1\n");
        write(
            &dir,
            "/proc/cmdline",
            "isolcpus=1 nohz_full=1 rcu_nocbs=1\n",
        );
        for c in 0..2 {
            write(
                &dir,
                &format!("/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor"),
                "performance\n",
            );
            write(
                &dir,
                &format!("/sys/devices/system/cpu/cpu{c}/topology/thread_siblings_list"),
                &format!("{c}\n"),
            );
        }
        write(
            &dir,
            "/sys/devices/system/clocksource/clocksource0/current_clocksource",
            "tsc\n",
        );
        // The exit-latency request can be made (idle CPUs kept polling).
        write(&dir, ctc_shared::rt::CPU_LATENCY_FILE, "");
        let mut m = fake_machine(&dir, "#1 SMP PREEMPT_RT");
        m.memlock = (None, None);
        m.rtprio = (Some(99), Some(99));
        m.timer_slack_ns = Some(1);
        let findings = inspect(&m, &[1]);
        let _ = std::fs::remove_dir_all(&dir);
        for f in &findings {
            if f.topic != "RT throttling" {
                assert_eq!(f.level, Level::Ok, "{f}");
            }
        }
    }

    #[test]
    fn the_floor_is_measured_on_each_core() {
        let floors = measure_floor(
            &[0],
            FloorOptions {
                interval: Duration::from_micros(500),
                duration: Duration::from_millis(100),
                rt_priority: None,
            },
        )
        .expect("core 0 exists");
        assert_eq!(floors.len(), 1);
        let f = &floors[0];
        assert!(f.samples > 0 && f.samples <= 200, "{f}");
        assert!(f.min_us <= f.avg_us && f.avg_us <= f.max_us, "{f}");
        assert!(f.p99_us <= f.max_us * 1.001 + 0.001, "{f}");
        assert!(measure_floor(
            &[],
            FloorOptions {
                interval: Duration::from_micros(500),
                duration: Duration::from_millis(10),
                rt_priority: None,
            }
        )
        .is_err());
        assert!(measure_floor(
            &[4096],
            FloorOptions {
                interval: Duration::from_micros(500),
                duration: Duration::from_millis(10),
                rt_priority: None,
            }
        )
        .unwrap_err()
        .contains("4096"));
    }
}
