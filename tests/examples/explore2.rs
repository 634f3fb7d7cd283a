use ctc_controller::{AnyController, Controller};
use ctc_shared::benchmark::{ChainCoordinates, ChainTask};
use ctc_shared::scenario::{Method, Scenario};

fn main() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
    let base = Scenario::load(format!("{dir}/canonical.toml")).unwrap();
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for m in Method::ALL {
            for h in [0.002, 0.001, 0.0005] {
                let mut s = base.with_cell(c, ChainTask::Collocated, m);
                s.h = h;
                let r = ctc::run(&s);
                let mut e = 0.0f64;
                for row in &r.trace.rows {
                    let t = row.t;
                    let a = 0.05 * (1.0 + 2.0 * t) * (-2.0 * t).exp();
                    e = e.max((row.sigma - a).abs());
                }
                println!("{c:?} {m:?} h={h} maxerr={e:.4e} ratio {:.4}", e / h);
            }
        }
    }
    for h in [0.002, 0.001, 0.0005] {
    for c in [ChainCoordinates::Absolute, ChainCoordinates::Relative] {
        for task in [ChainTask::Collocated, ChainTask::General] {
        let mut sb = base.with_cell(c, task, Method::BackwardEuler);
        sb.h = h;
        let mut so = base.with_cell(c, task, Method::OneStepMlm);
        so.h = h;
        let r = ctc::run(&sb);
        let mut cb = AnyController::new(&sb);
        let mut co = AnyController::new(&so);
        let rows = &r.trace.rows[..r.trace.rows.len() - 1];
        let ub: Vec<f64> = rows.iter().map(|row| cb.step(&row.q, &row.qd, row.t).unwrap().u[0]).collect();
        let uo: Vec<f64> = rows.iter().map(|row| co.step(&row.q, &row.qd, row.t).unwrap().u[0]).collect();
        let d = ub.iter().zip(&uo).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let ds = ub.iter().zip(&uo[1..]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let rate = uo.windows(2).map(|w| ((w[1] - w[0]) / h).abs()).fold(0.0, f64::max);
        let rate_b = ub.windows(2).map(|w| ((w[1] - w[0]) / h).abs()).fold(0.0, f64::max);
        let imax = ub.iter().zip(&uo).enumerate().max_by(|a, b| (a.1.0 - a.1.1).abs().total_cmp(&(b.1.0 - b.1.1).abs())).unwrap().0;
        println!("h={h} {c:?} {task:?} du {d:.4e} (/h {:.3}) shifted {ds:.3e} max|u'| {rate:.3} {rate_b:.3} at t={:.3}", d / h, rows[imax].t);
        }
    }
    }
}
