//! The URDF dynamics beside Pinocchio's C++ in the same run (issue 21,
//! item 8): this project's CRBA, nonlinear effects, gravity, RNEA and RNEA
//! derivatives (by dual numbers) timed on a robot of `models/urdf/`, and
//! Pinocchio 4.1's own (`bench/pinocchio/timing.cpp`, built by
//! `bench/pinocchio/build.sh`) on the model Pinocchio builds from the same
//! file. Both time the same way: 64 random states cycled, batches of a fixed
//! number of calls, the median over the batches of the mean time per call.

use std::hint::black_box;
use std::io;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use ctc_shared::model::urdf::{bias, crba, gravity, rnea, Robot, UrdfError, UrdfModel, Workspace};
use ctc_shared::model::ModelData;

use crate::lcg::Lcg;

/// The algorithms timed on both sides, in the order `timing.cpp` prints
/// them. ABA has no counterpart here (the plant factors M from CRBA).
pub const ALGORITHMS: [&str; 6] = [
    "crba",
    "nonlinear_effects",
    "gravity",
    "rnea",
    "rnea_derivatives",
    "aba",
];

/// States cycled through by every timing (as in `timing.cpp`).
const STATES: usize = 64;

/// One robot to time: its name in the table and its URDF text.
pub struct TimedRobot {
    pub name: String,
    pub file: PathBuf,
    pub text: String,
}

impl TimedRobot {
    /// The file as it is.
    pub fn read(name: &str, file: &Path) -> io::Result<Self> {
        Ok(TimedRobot {
            name: name.to_string(),
            file: file.to_path_buf(),
            text: std::fs::read_to_string(file)?,
        })
    }

    /// The same robot with its prismatic joints welded (the Panda's
    /// fingers: n = 7, as the Panda machine locks them).
    pub fn welded(&self, name: &str) -> Self {
        TimedRobot {
            name: name.to_string(),
            file: self.file.clone(),
            text: self.text.replace("type=\"prismatic\"", "type=\"fixed\""),
        }
    }
}

/// Median ns per call of each algorithm, `None` where a side has none.
pub type Times = [Option<f64>; ALGORITHMS.len()];

/// The median over `batches` batches of `batch` calls of the mean ns per
/// call, after one batch of warm-up; `call` gets the call's index.
fn median_ns(batch: usize, batches: usize, mut call: impl FnMut(usize)) -> f64 {
    (0..batch).for_each(&mut call);
    let mut times: Vec<f64> = (0..batches)
        .map(|_| {
            let start = Instant::now();
            (0..batch).for_each(&mut call);
            start.elapsed().as_nanos() as f64 / batch as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// This project's times on `robot`: CRBA and RNEA with a workspace the
/// caller keeps (as Pinocchio's `Data`), and the RNEA derivatives as
/// backward Euler takes them (`ModelData::inverse_dynamics_derivatives`,
/// dual numbers in lanes of 8).
pub fn time_ours(robot: &TimedRobot, batch: usize, batches: usize) -> Result<Times, UrdfError> {
    let tree = Robot::from_urdf(&robot.name, &robot.text)?;
    let n = tree.dofs();
    let model = UrdfModel::new(tree.clone(), &[])?;
    let mut rng = Lcg(5);
    let mut draw = || -> Vec<Vec<f64>> { (0..STATES).map(|_| rng.vector(n, 1.0)).collect() };
    let (q, v, a) = (draw(), draw(), draw());
    let mut ws = Workspace::<f64, 16>::new();
    let mut mass = vec![0.0; n * n];
    let mut tau = vec![0.0; n];
    let mut data = ModelData::new(&model);
    let at = |i: usize| i % STATES;
    let crba_ns = median_ns(batch, batches, |i| {
        crba(&tree, &mut ws, black_box(&q[at(i)]), &mut mass);
        black_box(&mass);
    });
    let nle_ns = median_ns(batch, batches, |i| {
        bias(&tree, &mut ws, black_box(&q[at(i)]), &v[at(i)], &mut tau);
        black_box(&tau);
    });
    let gravity_ns = median_ns(batch, batches, |i| {
        gravity(&tree, &mut ws, black_box(&q[at(i)]), &mut tau);
        black_box(&tau);
    });
    let rnea_ns = median_ns(batch, batches, |i| {
        let (qi, vi, ai) = (&q[at(i)], &v[at(i)], &a[at(i)]);
        rnea(
            &tree,
            &mut ws,
            black_box(qi),
            Some(vi),
            Some(ai),
            true,
            &mut tau,
        );
        black_box(&tau);
    });
    let derivatives_ns = median_ns(batch.div_ceil(8), batches, |i| {
        let (qi, vi, ai) = (&q[at(i)], &v[at(i)], &a[at(i)]);
        data.inverse_dynamics_derivatives(&model, black_box(qi), vi, ai, &[], &[]);
        black_box(&data.dynamics_q);
    });
    Ok([
        Some(crba_ns),
        Some(nle_ns),
        Some(gravity_ns),
        Some(rnea_ns),
        Some(derivatives_ns),
        None,
    ])
}

/// Why Pinocchio's side could not be timed.
#[derive(Debug)]
pub enum PinocchioError {
    /// The timing program is not built.
    Missing(PathBuf),
    /// Python could not build or save the model from the URDF.
    Convert { urdf: String, detail: String },
    /// The timing program failed or printed something else.
    Timing { program: PathBuf, detail: String },
}

impl std::fmt::Display for PinocchioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PinocchioError::Missing(p) => write!(
                f,
                "{} is not built: run `bash bench/pinocchio/build.sh` (it needs target/venv from ./test.sh and libeigen3-dev)",
                p.display()
            ),
            PinocchioError::Convert { urdf, detail } => {
                write!(f, "Pinocchio could not load {urdf}: {detail}")
            }
            PinocchioError::Timing { program, detail } => {
                write!(f, "{}: {detail}", program.display())
            }
        }
    }
}

