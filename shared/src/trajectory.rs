//! Desired trajectories zd(t) with their first two derivatives.

use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Trajectory {
    /// Rest to rest: from + (to - from)(10 x^3 - 15 x^4 + 6 x^5), x = (t - start)/duration.
    Quintic {
        from: f64,
        to: f64,
        #[serde(default)]
        start: f64,
        duration: f64,
    },
    /// offset + amplitude sin(2 pi frequency t).
    Sine {
        #[serde(default)]
        offset: f64,
        amplitude: f64,
        frequency: f64,
    },
    Constant {
        value: f64,
    },
}

impl Trajectory {
    pub fn position(&self, t: f64) -> f64 {
        match *self {
            Trajectory::Quintic {
                from,
                to,
                start,
                duration,
            } => {
                let x = ((t - start) / duration).clamp(0.0, 1.0);
                from + (to - from) * x * x * x * (10.0 - 15.0 * x + 6.0 * x * x)
            }
            Trajectory::Sine {
                offset,
                amplitude,
                frequency,
            } => offset + amplitude * (std::f64::consts::TAU * frequency * t).sin(),
            Trajectory::Constant { value } => value,
        }
    }

    pub fn velocity(&self, t: f64) -> f64 {
        match *self {
            Trajectory::Quintic {
                from,
                to,
                start,
                duration,
            } => {
                let x = (t - start) / duration;
                if !(0.0..=1.0).contains(&x) {
                    return 0.0;
                }
                (to - from) / duration * 30.0 * x * x * (1.0 - x) * (1.0 - x)
            }
            Trajectory::Sine {
                amplitude,
                frequency,
                ..
            } => {
                let w = std::f64::consts::TAU * frequency;
                amplitude * w * (w * t).cos()
            }
            Trajectory::Constant { .. } => 0.0,
        }
    }

    pub fn acceleration(&self, t: f64) -> f64 {
        match *self {
            Trajectory::Quintic {
                from,
                to,
                start,
                duration,
            } => {
                let x = (t - start) / duration;
                if !(0.0..=1.0).contains(&x) {
                    return 0.0;
                }
                (to - from) / (duration * duration) * 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
            }
            Trajectory::Sine {
                amplitude,
                frequency,
                ..
            } => {
                let w = std::f64::consts::TAU * frequency;
                -amplitude * w * w * (w * t).sin()
            }
            Trajectory::Constant { .. } => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives(traj: Trajectory) {
        let e = 1e-6;
        for i in 0..50 {
            let t = 0.013 + i as f64 * 0.047;
            let v = (traj.position(t + e) - traj.position(t - e)) / (2.0 * e);
            let a = (traj.velocity(t + e) - traj.velocity(t - e)) / (2.0 * e);
            assert!((v - traj.velocity(t)).abs() < 1e-6, "velocity at {t}");
            assert!(
                (a - traj.acceleration(t)).abs() < 1e-5,
                "acceleration at {t}"
            );
        }
    }

    #[test]
    fn quintic_is_rest_to_rest_with_consistent_derivatives() {
        let q = Trajectory::Quintic {
            from: 0.0,
            to: 0.2,
            start: 0.0,
            duration: 2.0,
        };
        assert_eq!(q.position(0.0), 0.0);
        assert!((q.position(2.0) - 0.2).abs() < 1e-15);
        assert_eq!(q.position(5.0), 0.2);
        assert!((q.position(1.0) - 0.1).abs() < 1e-15);
        assert_eq!(q.velocity(0.0), 0.0);
        assert_eq!(q.velocity(3.0), 0.0);
        check_derivatives(q);
    }

    #[test]
    fn sine_derivatives_are_consistent() {
        check_derivatives(Trajectory::Sine {
            offset: 0.1,
            amplitude: 0.3,
            frequency: 0.5,
        });
    }
}
