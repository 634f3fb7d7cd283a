//! Issue 5 item 9, hostile files: thousands of generated and mutated TOML
//! documents, derived from the shipped scenarios, go through the scenario
//! loader. It never panics; every rejection names the file and where (the
//! field, or for a TOML / schema error toml's line and column); and whatever
//! it accepts is a scenario that makes sense (positive periods and masses,
//! finite gains, a finite initial state, ...).
//!
//! Reproducible without dependencies: a hand-written splitmix64 generator
//! with a fixed seed. `HOSTILE_SEED=<u64>` and `HOSTILE_CASES=<n>` run
//! another sample; a failure prints the seed, the case and the document.

use std::cell::{Cell, RefCell};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::Once;

use ctc_plant::Simulator;
use ctc_shared::capacity::MAX_N;
use ctc_shared::scenario::{CoordinateSet, ModelSpec, SafeCommand, Scenario, ScenarioError, Task};
use ctc_shared::trajectory::{Trajectory, MAX_SMOOTH_ORDER};
use ctc_shared::{Equations, ModelData};
use ctc_tests::scenario;

const DEFAULT_SEED: u64 = 0x5eed_0000_0009_f11e;
const DEFAULT_CASES: usize = 6000;

/// splitmix64 (Steele, Lea, Flood 2014): tiny, full period, good enough to
/// pick mutations.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// True with probability `p`.
    fn chance(&mut self, p: f64) -> bool {
        ((self.next() >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

/// The keys of a model table: `[model]` and its `[plant.model]` overrides.
const MODEL_KEYS: &[&str] = &[
    "kind",
    "coordinates",
    "m1",
    "m2",
    "m3",
    "k",
    "d",
    "l23",
    "masses",
    "mass",
    "rod",
    "mc",
    "mp",
    "length",
    "g",
];

const ROBOT_KEYS: &[&str] = &[
    "locked",
    "actuated",
    "reference",
    "springs",
    "closures",
    "outputs",
];
const CLOSURE_KEYS: &[&str] = &["frames", "along", "distance"];
const SPRING_KEYS: &[&str] = &["joint", "stiffness", "rest", "damping"];
const OUTPUT_KEYS: &[&str] = &["name", "joint", "frame", "coordinate", "weight", "hold"];

/// Every table and key the loader knows (raw.rs); "" is the top level.
const SCHEMA: &[(&str, &[&str])] = &[
    ("", &["name"]),
    ("model", MODEL_KEYS),
    ("task", &["kind"]),
    (
        "trajectory",
        &[
            "kind",
            "from",
            "to",
            "start",
            "duration",
            "offset",
            "amplitude",
            "frequency",
            "value",
            "order",
        ],
    ),
    (
        "controller",
        &[
            "method",
            "kp",
            "kd",
            "newton_tolerance",
            "newton_max_iterations",
            "svd_fallback_condition",
            "rank_tolerance",
            "singular_condition",
        ],
    ),
    ("timing", &["h", "horizon"]),
    ("initial", &["sigma", "q", "qd"]),
    ("plant", &["substeps"]),
    ("plant.model", MODEL_KEYS),
    (
        "loop",
        &["mode", "late_command", "safe_command", "actuator_limit"],
    ),
];

/// The tables and keys of a URDF robot's [model] (known, not fuzzed: the
/// fuzzed documents are the shipped scenarios of the built-in kinds).
const ROBOT_SCHEMA: &[(&str, &[&str])] = &[
    ("model", &["urdf", "robot"]),
    ("plant.model", &["urdf", "robot"]),
    ("model.robot", ROBOT_KEYS),
    ("model.robot.springs", SPRING_KEYS),
    ("model.robot.outputs", OUTPUT_KEYS),
    ("model.robot.closures", CLOSURE_KEYS),
    ("plant.model.robot", ROBOT_KEYS),
    ("plant.model.robot.closures", CLOSURE_KEYS),
    ("plant.model.robot.springs", SPRING_KEYS),
    ("plant.model.robot.outputs", OUTPUT_KEYS),
];

/// Whether `field` (as `ScenarioError::field` gives it) is a table or a
/// `table.key` of the schema.
fn known_field(field: &str) -> bool {
    // An entry of an array of tables, `springs[0].joint`, is its table's key.
    let mut plain = String::with_capacity(field.len());
    let mut in_index = false;
    for c in field.chars() {
        match c {
            '[' => in_index = true,
            ']' => in_index = false,
            _ if !in_index => plain.push(c),
            _ => {}
        }
    }
    let field = plain.as_str();
    SCHEMA.iter().chain(ROBOT_SCHEMA).any(|(table, keys)| {
        (!table.is_empty() && field == *table)
            || keys.iter().any(|key| {
                if table.is_empty() {
                    field == *key
                } else {
                    field.strip_prefix(table).and_then(|r| r.strip_prefix('.')) == Some(key)
                }
            })
    })
}

/// Values no field should accept, or only some fields: the brief's list and
/// a few more edge cases of TOML and of f64.
const HOSTILE: &[&str] = &[
    "-1",
    "0",
    "-0.0",
    "0.0",
    "+0.0",
    "1e309",
    "-1e309",
    "nan",
    "+nan",
    "-nan",
    "inf",
    "+inf",
    "-inf",
    "1e-300",
    "-1e-300",
    "5e-324",
    "1e300",
    "1.7976931348623157e308",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "99999999999999999999999999",
    "0x7fffffffffffffff",
    "0b1",
    "0o777",
    "1_000",
    "1__0",
    "01",
    ".5",
    "5.",
    "1e",
    "\"\"",
    "\"x\"",
    "\" \"",
    "\"\\u0000\"",
    "\"nan\"",
    "\"1.0\"",
    "'chain'",
    "\"\"\"chain\"\"\"",
    "true",
    "false",
    "[]",
    "{}",
    "[1,2,3]",
    "[1.0, 2.0, 3.0]",
    "[0.0, 0.0, 0.0]",
    "[0.0, 0.0, -1.0]",
    "[0.0, 1e300, 1e300]",
    "[1e300, 1e300, 1e300]",
    "[1e308, -1e308, 0.0]",
    "[nan, 0.0, 0.0]",
    "[inf, 0.0, 0.0]",
    "[1.0, 2.0]",
    "[1.0, 2.0, 3.0, 4.0]",
    "[\"a\", \"b\", \"c\"]",
    "[[1.0], [2.0], [3.0]]",
    "{ kind = \"chain\" }",
    "1979-05-27T07:32:00Z",
    "07:32:00",
    "",
    "=",
    "\"unterminated",
];

/// Values a field may well accept, so that generated documents get through
/// to the checks on accepted scenarios, including legal extremes.
const PLAUSIBLE_NUMBERS: &[&str] = &[
    "0.001", "0.01", "0.05", "0.2", "0.5", "1", "1.0", "2.0", "4.0", "9.81", "10.0", "15.0",
    "100.0", "1e6", "1e-9", "1e-12", "1e12", "0.999", "3",
];

const STRING_CHOICES: &[&str] = &[
    "\"chain\"",
    "\"crane\"",
    "\"nchain\"",
    "\"absolute\"",
    "\"relative\"",
    "\"natural\"",
    "\"collocated\"",
    "\"non-collocated-1\"",
    "\"non-collocated-2\"",
    "\"general\"",
    "\"cart-position\"",
    "\"payload-position\"",
    "\"rod-top\"",
    "\"quintic\"",
    "\"smooth\"",
    "\"sine\"",
    "\"constant\"",
    "\"backward-euler\"",
    "\"two-step-mlm\"",
    "\"one-step-mlm\"",
    "\"lockstep\"",
    "\"realtime\"",
    "\"hold-last\"",
    "\"zero\"",
    "\"gravity\"",
];

/// Odd characters to splice in: controls, TOML syntax, non-ASCII, BOM,
/// bidi override, surrogate-adjacent and the last code point.
const ODD_CHARS: &[char] = &[
    '\0',
    '\t',
    '\n',
    '\r',
    '\u{7}',
    '\u{1b}',
    '\u{7f}',
    '"',
    '\'',
    '[',
    ']',
    '{',
    '}',
    '=',
    '#',
    '.',
    ',',
    '\\',
    ' ',
    'é',
    'ß',
    'Ω',
    '中',
    '\u{feff}',
    '\u{202e}',
    '\u{200b}',
    '\u{fffd}',
    '\u{d7ff}',
    '\u{e000}',
    '\u{10ffff}',
    '😀',
];

/// Hostile values of the right TOML type for numeric fields: they get past
/// serde, so the loader's own checks must catch them.
const HOSTILE_NUMBERS: &[&str] = &[
    "-1",
    "0",
    "-0.0",
    "0.0",
    "1e309",
    "-1e309",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "1e-300",
    "-1e-300",
    "5e-324",
    "1e300",
    "-1e300",
    "1.7976931348623157e308",
    "9223372036854775807",
    "-9223372036854775808",
    "1001",
    "10001",
];

const HOSTILE_STRINGS: &[&str] = &[
    "\"\"",
    "\"x\"",
    "\" \"",
    "\"Chain\"",
    "\"chain \"",
    "\"\\u0000\"",
    "\"nan\"",
    "\"\u{202e}crane\"",
];

const ARRAYS: &[&str] = &[
    "[]",
    "[0.0, 0.0, -1.0]",
    "[0.0, 0.0, 0.0]",
    "[0.1, 0.1, -1.0]",
    "[0.0, 1.0, 0.0]",
    "[0.0, 0.5, 1.0]",
    "[1.0, 1.0, 1.0]",
    "[0.0, 1e300, 1e300]",
    "[1e300, 1e300, 1e300]",
    "[1e300, 1e300, 0.0]",
    "[1e308, -1e308, 0.0]",
    "[nan, 0.0, 0.0]",
    "[inf, 0.0, 0.0]",
    "[1.0, 2.0]",
    "[1.0, 2.0, 3.0, 4.0]",
];

#[derive(Clone, Copy, PartialEq)]
enum Type {
    Text,
    Array,
    Integer,
    Number,
}

fn type_of(key: &str) -> Type {
    match key {
        "name" | "kind" | "coordinates" | "method" | "mode" | "late_command" | "safe_command" => {
            Type::Text
        }
        "q" | "qd" => Type::Array,
        "substeps" | "newton_max_iterations" | "masses" | "order" => Type::Integer,
        _ => Type::Number,
    }
}

/// A value for `key`: mostly of its type, plausible or hostile, sometimes
/// of any type at all.
fn value_for(rng: &mut Rng, key: &str, hostility: f64) -> String {
    if rng.chance(hostility / 3.0) {
        return rng.pick(HOSTILE).to_string();
    }
    let hostile = rng.chance(hostility);
    let pool = match (type_of(key), hostile) {
        (Type::Text, true) => HOSTILE_STRINGS,
        (Type::Text, false) if key == "name" => &["\"soak\"", "\"ünïcødé\"", "\"a b\""],
        (Type::Text, false) => STRING_CHOICES,
        (Type::Array, _) => ARRAYS,
        (Type::Integer, true) if key == "masses" => &[
            "-1",
            "0",
            "1",
            "2",
            "33",
            "1000",
            "9223372036854775807",
            "-9223372036854775808",
            "4.0",
            "nan",
        ],
        (Type::Integer, false) if key == "masses" => &["3", "4", "6", "12", "32"],
        (Type::Integer, true) if key == "order" => &[
            "-1",
            "0",
            "11",
            "4294967297",
            "9223372036854775807",
            "4.0",
            "nan",
        ],
        (Type::Integer, false) if key == "order" => &["1", "2", "4", "10"],
        (Type::Integer, true) => &[
            "-1",
            "0",
            "1001",
            "10001",
            "4294967297",
            "9223372036854775807",
            "-9223372036854775808",
            "4.0",
            "nan",
        ],
        (Type::Integer, false) => &["1", "4", "20", "1000", "10000"],
        (Type::Number, true) => HOSTILE_NUMBERS,
        (Type::Number, false) => PLAUSIBLE_NUMBERS,
    };
    rng.pick(pool).to_string()
}

/// A document built from the schema: random tables and keys, plausible or
/// hostile values.
fn generate(rng: &mut Rng) -> String {
    let mut out = String::new();
    for (table, keys) in SCHEMA {
        let essential = matches!(
            *table,
            "model" | "task" | "trajectory" | "controller" | "timing"
        );
        let p_table = match *table {
            _ if essential => 0.95,
            // Overrides are an extra: mostly absent, so that documents get through.
            "plant.model" => 0.3,
            _ => 0.6,
        };
        if !rng.chance(p_table) {
            continue;
        }
        if !table.is_empty() {
            out.push_str(&format!("[{table}]\n"));
        }
        for key in *keys {
            let p = match (*table, *key) {
                // The plant's model may not set these (only parameters differ).
                ("plant.model", "kind" | "coordinates" | "masses") => 0.05,
                (_, "kind" | "method" | "h" | "horizon" | "kp" | "kd") => 0.9,
                _ => 0.35,
            };
            if rng.chance(p) {
                let value = value_for(rng, key, 0.3);
                out.push_str(&format!("{key} = {value}\n"));
            }
        }
    }
    out
}

fn previous_boundary(text: &str, mut at: usize) -> usize {
    at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    at
}

/// `key = value # comment` split at the first `=`.
fn split_assignment(line: &str) -> Option<(&str, &str)> {
    let (key, rest) = line.split_once('=')?;
    if key.trim_start().starts_with('[') || key.trim_start().starts_with('#') {
        return None;
    }
    Some((key, rest))
}

/// The table each line belongs to ("" before the first header).
fn tables_of(lines: &[String]) -> Vec<String> {
    let mut current = String::new();
    lines
        .iter()
        .map(|line| {
            let t = line.trim();
            if t.starts_with('[') {
                current = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
            }
            current.clone()
        })
        .collect()
}

/// Replaces `key`'s line in `[table]` by `line`, or adds it after the
/// table's header (adding the table if there is none).
fn set_field(lines: &mut Vec<String>, table: &str, key: &str, line: String) {
    let tables = tables_of(lines);
    let existing = (0..lines.len()).find(|&i| {
        tables[i] == table && split_assignment(&lines[i]).is_some_and(|(k, _)| k.trim() == key)
    });
    if let Some(i) = existing {
        lines[i] = line;
    } else if table.is_empty() {
        lines.insert(0, line);
    } else if let Some(i) = (0..lines.len()).find(|&i| lines[i].trim() == format!("[{table}]")) {
        lines.insert(i + 1, line);
    } else {
        lines.push(format!("[{table}]"));
        lines.push(line);
    }
}

/// One random mutation of `doc`.
fn mutate(rng: &mut Rng, doc: &str) -> String {
    let mut lines: Vec<String> = doc.lines().map(str::to_string).collect();
    if lines.is_empty() {
        lines.push(String::new());
    }
    let n = lines.len();
    let assignments: Vec<usize> = (0..n)
        .filter(|&i| split_assignment(&lines[i]).is_some())
        .collect();
    let headers: Vec<usize> = (0..n)
        .filter(|&i| lines[i].trim_start().starts_with('['))
        .collect();
    match rng.below(16) {
        // Delete a line.
        0 => {
            lines.remove(rng.below(n));
        }
        // Duplicate a line, in place or elsewhere.
        1 => {
            let line = lines[rng.below(n)].clone();
            let at = rng.below(n + 1);
            lines.insert(at, line);
        }
        // Swap two lines.
        2 => {
            let (a, b) = (rng.below(n), rng.below(n));
            lines.swap(a, b);
        }
        // Replace a value with a hostile token.
        3 | 4 => {
            if let Some(&i) = (!assignments.is_empty()).then(|| rng.pick(&assignments)) {
                let (key, _) = split_assignment(&lines[i]).expect("an assignment");
                let value = value_for(rng, key.trim(), 0.8);
                lines[i] = format!("{key}= {value}");
            }
        }
        // Set a field of the schema in its own table (replace or add it),
        // mostly to a hostile value of the right type.
        5..=7 => {
            let (table, keys) = rng.pick(SCHEMA);
            let key = rng.pick(keys);
            let line = format!("{key} = {}", value_for(rng, key, 0.7));
            set_field(&mut lines, table, key, line);
        }
        // Rename a key.
        8 => {
            if let Some(&i) = (!assignments.is_empty()).then(|| rng.pick(&assignments)) {
                let (key, rest) = split_assignment(&lines[i]).expect("an assignment");
                let key = key.trim();
                let (_, keys) = rng.pick(SCHEMA);
                let other = rng.pick(keys);
                let renamed = match rng.below(9) {
                    0 => other.to_string(),
                    1 => format!("{key}x"),
                    2 => key.to_uppercase(),
                    3 => format!("\"{key}\""),
                    4 => "\"\"".to_string(),
                    5 => format!("model.{key}"),
                    6 => format!("{key}.{other}"),
                    7 => format!("{key}é"),
                    _ => key.chars().skip(1).collect(),
                };
                lines[i] = format!("{renamed} ={rest}");
            }
        }
        // Truncate at a random byte offset (on a character boundary).
        9 => {
            let text = lines.join("\n");
            let at = previous_boundary(&text, rng.below(text.len() + 1));
            return text[..at].to_string();
        }
        // Insert odd characters.
        10 => {
            let mut text = lines.join("\n");
            for _ in 0..1 + rng.below(4) {
                let at = previous_boundary(&text, rng.below(text.len() + 1));
                text.insert(at, *rng.pick(ODD_CHARS));
            }
            return text;
        }
        // Insert random bytes (as UTF-8 they become U+FFFD or themselves).
        11 => {
            let text = lines.join("\n");
            let bytes: Vec<u8> = (0..1 + rng.below(8)).map(|_| rng.next() as u8).collect();
            let at = previous_boundary(&text, rng.below(text.len() + 1));
            return format!(
                "{}{}{}",
                &text[..at],
                String::from_utf8_lossy(&bytes),
                &text[at..]
            );
        }
        // Change a table header.
        12 => {
            if let Some(&i) = (!headers.is_empty()).then(|| rng.pick(&headers)) {
                let name = lines[i]
                    .trim()
                    .trim_start_matches('[')
                    .trim_end_matches(']')
                    .to_string();
                let (other, _) = rng.pick(SCHEMA);
                lines[i] = match rng.below(9) {
                    0 => format!("[{other}]"),
                    1 => format!("[[{name}]]"),
                    2 => format!("[{name}.{name}]"),
                    3 => format!("[{name}"),
                    4 => name.clone(),
                    5 => "[]".to_string(),
                    6 => format!("[{}]", name.to_uppercase()),
                    7 => format!("[\"{name}\"]"),
                    _ => format!("[{name}x]"),
                };
            }
        }
        // Insert a known key with a hostile or plausible value somewhere.
        13 | 14 => {
            let (_, keys) = rng.pick(SCHEMA);
            let key = rng.pick(keys);
            let value = value_for(rng, key, 0.5);
            let at = rng.below(n + 1);
            lines.insert(at, format!("{key} = {value}"));
        }
        // Insert a whole table, possibly a duplicate one.
        _ => {
            let (table, keys) = rng.pick(SCHEMA);
            let table = if table.is_empty() { "extra" } else { table };
            let key = rng.pick(keys);
            let value = value_for(rng, key, 0.5);
            let at = rng.below(n + 1);
            lines.insert(at, format!("[{table}]\n{key} = {value}"));
        }
    }
    let mut text = lines.join("\n");
    if rng.chance(0.9) {
        text.push('\n');
    }
    text
}

/// What a rejection must say: the file, and where.
fn check_rejection(error: &ScenarioError, file: &str) -> Vec<String> {
    let mut problems = Vec::new();
    let message = error.to_string();
    if !message.contains(file) {
        problems.push(format!("the message does not name the file `{file}`"));
    }
    match error {
        ScenarioError::Invalid { field, .. } | ScenarioError::Missing { field, .. } => {
            if field.is_empty() {
                problems.push("the error names an empty field".into());
            } else if !message.contains(field.as_str()) {
                problems.push(format!("the message does not contain its field `{field}`"));
            }
            if !known_field(field) {
                problems.push(format!("`{field}` is not a field of the scenario schema"));
            }
            if error.field() != Some(field.as_str()) {
                problems.push("field() does not give the error's field".into());
            }
        }
        ScenarioError::Parse { message: inner, .. } => {
            if inner.trim().is_empty() {
                problems.push("the parse error has an empty message".into());
            } else if !inner.contains("line ") {
                problems.push("the parse error does not say at which line".into());
            }
            if error.field().is_some() {
                problems.push("a parse error claims a field".into());
            }
        }
        ScenarioError::Read { .. } => problems.push("from_toml reported a read error".into()),
        ScenarioError::Urdf { field, .. } => {
            if !message.contains(field.as_str()) || !known_field(field) {
                problems.push(format!(
                    "the URDF error's field `{field}` is not named or known"
                ));
            }
        }
    }
    problems
}

/// What an accepted scenario must satisfy: nothing nonsensical got through.
fn check_accepted(s: &Scenario, file: &str) -> Vec<String> {
    let mut problems = Vec::new();
    let mut require = |ok: bool, what: String| {
        if !ok {
            problems.push(what);
        }
    };
    let positive = |x: f64| x.is_finite() && x > 0.0;
    let non_negative = |x: f64| x.is_finite() && x >= 0.0;

    require(s.file == Path::new(file), format!("file = {:?}", s.file));
    require(!s.name.trim().is_empty(), format!("name = {:?}", s.name));
    // The controller's model and the plant's (with its overrides): each
    // with sane parameters.
    for (table, spec) in [("model", &s.model), ("plant.model", &s.plant_model)] {
        match *spec {
            ModelSpec::Chain { params: p, .. } => {
                for (name, v) in [
                    ("m1", p.m1),
                    ("m2", p.m2),
                    ("m3", p.m3),
                    ("k", p.k),
                    ("l23", p.l23),
                ] {
                    require(positive(v), format!("{table}.{name} = {v}"));
                }
                require(non_negative(p.d), format!("{table}.d = {}", p.d));
                require(non_negative(p.g), format!("{table}.g = {}", p.g));
            }
            ModelSpec::Crane { params: p } => {
                for (name, v) in [("mc", p.mc), ("mp", p.mp), ("length", p.length)] {
                    require(positive(v), format!("{table}.{name} = {v}"));
                }
                require(non_negative(p.g), format!("{table}.g = {}", p.g));
            }
            ModelSpec::NChain { params: p } => {
                require(
                    (3..=MAX_N).contains(&p.masses),
                    format!("{table}.masses = {}", p.masses),
                );
                for (name, v) in [("mass", p.mass), ("k", p.k), ("rod", p.rod)] {
                    require(positive(v), format!("{table}.{name} = {v}"));
                }
                require(non_negative(p.d), format!("{table}.d = {}", p.d));
                require(non_negative(p.g), format!("{table}.g = {}", p.g));
            }
            ModelSpec::File { ref model } => {
                require(
                    model.tasks.iter().all(|t| t.outputs.len() == s.sizes().l),
                    format!("{table}: a task without one output per input"),
                );
            }
            ModelSpec::Robot { ref model } => {
                let springs_sane = model
                    .equations
                    .springs
                    .iter()
                    .all(|k| non_negative(k.stiffness) && non_negative(k.damping));
                require(
                    springs_sane,
                    format!("{table}: a negative spring or damper"),
                );
                if table == "model" {
                    require(
                        model.outputs.len() == s.sizes().l,
                        format!("{table}: not one output per input"),
                    );
                }
            }
        }
    }
    match (&s.model, s.task) {
        (ModelSpec::Chain { .. }, Task::Chain(_)) => require(
            s.coordinate_set() != CoordinateSet::Natural,
            "a chain in natural coordinates".into(),
        ),
        (ModelSpec::Crane { .. }, Task::Crane(_))
        | (ModelSpec::NChain { .. }, Task::RodTop)
        | (ModelSpec::File { .. }, Task::File(_))
        | (ModelSpec::Robot { .. }, Task::Robot) => {}
        (model, task) => require(false, format!("task {task:?} on model {model:?}")),
    }
    // The plant's model differs from the controller's in parameters only:
    // the same kind, coordinate set and size (what the samples carry).
    let same_shape = match (&s.model, &s.plant_model) {
        (ModelSpec::Chain { coordinates: a, .. }, ModelSpec::Chain { coordinates: b, .. }) => {
            a == b
        }
        (ModelSpec::Crane { .. }, ModelSpec::Crane { .. }) => true,
        (ModelSpec::NChain { params: a }, ModelSpec::NChain { params: b }) => a.masses == b.masses,
        (ModelSpec::File { .. }, ModelSpec::File { .. }) => true,
        (ModelSpec::Robot { .. }, ModelSpec::Robot { .. }) => true,
        _ => false,
    };
    require(
        same_shape && s.plant_equations().sizes() == s.sizes(),
        format!("plant.model = {:?} for model {:?}", s.plant_model, s.model),
    );
    match s.trajectory {
        Trajectory::Quintic {
            from,
            to,
            start,
            duration,
        } => {
            require(from.is_finite(), format!("trajectory.from = {from}"));
            require(to.is_finite(), format!("trajectory.to = {to}"));
            require(non_negative(start), format!("trajectory.start = {start}"));
            require(
                positive(duration),
                format!("trajectory.duration = {duration}"),
            );
        }
        Trajectory::Smooth {
            from,
            to,
            start,
            duration,
            order,
        } => {
            require(from.is_finite(), format!("trajectory.from = {from}"));
            require(to.is_finite(), format!("trajectory.to = {to}"));
            require(non_negative(start), format!("trajectory.start = {start}"));
            require(
                positive(duration),
                format!("trajectory.duration = {duration}"),
            );
            require(
                (1..=MAX_SMOOTH_ORDER).contains(&order),
                format!("trajectory.order = {order}"),
            );
        }
        Trajectory::Sine {
            offset,
            amplitude,
            frequency,
        } => {
            require(offset.is_finite(), format!("trajectory.offset = {offset}"));
            require(
                amplitude.is_finite(),
                format!("trajectory.amplitude = {amplitude}"),
            );
            require(
                non_negative(frequency),
                format!("trajectory.frequency = {frequency}"),
            );
        }
        Trajectory::Constant { value } => {
            require(value.is_finite(), format!("trajectory.value = {value}"))
        }
    }
    // The reference the controller tracks is a number wherever it is used.
    let mut times = vec![0.0, s.h, 2.0 * s.h, s.horizon - s.h, s.horizon];
    if let Trajectory::Quintic {
        start, duration, ..
    }
    | Trajectory::Smooth {
        start, duration, ..
    } = s.trajectory
    {
        times.extend([start, start + 0.5 * duration, start + duration]);
    }
    times.sort_by(f64::total_cmp);
    times.dedup();
    for t in times {
        let r = &s.trajectory;
        let (p, v, a) = (r.position(t), r.velocity(t), r.acceleration(t));
        require(
            p.is_finite() && v.is_finite() && a.is_finite(),
            format!(
                "the reference at t = {t:e} s: position {p:e}, velocity {v:e}, acceleration {a:e}"
            ),
        );
    }
    let c = s.controller;
    require(non_negative(c.kp), format!("controller.kp = {}", c.kp));
    require(non_negative(c.kd), format!("controller.kd = {}", c.kd));
    require(
        positive(c.newton.tolerance),
        format!("controller.newton_tolerance = {}", c.newton.tolerance),
    );
    require(
        (1..=1000).contains(&c.newton.max_iterations),
        format!(
            "controller.newton_max_iterations = {}",
            c.newton.max_iterations
        ),
    );
    require(
        positive(c.newton.svd_fallback_condition),
        format!(
            "controller.svd_fallback_condition = {}",
            c.newton.svd_fallback_condition
        ),
    );
    require(
        positive(c.rank_tolerance) && c.rank_tolerance < 1.0,
        format!("controller.rank_tolerance = {}", c.rank_tolerance),
    );
    require(
        positive(c.singular_condition),
        format!("controller.singular_condition = {}", c.singular_condition),
    );
    require(positive(s.h), format!("timing.h = {}", s.h));
    require(
        positive(s.horizon) && s.horizon >= s.h,
        format!("timing.horizon = {} with h = {}", s.horizon, s.h),
    );
    // The run is a whole number of periods that usize can count: steps()
    // must not saturate (horizon / h = 1e303 is no run length).
    let steps = s.steps();
    require(
        steps >= 1 && (steps as f64 * s.h - s.horizon).abs() <= s.h,
        format!(
            "timing.horizon / timing.h = {:e} periods, steps() = {steps}",
            s.horizon / s.h
        ),
    );
    require(
        (1..=10_000).contains(&s.plant_substeps),
        format!("plant.substeps = {}", s.plant_substeps),
    );
    let limit = s.control_loop.actuator_limit;
    // +inf is the documented default: no limit.
    require(limit > 0.0, format!("loop.actuator_limit = {limit}"));
    require(
        s.initial.sigma.is_finite(),
        format!("initial.sigma = {}", s.initial.sigma),
    );
    let model = s.model();
    let sizes = model.sizes();
    let (q, qd) = s.initial_state();
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    require(
        q.len() == sizes.n && qd.len() == sizes.n,
        format!(
            "the initial state has {} and {} entries, n = {}",
            q.len(),
            qd.len(),
            sizes.n
        ),
    );
    require(
        finite(q.as_slice()) && finite(qd.as_slice()),
        format!(
            "the initial state q = {:?}, qd = {:?} is not finite",
            q.as_slice(),
            qd.as_slice()
        ),
    );
    let mut data = ModelData::new(&model);
    if s.initial.q.is_some() && q.len() == sizes.n {
        // The loader's own rule: an explicit q satisfies the constraint to 1e-9.
        data.constraint(&model, &q);
        let residual = data.constraint.amax();
        require(
            residual <= 1e-9,
            format!(
                "initial.q = {:?} has constraint residual {residual:e}",
                q.as_slice()
            ),
        );
    }
    if s.initial.qd.is_some() && q.len() == sizes.n && qd.len() == sizes.n {
        data.constraint_jacobian(&model, &q);
        let residual =
            (&data.constraint_jacobian * nalgebra::DVector::from_column_slice(&qd)).amax();
        require(
            residual <= 1e-9,
            format!(
                "initial.qd = {:?} has velocity constraint residual {residual:e}",
                qd.as_slice()
            ),
        );
    }
    let gravity =
        [s.control_loop.safe_command, s.control_loop.late_command].contains(&SafeCommand::Gravity);
    if gravity {
        let u = s.gravity_compensation();
        require(
            u.len() == sizes.l && finite(u.as_slice()),
            format!("the gravity safe command is {:?}", u.as_slice()),
        );
    }
    // The simulated plant (the plant's model, overrides and all) starts
    // from a finite state on its own constraint manifold, within rounding
    // of the state's magnitude: the loader's rule for an explicit initial.q,
    // for the plant's model, which the initial state was not computed with.
    if q.len() == sizes.n && qd.len() == sizes.n && finite(&q) && finite(&qd) {
        let plant = Simulator::new(s);
        let start = plant.measure();
        let drift = plant.constraint_drift();
        let scale = start
            .q
            .iter()
            .chain(start.qd.iter())
            .fold(1.0_f64, |a, x| a.max(x.abs()));
        require(
            start.q.len() == sizes.n
                && start.qd.len() == sizes.n
                && finite(&start.q)
                && finite(&start.qd)
                && drift <= 1e-9 * scale,
            format!(
                "the plant starts at q = {:?}, qd = {:?} with constraint drift {drift:e}",
                start.q, start.qd
            ),
        );
    }
    problems
}

#[derive(Default, Debug)]
struct Tally {
    accepted: usize,
    parse: usize,
    invalid: usize,
    missing: usize,
}

impl Tally {
    fn count(&mut self, outcome: Outcome) {
        match outcome {
            Outcome::Accepted => self.accepted += 1,
            Outcome::Parse => self.parse += 1,
            Outcome::Invalid | Outcome::Urdf => self.invalid += 1,
            Outcome::Missing => self.missing += 1,
            Outcome::Read | Outcome::Panic => {}
        }
    }
}

#[derive(Clone, Copy, Debug)]
enum Outcome {
    Accepted,
    Parse,
    Invalid,
    Missing,
    Read,
    Urdf,
    Panic,
}

impl Outcome {
    fn of(e: &ScenarioError) -> Self {
        match e {
            ScenarioError::Parse { .. } => Outcome::Parse,
            ScenarioError::Invalid { .. } => Outcome::Invalid,
            ScenarioError::Missing { .. } => Outcome::Missing,
            ScenarioError::Read { .. } => Outcome::Read,
            ScenarioError::Urdf { .. } => Outcome::Urdf,
        }
    }
}

struct Failure {
    case: usize,
    /// What the case is, for hand-written ones (" (...)"); empty otherwise.
    label: String,
    file: String,
    document: String,
    problems: Vec<String>,
}

thread_local! {
    /// Set while a document is examined: its panics are caught and
    /// reported with the document, so the hook stays quiet for them.
    static EXAMINING: Cell<bool> = const { Cell::new(false) };
    static PANIC_AT: RefCell<String> = const { RefCell::new(String::new()) };
}

/// A panic hook that records where an examined document panicked and
/// leaves every other panic (other tests run in parallel) to the default hook.
fn install_quiet_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if EXAMINING.with(Cell::get) {
                let at = info.location().map(|l| l.to_string()).unwrap_or_default();
                PANIC_AT.with(|p| *p.borrow_mut() = at);
            } else {
                default(info);
            }
        }));
    });
}

