//! `ctc monitor`: a read-only view of a running loop. The state (what the
//! plant's mirror samples said, the recent sigma history) and the pictures
//! of it (`render` for ratatui, `text_line` for a pipe, `list_table` for
//! `--list`) are plain code; `run_tui` and `run_text` are the thin shells
//! around the terminal and the clock.

use std::collections::VecDeque;
use std::io;
use std::time::{Duration, Instant};

use ctc_shared::monitor::{LoopInfo, MonitorLink, MonitorSample};
use ctc_shared::sample::CommandStatus;
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Row, Table};
use ratatui::Frame;

/// Plant time the sigma chart shows (s).
pub const HISTORY_S: f64 = 10.0;
/// Redraws per second of the terminal UI.
pub const REFRESH_HZ: f64 = 5.0;
/// Wall time without a mirror sample after which the monitor says so and
/// asks whether the plant's process is still alive (the plant sends 20 a
/// second of plant time; lockstep runs faster than that).
pub const SILENT_AFTER_S: f64 = 1.0;

/// What the monitor knows about its loop.
#[derive(Clone, Debug)]
pub struct View {
    pub info: LoopInfo,
    /// The newest mirror sample.
    pub latest: Option<MonitorSample>,
    /// (t, sigma) over the last `HISTORY_S` of plant time, oldest first.
    pub history: VecDeque<(f64, f64)>,
    /// Mirror samples received.
    pub received: u64,
    /// The loop has ended without (or before) a final sample: the plant's
    /// publisher left the monitor service, or its process is gone.
    pub plant_gone: bool,
    /// Wall time since the newest sample arrived (or since the monitor
    /// attached, before the first), in seconds.
    pub silent_s: f64,
}

impl View {
    pub fn new(info: LoopInfo) -> Self {
        View {
            info,
            latest: None,
            history: VecDeque::new(),
            received: 0,
            plant_gone: false,
            silent_s: 0.0,
        }
    }

    /// Takes the samples that arrived, oldest first. A sample older than
    /// the newest seen starts the history again (a new run under the same
    /// loop name).
    pub fn update(&mut self, samples: &[MonitorSample]) {
        for s in samples {
            if self.latest.is_some_and(|l| s.seq < l.seq) {
                self.history.clear();
            }
            self.received += 1;
            self.latest = Some(*s);
            if s.sigma.is_finite() {
                self.history.push_back((s.t, s.sigma));
            }
            while self
                .history
                .front()
                .is_some_and(|(t, _)| *t < s.t - HISTORY_S)
            {
                self.history.pop_front();
            }
        }
    }

    /// The loop has ended (the plant said so, or it left, or it died).
    pub fn finished(&self) -> bool {
        self.plant_gone || self.latest.is_some_and(|s| s.letter().is_some())
    }

    fn headline(&self) -> String {
        let i = &self.info;
        let or = |v: &str| if v.is_empty() { "?" } else { v }.to_string();
        format!(
            "loop `{}`: scenario {}, {}, {} {} ({}), h = {} s, horizon {} s",
            i.loop_name,
            or(i.get("scenario")),
            or(i.get("mode")),
            or(i.get("model")),
            or(i.get("coordinates")),
            or(i.get("sizes")),
            or(i.get("h")),
            or(i.get("horizon")),
        )
    }

    pub fn status(&self) -> String {
        let silent = self.silent_s > SILENT_AFTER_S;
        match (self.latest, self.plant_gone) {
            (Some(s), _) if s.letter().is_some() => format!(
                "the loop has ended: letter {}",
                s.letter().map(String::from).unwrap_or_default()
            ),
            (Some(s), true) => format!(
                "the loop has ended: the plant left without a letter; the values are its last \
                 sample, t = {:.3} s",
                s.t
            ),
            (None, true) => "the loop has ended before its first sample".into(),
            (None, false) if silent => format!(
                "waiting for the plant's first sample ({:.1} s)",
                self.silent_s
            ),
            (None, false) => "waiting for the plant's first sample".into(),
            (Some(s), false) if silent => format!(
                "running? no sample for {:.1} s (the values are from t = {:.3} s)",
                self.silent_s, s.t
            ),
            (Some(s), false) if s.in_outage == 1 => "running; CONTROLLER OUTAGE".into(),
            (Some(_), false) => "running".into(),
        }
    }
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

fn vector(values: &[f64]) -> String {
    let parts: Vec<String> = values.iter().map(|v| format!("{v:+.4e}")).collect();
    format!("[{}]", parts.join(", "))
}

fn command_status(code: u32) -> &'static str {
    CommandStatus::from_code(code).map_or("unknown", CommandStatus::key)
}

