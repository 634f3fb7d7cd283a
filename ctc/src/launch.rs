//! Starts the `plant` and `controller` binaries on one loop, waits for both
//! and collects their reports: what `ctc run` and `ctc table` do.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ctc_controller::serve::ControllerReport;
use ctc_plant::serve::PlantReport;
use ctc_shared::scenario::LoopMode;
use ctc_shared::transport::{TransportKind, Wait, ZENOH_BUILT};

use crate::document::{DocumentError, ScenarioDocument};

/// How long a process may outlive its failed peer before it is stopped.
const PEER_GRACE: Duration = Duration::from_secs(3);

/// Why a launch did not produce both reports.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(
        "the `{name}` binary is not at {}: build it with `cargo build --release --workspace`, \
         or install it beside ctc with `cargo install --path {name}`",
        path.display()
    )]
    BinaryMissing { name: &'static str, path: PathBuf },
    #[error(transparent)]
    Document(#[from] DocumentError),
    #[error("{}: cannot create the run folder: {source}", dir.display())]
    RunDir {
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: cannot create the folder for the plant's {what}: {source}", dir.display())]
    OutputDir {
        what: &'static str,
        dir: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot start {name}: {source}")]
    Spawn {
        name: &'static str,
        source: std::io::Error,
    },
    #[error("{name} failed ({status}):\n{stderr}")]
    Failed {
        name: &'static str,
        status: String,
        stderr: String,
    },
    #[error("cannot find {what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("the loop did not finish within {timeout:?}; both processes were stopped")]
    Timeout { timeout: Duration },
    #[error("--plant mujoco: {0}")]
    Mujoco(String),
    #[error("{name} wrote no readable report at {}: {reason}", file.display())]
    Report {
        name: &'static str,
        file: PathBuf,
        reason: String,
    },
}

/// Where the `plant` and `controller` executables are.
#[derive(Clone, Debug)]
pub struct Binaries {
    pub plant: PathBuf,
    pub controller: PathBuf,
}

impl Binaries {
    /// `$CTC_BIN_DIR` if set, else the folder of the running executable:
    /// cargo builds all of a workspace's binaries into one folder.
    pub fn locate() -> Result<Self, LaunchError> {
        let dir = match std::env::var_os("CTC_BIN_DIR") {
            Some(dir) => PathBuf::from(dir),
            None => std::env::current_exe()
                .ok()
                .and_then(|exe| exe.parent().map(Path::to_path_buf))
                .unwrap_or_default(),
        };
        Self::in_dir(&dir)
    }

    pub fn in_dir(dir: &Path) -> Result<Self, LaunchError> {
        let find = |name: &'static str| {
            let path = dir.join(name);
            if path.is_file() {
                Ok(path)
            } else {
                Err(LaunchError::BinaryMissing { name, path })
            }
        };
        Ok(Binaries {
            plant: find("plant")?,
            controller: find("controller")?,
        })
    }
}

/// What both processes reported about one run.
#[derive(Clone, Debug)]
pub struct LoopRun {
    pub loop_name: String,
    /// What sigma is measured in (the scenario's `sigma_unit`).
    pub sigma_unit: &'static str,
    pub plant: PlantReport,
    pub controller: ControllerReport,
    pub wall_time: Duration,
}

/// Why `LoopRun::write_reports` could not write a report.
#[derive(Debug, thiserror::Error)]
pub enum WriteReportsError {
    #[error("{}: cannot write the {name}'s report: {source}", file.display())]
    Io {
        name: &'static str,
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot encode the {name}'s report as TOML: {source}")]
    Encode {
        name: &'static str,
        source: toml::ser::Error,
    },
}

/// Why `LoopRun::mark_timeline` could not mark the plant's timeline (the
/// plant's file is left as it wrote it).
#[derive(Debug, thiserror::Error)]
pub enum MarkTimelineError {
    #[error("{}: cannot read the plant's timeline: {source}", file.display())]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {message}", file.display())]
    Invalid { file: PathBuf, message: String },
    #[error("{}: cannot write the marked timeline: {source}", file.display())]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("the run has no deadline record (not realtime)")]
    NotRealtime,
}

impl LoopRun {
    /// Adds the `controller_stall` column to the plant's timeline CSV at
    /// `path`, from both reports (written beside it, then renamed over it).
    pub fn mark_timeline(&self, path: &Path) -> Result<(), MarkTimelineError> {
        let deadlines = self
            .plant
            .deadlines
            .as_ref()
            .ok_or(MarkTimelineError::NotRealtime)?;
        let text = std::fs::read_to_string(path).map_err(|source| MarkTimelineError::Read {
            file: path.to_path_buf(),
            source,
        })?;
        let mut points = ctc_shared::deadline::parse_timeline_csv(&text).map_err(|message| {
            MarkTimelineError::Invalid {
                file: path.to_path_buf(),
                message,
            }
        })?;
        deadlines.mark_peer_stalls(&mut points, &self.controller.waiting);
        let mut marked = path.as_os_str().to_owned();
        marked.push(".marking");
        let marked = PathBuf::from(marked);
        let write = |file: PathBuf| move |source| MarkTimelineError::Write { file, source };
        ctc_shared::deadline::write_timeline_csv(&points, &marked)
            .map_err(write(marked.clone()))?;
        std::fs::rename(&marked, path).map_err(write(path.to_path_buf()))
    }

    /// Both processes' full reports (every itemised miss and gap) as
    /// `plant.toml` and `controller.toml` in `dir`, created if missing.
    pub fn write_reports(&self, dir: &Path) -> Result<(), WriteReportsError> {
        let io = |name, file: PathBuf| move |source| WriteReportsError::Io { name, file, source };
        std::fs::create_dir_all(dir).map_err(io("plant", dir.to_path_buf()))?;
        let plant = toml::to_string(&self.plant).map_err(|source| WriteReportsError::Encode {
            name: "plant",
            source,
        })?;
        let controller =
            toml::to_string(&self.controller).map_err(|source| WriteReportsError::Encode {
                name: "controller",
                source,
            })?;
        for (name, text) in [("plant", plant), ("controller", controller)] {
            let file = dir.join(format!("{name}.toml"));
            std::fs::write(&file, text).map_err(io(name, file.clone()))?;
        }
        Ok(())
    }
}

/// A loop name no other launch on this machine uses at the same time.
pub fn unique_loop_name(prefix: &str) -> String {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    format!(
        "{prefix}-{}-{}",
        std::process::id(),
        NEXT.fetch_add(1, Ordering::Relaxed)
    )
}

/// A TCP port on loopback that nobody listens on now (the OS picks it).
fn free_port() -> Result<u16, LaunchError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|listener| listener.local_addr())
        .map(|address| address.port())
        .map_err(|e| LaunchError::Io {
            what: "a free TCP port on 127.0.0.1 for zenoh".to_string(),
            source: e,
        })
}

/// Options of one launch; `run` starts the processes.
#[derive(Clone, Debug)]
pub struct LaunchBuilder {
    binaries: Binaries,
    document: ScenarioDocument,
    loop_name: Option<String>,
    mode: Option<LoopMode>,
    plant_wait: Wait,
    controller_wait: Wait,
    cores: Option<(usize, usize)>,
    rt_priority: Option<i32>,
    csv: Option<PathBuf>,
    mcap: Option<PathBuf>,
    hgrm_dir: Option<PathBuf>,
    timeline: Option<PathBuf>,
    timeout: Option<Duration>,
    transport: LaunchTransport,
    plant: PlantKind,
}

/// Which plant a launch starts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum PlantKind {
    /// The project's `plant` binary.
    #[default]
    Rust,
    /// MuJoCo through the Python package `ctc_plant` (`python -m
    /// ctc_plant.mujoco`, run by `$CTC_PYTHON` or `python3`).
    Mujoco,
}

