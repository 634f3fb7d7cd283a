//! `ctc replay`: the recorded states fed to a fresh controller offline (the
//! controller library's step, as the controller process takes it, no
//! processes), its answers compared with the recorded ones bit for bit; or,
//! with other settings, how they would have answered the same states.
//!
//! The controllers are deterministic functions of the states they are given
//! in order: the MLM methods of each state alone, backward Euler also of its
//! warm start (u and lambda of its last successful step). The replay steps
//! on the states the recording holds an answer to. Where it holds none (in
//! realtime, a state the controller skipped because the next one had
//! overwritten it in its buffer of one, or whose answer the plant never
//! read), it cannot know whether the controller stepped on it, and backward
//! Euler's next answers depend on that in their last bits. So before the
//! next answered state it tries which of the unanswered states the
//! controller stepped on (none, all, then every subset of up to four) and
//! keeps the one that reproduces the recorded answer to the bit; a run no
//! hypothesis reproduces is counted apart (`gaps_unresolved`), with the
//! differences after it until the answers agree again.
//!
//! Not compared: the step time (`compute_ns`), and NaN payloads (the
//! recording writes NaN as JSON null).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use ctc_controller::serve::{reply, step_on};
use ctc_controller::AnyController;
use ctc_record::{Recording, StateMessage};
use ctc_shared::periods::Arrival;
use ctc_shared::sample::{CommandSample, CommandStatus, StateSample};
use ctc_shared::scenario::{Method, Scenario};
use ctc_shared::trace::{Row, Trace};
use ctc_shared::{Inputs, Sizes};

use crate::document::{DocumentError, ScenarioDocument};
use crate::plot::RunColumn;

/// Mismatches itemised in the report.
const ITEMISED: usize = 20;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Record(#[from] ctc_record::RecordError),
    #[error("{}: the recorded scenario: {source}", file.display())]
    Scenario {
        file: PathBuf,
        source: DocumentError,
    },
    #[error(
        "{}: the recording has n = {rec_n}, l = {rec_l}; the scenario with the settings gives \
         n = {n}, l = {l}: replay answers the recorded states, so the model's size cannot change",
        file.display()
    )]
    Sizes {
        file: PathBuf,
        rec_n: usize,
        rec_l: usize,
        n: usize,
        l: usize,
    },
    #[error("{}: {source}", file.display())]
    Write {
        file: PathBuf,
        source: std::io::Error,
    },
}

/// One recorded answer and the replay's answer to the same state.
#[derive(Clone, Copy, Debug)]
pub struct Compared {
    pub seq: u64,
    pub t: f64,
    pub arrival: Arrival,
    pub recorded: CommandSample,
    pub replayed: CommandSample,
    /// The state before it had no recorded answer (backward Euler's warm start is unknown).
    pub after_gap: bool,
}

impl Compared {
    /// Status, l, u, iterations, rank, residual and condition equal to the
    /// bit (NaN equals NaN: the recording keeps no NaN payloads); the step
    /// time is not compared.
    pub fn identical(&self) -> bool {
        identical(&self.recorded, &self.replayed)
    }
}

fn identical(a: &CommandSample, b: &CommandSample) -> bool {
    let same = |x: f64, y: f64| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
    a.seq == b.seq
        && a.status == b.status
        && a.l == b.l
        && a.iterations == b.iterations
        && a.rank == b.rank
        && same(a.residual, b.residual)
        && same(a.condition, b.condition)
        && a.u.iter().zip(&b.u).all(|(x, y)| same(*x, *y))
}

/// The controller process's answer to a recorded state.
fn answer(controller: &mut AnyController, sizes: Sizes, s: &StateMessage) -> CommandSample {
    let mut state = StateSample::EMPTY;
    state.seq = s.seq;
    state.t = s.t;
    state.n = s.q.len() as u32;
    state.m = sizes.m as u32;
    state.l = sizes.l as u32;
    state.q[..s.q.len()].copy_from_slice(&s.q);
    state.qd[..s.qd.len()].copy_from_slice(&s.qd);
    reply(s.seq, 0, &step_on(controller, sizes, &state))
}

/// Which of `k` unanswered states a controller may have stepped on, most
/// likely first: none (it skipped them), all, then the rest (up to 4 states).
fn hypotheses(k: usize) -> Vec<Vec<bool>> {
    let mut list = vec![vec![false; k], vec![true; k]];
    if (1..=4).contains(&k) {
        for mask in 1..(1u32 << k) - 1 {
            list.push((0..k).map(|i| mask & (1 << i) != 0).collect());
        }
    }
    list.dedup();
    list
}