fn percent(part: u64, whole: u64) -> f64 {
    if whole == 0 {
        0.0
    } else {
        100.0 * part as f64 / whole as f64
    }
}

/// The terminal UI of `view` in `frame` (pure: no I/O).
pub fn render(frame: &mut Frame, view: &View) {
    let [head, values, latency, deadlines, chart, foot] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(6),
        Constraint::Length(5),
        Constraint::Length(4),
        Constraint::Min(6),
        Constraint::Length(1),
    ])
    .areas(frame.area());
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let status = if view.finished() || view.silent_s > SILENT_AFTER_S {
        Span::styled(view.status(), bold.fg(Color::Yellow))
    } else {
        Span::raw(view.status())
    };
    frame.render_widget(
        Paragraph::new(vec![
            Line::from(Span::styled(view.headline(), bold)),
            Line::from(status),
        ])
        .block(Block::bordered().title(" ctc monitor ")),
        head,
    );
    let Some(s) = view.latest else {
        frame.render_widget(
            Paragraph::new("no sample yet").block(Block::bordered()),
            values,
        );
        frame.render_widget(Line::from("q quits"), foot);
        return;
    };
    let n = (s.n as usize).min(s.q.len());
    let l = (s.l as usize).min(s.u.len());
    frame.render_widget(
        Paragraph::new(vec![
            Line::from(format!(
                "t = {:.3} s   period {} of {}   ({} samples received)",
                s.t, s.seq, s.total_steps, view.received
            )),
            Line::from(vec![
                Span::raw("sigma = "),
                Span::styled(format!("{:+.6e}", s.sigma), bold),
            ]),
            Line::from(format!(
                "u = {}   command {}   controller compute {} us",
                vector(&s.u[..l]),
                command_status(s.command_status),
                us(s.compute_ns)
            )),
            Line::from(format!("q = {}", vector(&s.q[..n]))),
        ])
        .block(Block::bordered().title(if view.finished() {
            " last values (the loop has ended) "
        } else {
            " values "
        })),
        values,
    );
    let row = |name: &str, p: &[u64; 6], count: u64| {
        let mut cells = vec![name.to_string()];
        cells.extend(p.iter().map(|v| us(*v)));
        cells.push(count.to_string());
        Row::new(cells)
    };
    let mut rows = vec![row("round trip", &s.round_trip_ns, s.round_trip_count)];
    if s.realtime == 1 {
        rows.push(row(
            "tick lateness",
            &s.tick_lateness_ns,
            s.tick_lateness_count,
        ));
    }
    let widths = [Constraint::Length(14)]
        .into_iter()
        .chain([Constraint::Length(9); 7]);
    frame.render_widget(
        Table::new(rows, widths)
            .header(
                Row::new(["us", "p50", "p90", "p99", "p99.9", "p99.99", "max", "count"])
                    .style(bold),
            )
            .block(Block::bordered().title(" latency (us) ")),
        latency,
    );
    let deadline_lines = if s.realtime == 1 {
        vec![
            Line::from(format!(
                "deadline misses {} ({:.2} % of {} periods), machine stalls {}, longest run {}, outages {}",
                s.deadline_misses,
                percent(s.deadline_misses, s.steps),
                s.steps,
                s.machine_stalls,
                s.longest_miss_run,
                s.outages
            )),
            Line::from(format!(
                "safe command applied {}, rejected {}, failed {}",
                s.safe_applied, s.rejected_commands, s.failed_commands
            )),
        ]
    } else {
        vec![Line::from(format!(
            "lockstep: no deadlines; safe command applied {}, rejected {}, failed {}",
            s.safe_applied, s.rejected_commands, s.failed_commands
        ))]
    };
    frame.render_widget(
        Paragraph::new(deadline_lines).block(Block::bordered().title(" deadlines ")),
        deadlines,
    );
    let points: Vec<(f64, f64)> = view.history.iter().copied().collect();
    let t1 = s.t.max(HISTORY_S);
    let t0 = t1 - HISTORY_S;
    let peak = points
        .iter()
        .map(|(_, v)| v.abs())
        .fold(0.0_f64, f64::max)
        .max(1e-12);
    let chart_widget = Chart::new(vec![Dataset::default()
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::default().fg(Color::Cyan))
        .data(&points)])
    .block(Block::bordered().title(format!(" sigma, last {HISTORY_S} s ")))
    .x_axis(
        Axis::default()
            .bounds([t0, t1])
            .labels([format!("{t0:.1}"), format!("{t1:.1} s")]),
    )
    .y_axis(
        Axis::default()
            .bounds([-peak, peak])
            .labels([format!("{:+.1e}", -peak), format!("{peak:+.1e}")]),
    );
    frame.render_widget(chart_widget, chart);
    frame.render_widget(Line::from("q quits"), foot);
}