/// What carries a launched loop.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum LaunchTransport {
    /// iceoryx2 shared memory (the default).
    #[default]
    Iceoryx2,
    /// zenoh on loopback: the plant listens on a free port, the controller
    /// connects. With `tls_dir`, mutual TLS with the certificates there
    /// (`ca.pem`, `plant.pem`, `plant-key.pem`, `controller.pem`,
    /// `controller-key.pem`); otherwise `--insecure`.
    Zenoh { tls_dir: Option<PathBuf> },
}

/// `ctc run`'s transport flags that do not make a transport.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum TransportFlagError {
    #[error("--tls-dir and --insecure are zenoh options: add --transport zenoh")]
    NotZenoh,
    #[error(
        "--transport zenoh: this build has no zenoh transport; \
         build with `cargo build --release --features zenoh`"
    )]
    NotBuilt,
    #[error("--transport zenoh needs --tls-dir DIR (mutual TLS) or --insecure")]
    NoTlsChoice,
    #[error("--tls-dir and --insecure exclude each other")]
    TlsAndInsecure,
}

impl LaunchTransport {
    /// The transport `--transport KIND [--tls-dir DIR | --insecure]` names:
    /// zenoh needs exactly one of the two (and a build with zenoh),
    /// iceoryx2 neither.
    pub fn from_flags(
        kind: TransportKind,
        tls_dir: Option<PathBuf>,
        insecure: bool,
    ) -> Result<Self, TransportFlagError> {
        match (kind, tls_dir, insecure) {
            (TransportKind::Iceoryx2, None, false) => Ok(LaunchTransport::Iceoryx2),
            (TransportKind::Iceoryx2, _, _) => Err(TransportFlagError::NotZenoh),
            (TransportKind::Zenoh, _, _) if !ZENOH_BUILT => Err(TransportFlagError::NotBuilt),
            (TransportKind::Zenoh, Some(dir), false) => {
                Ok(LaunchTransport::Zenoh { tls_dir: Some(dir) })
            }
            (TransportKind::Zenoh, None, true) => Ok(LaunchTransport::Zenoh { tls_dir: None }),
            (TransportKind::Zenoh, None, false) => Err(TransportFlagError::NoTlsChoice),
            (TransportKind::Zenoh, Some(_), true) => Err(TransportFlagError::TlsAndInsecure),
        }
    }
}

