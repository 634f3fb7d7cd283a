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
    /// Rest to rest with `order` = r vanishing derivatives at both ends:
    /// from + (to - from) S_r(x), S_r of degree 2r + 1 (r = 2 is the quintic,
    /// r = 4 is 126x^5 - 420x^6 + 540x^7 - 315x^8 + 70x^9). A non-collocated
    /// task needs z_d smooth up to its relative degree.
    Smooth {
        from: f64,
        to: f64,
        #[serde(default)]
        start: f64,
        duration: f64,
        order: u32,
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

/// Highest `order` of a smooth trajectory (degree 2r + 1 = 21).
pub const MAX_SMOOTH_ORDER: u32 = 10;

/// Monomial coefficients of S_r(x) = x^(r+1) sum_k binom(r+k, k) (1-x)^k.
fn smoothstep_coefficients(r: u32) -> [f64; 2 * MAX_SMOOTH_ORDER as usize + 2] {
    let binomial =
        |n: u32, k: u32| -> f64 { (0..k).fold(1.0, |b, i| b * (n - i) as f64 / (i + 1) as f64) };
    let mut c = [0.0; 2 * MAX_SMOOTH_ORDER as usize + 2];
    let r = r.min(MAX_SMOOTH_ORDER);
    for k in 0..=r {
        for i in 0..=k {
            let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
            c[(r + 1 + i) as usize] += binomial(r + k, k) * binomial(k, i) * sign;
        }
    }
    c
}

/// The `derivative`-th derivative of S_r at x in [0, 1].
fn smoothstep(r: u32, derivative: u32, x: f64) -> f64 {
    let c = smoothstep_coefficients(r);
    let mut value = 0.0;
    for j in (derivative as usize..c.len()).rev() {
        let falling: f64 = (0..derivative).map(|i| (j - i as usize) as f64).product();
        value = value * x + c[j] * falling;
    }
    // Horner above ran over powers j - derivative.
    value
}

impl Trajectory {
    /// The `derivative`-th time derivative of a smooth trajectory (0 outside the move).
    fn smooth(
        from: f64,
        to: f64,
        start: f64,
        duration: f64,
        order: u32,
        derivative: u32,
        t: f64,
    ) -> f64 {
        let x = (t - start) / duration;
        if derivative == 0 {
            return from + (to - from) * smoothstep(order, 0, x.clamp(0.0, 1.0));
        }
        if !(0.0..=1.0).contains(&x) {
            return 0.0;
        }
        (to - from) / duration.powi(derivative as i32) * smoothstep(order, derivative, x)
    }

    /// The `k`-th time derivative z_d^(k)(t) (k = 0 is the position). A
    /// quintic is the smooth trajectory of order 2. At a rest-to-rest
    /// trajectory's ends the derivatives above its order jump; there the
    /// value is the one inside the move (on [start, start + duration]).
    pub fn derivative(&self, k: u32, t: f64) -> f64 {
        match *self {
            Trajectory::Quintic {
                from,
                to,
                start,
                duration,
            } => Self::smooth(from, to, start, duration, 2, k, t),
            Trajectory::Smooth {
                from,
                to,
                start,
                duration,
                order,
            } => Self::smooth(from, to, start, duration, order, k, t),
            Trajectory::Sine {
                offset,
                amplitude,
                frequency,
            } => {
                let w = std::f64::consts::TAU * frequency;
                // d^k/dt^k sin(w t) = w^k sin(w t + k pi/2).
                let phase = w * t + k as f64 * std::f64::consts::FRAC_PI_2;
                let base = if k == 0 { offset } else { 0.0 };
                base + amplitude * w.powi(k as i32) * phase.sin()
            }
            Trajectory::Constant { value } => {
                if k == 0 {
                    value
                } else {
                    0.0
                }
            }
        }
    }

    /// How many time derivatives of z_d are continuous for all t: r for a
    /// rest-to-rest trajectory of order r (its derivative r + 1 jumps at
    /// both ends; a quintic's r = 2: its jerk jumps), None for a sine or a
    /// constant (all of them).
    pub fn continuous_derivatives(&self) -> Option<u32> {
        match *self {
            Trajectory::Quintic { .. } => Some(2),
            Trajectory::Smooth { order, .. } => Some(order),
            Trajectory::Sine { .. } | Trajectory::Constant { .. } => None,
        }
    }

    /// The largest jump of the first discontinuous derivative (number
    /// `continuous_derivatives() + 1`) of a rest-to-rest trajectory, at its
    /// start or its end (0 outside the move, the value inside it at the ends).
    pub fn first_jump(&self) -> Option<(u32, f64)> {
        let r = self.continuous_derivatives()?;
        let (start, duration) = match *self {
            Trajectory::Quintic {
                start, duration, ..
            }
            | Trajectory::Smooth {
                start, duration, ..
            } => (start, duration),
            _ => return None,
        };
        let jump = self
            .derivative(r + 1, start)
            .abs()
            .max(self.derivative(r + 1, start + duration).abs());
        Some((r + 1, jump))
    }

    pub fn position(&self, t: f64) -> f64 {
        match *self {
            Trajectory::Smooth {
                from,
                to,
                start,
                duration,
                order,
            } => Self::smooth(from, to, start, duration, order, 0, t),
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
            Trajectory::Smooth {
                from,
                to,
                start,
                duration,
                order,
            } => Self::smooth(from, to, start, duration, order, 1, t),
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
            Trajectory::Smooth {
                from,
                to,
                start,
                duration,
                order,
            } => Self::smooth(from, to, start, duration, order, 2, t),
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
    fn smooth_order_two_is_the_quintic_and_order_four_the_nonic() {
        let (from, to, start, duration) = (0.1, 0.9, 0.5, 3.0);
        let quintic = Trajectory::Quintic {
            from,
            to,
            start,
            duration,
        };
        let smooth = |order| Trajectory::Smooth {
            from,
            to,
            start,
            duration,
            order,
        };
        for i in 0..=40 {
            let t = start - 0.2 + i as f64 * 0.09;
            for (a, b) in [
                (quintic.position(t), smooth(2).position(t)),
                (quintic.velocity(t), smooth(2).velocity(t)),
                (quintic.acceleration(t), smooth(2).acceleration(t)),
            ] {
                assert!((a - b).abs() < 1e-12, "t = {t}: {a} vs {b}");
            }
            let x = ((t - start) / duration).clamp(0.0, 1.0);
            let nonic = 126.0 * x.powi(5) - 420.0 * x.powi(6) + 540.0 * x.powi(7)
                - 315.0 * x.powi(8)
                + 70.0 * x.powi(9);
            assert!((smooth(4).position(t) - (from + (to - from) * nonic)).abs() < 1e-12);
        }
        for order in 1..=MAX_SMOOTH_ORDER {
            check_derivatives(smooth(order));
            let s = smooth(order);
            assert!(
                (s.position(start + duration) - to).abs() < 1e-12,
                "order {order}"
            );
            // r vanishing derivatives at both ends: S_r^(k)(0) = S_r^(k)(1) = 0 for 1 <= k <= r.
            for k in 1..=order {
                for x in [0.0, 1.0] {
                    assert!(
                        smoothstep(order, k, x).abs() < 1e-6,
                        "order {order}, derivative {k} at {x}"
                    );
                }
            }
            assert!(
                smoothstep(order, order + 1, 0.0).abs() > 1e-3,
                "order {order} is not smoother than r"
            );
        }
    }

    #[test]
    fn higher_derivatives_are_consistent_and_the_first_jump_is_after_the_order() {
        let quintic = Trajectory::Quintic {
            from: 0.0,
            to: 1.0,
            start: 0.5,
            duration: 4.0,
        };
        let cases = [
            quintic,
            Trajectory::Smooth {
                from: 0.2,
                to: -0.4,
                start: 0.0,
                duration: 3.0,
                order: 5,
            },
            Trajectory::Sine {
                offset: 0.1,
                amplitude: 0.3,
                frequency: 0.7,
            },
        ];
        let e = 1e-5;
        for traj in cases {
            assert!((traj.derivative(0, 1.3) - traj.position(1.3)).abs() < 1e-12);
            assert!((traj.derivative(1, 1.3) - traj.velocity(1.3)).abs() < 1e-12);
            assert!((traj.derivative(2, 1.3) - traj.acceleration(1.3)).abs() < 1e-12);
            for k in 1..6 {
                for t in [0.9, 1.7, 2.6] {
                    let fd =
                        (traj.derivative(k - 1, t + e) - traj.derivative(k - 1, t - e)) / (2.0 * e);
                    let exact = traj.derivative(k, t);
                    assert!(
                        (fd - exact).abs() < 1e-5 * (1.0 + exact.abs()),
                        "{traj:?} derivative {k} at {t}: {fd} vs {exact}"
                    );
                }
            }
        }
        // The quintic's jerk jumps by 60 (to - from) / T^3 at both ends.
        assert_eq!(quintic.continuous_derivatives(), Some(2));
        let (k, jump) = quintic.first_jump().expect("rest to rest");
        assert_eq!(k, 3);
        assert!((jump - 60.0 / 64.0).abs() < 1e-12, "{jump}");
        assert_eq!(quintic.derivative(3, 0.4), 0.0);
        assert_eq!(cases[2].continuous_derivatives(), None);
        assert_eq!(cases[2].first_jump(), None);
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