/// One line for `--text`: the newest values.
pub fn text_line(view: &View) -> String {
    match view.latest {
        None => format!("loop `{}`: {}", view.info.loop_name, view.status()),
        Some(s) => {
            let l = (s.l as usize).min(s.u.len());
            format!(
                "t={:.3} seq={} sigma={:+.6e} u={} round_trip_us p50={} p99={} max={} misses={} stalls={} status={}",
                s.t,
                s.seq,
                s.sigma,
                vector(&s.u[..l]),
                us(s.round_trip_ns[0]),
                us(s.round_trip_ns[2]),
                us(s.round_trip_ns[5]),
                s.deadline_misses,
                s.machine_stalls,
                view.status()
            )
        }
    }
}

/// `ctc monitor --list`: one line per running loop.
pub fn list_table(loops: &[LoopInfo]) -> String {
    if loops.is_empty() {
        return "no loop is running on this machine\n".into();
    }
    let or = |v: &str| if v.is_empty() { "?" } else { v }.to_string();
    let w = loops
        .iter()
        .map(|i| i.loop_name.len())
        .max()
        .unwrap_or(0)
        .max(4);
    let mut out = format!(
        "{:<w$} {:<14} {:<9} {:<8} {:<11} {:<14} {:<8}\n",
        "LOOP", "SCENARIO", "MODE", "MODEL", "COORDINATES", "SIZES", "H"
    );
    for i in loops {
        out.push_str(&format!(
            "{:<w$} {:<14} {:<9} {:<8} {:<11} {:<14} {:<8}{}\n",
            i.loop_name,
            or(i.get("scenario")),
            or(i.get("mode")),
            or(i.get("model")),
            or(i.get("coordinates")),
            or(i.get("sizes")),
            or(i.get("h")),
            if i.mirrored {
                ""
            } else {
                "  (its plant has no monitor service: scenario and mode unknown)"
            }
        ));
    }
    out
}

/// Drains the link into the view; `last` is when the newest sample
/// arrived (or the monitor attached). The loop has ended when the plant's
/// publisher left, or when the samples stopped and its process is gone (a
/// killed plant stays registered); a sample after that is a new run under
/// the same name.
fn poll(
    link: &MonitorLink,
    view: &mut View,
    buffer: &mut Vec<MonitorSample>,
    last: &mut Instant,
) -> io::Result<()> {
    buffer.clear();
    link.receive_all(buffer).map_err(io::Error::other)?;
    view.update(buffer);
    if !buffer.is_empty() {
        *last = Instant::now();
        view.plant_gone = false;
    }
    view.silent_s = last.elapsed().as_secs_f64();
    if !link.plant_attached() || (view.silent_s > SILENT_AFTER_S && !link.plant_alive()) {
        view.plant_gone = true;
    }
    Ok(())
}

/// The terminal UI until `q`, Esc or Ctrl-C (or `seconds`).
pub fn run_tui(link: &MonitorLink, seconds: Option<f64>) -> io::Result<View> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let mut terminal = ratatui::try_init()?;
    let mut view = View::new(link.info().clone());
    let mut buffer = Vec::with_capacity(64);
    let started = Instant::now();
    let mut last = started;
    let frame_time = Duration::from_secs_f64(1.0 / REFRESH_HZ);
    let result = (|| -> io::Result<()> {
        loop {
            poll(link, &mut view, &mut buffer, &mut last)?;
            terminal.draw(|f| render(f, &view))?;
            if seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
                return Ok(());
            }
            if event::poll(frame_time)? {
                if let Event::Key(key) = event::read()? {
                    let ctrl_c = key.code == KeyCode::Char('c')
                        && key.modifiers.contains(KeyModifiers::CONTROL);
                    if key.kind == KeyEventKind::Press
                        && (matches!(key.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c)
                    {
                        return Ok(());
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result.map(|()| view)
}

/// `--text`: one line per refresh on stdout, until the loop has ended (the
/// last line says how) or `seconds` have passed.
pub fn run_text(
    link: &MonitorLink,
    seconds: Option<f64>,
    out: &mut impl io::Write,
) -> io::Result<View> {
    let mut view = View::new(link.info().clone());
    let mut buffer = Vec::with_capacity(64);
    let started = Instant::now();
    let mut last = started;
    let frame_time = Duration::from_secs_f64(1.0 / REFRESH_HZ);
    writeln!(out, "{}", view.headline())?;
    loop {
        poll(link, &mut view, &mut buffer, &mut last)?;
        writeln!(out, "{}", text_line(&view))?;
        out.flush()?;
        if view.finished() || seconds.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
            return Ok(view);
        }
        std::thread::sleep(frame_time);
    }
}