/// What the replay found.
#[derive(Clone, Debug)]
pub struct Replay {
    pub file: PathBuf,
    /// The scenario the replay ran (the recorded one with `--set` applied).
    pub scenario: Scenario,
    pub settings: Vec<String>,
    pub states: usize,
    /// States stepped on, and states the recording holds no answer to.
    pub stepped: usize,
    pub unanswered: usize,
    /// Runs of unanswered states before an answered one (backward Euler):
    /// resolved when one hypothesis of which of them the controller stepped
    /// on reproduces the next answer; and how many it had stepped on.
    pub gaps_resolved: usize,
    pub gaps_unresolved: usize,
    pub gap_states_stepped: usize,
    pub compared: Vec<Compared>,
    /// With `--set`: every published state's replayed answer (seq order).
    pub answers: Vec<(u64, CommandSample)>,
    recording: Recording,
}

impl Replay {
    pub fn identical(&self) -> usize {
        self.compared.iter().filter(|c| c.identical()).count()
    }

    /// Differences that nothing explains.
    pub fn mismatches(&self) -> impl Iterator<Item = &Compared> {
        self.compared
            .iter()
            .filter(|c| !c.identical() && !c.after_gap)
    }

    /// Differences right after an unanswered state (backward Euler only).
    pub fn after_gap(&self) -> usize {
        self.compared
            .iter()
            .filter(|c| !c.identical() && c.after_gap)
            .count()
    }

    /// Where the recording was cut short, when it was (`replay_intact`).
    pub fn truncated(&self) -> Option<&ctc_record::Truncation> {
        self.recording.truncated.as_ref()
    }

    /// Every recorded answer is reproduced, bit for bit.
    pub fn reproduces(&self) -> bool {
        !self.compared.is_empty() && self.mismatches().next().is_none()
    }

    /// The recorded answer to each state (the first one received).
    fn recorded_answers(&self) -> BTreeMap<u64, CommandSample> {
        let mut map = BTreeMap::new();
        for r in &self.recording.commands {
            map.entry(r.command.seq).or_insert(r.command);
        }
        map
    }

    /// CSV: per published state, the recorded and the replayed answer.
    pub fn write_csv(&self, path: &Path) -> Result<(), ReplayError> {
        let error = |source| ReplayError::Write {
            file: path.to_path_buf(),
            source,
        };
        let l = self.recording.l;
        let recorded = self.recorded_answers();
        let mut w = std::io::BufWriter::new(std::fs::File::create(path).map_err(error)?);
        let mut header = String::from("seq,t,sigma,recorded_status");
        for i in 0..l {
            let _ = write!(header, ",recorded_u{i}");
        }
        header.push_str(",replayed_status");
        for i in 0..l {
            let _ = write!(header, ",replayed_u{i}");
        }
        header.push_str(",replayed_iterations,replayed_condition");
        writeln!(w, "{header}").map_err(error)?;
        let states: BTreeMap<u64, (f64, f64)> = self
            .recording
            .states
            .iter()
            .map(|s| (s.seq, (s.t, s.sigma)))
            .collect();
        for (seq, answer) in self.answers() {
            let (t, sigma) = states.get(&seq).copied().unwrap_or((f64::NAN, f64::NAN));
            let mut line = format!("{seq},{t},{sigma:e}");
            let mut put = |c: Option<&CommandSample>| {
                let status = c.map_or("none".to_string(), |c| status_key(c.status));
                let _ = write!(line, ",{status}");
                for i in 0..l {
                    match c.filter(|c| (c.l as usize) > i) {
                        Some(c) => {
                            let _ = write!(line, ",{:e}", c.u[i]);
                        }
                        None => line.push(','),
                    }
                }
            };
            put(recorded.get(&seq));
            put(Some(&answer));
            let _ = write!(line, ",{},{:e}", answer.iterations, answer.condition);
            writeln!(w, "{line}").map_err(error)?;
        }
        w.flush().map_err(error)
    }

    /// The replayed answers: with `--set` every published state's, else the compared ones.
    fn answers(&self) -> Vec<(u64, CommandSample)> {
        if !self.answers.is_empty() {
            return self.answers.clone();
        }
        let mut map = BTreeMap::new();
        for c in &self.compared {
            map.entry(c.seq).or_insert(c.replayed);
        }
        map.into_iter().collect()
    }

    /// Two columns in the Fig. 2 layout: the recorded states with the
    /// recorded answers, and the same states with the replay's answers.
    pub fn columns(&self) -> Vec<RunColumn> {
        let recorded = self.recorded_answers();
        let replayed: BTreeMap<u64, CommandSample> = self.answers().into_iter().collect();
        let coordinates: Vec<String> = (0..self.recording.n).map(|i| format!("q{i}")).collect();
        let recorded_title = format!(
            "recorded: {} (kp {}, kd {})",
            self.recording.meta("method").unwrap_or("?"),
            self.recording.meta("kp").unwrap_or("?"),
            self.recording.meta("kd").unwrap_or("?")
        );
        let replayed_title = if self.settings.is_empty() {
            "replayed".to_string()
        } else {
            format!("replayed with {}", self.settings.join(", "))
        };
        [(recorded_title, &recorded), (replayed_title, &replayed)]
            .into_iter()
            .map(|(title, answers)| RunColumn {
                title,
                coordinates: coordinates.clone(),
                trace: self.trace_with(answers),
            })
            .collect()
    }

