use ctc_controller::{AnyController, Controller};
use ctc_shared::benchmark::{ChainCoordinates, ChainTask};
use ctc_shared::scenario::{Method, Scenario};

fn main() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
    let base = Scenario::load(format!("{dir}/canonical.toml")).unwrap();
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for m in Method::ALL {
            for h in [0.001, 0.0005, 0.002] {
                let mut s = base.with_cell(c, ChainTask::Collocated, m);
                s.h = h;
                s.horizon = 5.0;
                s.trajectory = ctc_shared::trajectory::Trajectory::Constant { value: 0.0 };
                let r = ctc::run(&s);
                let mut e = 0.0f64;
                for row in &r.trace.rows {
                    let t = row.t;
                    let a = 0.05 * (1.0 + 2.0 * t) * (-2.0 * t).exp();
                    e = e.max((row.sigma - a).abs());
                }
                println!("{c:?} {m:?} h={h} maxerr={e:.3e} ratio {:.3}", e / h);
            }
        }
    }
    // quintic trajectory too (canonical)
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for m in Method::ALL {
            let s = base.with_cell(c, ChainTask::Collocated, m);
            let r = ctc::run(&s);
            let mut e = 0.0f64;
            for row in &r.trace.rows {
                let t = row.t;
                let a = 0.05 * (1.0 + 2.0 * t) * (-2.0 * t).exp();
                e = e.max((row.sigma - a).abs());
            }
            println!("quintic {c:?} {m:?} maxerr={e:.3e} {:?} drift {:.2e}", r.letter, r.max_drift);
        }
    }
    // high gains
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for task in [ChainTask::NonCollocated1, ChainTask::NonCollocated2] {
            for m in Method::ALL {
                let mut s = base.with_cell(c, task, m);
                s.controller.kp = 100.0;
                s.controller.kd = 20.0;
                let r = ctc::run(&s);
                println!("high {c:?} {task:?} {m:?} {:?} {:?} tail {:.3e} final {:.3e} steps {}", r.letter, r.ending, r.tail_max_sigma, r.final_sigma, r.steps);
            }
        }
    }
    // BE vs 1-step u
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for task in ChainTask::ALL {
        let sb = base.with_cell(c, task, Method::BackwardEuler);
        let so = base.with_cell(c, task, Method::OneStepMlm);
        let r = ctc::run(&sb);
        let mut cb = AnyController::new(&sb);
        let mut co = AnyController::new(&so);
        let mut d = 0.0f64; let mut umax = 0.0f64;
        for row in &r.trace.rows[..r.trace.rows.len() - 1] {
            let ub = cb.step(&row.q, &row.qd, row.t).map(|c| c.u[0]);
            let uo = co.step(&row.q, &row.qd, row.t).map(|c| c.u[0]);
            if let (Ok(a), Ok(b)) = (ub, uo) {
            d = d.max((a - b).abs());
            umax = umax.max(a.abs());
            }
        }
        println!("BE vs 1step {c:?} {task:?} max du {d:.3e} umax {umax:.3}");
        }
    }
}