/// Pinocchio's side: its Python binding builds the model from the URDF
/// text and saves it (`saveToBinary`) under `work`; the C++ program loads
/// it and times each algorithm.
pub struct PinocchioTimer {
    pub program: PathBuf,
    pub python: PathBuf,
    pub work: PathBuf,
}

impl PinocchioTimer {
    /// The model file of `robot`, made once.
    pub fn model_file(&self, robot: &TimedRobot) -> Result<PathBuf, PinocchioError> {
        let stem: String = robot
            .name
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        let urdf = self.work.join(format!("{stem}.urdf"));
        let model = self.work.join(format!("{stem}.pinocchio"));
        let convert = |detail: String| PinocchioError::Convert {
            urdf: robot.file.display().to_string(),
            detail,
        };
        std::fs::create_dir_all(&self.work)
            .and_then(|()| std::fs::write(&urdf, &robot.text))
            .map_err(|e| convert(format!("{}: {e}", urdf.display())))?;
        let output = Command::new(&self.python)
            .arg("-c")
            .arg("import sys, pinocchio; pinocchio.buildModelFromUrdf(sys.argv[1]).saveToBinary(sys.argv[2])")
            .arg(&urdf)
            .arg(&model)
            .output()
            .map_err(|e| convert(format!("{}: {e}", self.python.display())))?;
        if !output.status.success() {
            return Err(convert(
                String::from_utf8_lossy(&output.stderr).trim().to_string(),
            ));
        }
        Ok(model)
    }

    /// Pinocchio's times on the saved model.
    pub fn time(
        &self,
        model: &Path,
        batch: usize,
        batches: usize,
    ) -> Result<Times, PinocchioError> {
        if !self.program.is_file() {
            return Err(PinocchioError::Missing(self.program.clone()));
        }
        let failed = |detail: String| PinocchioError::Timing {
            program: self.program.clone(),
            detail,
        };
        let output = Command::new(&self.program)
            .arg(model)
            .arg(batch.to_string())
            .arg(batches.to_string())
            .output()
            .map_err(|e| failed(e.to_string()))?;
        if !output.status.success() {
            return Err(failed(
                String::from_utf8_lossy(&output.stderr).trim().to_string(),
            ));
        }
        parse_times(&String::from_utf8_lossy(&output.stdout)).map_err(failed)
    }
}

/// `timing.cpp`'s output: one "NAME NS" line per algorithm of
/// [`ALGORITHMS`] (and "nv N", ignored).
pub fn parse_times(text: &str) -> Result<Times, String> {
    let mut times: Times = [None; ALGORITHMS.len()];
    for line in text.lines() {
        let Some((name, value)) = line.split_once(' ') else {
            return Err(format!("unexpected line {line:?}"));
        };
        if name == "nv" {
            continue;
        }
        let k = ALGORITHMS
            .iter()
            .position(|a| *a == name)
            .ok_or_else(|| format!("unknown algorithm {name:?}"))?;
        let ns: f64 = value
            .trim()
            .parse()
            .map_err(|_| format!("{name}: {value:?} is not a time"))?;
        times[k] = Some(ns);
    }
    match ALGORITHMS.iter().zip(&times).find(|(_, t)| t.is_none()) {
        Some((name, _)) => Err(format!("no time for {name}")),
        None => Ok(times),
    }
}

/// The median of the round medians of each algorithm.
pub fn median_of(rounds: &[Times]) -> Times {
    let mut out: Times = [None; ALGORITHMS.len()];
    for (k, o) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = rounds.iter().filter_map(|r| r[k]).collect();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        *o = Some(v[v.len() / 2]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timing_programs_output_is_read_or_refused_by_name() {
        let good = "nv 9\ncrba 1101.0\nnonlinear_effects 1614.8\ngravity 960.5\nrnea 1661.0\nrnea_derivatives 6689.0\naba 3590.2\n";
        let times = parse_times(good).expect("reads");
        assert_eq!(times[0], Some(1101.0));
        assert_eq!(times[5], Some(3590.2));
        let short = good.replace("aba 3590.2\n", "");
        assert_eq!(parse_times(&short), Err("no time for aba".to_string()));
        let bad = good.replace("1614.8", "fast");
        assert!(parse_times(&bad).unwrap_err().contains("nonlinear_effects"));
    }

    #[test]
    fn the_median_of_rounds_is_per_algorithm() {
        let round = |x: f64| -> Times { [Some(x), Some(2.0 * x), None, None, None, None] };
        let m = median_of(&[round(3.0), round(1.0), round(2.0)]);
        assert_eq!(m[0], Some(2.0));
        assert_eq!(m[1], Some(4.0));
        assert_eq!(m[2], None);
    }
}