/// Loads `document` as `file` and checks the outcome: what kind it was and
/// which rules it broke (a panic is one).
fn examine(document: &str, file: &str) -> (Outcome, Vec<String>) {
    EXAMINING.with(|e| e.set(true));
    let result = catch_unwind(AssertUnwindSafe(|| {
        match Scenario::from_toml(document, file) {
            Ok(s) => (Outcome::Accepted, check_accepted(&s, file)),
            Err(e) => (Outcome::of(&e), check_rejection(&e, file)),
        }
    }));
    EXAMINING.with(|e| e.set(false));
    result.unwrap_or_else(|payload| {
        let message = payload
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| payload.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_default();
        let at = PANIC_AT.with(|p| p.borrow().clone());
        (Outcome::Panic, vec![format!("PANIC at {at}: {message}")])
    })
}

/// The failures grouped by the rule they broke (the text of a problem up to
/// its first ` = `), each group with its count and its shortest document.
fn failure_report(failures: &[Failure], what: &str) -> String {
    let mut groups: Vec<(String, Vec<&Failure>)> = Vec::new();
    for f in failures {
        let mut rules: Vec<String> = f
            .problems
            .iter()
            .map(|p| {
                p.split(" = ")
                    .next()
                    .unwrap_or(p)
                    .chars()
                    .take(80)
                    .collect()
            })
            .collect();
        rules.dedup();
        for rule in rules {
            match groups.iter_mut().find(|(r, _)| *r == rule) {
                Some((_, members)) => members.push(f),
                None => groups.push((rule, vec![f])),
            }
        }
    }
    let mut report = format!(
        "{} of {what} broke a rule; by rule, with the shortest document of each:\n",
        failures.len()
    );
    for (rule, members) in &groups {
        let f = members
            .iter()
            .min_by_key(|f| f.document.len())
            .expect("a group has members");
        let cases: Vec<String> = members
            .iter()
            .take(20)
            .map(|m| format!("{}{}", m.case, m.label))
            .collect();
        report.push_str(&format!(
            "\n=== {rule}: {} documents (cases {}{}), e.g. case {}{} (file `{}`): {}\n{}\n=== end of case {}\n",
            members.len(),
            cases.join(", "),
            if members.len() > cases.len() { ", ..." } else { "" },
            f.case,
            f.label,
            f.file,
            f.problems.join("; "),
            f.document,
            f.case
        ));
    }
    report
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    match std::env::var(name) {
        Ok(v) => v
            .parse()
            .unwrap_or_else(|_| panic!("{name}={v} is not a number")),
        Err(_) => default,
    }
}

