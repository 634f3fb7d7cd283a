//! The loop over zenoh (`--features zenoh`): on loopback through the
//! launcher; across two network namespaces joined by a veth pair (two hosts
//! on one machine; needs root, as CI is); under a real partition (the veth
//! link down for 200 ms) and the test fault layer's loss; with mutual TLS;
//! and against peers that should get nothing through.
#![cfg(feature = "zenoh")]

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use ctc::launch::LaunchTransport;
use ctc::{Binaries, LaunchBuilder, ScenarioDocument};
use ctc_bench::netns::{Hosts, ADDRESS_A};
use ctc_controller::serve::ControllerReport;
use ctc_plant::serve::PlantReport;
use ctc_shared::sample::CommandSample;
use ctc_shared::scenario::LoopMode;
use ctc_shared::transport::net::wire::{sample_bytes, Attachment};
use ctc_shared::transport::net::{NetLinkBuilder, NetOptions};
use ctc_shared::transport::{ConnectError, LoopIdentity};
use ctc_tests::{binaries, document, unique, TempFile, FAULTS_VAR};
use zenoh::Wait as _;

/// One test at a time: realtime loops on two cores disturb each other.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn csv_of_in_process(doc: &ScenarioDocument) -> Vec<u8> {
    let file = TempFile::new("zenoh-reference", "csv");
    ctc::run(doc.scenario())
        .trace
        .write_csv(&file.0)
        .expect("temp dir is writable");
    std::fs::read(&file.0).expect("reference CSV")
}

#[test]
fn lockstep_over_zenoh_on_loopback_is_bit_identical_to_in_process() {
    let _serial = serial();
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let csv = TempFile::new("zenoh-loopback", "csv");
    let run = LaunchBuilder::new(binaries(), doc.clone())
        .loop_name(unique("zenoh-loopback"))
        .mode(LoopMode::Lockstep)
        .transport(LaunchTransport::Zenoh { tls_dir: None })
        .csv(&csv.0)
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(run.plant.transport, "zenoh");
    assert_eq!(run.plant.steps, 3000);
    assert_eq!(run.controller.cycles, 3000);
    assert_eq!(run.plant.refused_samples, 0);
    let got = std::fs::read(&csv.0).expect("the plant wrote its CSV");
    assert!(
        got == csv_of_in_process(&doc),
        "the zenoh trajectory differs"
    );
}

/// One process of a loop started by hand (in a namespace, with an environment).
struct Started {
    child: Child,
    report: TempFile,
}

