//! Soak: lockstep cycles through the two real processes, with no lost or
//! duplicated sample and flat memory.
//!
//! In CI: 200 000 cycles (`SHORT_CYCLES`) with event waits, which at tens
//! of microseconds a cycle give the memory sampler a run of 15 s or more.
//! The long version, a million cycles (issue 5 item 10), is ignored by
//! default; run it with
//! `cargo test --release -p ctc-tests --test soak -- --ignored --nocapture`
//! (`SOAK_CYCLES=<n>` for a longer one, `SOAK_WAIT=hybrid|spin|event`, default event).
//!
//! The realtime soak, ten minutes at 1 kHz with hybrid waits (issue 25),
//! is ignored too: `cargo test --release -p ctc-tests --test soak --
//! --ignored --nocapture realtime` (`SOAK_SECONDS=<s>`, default 600). It
//! checks that every period is in the trajectory CSV and the deadline
//! timeline once, in order, that the plant's counts are what the two files
//! say, and that memory stays flat.
//!
//! `LaunchBuilder::run` blocks, so a second thread finds the two children
//! by their loop name in `/proc/*/cmdline` and samples their resident set
//! every second: `VmRSS` from `/proc/<pid>/status` and, to say where any
//! growth is, the part of `/proc/<pid>/smaps` in private anonymous mappings
//! at least as large as a whole-run trace column (a plant that keeps one
//! row per period for the CSV reserves its columns, the smallest one u32
//! per period; without `--csv` it must not).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread;
use std::time::{Duration, Instant};

use ctc::LaunchBuilder;
use ctc_shared::scenario::LoopMode;
use ctc_shared::transport::Wait;
use ctc_tests::{binaries, document, unique};

/// The default and least number of cycles of the long soak (h = 1 ms: a 1000 s horizon).
const CYCLES: u64 = 1_000_000;
/// The CI soak.
const SHORT_CYCLES: u64 = 200_000;
/// Samples before this (from when the process was first seen) are warm-up:
/// connection, shared memory, first page faults of stacks and histograms.
/// Sampled often, because a lockstep cycle takes 3 to 100 us depending on
/// the waits and on how busy the machine is: the CI soak may last 1 s or 30.
const WARM_UP: Duration = Duration::from_millis(500);
const SAMPLE_EVERY: Duration = Duration::from_millis(50);
/// Allowed growth of the resident set between the first reading after the
/// warm-up and the last one. Those are most of the run apart (at least
/// ~1.4e5 of the CI soak's 2e5 cycles when it lasts 2 s or more), so one
/// leaked allocation per cycle (glibc's smallest chunk is 32 bytes) would
/// add more than 4 MiB. What may legitimately still be touched after the
/// warm-up is bounded by the latency histograms, whose buckets fault in as
/// new latencies appear (hdrhistogram 1 ns..10 s at 3 significant digits:
/// 25 600 u64 counters = 200 KiB each, up to three per process). 1 MiB sits
/// between the two.
const FLAT: u64 = 1024 * 1024;

/// One reading of one process's memory.
#[derive(Clone, Copy, Debug)]
struct Reading {
    /// Since the process was first seen.
    at: Duration,
    /// `VmRSS` of /proc/<pid>/status.
    vm_rss: u64,
    /// Sum of `Rss` over /proc/<pid>/smaps.
    smaps_rss: u64,
    /// `Rss` of the private anonymous mappings at least as large as the
    /// plant's smallest trace column (none in the controller).
    trace_rss: u64,
}

impl Reading {
    /// Resident bytes outside trace-sized mappings.
    fn outside_trace(&self) -> u64 {
        self.smaps_rss - self.trace_rss
    }
}

/// The children of this process started for `loop_name`, by role.
fn find_children(loop_name: &str) -> Vec<(&'static str, u32)> {
    let me = std::process::id();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmdline.split(|&b| b == 0).collect();
        let ours = args
            .windows(2)
            .any(|w| w[0] == b"--loop-name" && w[1] == loop_name.as_bytes());
        if !ours || parent_of(pid) != Some(me) {
            continue;
        }
        let name = Path::new(std::str::from_utf8(args[0]).unwrap_or_default())
            .file_name()
            .and_then(|n| n.to_str());
        match name {
            Some("plant") => found.push(("plant", pid)),
            Some("controller") => found.push(("controller", pid)),
            _ => {}
        }
    }
    found
}

fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) state ppid ...": comm may hold spaces and parentheses.
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(1)?.parse().ok()
}

/// `Name:   1234 kB` of a /proc file, in bytes.
fn kib_field(line: &str, name: &str) -> Option<u64> {
    let rest = line.strip_prefix(name)?.strip_prefix(':')?;
    let kib: u64 = rest.trim().strip_suffix("kB")?.trim().parse().ok()?;
    Some(kib * 1024)
}

/// The memory of `pid` now; `None` once it has exited (or is a zombie).
fn read_memory(pid: u32, at: Duration, trace_bytes: u64) -> Option<Reading> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let vm_rss = status.lines().find_map(|l| kib_field(l, "VmRSS"))?;
    let smaps = std::fs::read_to_string(format!("/proc/{pid}/smaps")).ok()?;
    let (mut smaps_rss, mut trace_rss) = (0, 0);
    // Each mapping: a header `start-end perms offset dev inode [path]`, then
    // `Size:`, `Rss:`, ... lines.
    let mut big_anonymous = false;
    for line in smaps.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let header = fields
            .first()
            .is_some_and(|f| f.contains('-') && !f.ends_with(':'));
        if header {
            big_anonymous = false;
            if fields.len() == 5 && fields[1].starts_with("rw") && fields[1].ends_with('p') {
                let range = fields[0].split_once('-');
                let size = range.and_then(|(a, b)| {
                    let a = u64::from_str_radix(a, 16).ok()?;
                    let b = u64::from_str_radix(b, 16).ok()?;
                    b.checked_sub(a)
                });
                big_anonymous = size.is_some_and(|s| s >= trace_bytes);
            }
        } else if let Some(rss) = kib_field(line, "Rss") {
            smaps_rss += rss;
            if big_anonymous {
                trace_rss += rss;
            }
        }
    }
    Some(Reading {
        at,
        vm_rss,
        smaps_rss,
        trace_rss,
    })
}

/// Samples both children of `loop_name` every `SAMPLE_EVERY` until they
/// exit or `done` is set; returns the readings by role.
fn sample_memory(
    loop_name: String,
    trace_bytes: u64,
    done: Arc<AtomicBool>,
) -> Vec<(&'static str, Vec<Reading>)> {
    let looking = Instant::now();
    let mut children = Vec::new();
    while children.len() < 2 {
        if done.load(Ordering::Relaxed) || looking.elapsed() > Duration::from_secs(60) {
            break;
        }
        for (role, pid) in find_children(&loop_name) {
            if !children.iter().any(|(_, p, _, _)| *p == pid) {
                children.push((role, pid, Instant::now(), Vec::new()));
            }
        }
        thread::sleep(Duration::from_millis(10));
    }
    let mut next = Instant::now();
    loop {
        let mut alive = 0;
        for (_, pid, seen, readings) in children.iter_mut() {
            if let Some(r) = read_memory(*pid, seen.elapsed(), trace_bytes) {
                readings.push(r);
                alive += 1;
            }
        }
        if alive == 0 || done.load(Ordering::Relaxed) {
            break;
        }
        next += SAMPLE_EVERY;
        while Instant::now() < next && !done.load(Ordering::Relaxed) {
            thread::sleep(Duration::from_millis(10));
        }
    }
    children
        .into_iter()
        .map(|(role, _, _, readings)| (role, readings))
        .collect()
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / (1024.0 * 1024.0)
}

/// Growth from `start` to `end` in bytes, signed, as MiB.
fn growth(start: u64, end: u64) -> f64 {
    (end as f64 - start as f64) / (1024.0 * 1024.0)
}

#[test]
fn two_hundred_thousand_lockstep_cycles_lose_nothing_and_keep_memory_flat() {
    soak(SHORT_CYCLES, Wait::Event);
}

#[test]
#[ignore = "soak: a million lockstep cycles through both processes; run with --ignored"]
fn a_million_lockstep_cycles_lose_nothing_and_keep_memory_flat() {
    let cycles: u64 = match std::env::var("SOAK_CYCLES") {
        Ok(v) => v.parse().expect("SOAK_CYCLES is a number of cycles"),
        Err(_) => CYCLES,
    };
    assert!(cycles >= CYCLES, "a soak is at least {CYCLES} cycles");
    let wait: Wait = match std::env::var("SOAK_WAIT") {
        Ok(v) => v.parse().unwrap_or_else(|e| panic!("SOAK_WAIT: {e}")),
        Err(_) => Wait::Event,
    };
    soak(cycles, wait);
}