fn shipped(file: &str) -> String {
    std::fs::read_to_string(scenario(file)).expect("shipped scenario")
}

/// What the fuzzer starts from: the shipped scenarios, and each with
/// `[plant.model]` overrides (a plant that differs from what the controller
/// believes), labelled for the check that every one of them loads.
fn bases() -> Vec<(String, String)> {
    let mut bases: Vec<(String, String)> = ["canonical.toml", "crane.toml", "nchain.toml"]
        .iter()
        .map(|f| (f.to_string(), shipped(f)))
        .collect();
    for (file, overrides) in [
        ("canonical.toml", "m3 = 1.3\nk = 90.0"),
        ("crane.toml", "mp = 1.3"),
        ("nchain.toml", "mass = 1.3\nrod = 0.6\nd = 0.0"),
    ] {
        bases.push((
            format!("{file} with [plant.model]"),
            format!("{}\n[plant.model]\n{overrides}\n", shipped(file)),
        ));
    }
    bases
}

#[test]
fn hostile_scenario_files_never_panic_and_every_rejection_names_where() {
    install_quiet_hook();
    let seed: u64 = env_or("HOSTILE_SEED", DEFAULT_SEED);
    let cases: usize = env_or("HOSTILE_CASES", DEFAULT_CASES);
    let bases = bases();
    for (file, text) in &bases {
        let (outcome, problems) = examine(text, file);
        assert!(
            matches!(outcome, Outcome::Accepted) && problems.is_empty(),
            "{file}: {outcome:?} {problems:?}"
        );
        let overridden = Scenario::from_toml(text, file)
            .expect("accepted above")
            .has_plant_overrides();
        assert_eq!(overridden, file.contains("[plant.model]"), "{file}");
    }

    let mut rng = Rng(seed);
    let mut tally = Tally::default();
    let mut failures: Vec<Failure> = Vec::new();
    for case in 0..cases {
        let document = match rng.below(10) {
            // Built from the schema, perhaps mutated once.
            0..=2 => {
                let mut doc = generate(&mut rng);
                if rng.chance(0.3) {
                    doc = mutate(&mut rng, &doc);
                }
                doc
            }
            // A shipped file with well-formed but hostile fields: these get
            // past TOML and serde to the loader's own checks.
            3..=5 => {
                let mut lines: Vec<String> =
                    rng.pick(&bases).1.lines().map(str::to_string).collect();
                for _ in 0..1 + rng.below(3) {
                    let (table, keys) = rng.pick(SCHEMA);
                    let key = rng.pick(keys);
                    let line = format!("{key} = {}", value_for(&mut rng, key, 0.6));
                    set_field(&mut lines, table, key, line);
                }
                lines.join("\n")
            }
            // A shipped file, mutated one to three times in any way.
            _ => {
                let mut doc = rng.pick(&bases).1.clone();
                for _ in 0..1 + rng.below(3) {
                    doc = mutate(&mut rng, &doc);
                }
                doc
            }
        };
        let file = match case % 3 {
            0 => format!("hostile/case-{case:05}.toml"),
            1 => format!("hostile dir/ünïcødé {case:05}.toml"),
            _ => format!("case-{case:05}"),
        };
        let (outcome, problems) = examine(&document, &file);
        tally.count(outcome);
        if !problems.is_empty() {
            failures.push(Failure {
                case,
                label: String::new(),
                file,
                document,
                problems,
            });
        }
    }

    println!(
        "hostile files: seed {seed:#x}, {cases} documents: {} accepted, {} parse errors, \
         {} invalid fields, {} missing fields, {} broke a rule",
        tally.accepted,
        tally.parse,
        tally.invalid,
        tally.missing,
        failures.len()
    );
    if !failures.is_empty() {
        panic!(
            "{}",
            failure_report(
                &failures,
                &format!("{cases} hostile documents (HOSTILE_SEED={seed:#x})")
            )
        );
    }
    // The sample must exercise every outcome, or it proves little.
    assert!(tally.accepted >= cases / 50, "{tally:?}");
    assert!(tally.parse >= cases / 10, "{tally:?}");
    assert!(tally.invalid >= cases / 10, "{tally:?}");
    assert!(tally.missing >= cases / 100, "{tally:?}");
}