impl Started {
    fn finish(mut self, timeout: Duration) -> (Output, String) {
        let end = Instant::now() + timeout;
        while self.child.try_wait().ok().flatten().is_none() {
            if Instant::now() > end {
                let _ = self.child.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let output = self
            .child
            .wait_with_output()
            .expect("the process was started");
        let report = std::fs::read_to_string(&self.report.0).unwrap_or_default();
        (output, report)
    }
}

/// Starts `binary scenario args...`, in the namespace `ns` if given.
fn start(
    ns: Option<&str>,
    binary: &Path,
    scenario: &Path,
    args: &[String],
    env: &[(&str, &str)],
) -> Started {
    let report = TempFile::new("zenoh-report", "toml");
    let mut command = match ns {
        Some(ns) => Hosts::command(ns, binary),
        None => Command::new(binary),
    };
    command
        .arg(scenario)
        .args(args)
        .arg("--report")
        .arg(&report.0)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (k, v) in env {
        command.env(k, v);
    }
    Started {
        child: command.spawn().expect("the binary starts"),
        report,
    }
}

fn args(items: &[&str]) -> Vec<String> {
    items.iter().map(|s| s.to_string()).collect()
}

fn plant_report(output: &Output, text: &str) -> PlantReport {
    toml::from_str(text).unwrap_or_else(|e| {
        panic!(
            "no plant report ({e}); plant stderr:\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    })
}

fn controller_report(output: &Output, text: &str) -> ControllerReport {
    toml::from_str(text).unwrap_or_else(|e| {
        panic!(
            "no controller report ({e}); controller stderr:\n{}",
            String::from_utf8_lossy(&output.stderr)
        )
    })
}

/// A loop of the plant in one host and the controller in the other.
struct TwoHostRun {
    plant: PlantReport,
    controller: ControllerReport,
    csv: Vec<u8>,
}

fn two_host_run(
    hosts: &Hosts,
    doc: &ScenarioDocument,
    mode: LoopMode,
    during: impl FnOnce(),
) -> TwoHostRun {
    let scenario = TempFile::new("zenoh-two-hosts", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let csv = TempFile::new("zenoh-two-hosts", "csv");
    let loop_name = unique("two-hosts");
    let b = binaries();
    let csv_path = csv.0.display().to_string();
    let mut plant_args = args(&[
        "--loop-name",
        &loop_name,
        "--mode",
        mode.key(),
        "--transport",
        "zenoh",
        "--insecure",
        "--csv",
        &csv_path,
    ]);
    plant_args.extend(args(&["--listen", &format!("tcp/{ADDRESS_A}:7447")]));
    let controller_args = args(&[
        "--loop-name",
        &loop_name,
        "--transport",
        "zenoh",
        "--insecure",
        "--connect",
        &format!("tcp/{ADDRESS_A}:7447"),
    ]);
    let plant = start(Some(&hosts.a), &b.plant, &scenario.0, &plant_args, &[]);
    let controller = start(
        Some(&hosts.b),
        &b.controller,
        &scenario.0,
        &controller_args,
        &[],
    );
    during();
    let timeout = Duration::from_secs_f64(30.0 + 3.0 * doc.scenario().horizon);
    let (p_out, p_report) = plant.finish(timeout);
    let (c_out, c_report) = controller.finish(Duration::from_secs(10));
    TwoHostRun {
        plant: plant_report(&p_out, &p_report),
        controller: controller_report(&c_out, &c_report),
        csv: std::fs::read(&csv.0).unwrap_or_default(),
    }
}

#[test]
fn across_a_veth_pair_lockstep_is_bit_identical_and_realtime_gives_a() {
    let _serial = serial();
    let hosts = Hosts::new().unwrap_or_else(|e| panic!("{e}"));
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let run = two_host_run(&hosts, &doc, LoopMode::Lockstep, || {});
    assert_eq!(run.plant.steps, 3000);
    assert!(
        run.csv == csv_of_in_process(&doc),
        "the trajectory across the veth pair differs from the in-process one"
    );

    let doc = document("canonical.toml", &["timing.horizon=5.0"]);
    // This VM stalls at times for seconds (a plain iceoryx2 loop then
    // misses 12 to 70 % of its deadlines, and the loop diverges): a run in
    // which more than a quarter of the periods missed is the machine's, and
    // is run again, at most three times in all; any run on a machine that
    // lets the loop keep its deadlines must give A.
    let mut attempts = Vec::new();
    let run = loop {
        let run = two_host_run(&hosts, &doc, LoopMode::Realtime, || {});
        eprintln!(
            "veth realtime: letter {}, {} misses, round trip {}",
            run.plant.letter, run.plant.deadline_misses, run.plant.round_trip
        );
        let stalled = run.plant.deadline_misses * 4 > run.plant.steps.max(1);
        if run.plant.letter == "A" || !stalled || attempts.len() == 2 {
            break run;
        }
        attempts.push((run.plant.letter.clone(), run.plant.deadline_misses));
    };
    // Whatever the machine did: every period the plant ran is in its CSV,
    // and every period that did not miss was the controller's answer.
    assert_eq!(
        rows(&run.csv) as u64,
        run.plant.steps + 1,
        "{:?}",
        run.plant
    );
    assert!(
        run.controller.cycles + run.plant.deadline_misses >= run.plant.steps,
        "{} cycles, {:?}",
        run.controller.cycles,
        run.plant
    );
    let stalled = run.plant.deadline_misses * 4 > run.plant.steps.max(1);
    if stalled {
        // Three runs in a row on a machine that did not let the loop keep
        // a quarter of its deadlines: the letter is the machine's.
        eprintln!(
            "veth realtime: the machine stalled in all three runs ({attempts:?} and {} misses \
             of {}); the letter A was not checked",
            run.plant.deadline_misses, run.plant.steps
        );
        return;
    }
    assert_eq!(
        run.plant.letter, "A",
        "{:?} (earlier stalled attempts: {attempts:?})",
        run.plant
    );
    assert_eq!(run.plant.steps, 5000);
}

/// Counts the records of a trajectory CSV (one per period, header excluded).
fn rows(csv: &[u8]) -> usize {
    csv.split(|b| *b == b'\n')
        .filter(|line| !line.is_empty())
        .count()
        .saturating_sub(1)
}

#[test]
fn a_partition_is_an_outage_with_the_safe_command_and_the_loop_recovers() {
    let _serial = serial();
    let hosts = Hosts::new().unwrap_or_else(|e| panic!("{e}"));
    let doc = document("canonical.toml", &["timing.horizon=5.0"]);
    let run = two_host_run(&hosts, &doc, LoopMode::Realtime, || {
        // The plant's loop starts after the handshake; cut the link well inside the run.
        std::thread::sleep(Duration::from_millis(2000));
        hosts.link(false).unwrap_or_else(|e| panic!("{e}"));
        std::thread::sleep(Duration::from_millis(200));
        hosts.link(true).unwrap_or_else(|e| panic!("{e}"));
    });
    let p = &run.plant;
    eprintln!("partition: outages {:?}, letter {}", p.outages, p.letter);
    assert_eq!(p.steps, 5000, "{p:?}");
    // Every period is in the record, the partition's included.
    assert_eq!(rows(&run.csv), 5001);
    // The partition's outage is the longest (a loaded machine can add
    // short ones of about OUTAGE_AFTER_MISSES periods elsewhere).
    let partition = p
        .outages
        .iter()
        .max_by_key(|o| o.periods)
        .unwrap_or_else(|| panic!("no outage detected: {p:?}"));
    let cut = partition.periods;
    assert!(
        (150..=3000).contains(&cut),
        "the 200 ms partition gave {cut} outage periods: {:?}",
        p.outages
    );
    // The cut is 2 s after the processes start; the plant's clock starts
    // after the handshake, which a loaded machine can delay by a second.
    assert!(
        (0.3..2.5).contains(&partition.start_t),
        "outage at t = {} s, the link was cut 2 s after the processes started",
        partition.start_t
    );
    assert!(
        partition.end_t.is_some(),
        "the loop did not recover: {:?}",
        p.outages
    );
    assert!(p.safe_applied >= cut);
    // The controller came back: it served most periods (the partition's
    // 200 ms and what a loaded machine adds aside).
    assert!(
        run.controller.cycles + p.deadline_misses >= p.steps,
        "{} cycles, {:?}",
        run.controller.cycles,
        p
    );
}

/// The plant and controller with the test fault layer from [`FAULTS_VAR`]
/// (tests/src/bin/); `binaries()` are the ones a user runs, which ignore it.
fn fault_binaries() -> Binaries {
    Binaries {
        plant: env!("CARGO_BIN_EXE_ctc-test-faults-plant").into(),
        controller: env!("CARGO_BIN_EXE_ctc-test-faults-controller").into(),
    }
}

/// A loop over zenoh on loopback, both processes (`b`) with the environment `env`.
struct LoopbackRun {
    plant: PlantReport,
    plant_stderr: String,
    controller_stderr: String,
    csv: Vec<u8>,
}

fn loopback_run(
    b: &Binaries,
    doc: &ScenarioDocument,
    mode: LoopMode,
    env: &[(&str, &str)],
) -> LoopbackRun {
    let scenario = TempFile::new("zenoh-loopback", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let csv = TempFile::new("zenoh-loopback", "csv");
    let loop_name = unique("zenoh-loopback");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let plant = start(
        None,
        &b.plant,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--mode",
            mode.key(),
            "--transport",
            "zenoh",
            "--insecure",
            "--listen",
            &endpoint,
            "--csv",
            &csv.0.display().to_string(),
        ]),
        env,
    );
    let controller = start(
        None,
        &b.controller,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--transport",
            "zenoh",
            "--insecure",
            "--connect",
            &endpoint,
        ]),
        env,
    );
    let timeout = Duration::from_secs_f64(60.0 + 10.0 * doc.scenario().horizon);
    let (p_out, p_text) = plant.finish(timeout);
    let (c_out, c_text) = controller.finish(Duration::from_secs(10));
    controller_report(&c_out, &c_text);
    LoopbackRun {
        plant: plant_report(&p_out, &p_text),
        plant_stderr: String::from_utf8_lossy(&p_out.stderr).into_owned(),
        controller_stderr: String::from_utf8_lossy(&c_out.stderr).into_owned(),
        csv: std::fs::read(&csv.0).unwrap_or_default(),
    }
}

#[test]
fn loss_from_the_fault_layer_costs_single_periods_and_the_records_keep_them() {
    let _serial = serial();
    let doc = document("canonical.toml", &["timing.horizon=5.0"]);
    let run = loopback_run(
        &fault_binaries(),
        &doc,
        LoopMode::Realtime,
        &[(FAULTS_VAR, "loss=0.01,seed=3")],
    );
    let p = &run.plant;
    assert!(
        run.plant_stderr.contains("test fault layer on"),
        "{}",
        run.plant_stderr
    );
    assert_eq!(p.steps, 5000);
    assert_eq!(rows(&run.csv), 5001);
    // 1 % of the states and 1 % of the commands are lost: about 100 periods
    // go without a command, each answered with the safe command.
    let misses = p.deadlines.as_ref().map_or(0, |d| d.misses);
    eprintln!("1 % loss: {misses} misses, letter {}", p.letter);
    // At least the lost samples' periods (the seed fixes which are lost);
    // how many more the machine adds is not this test's (756 on a loaded
    // CI machine, 1 904 on a stalling one).
    assert!(misses >= 40, "{misses} misses: {p:?}");
    assert!(p.safe_applied >= misses);
    assert!(p.letter == "A" || p.letter == "B", "letter {}", p.letter);
}

#[test]
fn a_two_millisecond_delay_changes_no_lockstep_result_and_is_an_outage_at_one_kilohertz() {
    let _serial = serial();
    let delay = [(FAULTS_VAR, "delay_ms=2")];
    // Lockstep: the same trajectory, each round trip at least the 4 ms of
    // the two delayed samples.
    let doc = document("canonical.toml", &["timing.horizon=1.0"]);
    let run = loopback_run(&fault_binaries(), &doc, LoopMode::Lockstep, &delay);
    assert!(
        run.csv == csv_of_in_process(&doc),
        "the delayed trajectory differs"
    );
    assert!(
        run.plant.round_trip.p50_us >= 4000.0,
        "round trip p50 {} us",
        run.plant.round_trip.p50_us
    );
    // Realtime at 1 kHz: no answer can come within its period, so the plant
    // takes the controller as gone after OUTAGE_AFTER_MISSES periods and
    // applies the safe command; every period is still recorded.
    let doc = document("canonical.toml", &["timing.horizon=2.0"]);
    let run = loopback_run(&fault_binaries(), &doc, LoopMode::Realtime, &delay);
    let p = &run.plant;
    eprintln!("2 ms delay, realtime: outages {:?}", p.outages);
    assert_eq!(rows(&run.csv), 2001);
    let first = p.outages.first().expect("an outage");
    assert!(first.start_t < 0.05, "outage from t = {} s", first.start_t);
    assert!(p.safe_applied >= 1900, "{p:?}");
}

/// Writes a CA and certificates (CN = ctc-plant, ctc-controller, intruder,
/// and a second ctc-plant and ctc-controller of their own keys, plant2 and
/// controller2; the names `localhost` and 127.0.0.1) into `dir` with openssl.
fn certificates(dir: &Path) {
    let run = |args: &[&str]| {
        let out = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl is installed");
        assert!(
            out.status.success(),
            "openssl {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr)
        );
    };
    std::fs::create_dir_all(dir).expect("temp dir is writable");
    run(&[
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=ctc-test-ca",
        "-keyout",
        "ca-key.pem",
        "-out",
        "ca.pem",
    ]);
    std::fs::write(
        dir.join("san.ext"),
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n",
    )
    .expect("temp dir is writable");
    for (file, name) in [
        ("plant", "ctc-plant"),
        ("controller", "ctc-controller"),
        ("intruder", "intruder"),
        ("plant2", "ctc-plant"),
        ("controller2", "ctc-controller"),
    ] {
        run(&[
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-subj",
            &format!("/CN={name}"),
            "-keyout",
            &format!("{file}-key.pem"),
            "-out",
            &format!("{file}.csr"),
        ]);
        run(&[
            "x509",
            "-req",
            "-in",
            &format!("{file}.csr"),
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca-key.pem",
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            "san.ext",
            "-out",
            &format!("{file}.pem"),
        ]);
    }
}

#[test]
fn with_mutual_tls_the_loop_runs_and_peers_without_the_right_certificate_get_nothing_through() {
    let _serial = serial();
    let dir = TempFile::new("zenoh-tls", "d");
    certificates(&dir.0);
    // The canonical cell, whole: its letter is A.
    let doc = document("canonical.toml", &[]);
    let run = LaunchBuilder::new(binaries(), doc.clone())
        .loop_name(unique("zenoh-tls"))
        .mode(LoopMode::Lockstep)
        .transport(LaunchTransport::Zenoh {
            tls_dir: Some(dir.0.clone()),
        })
        .run()
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(run.plant.letter, "A");
    assert_eq!(run.plant.steps, 15000);

    // A plant that waits for its controller, and two that try to be it.
    let scenario = TempFile::new("zenoh-tls", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let loop_name = unique("zenoh-tls-guard");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let pem = |name: &str| dir.0.join(name).display().to_string();
    let tls = |who: &str| {
        args(&[
            "--tls-ca",
            &pem("ca.pem"),
            "--tls-cert",
            &pem(&format!("{who}.pem")),
            "--tls-key",
            &pem(&format!("{who}-key.pem")),
        ])
    };
    let b = binaries();
    let mut plant_args = args(&[
        "--loop-name",
        &loop_name,
        "--mode",
        "lockstep",
        "--transport",
        "zenoh",
        "--listen",
        &format!("tls/localhost:{port}"),
        "--connect-timeout",
        "6",
    ]);
    plant_args.extend(tls("plant"));
    let plant = start(None, &b.plant, &scenario.0, &plant_args, &[]);
    // A controller whose certificate the CA signed, but with another name:
    // the plant's access control lets nothing of it in.
    let mut intruder_args = args(&[
        "--loop-name",
        &loop_name,
        "--transport",
        "zenoh",
        "--connect",
        &format!("tls/localhost:{port}"),
        "--connect-timeout",
        "3",
    ]);
    intruder_args.extend(tls("intruder"));
    let intruder = start(None, &b.controller, &scenario.0, &intruder_args, &[]);
    // A controller without certificates, on plain TCP to the TLS port.
    let plain = start(
        None,
        &b.controller,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--transport",
            "zenoh",
            "--insecure",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--connect-timeout",
            "3",
        ]),
        &[],
    );
    for (who, started) in [("intruder", intruder), ("plain", plain)] {
        let (out, _) = started.finish(Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{who}: {stderr}");
        assert!(stderr.contains("no plant answered"), "{who}: {stderr}");
    }
    let (out, _) = plant.finish(Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "{stderr}");
    assert!(stderr.contains("no controller connected"), "{stderr}");
}

#[test]
fn a_second_controller_is_refused_and_foreign_samples_are_counted() {
    let _serial = serial();
    // Long enough for the bare peer's samples and the second controller's
    // 3 s of asking (a "taken" answer is asked again until the timeout).
    let doc = document("canonical.toml", &["timing.horizon=7.0"]);
    let scenario = TempFile::new("zenoh-bad-peers", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let loop_name = unique("zenoh-bad-peers");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let b = binaries();
    let plant = start(
        None,
        &b.plant,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--mode",
            "realtime",
            "--transport",
            "zenoh",
            "--insecure",
            "--listen",
            &endpoint,
        ]),
        &[],
    );
    let controller = start(
        None,
        &b.controller,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--transport",
            "zenoh",
            "--insecure",
            "--connect",
            &endpoint,
        ]),
        &[],
    );
    // A bare zenoh peer publishes on the command key: without an
    // attachment, with a wrong size, and as a well-formed sample of its own.
    let mut config = zenoh::Config::default();
    config
        .insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]"))
        .expect("endpoint config");
    config
        .insert_json5("scouting/multicast/enabled", "false")
        .expect("scouting config");
    let session = zenoh::open(config).wait().expect("a bare zenoh session");
    // Not before the loop runs: states flow once the plant took the first
    // controller (a fixed pause lost that race on a loaded machine).
    let states = session
        .declare_subscriber(format!("ctc/{loop_name}/state"))
        .wait()
        .expect("a state subscriber");
    states
        .recv_timeout(Duration::from_secs(30))
        .ok()
        .flatten()
        .expect("the plant publishes states within 30 s");
    drop(states);
    let key = format!("ctc/{loop_name}/command");
    let mut command = CommandSample::EMPTY;
    command.l = 1;
    command.u[0] = 1.0e6;
    let own = Attachment::new::<CommandSample>(
        ctc_shared::transport::net::wire::fnv1a(loop_name.as_bytes()),
        session.zid().to_le_bytes(),
        [0; 16],
    );
    let sent = 300;
    for i in 0..sent {
        let put = session.put(&key, sample_bytes(&command).to_vec());
        let put = match i % 3 {
            0 => put,
            1 => session
                .put(&key, vec![0u8; 17])
                .attachment(own.to_bytes().to_vec()),
            _ => put.attachment(own.to_bytes().to_vec()),
        };
        put.wait().expect("the bare peer publishes");
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(session);
    // A second controller with the same scenario is refused by the plant.
    let options = NetOptions {
        connect: vec![endpoint.clone()],
        insecure: true,
        ..NetOptions::default()
    };
    let second = NetLinkBuilder::new(&loop_name, LoopIdentity::of(doc.scenario()), options)
        .timeout(Duration::from_secs(3))
        .controller();
    match second {
        Err(ConnectError::AlreadyConnected { role, .. }) => assert_eq!(role, "controller"),
        Err(other) => panic!("the second controller got another error: {other}"),
        Ok(_) => {
            let (out, text) = plant.finish(Duration::from_secs(60));
            panic!(
                "a second controller was admitted; plant report:\n{text}\nplant stderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        }
    }
    let (p_out, p_text) = plant.finish(Duration::from_secs(60));
    let (c_out, c_text) = controller.finish(Duration::from_secs(10));
    let p = plant_report(&p_out, &p_text);
    controller_report(&c_out, &c_text);
    assert!(
        p.refused_samples >= sent * 9 / 10 && p.refused_samples <= sent,
        "{} of {sent} foreign samples refused",
        p.refused_samples
    );
    // None of them moved the plant: its letter is its controller's.
    assert_eq!(p.letter, "A", "{p:?}");
    assert_eq!(p.rejected_commands, 0);
}

#[test]
fn a_controller_started_again_takes_over_when_the_first_was_killed() {
    let _serial = serial();
    let doc = document("canonical.toml", &["timing.horizon=6.0"]);
    let scenario = TempFile::new("zenoh-takeover", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let loop_name = unique("zenoh-takeover");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port");
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let b = binaries();
    let plant = start(
        None,
        &b.plant,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--mode",
            "realtime",
            "--transport",
            "zenoh",
            "--insecure",
            "--listen",
            &endpoint,
        ]),
        &[],
    );
    let controller = || {
        start(
            None,
            &b.controller,
            &scenario.0,
            &args(&[
                "--loop-name",
                &loop_name,
                "--transport",
                "zenoh",
                "--insecure",
                "--connect",
                &endpoint,
            ]),
            &[],
        )
    };
    let mut first = controller();
    std::thread::sleep(Duration::from_millis(2000));
    first.child.kill().expect("the first controller is running");
    let _ = first.child.wait();
    std::thread::sleep(Duration::from_millis(300));
    let second = controller();
    let (p_out, p_text) = plant.finish(Duration::from_secs(60));
    let (c_out, c_text) = second.finish(Duration::from_secs(10));
    eprintln!("{}", String::from_utf8_lossy(&p_out.stderr));
    let p = plant_report(&p_out, &p_text);
    let c = controller_report(&c_out, &c_text);
    eprintln!(
        "takeover: outages {:?}, second controller {} cycles",
        p.outages, c.cycles
    );
    assert_eq!(p.steps, 6000);
    // The kill is an outage with the safe command; the second controller ends it.
    let outage = p
        .outages
        .iter()
        .max_by_key(|o| o.periods)
        .unwrap_or_else(|| panic!("no outage: {p:?}"));
    assert!(outage.periods >= 200, "{:?}", p.outages);
    assert!(outage.end_t.is_some(), "nobody took over: {:?}", p.outages);
    assert!(
        c.cycles > 1500,
        "the second controller served {} states",
        c.cycles
    );
}

#[test]
fn the_plant_and_controller_binaries_ignore_the_fault_variable() {
    let _serial = serial();
    let all_lost = [(FAULTS_VAR, "loss=1.0")];
    let doc = document("canonical.toml", &["timing.horizon=1.0"]);
    // The binaries a user runs, with the variable that would drop every
    // sample: the loop is the in-process one, and neither says a word of it.
    let run = loopback_run(&binaries(), &doc, LoopMode::Lockstep, &all_lost);
    for stderr in [&run.plant_stderr, &run.controller_stderr] {
        assert!(!stderr.contains("fault layer"), "{stderr}");
    }
    assert_eq!(run.plant.steps, 1000, "{:?}", run.plant);
    assert!(
        run.csv == csv_of_in_process(&doc),
        "the trajectory differs: the binaries honoured {FAULTS_VAR}"
    );
    // The same variable in the tests' wrappers: the layer is on and no
    // command reaches the plant (it stops after its 5 s command timeout).
    let run = loopback_run(&fault_binaries(), &doc, LoopMode::Lockstep, &all_lost);
    assert!(
        run.plant_stderr.contains("test fault layer on") && run.plant_stderr.contains("100 %"),
        "{}",
        run.plant_stderr
    );
    assert!(run.plant.steps < 1000, "{:?}", run.plant);
}

/// `--tls-ca`, `--tls-cert`, `--tls-key` of `who`'s certificate in `dir`.
fn tls_flags(dir: &Path, who: &str) -> Vec<String> {
    let pem = |name: &str| dir.join(name).display().to_string();
    args(&[
        "--tls-ca",
        &pem("ca.pem"),
        "--tls-cert",
        &pem(&format!("{who}.pem")),
        "--tls-key",
        &pem(&format!("{who}-key.pem")),
    ])
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn with_tls_a_plain_endpoint_in_a_zenoh_config_file_stops_the_process_naming_it() {
    let _serial = serial();
    let dir = TempFile::new("zenoh-config-tls", "d");
    certificates(&dir.0);
    let scenario = TempFile::new("zenoh-config-tls", "toml");
    document("canonical.toml", &[])
        .write(&scenario.0)
        .expect("temp dir is writable");
    let port = free_port();
    let b = binaries();
    for (binary, who, file_text, endpoint) in [
        (
            &b.plant,
            "plant",
            format!(r#"{{ listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }} }}"#),
            format!("listen endpoint `tcp/127.0.0.1:{port}`"),
        ),
        (
            &b.controller,
            "controller",
            format!(r#"{{ connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }} }}"#),
            format!("connect endpoint `tcp/127.0.0.1:{port}`"),
        ),
    ] {
        let file = TempFile::new("zenoh-config-tls", "json5");
        std::fs::write(&file.0, file_text).expect("temp dir is writable");
        let mut flags = args(&[
            "--loop-name",
            &unique("zenoh-config-tls"),
            "--transport",
            "zenoh",
            "--zenoh-config",
            &file.0.display().to_string(),
        ]);
        flags.extend(tls_flags(&dir.0, who));
        let (out, _) =
            start(None, binary, &scenario.0, &flags, &[]).finish(Duration::from_secs(20));
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{who}: {stderr}");
        let expected = format!(
            "{endpoint} (from {}) is not a tls/ endpoint",
            file.0.display()
        );
        assert!(stderr.contains(&expected), "{who}: {stderr}");
    }
}

/// The TCP ports process `pid` listens on (its sockets in LISTEN state).
fn listening_ports(pid: u32) -> Vec<u16> {
    let inodes: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .map(|dir| {
            dir.filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
                .filter_map(|link| {
                    let link = link.to_string_lossy().into_owned();
                    Some(
                        link.strip_prefix("socket:[")?
                            .strip_suffix(']')?
                            .to_string(),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    let mut ports = Vec::new();
    for table in ["tcp", "tcp6"] {
        let text = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")).unwrap_or_default();
        for line in text.lines().skip(1) {
            let fields: Vec<&str> = line.split_whitespace().collect();
            // sl local_address rem_address st ... uid timeout inode
            let (Some(local), Some(state), Some(inode)) =
                (fields.get(1), fields.get(3), fields.get(9))
            else {
                continue;
            };
            if *state == "0A" && inodes.iter().any(|i| i == inode) {
                let port = local
                    .rsplit(':')
                    .next()
                    .and_then(|p| u16::from_str_radix(p, 16).ok());
                ports.extend(port);
            }
        }
    }
    ports
}

#[test]
fn a_zenoh_config_file_without_listen_endpoints_opens_no_listener() {
    let _serial = serial();
    // The controller listens here and the plant connects, its endpoint and
    // everything else from a file without listen endpoints: zenoh's own
    // default would be a TCP listener on every interface.
    let doc = document("canonical.toml", &["timing.horizon=3.0"]);
    let scenario = TempFile::new("zenoh-no-listen", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let loop_name = unique("zenoh-no-listen");
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let file = TempFile::new("zenoh-no-listen", "json5");
    std::fs::write(
        &file.0,
        format!(r#"{{ connect: {{ endpoints: ["{endpoint}"] }} }}"#),
    )
    .expect("temp dir is writable");
    let b = binaries();
    let controller = start(
        None,
        &b.controller,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--transport",
            "zenoh",
            "--insecure",
            "--listen",
            &endpoint,
        ]),
        &[],
    );
    let plant = start(
        None,
        &b.plant,
        &scenario.0,
        &args(&[
            "--loop-name",
            &loop_name,
            "--mode",
            "realtime",
            "--transport",
            "zenoh",
            "--insecure",
            "--zenoh-config",
            &file.0.display().to_string(),
        ]),
        &[],
    );
    std::thread::sleep(Duration::from_millis(2000));
    let plant_ports = listening_ports(plant.child.id());
    let controller_ports = listening_ports(controller.child.id());
    let (p_out, p_text) = plant.finish(Duration::from_secs(60));
    let (c_out, c_text) = controller.finish(Duration::from_secs(10));
    let p = plant_report(&p_out, &p_text);
    controller_report(&c_out, &c_text);
    // The loop ran over the file's connect endpoint.
    assert_eq!(p.steps, 3000, "{p:?}");
    // The count sees the controller's one listener, and the plant has none.
    assert_eq!(controller_ports, [port]);
    assert!(
        plant_ports.is_empty(),
        "the plant listens on {plant_ports:?}"
    );
}

/// A bare zenoh session with `who`'s certificate, connected to `endpoint`:
/// it is not held to anything ctc's own sessions keep to.
fn tls_session(dir: &Path, who: &str, endpoint: &str) -> zenoh::Session {
    let pem = |name: &str| format!("{:?}", dir.join(name).display().to_string());
    let mut config = zenoh::Config::default();
    for (key, value) in [
        ("mode", "\"peer\"".to_string()),
        ("connect/endpoints", format!("[\"{endpoint}\"]")),
        ("listen/endpoints", "[]".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("transport/link/tls/root_ca_certificate", pem("ca.pem")),
        (
            "transport/link/tls/connect_certificate",
            pem(&format!("{who}.pem")),
        ),
        (
            "transport/link/tls/connect_private_key",
            pem(&format!("{who}-key.pem")),
        ),
        ("transport/link/tls/enable_mtls", "true".to_string()),
    ] {
        config
            .insert_json5(key, &value)
            .unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
    }
    zenoh::open(config)
        .wait()
        .unwrap_or_else(|e| panic!("{who}'s session: {e}"))
}

#[test]
fn with_mutual_tls_only_the_controller_the_plant_took_can_command_it() {
    let _serial = serial();
    let dir = TempFile::new("zenoh-roles", "d");
    certificates(&dir.0);
    let doc = document("canonical.toml", &[]);
    let scenario = TempFile::new("zenoh-roles", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let csv = TempFile::new("zenoh-roles", "csv");
    let loop_name = unique("zenoh-roles");
    let endpoint = format!("tls/localhost:{}", free_port());
    let b = binaries();
    let mut plant_args = args(&[
        "--loop-name",
        &loop_name,
        "--mode",
        "lockstep",
        "--transport",
        "zenoh",
        "--listen",
        &endpoint,
        "--connect-timeout",
        "30",
        "--csv",
        &csv.0.display().to_string(),
    ]);
    plant_args.extend(tls_flags(&dir.0, "plant"));
    let plant = start(None, &b.plant, &scenario.0, &plant_args, &[]);
    std::thread::sleep(Duration::from_millis(1000));

    // The plant's own certificate acting as a controller is not answered.
    let mut fake_args = args(&[
        "--loop-name",
        &loop_name,
        "--transport",
        "zenoh",
        "--connect",
        &endpoint,
        "--connect-timeout",
        "3",
    ]);
    fake_args.extend(tls_flags(&dir.0, "plant"));
    let (out, _) =
        start(None, &b.controller, &scenario.0, &fake_args, &[]).finish(Duration::from_secs(20));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("no plant answered"), "{stderr}");

    // The controller, its session id set in a zenoh configuration file
    // (with its tls/ connect endpoint) so that the others can claim it.
    let zid = "c7c7c7c7c7c7c7c7c7c7c7c7c7c7c7c7";
    let config = TempFile::new("zenoh-roles", "json5");
    std::fs::write(
        &config.0,
        format!(r#"{{ id: "{zid}", connect: {{ endpoints: ["{endpoint}"] }} }}"#),
    )
    .expect("temp dir is writable");
    let mut controller_args = args(&[
        "--loop-name",
        &loop_name,
        "--transport",
        "zenoh",
        "--zenoh-config",
        &config.0.display().to_string(),
    ]);
    controller_args.extend(tls_flags(&dir.0, "controller"));
    // Certificates the CA signed publish well-formed commands on the loop's
    // command key in the controller's name: a second controller's (its
    // role's, so they reach the plant), a second plant's and the plant's
    // own (not its role's), and one of another name.
    let sessions: Vec<(&str, zenoh::Session)> = ["controller2", "plant2", "plant", "intruder"]
        .into_iter()
        .map(|who| (who, tls_session(&dir.0, who, &endpoint)))
        .collect();
    let controller = start(None, &b.controller, &scenario.0, &controller_args, &[]);
    let sender: zenoh::config::ZenohId = zid.parse().expect("a zenoh id");
    let forged = Attachment::new::<CommandSample>(
        ctc_shared::transport::net::wire::fnv1a(loop_name.as_bytes()),
        sender.to_le_bytes(),
        [0; 16],
    )
    .to_bytes()
    .to_vec();
    let key = format!("ctc/{loop_name}/command");
    let l = doc.scenario().sizes().l;
    let mut plant = plant;
    let mut sent = [0u64; 4];
    let end = Instant::now() + Duration::from_secs(60);
    let mut seq = 0u64;
    while plant.child.try_wait().ok().flatten().is_none() && Instant::now() < end {
        for (i, (who, session)) in sessions.iter().enumerate() {
            let mut command = CommandSample::EMPTY;
            command.seq = seq;
            command.l = l as u32;
            session
                .put(&key, sample_bytes(&command).to_vec())
                .attachment(forged.clone())
                .wait()
                .unwrap_or_else(|e| panic!("{who} publishes: {e}"));
            sent[i] += 1;
        }
        seq = (seq + 1) % 15_000;
        std::thread::sleep(Duration::from_micros(500));
    }
    drop(sessions);
    let (p_out, p_text) = plant.finish(Duration::from_secs(10));
    let (c_out, c_text) = controller.finish(Duration::from_secs(10));
    let p = plant_report(&p_out, &p_text);
    controller_report(&c_out, &c_text);
    eprintln!(
        "forged commands sent {sent:?} (controller2, plant2, plant, intruder); refused {}",
        p.refused_samples
    );
    // None was applied: the trajectory is the in-process one.
    assert_eq!(p.steps, 15000, "{p:?}");
    assert_eq!(p.out_of_sequence_commands, 0, "{p:?}");
    assert_eq!(p.rejected_commands + p.failed_commands, 0, "{p:?}");
    assert!(
        std::fs::read(&csv.0).unwrap_or_default() == csv_of_in_process(&doc),
        "forged commands changed the trajectory"
    );
    // Only the second controller's reached the plant (and were refused:
    // without the secret of the controller the plant took); the others'
    // certificates may not put commands at all.
    assert!(
        p.refused_samples <= sent[0],
        "{} refused, more than the {} the second controller sent",
        p.refused_samples,
        sent[0]
    );
    assert!(
        p.refused_samples > 0,
        "the second controller's commands never reached the plant"
    );
}

/// One thread of a process as /proc shows it.
#[derive(Debug)]
struct ThreadSettings {
    tid: u32,
    name: String,
    /// SCHED_OTHER 0, SCHED_FIFO 1 (`stat` field 41).
    policy: u32,
    /// `Cpus_allowed_list` of `status`.
    cpus: String,
}

fn thread_settings(pid: u32) -> Vec<ThreadSettings> {
    let mut threads = Vec::new();
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return threads;
    };
    for task in tasks.flatten() {
        let dir = task.path();
        let (Ok(stat), Ok(status)) = (
            std::fs::read_to_string(dir.join("stat")),
            std::fs::read_to_string(dir.join("status")),
        ) else {
            continue; // the thread ended meanwhile
        };
        let Some((head, rest)) = stat.rsplit_once(')') else {
            continue;
        };
        // Fields from 3 on follow the name; the policy is field 41.
        let policy = rest
            .split_whitespace()
            .nth(41 - 3)
            .and_then(|p| p.parse().ok());
        let cpus = status
            .lines()
            .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
            .map(|c| c.trim().to_string());
        if let (Some(policy), Some(cpus)) = (policy, cpus) {
            threads.push(ThreadSettings {
                tid: task.file_name().to_string_lossy().parse().unwrap_or(0),
                name: head.split_once('(').map_or("", |(_, n)| n).to_string(),
                policy,
                cpus,
            });
        }
    }
    threads
}

/// `--core` and `--rt-priority` are for the loop thread only: zenoh's
/// runtime threads (its receive and transmit tasks) must neither share the
/// loop's core nor its SCHED_FIFO priority, behind a spinning loop thread
/// with no priority inheritance on their locks (issue 23, item 5). Over
/// loopback at 1 kHz for 5 s, both processes pinned and SCHED_FIFO 80.
#[test]
fn with_a_core_and_rt_priority_only_the_loop_thread_takes_them_and_zenoh_threads_do_not() {
    let _serial = serial();
    let b = binaries();
    let doc = document("canonical.toml", &["timing.horizon=5.0"]);
    let scenario = TempFile::new("zenoh-rt-threads", "toml");
    doc.write(&scenario.0).expect("temp dir is writable");
    let loop_name = unique("zenoh-rt-threads");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let common = |core: &str| {
        args(&[
            "--loop-name",
            &loop_name,
            "--transport",
            "zenoh",
            "--insecure",
            "--core",
            core,
            "--rt-priority",
            "80",
        ])
    };
    let mut plant_args = common("0");
    plant_args.extend(args(&["--mode", "realtime", "--listen", &endpoint]));
    let mut controller_args = common("1");
    controller_args.extend(args(&["--connect", &endpoint]));
    let plant = start(None, &b.plant, &scenario.0, &plant_args, &[]);
    let controller = start(None, &b.controller, &scenario.0, &controller_args, &[]);
    // Mid-run: the loop is going and zenoh has opened what it opens.
    std::thread::sleep(Duration::from_secs(3));
    let seen = [
        ("plant", plant.child.id(), "0"),
        ("controller", controller.child.id(), "1"),
    ]
    .map(|(who, pid, core)| (who, pid, core, thread_settings(pid)));
    let (p_out, p_text) = plant.finish(Duration::from_secs(60));
    let (c_out, c_text) = controller.finish(Duration::from_secs(10));
    let p = plant_report(&p_out, &p_text);
    controller_report(&c_out, &c_text);
    for (who, pid, core, threads) in &seen {
        assert!(
            threads.len() > 1,
            "{who}: no zenoh threads seen: {threads:?}"
        );
        for t in threads {
            let loop_thread = t.tid == *pid;
            if loop_thread {
                assert_eq!(t.policy, 1, "{who}'s loop thread is not SCHED_FIFO: {t:?}");
                assert_eq!(
                    &t.cpus, core,
                    "{who}'s loop thread is not on its core: {t:?}"
                );
            } else {
                assert_eq!(
                    t.policy, 0,
                    "{who}: thread {} took the loop's SCHED_FIFO ({threads:?})",
                    t.name
                );
                assert_ne!(
                    &t.cpus, core,
                    "{who}: thread {} is pinned to the loop's core ({threads:?})",
                    t.name
                );
            }
        }
    }
    let misses = p.deadlines.as_ref().map_or(0, |d| d.misses);
    eprintln!(
        "pinned SCHED_FIFO 80 over zenoh: {misses} of 5000 periods missed, letter {}",
        p.letter
    );
    assert_eq!(p.steps, 5000);
    assert_eq!(p.letter, "A", "{p:?}");
}