#[test]
#[ignore = "soak: ten minutes of the realtime loop at 1 kHz; run with --ignored"]
fn ten_minutes_of_the_realtime_loop_keep_every_period_and_memory_flat() {
    let seconds: u64 = match std::env::var("SOAK_SECONDS") {
        Ok(v) => v
            .parse()
            .expect("SOAK_SECONDS is a whole number of seconds"),
        Err(_) => 600,
    };
    let cycles = seconds * 1000;
    let horizon = format!("timing.horizon={seconds}");
    let doc = document("canonical.toml", &[&horizon, "loop.mode=realtime"]);
    assert_eq!(doc.scenario().h, 0.001);
    assert_eq!(doc.scenario().steps() as u64, cycles);
    let loop_name = unique("soak-rt");
    let csv = ctc_tests::TempFile::new("soak-rt", "csv");
    let timeline = ctc_tests::TempFile::new("soak-rt-timeline", "csv");
    // The plant keeps the CSV's columns for the whole run (and the timeline's).
    let trace_bytes = (cycles + 1) * std::mem::size_of::<u32>() as u64;

    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (loop_name, done) = (loop_name.clone(), done.clone());
        thread::spawn(move || sample_memory(loop_name, trace_bytes, done))
    };
    let result = LaunchBuilder::new(binaries(), doc)
        .loop_name(&loop_name)
        .mode(LoopMode::Realtime)
        .plant_wait(Wait::Hybrid)
        .controller_wait(Wait::Hybrid)
        .csv(&csv.0)
        .timeline(&timeline.0)
        .timeout(Duration::from_secs(seconds + 120))
        .run();
    done.store(true, Ordering::Relaxed);
    let memory = sampler.join().expect("the memory sampler does not panic");
    let run = result.unwrap_or_else(|e| panic!("{e}"));
    let (p, c) = (&run.plant, &run.controller);
    let d = p
        .deadlines
        .as_ref()
        .expect("a realtime run has a deadline record");
    println!(
        "realtime soak: loop `{}`, {} periods at 1 kHz, hybrid waits, wall {:.1} s",
        run.loop_name,
        p.steps,
        run.wall_time.as_secs_f64()
    );
    println!(
        "  plant: letter {}, {}; deadline misses {} ({:.4} %), machine stalls {}, longest run {}, \
         late {}, stale {}, out of sequence {}, rejected {}, safe applied {}, outages {}; \
         controller: {} cycles",
        p.letter,
        p.ending,
        d.misses,
        d.miss_percent,
        d.machine_stalls,
        d.longest_miss_run,
        p.late_commands,
        p.stale_commands,
        p.out_of_sequence_commands,
        p.rejected_commands,
        p.safe_applied,
        p.outages.len(),
        c.cycles
    );
    assert_eq!(p.ending, "completed", "{p:?}");
    assert_eq!(p.letter, "A", "{p:?}");
    assert_eq!(p.steps, cycles, "{p:?}");
    assert_eq!(d.periods, cycles, "{d:?}");
    assert_eq!(d.misses, p.deadline_misses, "{p:?}");
    assert_eq!(p.rejected_commands + p.failed_commands, 0, "{p:?}");
    // The controller answers each state it reads once; a state it never
    // read (overwritten while it was off its CPU) is one it cannot answer.
    assert!(c.cycles <= cycles, "{c:?}");
    assert!(cycles - c.cycles <= d.misses, "{c:?} {d:?}");

    // The trajectory: one row per period's state and the final state, times
    // in order; a period's row carries the controller's residual exactly
    // when its command was applied (NaN otherwise, as the final state's).
    let text = std::fs::read_to_string(&csv.0).expect("the plant wrote its CSV");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let residual = header
        .iter()
        .position(|c| *c == "residual")
        .expect("a residual column");
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len() as u64, cycles + 1, "rows of {}", csv.0.display());
    let mut previous = f64::NEG_INFINITY;
    let mut without_command = 0u64;
    for (i, row) in rows.iter().enumerate() {
        assert_eq!(row.len(), header.len(), "CSV row {i}");
        let t: f64 = row[0].parse().expect("a time");
        assert!(t > previous, "CSV row {i}: t {t} after {previous}");
        previous = t;
        let r: f64 = row[residual].parse().expect("a residual");
        without_command += (i + 1 < rows.len() && r.is_nan()) as u64;
    }
    assert_eq!(
        without_command, p.deadline_misses,
        "periods without the controller's command in the CSV, against the report {p:?}"
    );

    // The deadline timeline: every period once, in order, its misses and
    // machine stalls the record's.
    let points = ctc_shared::deadline::parse_timeline_csv(
        &std::fs::read_to_string(&timeline.0).expect("the plant wrote its timeline"),
    )
    .expect("the timeline parses");
    assert_eq!(points.len() as u64, cycles);
    for (i, point) in points.iter().enumerate() {
        assert_eq!(point.seq, i as u64, "timeline row {i}");
    }
    let missed = points.iter().filter(|p| p.missed).count() as u64;
    let stalls = points.iter().filter(|p| p.machine_stall).count() as u64;
    assert_eq!(missed, d.misses, "{d:?}");
    assert_eq!(stalls, d.machine_stalls, "{d:?}");
    assert_flat(&memory, &loop_name, trace_bytes, true);
}