/// `(table, key, value)`: set the field (`Some`) or remove it (`None`).
type Edit<'a> = (&'a str, &'a str, Option<&'a str>);

/// `base` with fields set or removed in their tables.
fn edited(base: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = base.lines().map(str::to_string).collect();
    for (table, key, value) in edits {
        match value {
            Some(v) => set_field(&mut lines, table, key, format!("{key} = {v}")),
            None => {
                let tables = tables_of(&lines);
                let keep: Vec<bool> = (0..lines.len())
                    .map(|i| {
                        !(tables[i] == *table
                            && split_assignment(&lines[i]).is_some_and(|(k, _)| k.trim() == *key))
                    })
                    .collect();
                let mut keep = keep.into_iter();
                lines.retain(|_| keep.next().unwrap_or(true));
            }
        }
    }
    lines.join("\n") + "\n"
}

/// Documents at the edges of f64 that random sampling reaches only now and
/// then, each written out: rejected with the field, or a scenario that
/// makes sense (finite initial state, constraint residual that is a number,
/// a reference trajectory that is finite, a run length that is a count).
#[test]
fn edge_values_are_rejected_with_their_field_or_make_sense() {
    install_quiet_hook();
    const MAX: &str = "1.7976931348623157e308";
    let canonical = shipped("canonical.toml");
    let crane = shipped("crane.toml");
    let nchain = shipped("nchain.toml");
    let cases: Vec<(&str, &String, Vec<Edit>)> = vec![
        ("g at f64::MAX", &canonical, vec![("model", "g", Some(MAX))]),
        (
            "k at the smallest subnormal",
            &canonical,
            vec![("model", "k", Some("5e-324"))],
        ),
        (
            "m1 at f64::MAX",
            &canonical,
            vec![("model", "m1", Some(MAX))],
        ),
        (
            "crane g at f64::MAX",
            &crane,
            vec![("model", "g", Some(MAX))],
        ),
        (
            "crane mp at f64::MAX",
            &crane,
            vec![
                ("model", "mp", Some(MAX)),
                ("loop", "safe_command", Some("\"gravity\"")),
            ],
        ),
        (
            "horizon of 1e300 s",
            &canonical,
            vec![("timing", "horizon", Some("1e300"))],
        ),
        (
            "period of 1e-300 s",
            &canonical,
            vec![("timing", "h", Some("1e-300"))],
        ),
        (
            "horizon of i64::MAX s",
            &canonical,
            vec![("timing", "horizon", Some("9223372036854775807"))],
        ),
        (
            "horizon and period both subnormal",
            &canonical,
            vec![
                ("timing", "h", Some("5e-324")),
                ("timing", "horizon", Some("1e-323")),
            ],
        ),
        (
            "crane q off the circle, residual overflows to NaN",
            &crane,
            vec![
                ("model", "length", Some("1e300")),
                ("initial", "sigma", None),
                ("initial", "q", Some("[0.0, 1e300, 1e300]")),
            ],
        ),
        (
            "crane qd off the tangent, residual overflows to NaN",
            &crane,
            vec![
                ("initial", "sigma", None),
                ("initial", "q", Some("[0.0, 0.6, -0.8]")),
                ("initial", "qd", Some("[1.5e308, 1.5e308, 1.0]")),
            ],
        ),
        (
            "quintic over a subnormal duration",
            &canonical,
            vec![("trajectory", "duration", Some("5e-324"))],
        ),
        (
            "quintic between -MAX and MAX",
            &canonical,
            vec![
                ("trajectory", "from", Some("-1.7976931348623157e308")),
                ("trajectory", "to", Some(MAX)),
            ],
        ),
        (
            "sine of huge amplitude and frequency",
            &canonical,
            vec![
                ("trajectory", "kind", Some("\"sine\"")),
                ("trajectory", "from", None),
                ("trajectory", "to", None),
                ("trajectory", "duration", None),
                ("trajectory", "amplitude", Some("1e300")),
                ("trajectory", "frequency", Some("1e300")),
            ],
        ),
        (
            "initial sigma at f64::MAX",
            &canonical,
            vec![("initial", "sigma", Some(MAX))],
        ),
        (
            "negative zero period",
            &canonical,
            vec![("timing", "h", Some("-0.0"))],
        ),
        (
            "NaN actuator limit",
            &canonical,
            vec![("loop", "actuator_limit", Some("nan"))],
        ),
        (
            "substeps beyond u32",
            &canonical,
            vec![("plant", "substeps", Some("4294967297"))],
        ),
        (
            "Newton iterations beyond u32",
            &canonical,
            vec![("controller", "newton_max_iterations", Some("4294967297"))],
        ),
        (
            "a name of one NUL",
            &canonical,
            vec![("", "name", Some("\"\\u0000\""))],
        ),
        (
            "smooth of the highest order over a subnormal duration",
            &canonical,
            vec![
                ("trajectory", "kind", Some("\"smooth\"")),
                ("trajectory", "order", Some("10")),
                ("trajectory", "duration", Some("5e-324")),
            ],
        ),
        (
            "smooth between -MAX and MAX",
            &canonical,
            vec![
                ("trajectory", "kind", Some("\"smooth\"")),
                ("trajectory", "order", Some("4")),
                ("trajectory", "from", Some("-1.7976931348623157e308")),
                ("trajectory", "to", Some(MAX)),
            ],
        ),
        (
            "nchain at the coordinate capacity",
            &nchain,
            vec![("model", "masses", Some("32"))],
        ),
        (
            "nchain one mass beyond the capacity",
            &nchain,
            vec![("model", "masses", Some("33"))],
        ),
        (
            "nchain of i64::MAX masses",
            &nchain,
            vec![("model", "masses", Some("9223372036854775807"))],
        ),
        (
            "nchain mass at f64::MAX",
            &nchain,
            vec![("model", "mass", Some(MAX))],
        ),
        (
            "nchain g at f64::MAX",
            &nchain,
            vec![("model", "g", Some(MAX))],
        ),
        (
            "nchain rod of 1e300 m",
            &nchain,
            vec![("model", "rod", Some("1e300"))],
        ),
        (
            "nchain with explicit q off the rod",
            &nchain,
            vec![
                ("initial", "sigma", None),
                ("initial", "q", Some("[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]")),
            ],
        ),
        (
            "plant mass at f64::MAX",
            &nchain,
            vec![("plant.model", "mass", Some(MAX))],
        ),
        (
            "plant rod of 1e300 m",
            &nchain,
            vec![("plant.model", "rod", Some("1e300"))],
        ),
        (
            "plant with another number of masses",
            &nchain,
            vec![("plant.model", "masses", Some("7"))],
        ),
        (
            "plant of another kind",
            &canonical,
            vec![("plant.model", "kind", Some("\"crane\""))],
        ),
        (
            "plant in other coordinates",
            &canonical,
            vec![("plant.model", "coordinates", Some("\"absolute\""))],
        ),
        (
            "plant with a field of another kind",
            &canonical,
            vec![("plant.model", "mp", Some("1.0"))],
        ),
        (
            "plant m1 at the smallest subnormal",
            &canonical,
            vec![("plant.model", "m1", Some("5e-324"))],
        ),
        (
            "plant g at f64::MAX",
            &canonical,
            vec![("plant.model", "g", Some(MAX))],
        ),
        (
            "plant crane cable of 1e300 m",
            &crane,
            vec![("plant.model", "length", Some("1e300"))],
        ),
        (
            "plant crane cable of 1e-300 m",
            &crane,
            vec![("plant.model", "length", Some("1e-300"))],
        ),
        (
            "crane cable of 1e300 m",
            &crane,
            vec![("model", "length", Some("1e300"))],
        ),
        (
            "crane cable of 1e-300 m",
            &crane,
            vec![("model", "length", Some("1e-300"))],
        ),
        (
            "chain rod of f64::MAX",
            &canonical,
            vec![("model", "l23", Some(MAX))],
        ),
        (
            "plant chain rod of f64::MAX",
            &canonical,
            vec![("plant.model", "l23", Some(MAX))],
        ),
        (
            "plant chain rod of f64::MAX and a heavier m3",
            &canonical,
            vec![
                ("plant.model", "l23", Some(MAX)),
                ("plant.model", "m3", Some("1.3")),
            ],
        ),
        (
            "plant crane cable twice as long",
            &crane,
            vec![("plant.model", "length", Some("2.0"))],
        ),
        (
            "plant crane cable 20 times shorter",
            &crane,
            vec![("plant.model", "length", Some("0.05"))],
        ),
        (
            "plant crane cable of 1 cm",
            &crane,
            vec![("plant.model", "length", Some("0.01"))],
        ),
        (
            "plant crane payload of NaN kg",
            &crane,
            vec![("plant.model", "mp", Some("nan"))],
        ),
    ];
    let mut failures = Vec::new();
    let mut outcomes = Vec::new();
    for (case, (what, base, edits)) in cases.iter().enumerate() {
        let document = edited(base, edits);
        let file = format!("edge/{case:02}.toml");
        let (outcome, problems) = examine(&document, &file);
        outcomes.push(format!("{case:2} {what}: {outcome:?}"));
        if !problems.is_empty() {
            failures.push(Failure {
                case,
                label: format!(" ({what})"),
                file,
                document,
                problems,
            });
        }
    }
    println!("edge values:\n{}", outcomes.join("\n"));
    if !failures.is_empty() {
        panic!(
            "{}",
            failure_report(&failures, &format!("{} edge documents", cases.len()))
        );
    }
}
