//! `ctc monitor`: a third process attaches to a running loop read-only
//! (the plant's mirror service), without disturbing it and without opening
//! the loop to a second controller or plant; its terminal UI through
//! ratatui's test backend; `--list` through service discovery.

use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use ctc::monitor::{render, View};
use ctc::LaunchBuilder;
use ctc_shared::deadline::{parse_timeline_csv, TimelinePoint};
use ctc_shared::monitor::{
    LoopInfo, MonitorError, MonitorLink, MonitorSample, MAX_MONITORS, MIRROR_INTERVAL_S,
};
use ctc_tests::{binaries, ctc_binary, document, unique, TempFile};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

/// One process test at a time (two cores: realtime runs side by side would
/// measure each other).
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// `ctc monitor LOOP --text --seconds S` as a child process.
fn spawn_monitor(loop_name: &str, seconds: f64) -> Child {
    Command::new(ctc_binary())
        .args(["monitor", loop_name, "--text", "--seconds"])
        .arg(seconds.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ctc monitor starts")
}

/// The (seq, sigma) of each value line a `--text` monitor printed.
fn value_lines(out: &Output) -> Vec<(u64, f64)> {
    text(&out.stdout)
        .lines()
        .filter_map(|line| {
            let field = |key: &str| {
                line.split_whitespace()
                    .find_map(|w| w.strip_prefix(key))
                    .map(str::to_string)
            };
            Some((field("seq=")?.parse().ok()?, field("sigma=")?.parse().ok()?))
        })
        .collect()
}

/// A monitor's output: it exited 0 and printed live, advancing values.
fn assert_watched(out: &Output, what: &str) -> Vec<(u64, f64)> {
    assert!(
        out.status.success(),
        "{what}: {:?}\n{}\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    let values = value_lines(out);
    assert!(
        values.len() >= 2,
        "{what}: too few value lines:\n{}",
        text(&out.stdout)
    );
    assert!(
        values.windows(2).all(|w| w[0].0 <= w[1].0) && values[0].0 < values[values.len() - 1].0,
        "{what}: the periods do not advance: {values:?}"
    );
    assert!(
        values.iter().all(|(_, s)| s.is_finite() && s.abs() < 0.2),
        "{what}: {values:?}"
    );
    values
}

/// Long enough that the canonical cell's tail (the last 20 %) is far below
/// the 1e-3 m of an A (3.6e-5 m at 4.8 s): at 4 s it was 6e-4 m, and the
/// outage of a machine stall could tip it over.
const HORIZON: &str = "timing.horizon=6.0";
const PERIODS: u64 = 6000;

/// The sequence numbers of the periods at whose end the plant published a
/// mirror sample to `monitor`: every `MIRROR_INTERVAL_S` of plant time from
/// the first period the monitor printed to the last (it was attached all
/// that time, so the plant published at each).
fn mirrored_periods(values: &[(u64, f64)], every: u64) -> Vec<u64> {
    let (first, last) = (values[0].0, values[values.len() - 1].0);
    (first.div_ceil(every)..=last / every)
        .map(|k| k * every)
        .collect()
}

#[test]
fn a_monitor_attaching_and_leaving_does_not_disturb_a_realtime_run() {
    let _serial = serial();
    // A realtime run with its per-period timeline, watched twice by a
    // monitor that attaches and leaves.
    let name = unique("monitor-watched");
    let timeline = TempFile::new("monitor-watched", "csv");
    let doc = document("canonical.toml", &[HORIZON, "loop.mode=realtime"]);
    let h = doc.scenario().h;
    let (loop_name, path) = (name.clone(), timeline.0.clone());
    let watched = std::thread::spawn(move || {
        LaunchBuilder::new(binaries(), doc)
            .loop_name(loop_name)
            .timeline(path)
            .run()
            .unwrap_or_else(|e| panic!("{e}"))
    });
    std::thread::sleep(Duration::from_millis(700));
    let first = spawn_monitor(&name, 1.5)
        .wait_with_output()
        .expect("monitor ends");
    std::thread::sleep(Duration::from_millis(300));
    let second = spawn_monitor(&name, 1.5)
        .wait_with_output()
        .expect("monitor ends");
    let watched = watched.join().expect("watched run");

    let first = assert_watched(&first, "first monitor");
    let second = assert_watched(&second, "second monitor");
    assert!(
        first[first.len() - 1].0 < second[0].0,
        "the second monitor saw later periods: {first:?} {second:?}"
    );
    assert_eq!(watched.plant.letter, "A", "{:?}", watched.plant);
    assert_eq!(watched.plant.steps, PERIODS, "{:?}", watched.plant);

    // The plant publishes a mirror sample at the end of a period, between
    // applying the command and waiting for the next tick. A monitor that
    // held it up there (a blocking publish, a lock shared with the
    // monitor) for a period or more pushes the period's own work into the
    // next one: the next tick's lateness is then at least this period's
    // lateness plus its round trip (the deadline when it missed), which an
    // undisturbed plant, back at its wait long before the tick, reaches
    // only when held off the CPU. So the periods after mirror samples must
    // be pushed like that as rarely as the run's other periods: of them,
    // fewer than half, where the others' rate is under 20 % (a binomial
    // count of n = 50 or so at 0.2 exceeds n/2 with probability below
    // 1e-4; held up, nearly all are pushed).
    let text = std::fs::read_to_string(&timeline.0).expect("the plant wrote its timeline");
    let points = parse_timeline_csv(&text).unwrap_or_else(|e| panic!("{e}"));
    let every = (MIRROR_INTERVAL_S / h).round() as u64;
    let mirrored: Vec<u64> = [&first, &second]
        .iter()
        .flat_map(|values| mirrored_periods(values, every))
        .collect();
    let deadline_us = h * 1e6 * ctc_plant::serve::DEADLINE_FRACTION;
    let pushed = |w: &[TimelinePoint]| {
        let used = w[0].tick_lateness_us
            + if w[0].missed {
                deadline_us
            } else {
                w[0].round_trip_us
            };
        w[1].tick_lateness_us >= used
    };
    let (mut after, mut others) = ((0, 0), (0, 0));
    for w in points.windows(2) {
        let count = if mirrored.contains(&w[0].seq) {
            &mut after
        } else {
            &mut others
        };
        count.0 += pushed(w) as usize;
        count.1 += 1;
    }
    let rate = others.0 as f64 / others.1 as f64;
    println!(
        "deadline misses {}; next tick pushed past the period's work after {} of {} mirror \
         samples, after {} of {} other periods ({:.1} %)",
        watched.plant.deadline_misses,
        after.0,
        after.1,
        others.0,
        others.1,
        100.0 * rate
    );
    assert!(after.1 >= 30, "{} mirror samples", after.1);
    // Judged against the other periods of the same run, not an absolute
    // bound: a busy CI machine pushed 24.6 % of them (the old bound, 20 %,
    // failed there). Without an effect of the monitor the periods after a
    // mirror sample are pushed as often as the others: a binomial count,
    // bounded here at four standard deviations above its mean. A monitor
    // that held the plant up after every sample fails this below 60 %.
    assert!(
        rate < 0.6,
        "the machine held the plant off in {:.1} % of the periods: too busy to tell",
        100.0 * rate
    );
    let n = after.1 as f64;
    let bound = n * rate + 4.0 * (n * rate * (1.0 - rate)).sqrt() + 3.0;
    assert!(
        (after.0 as f64) <= bound,
        "{} of the {} periods after a mirror sample pushed the next tick past the \
         period's work ({:.1} % of the others, at most {bound:.0} expected): the monitor \
         holds the plant up",
        after.0,
        after.1,
        100.0 * rate
    );
}

#[test]
fn a_second_controller_or_plant_is_refused_while_monitors_are_attached() {
    let _serial = serial();
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let file = TempFile::new("monitor-second", "toml");
    doc.write(&file.0).expect("temp dir is writable");
    let loop_name = unique("monitor-second");
    let b = binaries();
    let start = |bin: &std::path::Path| {
        Command::new(bin)
            .arg(&file.0)
            .args(["--loop-name", &loop_name])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("process starts")
    };
    let plant = start(&b.plant);
    let first = start(&b.controller);
    std::thread::sleep(Duration::from_millis(500));
    let monitor = spawn_monitor(&loop_name, 1.5);
    std::thread::sleep(Duration::from_millis(300));
    // The monitor service admits MAX_MONITORS: with the process above,
    // MAX_MONITORS - 1 more here, and the next one is refused.
    let mut here = Vec::new();
    let refused = loop {
        match MonitorLink::attach(&loop_name) {
            Ok(link) => here.push(link),
            Err(e) => break e,
        }
        assert!(
            here.len() < MAX_MONITORS,
            "more than {MAX_MONITORS} monitors"
        );
    };
    assert!(
        matches!(refused, MonitorError::TooManyMonitors(ref l) if *l == loop_name),
        "{refused}"
    );
    assert_eq!(here.len(), MAX_MONITORS - 1);
    let info = here[0].info();
    assert_eq!(info.get("scenario"), "canonical");
    assert_eq!(info.get("mode"), "realtime");
    let run = |bin: &std::path::Path| {
        Command::new(bin)
            .arg(&file.0)
            .args(["--loop-name", &loop_name, "--connect-timeout", "1"])
            .output()
            .expect("process runs")
    };
    let second = run(&b.controller);
    let stderr = text(&second.stderr);
    assert_eq!(second.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("already has a controller"), "{stderr}");
    let second_plant = run(&b.plant);
    let stderr = text(&second_plant.stderr);
    assert_eq!(second_plant.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("already has a plant"), "{stderr}");
    // The monitors still see the loop, which finishes undisturbed.
    let monitor = monitor.wait_with_output().expect("monitor ends");
    assert_watched(&monitor, "monitor beside the refused peers");
    let mut samples = Vec::new();
    here[0]
        .receive_all(&mut samples)
        .expect("the in-process monitor reads");
    assert!(!samples.is_empty(), "the in-process monitor got nothing");
    let plant = plant.wait_with_output().expect("plant ends");
    let first = first.wait_with_output().expect("controller ends");
    assert!(plant.status.success(), "{}", text(&plant.stderr));
    assert!(first.status.success(), "{}", text(&first.stderr));
    // The last mirror sample says how the run ended, as the plant's report does.
    let mut last = Vec::new();
    here[0].receive_all(&mut last).expect("reads");
    let letter = last.last().and_then(MonitorSample::letter);
    let report = text(&plant.stdout);
    let reported = report
        .split("letter ")
        .nth(1)
        .and_then(|rest| rest.chars().next());
    assert!(reported.is_some(), "{report}");
    assert_eq!(letter, reported, "{:?}\n{report}", last.last());
    assert!(!here[0].plant_attached());
}

/// Waits for `child` at most `limit`; on timeout it is killed and `None` returned.
fn wait_at_most(mut child: Child, limit: Duration) -> Option<Output> {
    let asked = std::time::Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(_)) => return child.wait_with_output().ok(),
            Ok(None) if asked.elapsed() < limit => std::thread::sleep(Duration::from_millis(20)),
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                return None;
            }
        }
    }
}