impl LaunchBuilder {
    pub fn new(binaries: Binaries, document: ScenarioDocument) -> Self {
        LaunchBuilder {
            binaries,
            document,
            loop_name: None,
            mode: None,
            plant_wait: Wait::Hybrid,
            controller_wait: Wait::Hybrid,
            cores: None,
            rt_priority: None,
            csv: None,
            mcap: None,
            hgrm_dir: None,
            timeline: None,
            timeout: None,
            transport: LaunchTransport::Iceoryx2,
            plant: PlantKind::Rust,
        }
    }

    /// Default: a unique name derived from the scenario's name.
    pub fn loop_name(mut self, name: impl Into<String>) -> Self {
        self.loop_name = Some(name.into());
        self
    }

    /// Default: the scenario's `loop.mode`.
    pub fn mode(mut self, mode: LoopMode) -> Self {
        self.mode = Some(mode);
        self
    }

    pub fn plant_wait(mut self, wait: Wait) -> Self {
        self.plant_wait = wait;
        self
    }

    pub fn controller_wait(mut self, wait: Wait) -> Self {
        self.controller_wait = wait;
        self
    }

    /// Pins the plant to the first core and the controller to the second.
    pub fn cores(mut self, plant: usize, controller: usize) -> Self {
        self.cores = Some((plant, controller));
        self
    }

    pub fn rt_priority(mut self, priority: i32) -> Self {
        self.rt_priority = Some(priority);
        self
    }

    /// The plant writes the trajectory here.
    pub fn csv(mut self, path: impl Into<PathBuf>) -> Self {
        self.csv = Some(path.into());
        self
    }

    /// The plant writes the run as MCAP here (after the loop).
    pub fn mcap(mut self, path: impl Into<PathBuf>) -> Self {
        self.mcap = Some(path.into());
        self
    }

    /// Both processes write their histograms into this folder.
    pub fn hgrm_dir(mut self, dir: impl Into<PathBuf>) -> Self {
        self.hgrm_dir = Some(dir.into());
        self
    }

    /// Realtime: the plant writes its per-period deadline timeline here (CSV).
    pub fn timeline(mut self, path: impl Into<PathBuf>) -> Self {
        self.timeline = Some(path.into());
        self
    }

    /// Default: iceoryx2.
    pub fn transport(mut self, transport: LaunchTransport) -> Self {
        self.transport = transport;
        self
    }

    /// Default: the project's plant.
    pub fn plant(mut self, plant: PlantKind) -> Self {
        self.plant = plant;
        self
    }

    /// Default: a minute plus four times the horizon.
    pub fn timeout(mut self, timeout: Duration) -> Self {
        self.timeout = Some(timeout);
        self
    }

