//! The record of one run: one row per control period, written as CSV on
//! request. Rows are stored flat with the run's own n and l, reserved
//! before the loop starts, so recording never allocates.

use std::io::Write;
use std::path::Path;

use crate::fixed::{Coordinates, Inputs};

/// What happened at one control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub t: f64,
    pub q: Coordinates,
    pub qd: Coordinates,
    /// The servo error (the largest row when there are several).
    pub sigma: f64,
    /// The command applied over [t, t + h] (NaN on the last row and on a failed step).
    pub u: Inputs,
    pub iterations: u32,
    pub residual: f64,
    pub condition: f64,
}

/// The rows of a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    n: usize,
    l: usize,
    t: Vec<f64>,
    /// n values per row, then n velocities.
    states: Vec<f64>,
    sigma: Vec<f64>,
    u: Vec<f64>,
    iterations: Vec<u32>,
    residual: Vec<f64>,
    condition: Vec<f64>,
}

impl Trace {
    /// Room for `rows` rows of a model with n coordinates and l inputs.
    pub fn with_capacity(rows: usize, n: usize, l: usize) -> Self {
        Trace {
            n,
            l,
            t: Vec::with_capacity(rows),
            states: Vec::with_capacity(rows * 2 * n),
            sigma: Vec::with_capacity(rows),
            u: Vec::with_capacity(rows * l),
            iterations: Vec::with_capacity(rows),
            residual: Vec::with_capacity(rows),
            condition: Vec::with_capacity(rows),
        }
    }

    /// Appends a row (no allocation while within the reserved capacity).
    pub fn push(&mut self, row: &Row) {
        self.t.push(row.t);
        self.states.extend_from_slice(&row.q[..self.n]);
        self.states.extend_from_slice(&row.qd[..self.n]);
        self.sigma.push(row.sigma);
        self.u.extend_from_slice(&row.u[..self.l]);
        self.iterations.push(row.iterations);
        self.residual.push(row.residual);
        self.condition.push(row.condition);
    }

    pub fn len(&self) -> usize {
        self.t.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// Row `i` (None beyond the end).
    pub fn row(&self, i: usize) -> Option<Row> {
        if i >= self.len() {
            return None;
        }
        let (n, l) = (self.n, self.l);
        let state = &self.states[i * 2 * n..(i + 1) * 2 * n];
        let fixed = |v: &[f64]| Coordinates::from_slice(v).unwrap_or(Coordinates::zeros(0));
        Some(Row {
            t: self.t[i],
            q: fixed(&state[..n]),
            qd: fixed(&state[n..]),
            sigma: self.sigma[i],
            u: Inputs::from_slice(&self.u[i * l..(i + 1) * l]).unwrap_or(Inputs::zeros(0)),
            iterations: self.iterations[i],
            residual: self.residual[i],
            condition: self.condition[i],
        })
    }

    pub fn rows(&self) -> impl Iterator<Item = Row> + '_ {
        (0..self.len()).filter_map(|i| self.row(i))
    }

    pub fn last(&self) -> Option<Row> {
        self.len().checked_sub(1).and_then(|i| self.row(i))
    }

    /// The servo error of every row.
    pub fn sigmas(&self) -> &[f64] {
        &self.sigma
    }

    pub fn times(&self) -> &[f64] {
        &self.t
    }

    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        write!(w, "t")?;
        for i in 0..self.n {
            write!(w, ",q{i}")?;
        }
        for i in 0..self.n {
            write!(w, ",qd{i}")?;
        }
        write!(w, ",sigma")?;
        for i in 0..self.l {
            write!(w, ",u{i}")?;
        }
        writeln!(w, ",iterations,residual,condition")?;
        for r in self.rows() {
            write!(w, "{}", r.t)?;
            for v in r.q.iter().chain(r.qd.iter()) {
                write!(w, ",{v:e}")?;
            }
            write!(w, ",{:e}", r.sigma)?;
            for v in r.u.iter() {
                write!(w, ",{v:e}")?;
            }
            writeln!(w, ",{},{:e},{:e}", r.iterations, r.residual, r.condition)?;
        }
        w.flush()
    }
}