/// The last line a monitor printed.
fn last_line(out: &Output) -> String {
    text(&out.stdout)
        .lines()
        .last()
        .unwrap_or_default()
        .to_string()
}

#[test]
fn a_text_monitor_says_the_loop_has_ended_and_exits_when_its_plant_is_killed() {
    let _serial = serial();
    // Realtime for 30 s: the plant is killed long before it ends.
    let doc = document("canonical.toml", &["timing.horizon=30.0"]);
    let file = TempFile::new("monitor-killed", "toml");
    doc.write(&file.0).expect("temp dir is writable");
    let loop_name = unique("monitor-killed");
    let b = binaries();
    let start = |bin: &std::path::Path| {
        Command::new(bin)
            .arg(&file.0)
            .args(["--loop-name", &loop_name])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("process starts")
    };
    let mut plant = start(&b.plant);
    let mut controller = start(&b.controller);
    std::thread::sleep(Duration::from_millis(700));
    // No --seconds: only the end of the loop ends it.
    let monitor = Command::new(ctc_binary())
        .args(["monitor", &loop_name, "--text"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ctc monitor starts");
    std::thread::sleep(Duration::from_millis(1000));
    // SIGKILL: the plant cannot leave the monitor service, and its
    // publisher stays registered until a live process removes a dead one's
    // resources (opening a service does): the controller goes with it, so
    // only the monitor can tell.
    controller.kill().expect("kill the controller");
    plant.kill().expect("kill the plant");
    let _ = controller.wait();
    let _ = plant.wait();
    let killed = std::time::Instant::now();
    let out = wait_at_most(monitor, Duration::from_secs(20));
    let waited = killed.elapsed();
    let out = out.expect("the monitor still runs 20 s after its plant was killed");
    assert!(
        out.status.success(),
        "{:?}\n{}\n{}",
        out.status,
        text(&out.stdout),
        text(&out.stderr)
    );
    assert!(
        value_lines(&out).len() >= 2,
        "it watched the run first:\n{}",
        text(&out.stdout)
    );
    let last = last_line(&out);
    assert!(
        last.contains("status=the loop has ended: the plant left without a letter"),
        "{last}"
    );
    println!("the monitor left {waited:?} after the plant was killed");
    assert!(waited < Duration::from_secs(10), "{waited:?}");
}

#[test]
fn a_monitor_outliving_its_run_says_it_ended_and_a_late_one_is_told() {
    let _serial = serial();
    let loop_name = unique("monitor-outlived");
    let name = loop_name.clone();
    let running = std::thread::spawn(move || {
        let doc = document("canonical.toml", &["timing.horizon=2.0"]);
        LaunchBuilder::new(binaries(), doc)
            .loop_name(name)
            .run()
            .unwrap_or_else(|e| panic!("{e}"))
    });
    std::thread::sleep(Duration::from_millis(700));
    // A text monitor without --seconds ends with the run, and says how.
    let watching = Command::new(ctc_binary())
        .args(["monitor", &loop_name, "--text"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("ctc monitor starts");
    // One held here keeps the monitor service after the run.
    let held = MonitorLink::attach(&loop_name).unwrap_or_else(|e| panic!("{e}"));
    let run = running.join().expect("loop");
    let out = wait_at_most(watching, Duration::from_secs(20))
        .expect("the text monitor still runs 20 s after the loop ended");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let last = last_line(&out);
    assert!(
        last.contains(&format!(
            "status=the loop has ended: letter {}",
            run.plant.letter
        )),
        "{last}\n{:?}",
        run.plant
    );
    assert!(!held.plant_attached());
    assert!(!held.plant_alive());
    // A monitor arriving now finds the left-over service: told, exit 4, at once.
    let asked = std::time::Instant::now();
    let late = Command::new(ctc_binary())
        .args(["monitor", &loop_name, "--text", "--seconds", "30"])
        .output()
        .expect("ctc monitor runs");
    let stderr = text(&late.stderr);
    assert_eq!(
        late.status.code(),
        Some(4),
        "{stderr}\n{}",
        text(&late.stdout)
    );
    assert!(
        stderr.contains(&format!("loop `{loop_name}` has ended")),
        "{stderr}"
    );
    assert!(
        asked.elapsed() < Duration::from_secs(10),
        "{:?}",
        asked.elapsed()
    );
    assert!(matches!(
        MonitorLink::attach(&loop_name),
        Err(MonitorError::Ended(ref l)) if *l == loop_name
    ));
    drop(held);
}

#[test]
fn list_finds_a_running_loop_by_its_unique_name() {
    let _serial = serial();
    let loop_name = unique("monitor-list");
    let name = loop_name.clone();
    let running = std::thread::spawn(move || {
        let doc = document("canonical.toml", &["timing.horizon=2.0"]);
        LaunchBuilder::new(binaries(), doc)
            .loop_name(name)
            .run()
            .unwrap_or_else(|e| panic!("{e}"))
    });
    std::thread::sleep(Duration::from_millis(800));
    let list = || {
        let out = Command::new(ctc_binary())
            .args(["monitor", "--list"])
            .output()
            .expect("ctc monitor --list runs");
        assert!(out.status.success(), "{}", text(&out.stderr));
        text(&out.stdout)
    };
    let listed = list();
    let line = listed
        .lines()
        .find(|l| l.split_whitespace().next() == Some(loop_name.as_str()))
        .unwrap_or_else(|| panic!("`{loop_name}` not listed:\n{listed}"));
    let columns: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(
        &columns[..6],
        &[
            loop_name.as_str(),
            "canonical",
            "realtime",
            "chain",
            "relative",
            "n=3,m=1,l=1"
        ],
        "{line}"
    );
    let run = running.join().expect("loop");
    assert_eq!(run.plant.steps, 2000, "{:?}", run.plant);
    // Gone with its processes.
    let listed = list();
    assert!(
        !listed
            .lines()
            .any(|l| l.split_whitespace().next() == Some(loop_name.as_str())),
        "{listed}"
    );
}

#[test]
fn a_monitor_of_a_loop_that_is_not_running_names_it_and_exits() {
    let loop_name = unique("monitor-nobody");
    let out = Command::new(ctc_binary())
        .args(["monitor", &loop_name, "--text"])
        .output()
        .expect("ctc monitor runs");
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains(&format!("no loop `{loop_name}` is running")),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    // The terminal UI without a terminal: told to use --text.
    let out = Command::new(ctc_binary())
        .args(["monitor", &loop_name])
        .output()
        .expect("ctc monitor runs");
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("--text"), "{stderr}");
    // A nonsensical duration.
    let out = Command::new(ctc_binary())
        .args(["monitor", &loop_name, "--text", "--seconds", "-1"])
        .output()
        .expect("ctc monitor runs");
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
}

fn info() -> LoopInfo {
    let attributes = [
        ("scenario", "canonical"),
        ("mode", "realtime"),
        ("model", "chain"),
        ("coordinates", "relative"),
        ("sizes", "n=3,m=1,l=1"),
        ("h", "0.001"),
        ("horizon", "15"),
        ("plant-wait", "hybrid"),
    ];
    LoopInfo {
        loop_name: "cell7".into(),
        attributes: attributes
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
        monitors: 1,
        mirrored: true,
    }
}

fn sample(seq: u64, sigma: f64) -> MonitorSample {
    let mut s = MonitorSample::EMPTY;
    s.seq = seq;
    s.t = seq as f64 * 1e-3;
    s.sigma = sigma;
    s.steps = seq;
    s.total_steps = 15_000;
    s.deadline_misses = 7;
    s.machine_stalls = 5;
    s.longest_miss_run = 3;
    s.realtime = 1;
    s.compute_ns = 4_200;
    s.round_trip_ns = [148_200, 197_000, 652_300, 3_800_000, 7_500_000, 7_528_400];
    s.tick_lateness_ns = [
        106_700, 156_900, 3_766_000, 8_609_000, 12_181_000, 12_181_500,
    ];
    s.round_trip_count = 993;
    s.tick_lateness_count = 1001;
    s.n = 3;
    s.q[..3].copy_from_slice(&[0.25, -0.5, 1.5]);
    s.l = 1;
    s.u[0] = 28.664;
    s
}

/// The UI drawn into a test backend, as lines of text.
fn screen(view: &View, width: u16, height: u16) -> String {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("test terminal");
    terminal.draw(|f| render(f, view)).expect("draws");
    let buffer = terminal.backend().buffer();
    let mut out = String::new();
    for y in 0..buffer.area.height {
        for x in 0..buffer.area.width {
            out.push_str(buffer[(x, y)].symbol());
        }
        out.push('\n');
    }
    out
}

#[test]
fn the_terminal_ui_shows_the_loops_values() {
    let mut view = View::new(info());
    let empty = screen(&view, 120, 40);
    assert!(
        empty.contains("loop `cell7`: scenario canonical, realtime"),
        "{empty}"
    );
    assert!(
        empty.contains("waiting for the plant's first sample"),
        "{empty}"
    );

    // Two seconds of samples, 20 a second, sigma decaying.
    let samples: Vec<MonitorSample> = (0..=40)
        .map(|k| sample(1000 + 50 * k, 1.0e-2 * (-0.1 * k as f64).exp()))
        .collect();
    view.update(&samples);
    assert_eq!(view.received, 41);
    assert_eq!(view.history.len(), 41);
    let last = samples[40];
    let shown = screen(&view, 120, 40);
    for want in [
        "chain relative (n=3,m=1,l=1), h = 0.001 s, horizon 15 s".to_string(),
        "t = 3.000 s   period 3000 of 15000".to_string(),
        format!("sigma = {:+.6e}", last.sigma),
        "u = [+2.8664e1]   command ok   controller compute 4.2 us".to_string(),
        "q = [+2.5000e-1, -5.0000e-1, +1.5000e0]".to_string(),
        "deadline misses 7 (0.23 % of 3000 periods), machine stalls 5, longest run 3".to_string(),
        "running".to_string(),
    ] {
        assert!(shown.contains(&want), "`{want}` not shown:\n{shown}");
    }
    let row = |name: &str| {
        shown
            .lines()
            .find(|l| l.contains(name))
            .map(|l| l.split_whitespace().map(str::to_string).collect::<Vec<_>>())
            .unwrap_or_else(|| panic!("no `{name}` row:\n{shown}"))
    };
    let round_trip = row("round trip");
    for value in [
        "148.2", "197.0", "652.3", "3800.0", "7500.0", "7528.4", "993",
    ] {
        assert!(
            round_trip.iter().any(|c| c == value),
            "{value}: {round_trip:?}"
        );
    }
    let tick = row("tick lateness");
    assert!(tick.iter().any(|c| c == "12181.5"), "{tick:?}");
    // The sigma chart drew its curve (braille dots) inside its block.
    let chart = shown
        .lines()
        .skip_while(|l| !l.contains("sigma, last 10 s"))
        .collect::<Vec<_>>()
        .join("\n");
    assert!(
        chart
            .chars()
            .any(|c| ('\u{2801}'..='\u{28ff}').contains(&c)),
        "no curve:\n{shown}"
    );

    // The end of the run, then a new run under the same name.
    let mut over = sample(15_000, 1e-5);
    over.letter = 'A' as u32;
    view.update(&[over]);
    assert!(view.finished());
    let shown = screen(&view, 120, 40);
    assert!(shown.contains("the loop has ended: letter A"), "{shown}");
    assert!(
        shown.contains("last values (the loop has ended)"),
        "{shown}"
    );
    view.update(&[sample(10, 1e-2)]);
    assert_eq!(view.history.len(), 1, "a new run starts the history again");

    // Samples that stop: said, with the time of the values shown; then the
    // plant gone without a letter (killed): the loop has ended.
    let mut stopped = View::new(info());
    stopped.update(&[sample(2000, 1e-3)]);
    stopped.silent_s = 2.5;
    let shown = screen(&stopped, 120, 40);
    assert!(
        shown.contains("running? no sample for 2.5 s (the values are from t = 2.000 s)"),
        "{shown}"
    );
    assert!(!stopped.finished());
    stopped.plant_gone = true;
    assert!(stopped.finished());
    let shown = screen(&stopped, 120, 40);
    assert!(
        shown.contains("the loop has ended: the plant left without a letter"),
        "{shown}"
    );
    assert!(
        ctc::monitor::text_line(&stopped).contains("status=the loop has ended"),
        "{}",
        ctc::monitor::text_line(&stopped)
    );

    // Lockstep: no deadlines, no tick lateness row.
    let mut lockstep = View::new(info());
    let mut s = sample(100, 1e-3);
    s.realtime = 0;
    lockstep.update(&[s]);
    let shown = screen(&lockstep, 120, 40);
    assert!(shown.contains("lockstep: no deadlines"), "{shown}");
    assert!(!shown.contains("tick lateness"), "{shown}");
}