    fn trace_with(&self, answers: &BTreeMap<u64, CommandSample>) -> Trace {
        let (n, l) = (self.recording.n, self.recording.l);
        let mut trace = Trace::with_capacity(self.recording.states.len(), n, l);
        for s in &self.recording.states {
            let u = answers
                .get(&s.seq)
                .filter(|c| c.l as usize == l)
                .and_then(|c| Inputs::from_slice(&c.u[..l]))
                .unwrap_or(Inputs::repeat(l, f64::NAN));
            trace.push(&Row {
                t: s.t,
                q: s.q,
                qd: s.qd,
                sigma: s.sigma,
                u,
                iterations: 0,
                residual: f64::NAN,
                condition: f64::NAN,
            });
        }
        trace
    }
}

fn status_key(code: u32) -> String {
    CommandStatus::from_code(code).map_or_else(|| format!("unknown-{code}"), |s| s.key().into())
}

/// Replays `file`; `settings` are `--set` assignments (empty: the check).
/// A file cut short is refused (`replay_intact` replays what is before the cut).
pub fn replay(file: &Path, settings: &[String]) -> Result<Replay, ReplayError> {
    replay_recording(ctc_record::read(file)?, file, settings)
}

/// `replay`, but a file cut short is replayed up to the cut; the replay
/// says so (`truncated`, and the first lines of its report).
pub fn replay_intact(file: &Path, settings: &[String]) -> Result<Replay, ReplayError> {
    replay_recording(ctc_record::read_intact(file)?, file, settings)
}

fn replay_recording(
    recording: Recording,
    file: &Path,
    settings: &[String],
) -> Result<Replay, ReplayError> {
    let scenario_error = |source| ReplayError::Scenario {
        file: file.to_path_buf(),
        source,
    };
    let label = PathBuf::from(format!(
        "{}:{}",
        file.display(),
        ctc_record::SCENARIO_ATTACHMENT
    ));
    let mut document =
        ScenarioDocument::from_text(&recording.scenario_text, label).map_err(scenario_error)?;
    for s in settings {
        document.assign(s).map_err(scenario_error)?;
    }
    let scenario = document.scenario().clone();
    let sizes = scenario.sizes();
    if (sizes.n, sizes.l) != (recording.n, recording.l) {
        return Err(ReplayError::Sizes {
            file: file.to_path_buf(),
            rec_n: recording.n,
            rec_l: recording.l,
            n: sizes.n,
            l: sizes.l,
        });
    }
    let mut controller = AnyController::new(&scenario);
    let warm_start = scenario.controller.method == Method::BackwardEuler;

    let mut answered: BTreeMap<u64, Vec<(Arrival, CommandSample)>> = BTreeMap::new();
    for r in &recording.commands {
        answered
            .entry(r.command.seq)
            .or_default()
            .push((r.arrival, r.command));
    }
    // The states the plant published (each has an applied record).
    let published: std::collections::BTreeSet<u64> =
        recording.applied.iter().map(|a| a.seq).collect();

    let mut replay = Replay {
        file: file.to_path_buf(),
        scenario,
        settings: settings.to_vec(),
        states: recording.states.len(),
        stepped: 0,
        unanswered: 0,
        gaps_resolved: 0,
        gaps_unresolved: 0,
        gap_states_stepped: 0,
        compared: Vec::new(),
        answers: Vec::new(),
        recording: recording.clone(),
    };
    let mut pending: Vec<&StateMessage> = Vec::new();
    let mut unresolved = false;
    for s in &recording.states {
        let recorded = answered.get(&s.seq);
        if !settings.is_empty() {
            // Another setting: every published state, as the plant sent them.
            if published.contains(&s.seq) {
                let replayed = answer(&mut controller, sizes, s);
                replay.stepped += 1;
                replay.answers.push((s.seq, replayed));
                for (arrival, command) in recorded.into_iter().flatten() {
                    replay.compared.push(Compared {
                        seq: s.seq,
                        t: s.t,
                        arrival: *arrival,
                        recorded: *command,
                        replayed,
                        after_gap: false,
                    });
                }
            }
            continue;
        }
        let Some(recorded) = recorded.filter(|r| !r.is_empty()) else {
            if published.contains(&s.seq) {
                replay.unanswered += 1;
                if warm_start {
                    pending.push(s);
                }
            }
            continue;
        };
        let first = recorded[0].1;
        let replayed = match controller.carried().filter(|_| !pending.is_empty()) {
            None => {
                replay.stepped += 1;
                answer(&mut controller, sizes, s)
            }
            Some(before) => {
                let mut found = None;
                for hypothesis in hypotheses(pending.len()) {
                    controller.restore(&before);
                    for (g, _) in pending.iter().zip(&hypothesis).filter(|(_, h)| **h) {
                        answer(&mut controller, sizes, g);
                    }
                    let a = answer(&mut controller, sizes, s);
                    if identical(&first, &a) {
                        found = Some((hypothesis.iter().filter(|h| **h).count(), a));
                        break;
                    }
                }
                let replayed = match found {
                    Some((stepped, a)) => {
                        replay.gaps_resolved += 1;
                        replay.gap_states_stepped += stepped;
                        replay.stepped += stepped;
                        unresolved = false;
                        a
                    }
                    None => {
                        // No hypothesis reproduces it: take "skipped" and say so.
                        controller.restore(&before);
                        replay.gaps_unresolved += 1;
                        unresolved = true;
                        answer(&mut controller, sizes, s)
                    }
                };
                replay.stepped += 1;
                pending.clear();
                replayed
            }
        };
        for (arrival, command) in recorded {
            replay.compared.push(Compared {
                seq: s.seq,
                t: s.t,
                arrival: *arrival,
                recorded: *command,
                replayed,
                after_gap: unresolved,
            });
        }
        if identical(&first, &replayed) {
            unresolved = false;
        }
    }
    Ok(replay)
}