    /// Starts the plant, then the controller; waits for both; returns their reports.
    pub fn run(self) -> Result<LoopRun, LaunchError> {
        let scenario = self.document.scenario();
        let loop_name = self
            .loop_name
            .clone()
            .unwrap_or_else(|| unique_loop_name(&scenario.name));
        let timeout = self
            .timeout
            .unwrap_or(Duration::from_secs_f64(60.0 + 4.0 * scenario.horizon));
        // The plant writes these at the end of the run: a missing folder
        // would lose the run there, so it is made (or refused) now.
        for (what, file) in [
            ("trajectory CSV", &self.csv),
            ("deadline timeline", &self.timeline),
            ("MCAP recording", &self.mcap),
        ] {
            let Some(dir) = file.as_deref().and_then(Path::parent) else {
                continue;
            };
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|source| LaunchError::OutputDir {
                    what,
                    dir: dir.to_path_buf(),
                    source,
                })?;
            }
        }
        let dir = RunDir::create(&loop_name)?;
        let scenario_file = self.document.write_in(&dir.path)?;

        let mut plant = match self.plant {
            PlantKind::Rust => {
                let mut plant = Command::new(&self.binaries.plant);
                plant.arg(&scenario_file).args([
                    "--loop-name",
                    &loop_name,
                    "--wait",
                    self.plant_wait.key(),
                ]);
                if let Some(timeline) = &self.timeline {
                    plant.arg("--timeline").arg(timeline);
                }
                if let Some(mcap) = &self.mcap {
                    plant.arg("--mcap").arg(mcap);
                }
                plant
            }
            PlantKind::Mujoco => {
                let mut plant = self.mujoco_plant(scenario, &dir.path, &loop_name)?;
                // The Python plant spins or waits on the event; hybrid and
                // the others are the Rust plant's.
                let wait = if self.plant_wait == Wait::Spin {
                    "spin"
                } else {
                    "event"
                };
                plant.args(["--wait", wait]);
                plant
            }
        };
        plant.arg("--report").arg(dir.path.join("plant.toml"));
        if let Some(mode) = self.mode {
            plant.args(["--mode", mode.key()]);
        }
        // A MuJoCo plant's recording is made here from its CSV and period log.
        let foreign_record = match (&self.mcap, self.plant) {
            (Some(mcap), PlantKind::Mujoco) => {
                let csv = self
                    .csv
                    .clone()
                    .unwrap_or_else(|| dir.path.join("trajectory.csv"));
                let periods = dir.path.join("periods.json");
                plant.arg("--periods").arg(&periods);
                Some((mcap.clone(), csv, periods))
            }
            _ => None,
        };
        if let Some(csv) = self
            .csv
            .as_ref()
            .or(foreign_record.as_ref().map(|(_, csv, _)| csv))
        {
            plant.arg("--csv").arg(csv);
        }
        let mut controller = Command::new(&self.binaries.controller);
        controller
            .arg(&scenario_file)
            .args([
                "--loop-name",
                &loop_name,
                "--wait",
                self.controller_wait.key(),
            ])
            .arg("--report")
            .arg(dir.path.join("controller.toml"));
        if scenario.has_plant_overrides() {
            // The scenario itself says the plant differs: that is the experiment.
            controller.arg("--allow-model-mismatch");
        }
        if let Some(hgrm) = &self.hgrm_dir {
            controller.arg("--hgrm-dir").arg(hgrm);
            if self.plant == PlantKind::Rust {
                plant.arg("--hgrm-dir").arg(hgrm);
            }
        }
        for command in [&mut plant, &mut controller] {
            if let Some(priority) = self.rt_priority {
                command.args(["--rt-priority", &priority.to_string()]);
            }
        }
        if let Some((p, c)) = self.cores {
            plant.args(["--core", &p.to_string()]);
            controller.args(["--core", &c.to_string()]);
        }
        if let LaunchTransport::Zenoh { tls_dir } = &self.transport {
            let port = free_port()?;
            let scheme = if tls_dir.is_some() { "tls" } else { "tcp" };
            // TLS verifies the listener's name: the certificates name `localhost`.
            let host = if tls_dir.is_some() {
                "localhost"
            } else {
                "127.0.0.1"
            };
            plant.args([
                "--transport",
                "zenoh",
                "--listen",
                &format!("{scheme}/{host}:{port}"),
            ]);
            controller.args([
                "--transport",
                "zenoh",
                "--connect",
                &format!("{scheme}/{host}:{port}"),
            ]);
            for (command, role) in [(&mut plant, "plant"), (&mut controller, "controller")] {
                match tls_dir {
                    Some(dir) => {
                        command
                            .arg("--tls-ca")
                            .arg(dir.join("ca.pem"))
                            .arg("--tls-cert")
                            .arg(dir.join(format!("{role}.pem")))
                            .arg("--tls-key")
                            .arg(dir.join(format!("{role}-key.pem")));
                    }
                    None => {
                        command.arg("--insecure");
                    }
                }
            }
        }

        let started = Instant::now();
        // A process that is dropped is stopped: nothing outlives an early return.
        let mut plant = Process::spawn("plant", plant, &dir.path)?;
        let mut controller = Process::spawn("controller", controller, &dir.path)?;
        let (plant_status, controller_status) = wait_both(&mut plant, &mut controller, timeout)?;
        let wall_time = started.elapsed();
        for (process, status) in [(&plant, plant_status), (&controller, controller_status)] {
            if !status.success() {
                return Err(LaunchError::Failed {
                    name: process.name,
                    status: status.to_string(),
                    stderr: process.stderr(),
                });
            }
        }
        let plant_report: PlantReport = read_report("plant", &dir.path.join("plant.toml"))?;
        if let Some((mcap, csv, periods)) = &foreign_record {
            let text =
                std::fs::read_to_string(&scenario_file).map_err(|source| LaunchError::Io {
                    what: format!("{} (the run's scenario)", scenario_file.display()),
                    source,
                })?;
            let info = ctc_record::RunInfo {
                recorder: "mujoco plant (ctc_plant)",
                mode: &plant_report.mode,
                scenario_text: &text,
            };
            crate::foreign_record::write(mcap, scenario, &info, csv, periods)
                .map_err(|e| LaunchError::Mujoco(format!("the recording: {e}")))?;
        }
        Ok(LoopRun {
            loop_name,
            sigma_unit: self.document.scenario().sigma_unit(),
            plant: plant_report,
            controller: read_report("controller", &dir.path.join("controller.toml"))?,
            wall_time,
        })
    }
}

