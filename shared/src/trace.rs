//! The record of one run: one row per control period, written as CSV on request.

use std::io::Write;
use std::path::Path;

use crate::system::{L, N};
use crate::Vector;

/// What happened at one control period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub t: f64,
    pub q: Vector<N>,
    pub qd: Vector<N>,
    pub sigma: f64,
    /// The command applied over [t, t + h] (NaN on the last row and on a failed step).
    pub u: Vector<L>,
    pub iterations: u32,
    pub residual: f64,
    pub condition: f64,
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    pub rows: Vec<Row>,
}

impl Trace {
    pub fn with_capacity(n: usize) -> Self {
        Trace {
            rows: Vec::with_capacity(n),
        }
    }

    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        write!(w, "t")?;
        for i in 0..N {
            write!(w, ",q{i}")?;
        }
        for i in 0..N {
            write!(w, ",qd{i}")?;
        }
        write!(w, ",sigma")?;
        for i in 0..L {
            write!(w, ",u{i}")?;
        }
        writeln!(w, ",iterations,residual,condition")?;
        for r in &self.rows {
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