impl std::fmt::Display for Replay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let r = &self.recording;
        writeln!(
            f,
            "{}: {} recorded by {} ({}), {} states, {} recorded answers",
            self.file.display(),
            r.meta("scenario").unwrap_or("?"),
            r.meta("recorder").unwrap_or("?"),
            r.meta("mode").unwrap_or("?"),
            self.states,
            r.commands.len()
        )?;
        if let Some(cut) = &r.truncated {
            writeln!(
                f,
                "  WARNING: the file is cut short; only what is before the cut was replayed: {cut}"
            )?;
        }
        if self.settings.is_empty() {
            writeln!(
                f,
                "  replayed {} states offline ({}); {} states have no recorded answer",
                self.stepped,
                self.scenario.controller.method.key(),
                self.unanswered
            )?;
            if self.gaps_resolved + self.gaps_unresolved > 0 {
                writeln!(
                    f,
                    "  {} runs of them before an answer: {} resolved (the controller had stepped \
                     on {} of their states), {} not",
                    self.gaps_resolved + self.gaps_unresolved,
                    self.gaps_resolved,
                    self.gap_states_stepped,
                    self.gaps_unresolved
                )?;
            }
            let mismatches: Vec<&Compared> = self.mismatches().collect();
            writeln!(
                f,
                "  {} of {} recorded answers identical bit for bit, {} differ{}",
                self.identical(),
                self.compared.len(),
                mismatches.len(),
                if self.after_gap() > 0 {
                    format!(
                        " (and {} after states without a recorded answer that no \
                         hypothesis of backward Euler's warm start reproduces)",
                        self.after_gap()
                    )
                } else {
                    String::new()
                }
            )?;
            for c in mismatches.iter().take(ITEMISED) {
                writeln!(
                    f,
                    "    seq {} t = {:.4} s ({}): recorded {} u {:?}, replayed {} u {:?}",
                    c.seq,
                    c.t,
                    c.arrival.key(),
                    status_key(c.recorded.status),
                    &c.recorded.u[..c.recorded.l as usize],
                    status_key(c.replayed.status),
                    &c.replayed.u[..c.replayed.l as usize]
                )?;
            }
        } else {
            let l = self.recording.l;
            let differ = self.compared.iter().filter(|c| !c.identical()).count();
            let largest = self
                .compared
                .iter()
                .filter(|c| c.recorded.l as usize == l && c.replayed.l as usize == l)
                .flat_map(|c| (0..l).map(move |i| (c.recorded.u[i] - c.replayed.u[i]).abs()))
                .fold(0.0_f64, f64::max);
            let failed = self
                .answers
                .iter()
                .filter(|(_, a)| a.status != CommandStatus::Ok as u32)
                .count();
            writeln!(
                f,
                "  replayed {} states with {}: {} of {} recorded answers differ, largest |du| {:.3e}; \
                 {} replayed steps failed",
                self.stepped,
                self.settings.join(", "),
                differ,
                self.compared.len(),
                largest,
                failed
            )?;
        }
        Ok(())
    }
}
