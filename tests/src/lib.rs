//! Shared helpers of the integration tests: the shipped scenarios, the
//! built binaries, unique names and temporary files.

use std::path::PathBuf;
use std::process::{Child, Output};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ctc::{Binaries, ScenarioDocument};

pub mod reference;

/// What `realtime_pair` gives back: the plant's report, the controller's
/// exit and its report.
pub type PairRun = (
    ctc_plant::serve::PlantReport,
    Result<ctc_controller::serve::Exit, ctc_shared::transport::SendError>,
    ctc_controller::serve::ControllerReport,
);

/// The real plant and controller loops of `scenario` in two threads of
/// this process over iceoryx2, realtime, on a loop named after `tag`: the
/// controller `controller` makes (on its own thread), the plant driven by
/// `driver`. Both wait up to 30 s for each other.
pub fn realtime_pair<C, D>(
    scenario: &ctc_shared::scenario::Scenario,
    tag: &str,
    controller: impl FnOnce(&ctc_shared::scenario::Scenario) -> C + Send + 'static,
    driver: D,
) -> PairRun
where
    C: ctc_controller::Controller,
    D: ctc_plant::driver::PlantDriver,
{
    use ctc_controller::serve::ControllerLoop;
    use ctc_plant::serve::{PlantLoop, PlantOptions};
    use ctc_shared::transport::{Endpoint, LinkBuilder, LoopIdentity};
    const PEER_TIMEOUT: Duration = Duration::from_secs(30);
    let name = unique(tag);
    let controller_scenario = scenario.clone();
    let controller_name = name.clone();
    let controller = std::thread::spawn(move || {
        let link = LinkBuilder::new(&controller_name, LoopIdentity::of(&controller_scenario))
            .controller()
            .expect("controller link");
        assert!(link.wait_for_peer(PEER_TIMEOUT));
        let mut control_loop = ControllerLoop::new(
            controller(&controller_scenario),
            controller_scenario.sizes(),
            &link,
            PEER_TIMEOUT,
        )
        .period(controller_scenario.h);
        (control_loop.run(), control_loop.report())
    });
    let link = LinkBuilder::new(&name, LoopIdentity::of_plant(scenario))
        .plant()
        .expect("plant link");
    assert!(link.wait_for_peer(PEER_TIMEOUT));
    let options = PlantOptions {
        mode: ctc_shared::scenario::LoopMode::Realtime,
        command_timeout: PEER_TIMEOUT,
        record_trace: false,
    };
    let report = PlantLoop::new(scenario, driver, &link, options)
        .run()
        .expect("plant loop runs");
    let (exit, controller_report) = controller.join().expect("controller thread");
    (report, exit, controller_report)
}

/// A shipped scenario file, e.g. `scenario("canonical.toml")`.
pub fn scenario(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(file)
}

/// A shipped scenario with `section.field=value` assignments applied.
pub fn document(file: &str, assignments: &[&str]) -> ScenarioDocument {
    let mut doc = ScenarioDocument::load(scenario(file)).expect("shipped scenario loads");
    for a in assignments {
        doc.assign(a).expect("test assignment is valid");
    }
    doc
}

/// The `plant` and `controller` binaries of this build: cargo puts them in
/// the target folder above the test executable's `deps/` (they are built
/// because their packages have integration tests of their own). Run these
/// tests with `--workspace` (or `cargo build --release` first): `-p ctc-tests`
/// alone does not rebuild the binaries and would test stale ones.
pub fn binaries() -> Binaries {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("test executable lives in target/<profile>/deps");
    Binaries::in_dir(dir).unwrap_or_else(|e| panic!("{e}"))
}

/// The `ctc` binary of this build, beside `plant` and `controller`.
pub fn ctc_binary() -> PathBuf {
    let path = binaries()
        .plant
        .parent()
        .expect("the plant binary is in a folder")
        .join("ctc");
    assert!(path.is_file(), "{} is not built", path.display());
    path
}

/// The Python the tests run: `$CTC_PYTHON` (./test.sh sets it to the virtual
/// environment it made under target/venv), else that environment when it is
/// there, else `python3` from the PATH.
pub fn python() -> PathBuf {
    if let Some(path) = std::env::var_os("CTC_PYTHON").filter(|p| !p.is_empty()) {
        return PathBuf::from(path);
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/venv/bin/python3");
    if venv.is_file() {
        return venv;
    }
    PathBuf::from("python3")
}

/// A name (loop name, file stem) no other test of any run uses at the same time.
pub fn unique(tag: &str) -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    format!(
        "{tag}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// Column `name` of a trajectory CSV (`--csv`), every row.
pub fn csv_column(csv: &std::path::Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(csv).unwrap_or_else(|e| panic!("{}: {e}", csv.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("a header").split(',').collect();
    let at = header
        .iter()
        .position(|h| *h == name)
        .unwrap_or_else(|| panic!("no column {name} in {header:?}"));
    lines
        .map(|l| {
            l.split(',')
                .nth(at)
                .expect("a value")
                .parse()
                .expect("a number")
        })
        .collect()
}

/// A fresh path in the temp folder; the file is removed when dropped.
pub struct TempFile(pub PathBuf);

impl TempFile {
    pub fn new(tag: &str, extension: &str) -> Self {
        TempFile(std::env::temp_dir().join(format!("{}.{extension}", unique(tag))))
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if self.0.is_dir() {
            let _ = std::fs::remove_dir_all(&self.0);
        } else {
            let _ = std::fs::remove_file(&self.0);
        }
    }
}

/// The environment variable that switches the test fault layer on in the
/// tests' wrappers of the plant and controller (`delay_ms=2,loss=0.01,seed=7`).
#[cfg(feature = "zenoh")]
pub const FAULTS_VAR: &str = "CTC_TEST_NET_FAULTS";

/// The faults [`FAULTS_VAR`] asks for, if any.
#[cfg(feature = "zenoh")]
pub fn faults_from_env() -> Result<Option<ctc_shared::transport::net::Faults>, String> {
    match std::env::var(FAULTS_VAR) {
        Ok(text) if !text.trim().is_empty() => ctc_shared::transport::net::Faults::parse(&text)
            .map(Some)
            .map_err(|e| format!("{FAULTS_VAR}: {e}")),
        _ => Ok(None),
    }
}

/// Waits for a child at most `limit`; kills it and fails, with its output,
/// if it takes longer.
pub fn finish_within(mut child: Child, limit: Duration, what: &str) -> Output {
    let started = Instant::now();
    while started.elapsed() < limit {
        if let Ok(Some(_)) = child.try_wait() {
            return child.wait_with_output().expect("output");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let _ = child.kill();
    let out = child.wait_with_output().expect("output");
    panic!(
        "{what} did not end within {limit:?}\nstdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