fn read_report<T: serde::de::DeserializeOwned>(
    name: &'static str,
    file: &Path,
) -> Result<T, LaunchError> {
    let report = |reason: String| LaunchError::Report {
        name,
        file: file.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(file).map_err(|e| report(e.to_string()))?;
    toml::from_str(&text).map_err(|e| report(e.to_string()))
}

/// Polls both children until they exit; a failed one gives its peer
/// `PEER_GRACE` to notice before the peer is stopped.
fn wait_both(
    plant: &mut Process,
    controller: &mut Process,
    timeout: Duration,
) -> Result<(ExitStatus, ExitStatus), LaunchError> {
    let started = Instant::now();
    let mut first_failure: Option<Instant> = None;
    loop {
        let p = plant.try_wait();
        let c = controller.try_wait();
        if let (Some(p), Some(c)) = (p, c) {
            return Ok((p, c));
        }
        if [p, c].iter().flatten().any(|s| !s.success()) {
            let since = *first_failure.get_or_insert_with(Instant::now);
            if since.elapsed() > PEER_GRACE {
                plant.stop();
                controller.stop();
            }
        }
        if started.elapsed() > timeout {
            plant.stop();
            controller.stop();
            return Err(LaunchError::Timeout { timeout });
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// One child process with its output captured in the run folder.
struct Process {
    name: &'static str,
    child: Child,
    stderr_file: PathBuf,
}

impl Process {
    fn spawn(name: &'static str, mut command: Command, dir: &Path) -> Result<Self, LaunchError> {
        let spawn = |source| LaunchError::Spawn { name, source };
        let stdout = File::create(dir.join(format!("{name}.out"))).map_err(spawn)?;
        let stderr_file = dir.join(format!("{name}.err"));
        let stderr = File::create(&stderr_file).map_err(spawn)?;
        let child = command
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .map_err(spawn)?;
        Ok(Process {
            name,
            child,
            stderr_file,
        })
    }

    fn try_wait(&mut self) -> Option<ExitStatus> {
        self.child.try_wait().ok().flatten()
    }

    /// SIGTERM (the processes then write what they recorded), SIGKILL after 2 s.
    fn stop(&mut self) {
        let child = &mut self.child;
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        if let Ok(pid) = i32::try_from(child.id()) {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe { libc::kill(pid, libc::SIGTERM) };
        }
        let asked = Instant::now();
        while asked.elapsed() < Duration::from_secs(2) {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = child.kill();
        let _ = child.wait();
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.stderr_file).unwrap_or_default()
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.stop();
    }
}

/// A private folder for one launch's scenario, reports and output; removed afterwards.
struct RunDir {
    path: PathBuf,
}

impl RunDir {
    fn create(loop_name: &str) -> Result<Self, LaunchError> {
        let path = std::env::temp_dir().join(format!("ctc-{loop_name}"));
        std::fs::create_dir_all(&path).map_err(|source| LaunchError::RunDir {
            dir: path.clone(),
            source,
        })?;
        Ok(RunDir { path })
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

impl LaunchBuilder {
    /// `python -m ctc_plant.mujoco --description FILE`: the MuJoCo plant with
    /// the scenario's plant description written beside the run's scenario.
    /// The repository's `python/` goes on PYTHONPATH (the package need not
    /// be installed from a source tree); `mujoco` and `iceoryx2` must be.
    fn mujoco_plant(
        &self,
        scenario: &ctc_shared::scenario::Scenario,
        dir: &Path,
        loop_name: &str,
    ) -> Result<Command, LaunchError> {
        let refused = [
            (
                self.timeline.is_some(),
                "--timeline (the Rust plant's deadline record)",
            ),
            (
                self.transport != LaunchTransport::Iceoryx2,
                "--transport zenoh (the Python plant speaks iceoryx2)",
            ),
        ];
        if let Some((_, what)) = refused.iter().find(|(given, _)| *given) {
            return Err(LaunchError::Mujoco(format!("not with {what}")));
        }
        let description = crate::plant_description::PlantDescription::of(scenario)
            .map_err(|e| LaunchError::Mujoco(e.to_string()))?;
        if description.robot.is_none() {
            return Err(LaunchError::Mujoco(format!(
                "scenario `{}` is not a URDF robot: the MuJoCo plant loads `[model] urdf = \"...\"` \
                 scenarios (ctc machines lists them)",
                scenario.name
            )));
        }
        let file = dir.join("plant-description.toml");
        std::fs::write(&file, description.to_toml()).map_err(|source| LaunchError::Io {
            what: format!("{} (writing it)", file.display()),
            source,
        })?;
        let python = std::env::var_os("CTC_PYTHON").unwrap_or_else(|| "python3".into());
        let package = Path::new(env!("CARGO_MANIFEST_DIR")).join("../python");
        let mut path = std::env::var_os("PYTHONPATH").unwrap_or_default();
        if package.is_dir() {
            let mut joined = package.into_os_string();
            if !path.is_empty() {
                joined.push(":");
                joined.push(&path);
            }
            path = joined;
        }
        let probe = Command::new(&python)
            .args(["-c", "import ctc_plant.mujoco, mujoco, iceoryx2, numpy"])
            .env("PYTHONPATH", &path)
            .output()
            .map_err(|source| LaunchError::Spawn {
                name: "python (CTC_PYTHON)",
                source,
            })?;
        if !probe.status.success() {
            return Err(LaunchError::Mujoco(format!(
                "{} cannot import what it needs ({}); install it with \
                 `python3 -m pip install ./python mujoco iceoryx2==0.10.0 numpy` from the repository \
                 (or name another interpreter with CTC_PYTHON)",
                Path::new(&python).display(),
                String::from_utf8_lossy(&probe.stderr)
                    .lines()
                    .last()
                    .unwrap_or("no output")
            )));
        }
        let mut plant = Command::new(&python);
        plant
            .env("PYTHONPATH", &path)
            .args(["-m", "ctc_plant.mujoco", "--description"])
            .arg(&file)
            .args(["--loop-name", loop_name]);
        Ok(plant)
    }
}

impl std::fmt::Display for LoopRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.plant;
        let c = &self.controller;
        writeln!(
            f,
            "{} on loop `{}` ({}), two processes over {}, {:.2} s wall time",
            p.scenario,
            self.loop_name,
            p.mode,
            if p.transport.is_empty() {
                "iceoryx2"
            } else {
                &p.transport
            },
            self.wall_time.as_secs_f64()
        )?;
        if p.refused_samples + c.refused_samples > 0 {
            writeln!(
                f,
                "  refused samples (not the peer's): {} at the plant, {} at the controller",
                p.refused_samples, c.refused_samples
            )?;
        }
        writeln!(
            f,
            "  classification {}: {}, {} steps",
            p.letter, p.ending, p.steps
        )?;
        writeln!(
            f,
            "  final |sigma| {:.3e}{u}, tail max |sigma| {:.3e}{u}, max constraint drift {:.1e}",
            p.final_sigma.abs(),
            p.tail_max_sigma,
            p.max_drift,
            u = ctc_plant::serve::unit_suffix(self.sigma_unit)
        )?;
        writeln!(
            f,
            "  deadline misses {}, late {}, stale {}, out of sequence {}, rejected {}, failed {}, safe command applied {}",
            p.deadline_misses,
            p.late_commands,
            p.stale_commands,
            p.out_of_sequence_commands,
            p.rejected_commands,
            p.failed_commands,
            p.safe_applied
        )?;
        for outage in &p.outages {
            writeln!(f, "  {outage}")?;
        }
        if let Some(d) = &p.deadlines {
            writeln!(f, "  {d}")?;
            if d.misses > 0 {
                let e = d.kernel_evidence(&c.run_queue);
                let peer = d.peer_stalls(&c.waiting);
                write!(
                    f,
                    "    the controller waited for a CPU as long as the slack in {} of them; the kernel's \
                     evidence (the two threads' run-queue waits together) puts {} on the machine, \
                     and the loop's own are {} ({:.4} %)",
                    e.controller,
                    e.machine,
                    d.misses - e.machine,
                    d.loop_own_percent(e)
                )?;
                if e.unknown > 0 {
                    write!(
                        f,
                        " ({} the records cannot tell, counted as the loop's)",
                        e.unknown
                    )?;
                }
                writeln!(
                    f,
                    "\n    by the loop's own clocks (a diagnostic): {} in periods the controller was \
                     off its CPU near the deadline or slept through it",
                    peer.stalls
                )?;
            }
        }
        writeln!(
            f,
            "  controller: {} cycles, {} rejected inputs, {} out-of-sequence states, {} failed steps",
            c.cycles,
            c.rejected_inputs,
            c.out_of_sequence_states,
            c.failed_steps
        )?;
        writeln!(f, "  latency (us)")?;
        for summary in [
            Some(&p.round_trip),
            p.tick_jitter.as_ref(),
            p.tick_wake_up.as_ref(),
            Some(&c.compute),
            Some(&c.wake_up),
        ]
        .into_iter()
        .flatten()
        {
            writeln!(f, "    {summary}")?;
        }
        writeln!(f, "  plant {}", p.waiting)?;
        writeln!(f, "  controller {}", c.waiting)?;
        writeln!(f, "  plant: {}", p.waiting.throttling)?;
        if c.waiting.throttling != p.waiting.throttling {
            writeln!(f, "  controller: {}", c.waiting.throttling)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transport_flags_name_one_transport_or_say_what_is_wrong() {
        use TransportKind::{Iceoryx2, Zenoh};
        let dir = || Some(PathBuf::from("certs"));
        assert_eq!(
            LaunchTransport::from_flags(Iceoryx2, None, false),
            Ok(LaunchTransport::Iceoryx2)
        );
        for (tls_dir, insecure) in [(dir(), false), (None, true), (dir(), true)] {
            assert_eq!(
                LaunchTransport::from_flags(Iceoryx2, tls_dir, insecure),
                Err(TransportFlagError::NotZenoh)
            );
        }
        if !ZENOH_BUILT {
            assert_eq!(
                LaunchTransport::from_flags(Zenoh, None, true),
                Err(TransportFlagError::NotBuilt)
            );
            return;
        }
        assert_eq!(
            LaunchTransport::from_flags(Zenoh, dir(), false),
            Ok(LaunchTransport::Zenoh { tls_dir: dir() })
        );
        assert_eq!(
            LaunchTransport::from_flags(Zenoh, None, true),
            Ok(LaunchTransport::Zenoh { tls_dir: None })
        );
        assert_eq!(
            LaunchTransport::from_flags(Zenoh, None, false),
            Err(TransportFlagError::NoTlsChoice)
        );
        assert_eq!(
            LaunchTransport::from_flags(Zenoh, dir(), true),
            Err(TransportFlagError::TlsAndInsecure)
        );
    }
}