fn soak(cycles: u64, wait: Wait) {
    let horizon = format!("timing.horizon={:.3}", cycles as f64 * 0.001);
    let doc = document("canonical.toml", &[&horizon, "loop.mode=lockstep"]);
    assert_eq!(doc.scenario().h, 0.001);
    assert_eq!(doc.scenario().steps() as u64, cycles);
    // What a plant recording the trace reserves for its smallest column
    // (the Newton iterations, a u32 per period and the final state); the
    // others (t, sigma, u, the states) are at least as large.
    let trace_bytes = (cycles + 1) * std::mem::size_of::<u32>() as u64;
    let loop_name = unique("soak");

    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (loop_name, done) = (loop_name.clone(), done.clone());
        thread::spawn(move || sample_memory(loop_name, trace_bytes, done))
    };
    let result = LaunchBuilder::new(binaries(), doc)
        .loop_name(&loop_name)
        .mode(LoopMode::Lockstep)
        .plant_wait(wait)
        .controller_wait(wait)
        .timeout(Duration::from_secs(3600))
        .run();
    done.store(true, Ordering::Relaxed);
    let memory = sampler.join().expect("the memory sampler does not panic");
    let run = result.unwrap_or_else(|e| panic!("{e}"));
    let (p, c) = (&run.plant, &run.controller);

    let wall = run.wall_time.as_secs_f64();
    println!(
        "soak: loop `{}`, {} lockstep cycles, {wait} waits",
        run.loop_name, p.steps
    );
    println!(
        "  wall time {wall:.1} s, {:.0} cycles/s",
        p.steps as f64 / wall
    );
    let rt = &p.round_trip;
    println!(
        "  plant round trip (us): p50 {:.2}, p99 {:.2}, p99.9 {:.2}, p99.99 {:.2}, max {:.2} (n = {})",
        rt.p50_us, rt.p99_us, rt.p999_us, rt.p9999_us, rt.max_us, rt.count
    );
    println!(
        "  controller compute (us): p50 {:.2}, p99 {:.2}, p99.9 {:.2}, max {:.2} (n = {})",
        c.compute.p50_us, c.compute.p99_us, c.compute.p999_us, c.compute.max_us, c.compute.count
    );
    println!(
        "  plant: letter {}, {}, final |sigma| {:.3e} m; stale {}, out of sequence {}, \
         late {}, rejected {}, failed {}, safe applied {}; controller: {} cycles, \
         {} rejected inputs, {} failed steps",
        p.letter,
        p.ending,
        p.final_sigma.abs(),
        p.stale_commands,
        p.out_of_sequence_commands,
        p.late_commands,
        p.rejected_commands,
        p.failed_commands,
        p.safe_applied,
        c.cycles,
        c.rejected_inputs,
        c.failed_steps
    );

    // Nothing lost, nothing duplicated: every one of the states got
    // exactly one command, timed once, and nothing else arrived.
    assert_eq!(p.ending, "completed", "{p:?}");
    assert_eq!(p.letter, "A", "{p:?}");
    assert_eq!(p.steps, cycles, "{p:?}");
    assert_eq!(c.cycles, cycles, "{c:?}");
    assert_eq!(rt.count, cycles, "{p:?}");
    assert_eq!(c.compute.count, cycles, "{c:?}");
    // Late, stale and missed are counted only in realtime: nothing to assert
    // in lockstep (the counters are 0 there by construction).
    assert_eq!(p.out_of_sequence_commands, 0, "{p:?}");
    assert_eq!(p.rejected_commands, 0, "{p:?}");
    assert_eq!(p.failed_commands, 0, "{p:?}");
    assert_eq!(p.safe_applied, 0, "{p:?}");
    assert!(p.outages.is_empty(), "{p:?}");
    assert_eq!(c.rejected_inputs, 0, "{c:?}");
    assert_eq!(c.failed_steps, 0, "{c:?}");

    assert_flat(&memory, &loop_name, trace_bytes, false);
}

/// The resident set of each process grew less than [`FLAT`] between the
/// warm-up and the end. With `recording` (a realtime run whose plant writes
/// a CSV): outside the trace-sized mappings, which the plant reserved at the
/// start and whose pages are touched as the run fills them, and from the
/// middle of the run: what a realtime loop still touches after its warm-up
/// is bounded (latency histogram buckets, itemised records reserved at
/// start; 1.2 MiB in the controller in a 10-minute run on a loaded machine)
/// and fills early, while a leak of one allocation per period would add
/// 32 B x 270 000 periods = 8 MiB over the second half.
fn assert_flat(
    memory: &[(&'static str, Vec<Reading>)],
    loop_name: &str,
    trace_bytes: u64,
    recording: bool,
) {
    let roles: Vec<&str> = memory.iter().map(|(role, _)| *role).collect();
    assert!(
        roles.contains(&"plant") && roles.contains(&"controller"),
        "the sampler found {roles:?} for loop `{loop_name}`"
    );
    for (role, readings) in memory {
        let last_at = readings.last().map_or(Duration::ZERO, |r| r.at);
        let from = if recording {
            WARM_UP.max(last_at / 2)
        } else {
            WARM_UP
        };
        let start = readings
            .iter()
            .find(|r| r.at >= from)
            .unwrap_or_else(|| panic!("{role}: no reading after {from:?}: {readings:?}"));
        // Not the last reading: it may catch the process building and
        // writing its report on the way out (a megabyte or two of TOML),
        // which is not the loop's memory. The last one at 95 % of the
        // sampled time is as late in the loop as any growth could hide.
        let end = readings
            .iter()
            .rev()
            .find(|r| r.at.as_secs_f64() <= 0.95 * last_at.as_secs_f64())
            .unwrap_or(start);
        assert!(
            end.at > start.at,
            "{role}: a single reading after the warm-up: {readings:?}"
        );
        let peak = readings.iter().map(|r| r.vm_rss).max().unwrap_or(0);
        println!(
            "  {role} VmRSS: {:.2} MiB at {:.0} s, {:.2} MiB at {:.0} s ({:+.3} MiB), peak {:.2} MiB; \
             outside trace-sized mappings {:.2} -> {:.2} MiB ({:+.3} MiB), inside {:.2} -> {:.2} MiB; \
             {} readings",
            mib(start.vm_rss),
            start.at.as_secs_f64(),
            mib(end.vm_rss),
            end.at.as_secs_f64(),
            growth(start.vm_rss, end.vm_rss),
            mib(peak),
            mib(start.outside_trace()),
            mib(end.outside_trace()),
            growth(start.outside_trace(), end.outside_trace()),
            mib(start.trace_rss),
            mib(end.trace_rss),
            readings.len()
        );
        let grown = if recording {
            end.outside_trace().saturating_sub(start.outside_trace())
        } else {
            end.vm_rss.saturating_sub(start.vm_rss)
        };
        let shown: Vec<&Reading> = readings
            .iter()
            .take(3)
            .chain(readings.iter().rev().take(3))
            .collect();
        assert!(
            grown < FLAT,
            "{role}: {} grew by {grown} bytes (limit {FLAT}): {:+.3} MiB outside and \
             {:+.3} MiB inside mappings of at least {trace_bytes} bytes (a trace column); \
             first and last readings {shown:?}",
            if recording {
                "memory outside the trace"
            } else {
                "VmRSS"
            },
            growth(start.outside_trace(), end.outside_trace()),
            growth(start.trace_rss, end.trace_rss),
        );
    }
}
