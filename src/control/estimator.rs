//! What the controller is given instead of the raw measurement (method §19): the measurement
//! predicted over the vision latency with the commands sent since the image was taken, and, if
//! asked, filtered by a Kalman filter on h13, h33 and ψ that uses the robot's model.
//!
//! **The output model.** With u = h13/αx, a unicycle under (v, ω) moves the outputs by
//! u̇ = ω h33 and ḣ33 = (nz/d) v − ω u (method §4 differentiated with ẋ = −v sin φ,
//! ż = v cos φ, φ̇ = ω: the decoupling of method §7), linear in (u, h33) for a known command.
//! Over Δ at a constant command, with θ = ωΔ, exactly:
//! u' = u cos θ + h33 sin θ + k v (1 − cos θ)/ω, h33' = −u sin θ + h33 cos θ + k v sin θ/ω
//! (k = nz/d). ψ, the direction of the line of sight, moves by ψ̇ = −v sin(φ − ψ)/ρ; φ − ψ and
//! ρ follow from (u, h33), ψ and k (see [`psi_rate`]).

use std::collections::VecDeque;

use nalgebra::{Matrix2, Vector2};
use serde::Serialize;

use super::law::LawModel;
use crate::measurement::Measurement;
use crate::robot::Command;

/// How the controller's input is estimated from the measurements.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimatorConfig {
    /// Predict the measurement from the image's time to the command's with the commands sent.
    pub predict: bool,
    /// The Kalman filter's noise model, if the measurements are filtered.
    pub filter: Option<FilterNoise>,
}

impl Default for EstimatorConfig {
    /// Prediction on, no filter.
    fn default() -> Self {
        EstimatorConfig {
            predict: true,
            filter: None,
        }
    }
}

/// The Kalman filter's noise: standard deviations of a measurement and of the model's drift
/// per √s (what the model leaves out: a wrong nz/d, wheel slip); and its innovation gate, which
/// refuses a measurement too far from the prediction to be noise (a frame whose consensus is of
/// another plane, a ψ from a poor F).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FilterNoise {
    /// σ of a measured h13, px.
    pub h13_px: f64,
    /// σ of a measured h33.
    pub h33: f64,
    /// σ of a measured ψ, rad.
    pub psi: f64,
    /// Drift of h13 per √s, px.
    pub drift_h13_px: f64,
    /// Drift of h33 per √s.
    pub drift_h33: f64,
    /// Drift of ψ per √s, rad.
    pub drift_psi: f64,
    /// The gate: a measurement of (h13, h33) whose Mahalanobis distance from the prediction
    /// (under the prediction's covariance plus the measurement's) exceeds this is refused, and
    /// the prediction stands in for it; so is a ψ this many standard deviations off, from
    /// [`PSI_GATE_MIN_DISTANCE_M`] out. 0: no gate.
    pub gate: f64,
    /// After refusing for this long without a break, s, the filter starts again from the
    /// measurement (the prediction, not the images, may be what went wrong); (h13, h33) and ψ
    /// each on their own.
    pub gate_reset_s: f64,
}

impl Default for FilterNoise {
    /// What the image loop measures (RMS against the truth, BENCHMARKS.md: about 0.15 px,
    /// 0.007, 0.3°), with drifts of 1 px, 0.002 and 0.1° per √s; the gate at 4 σ, reset after
    /// 1 s of refusals.
    fn default() -> Self {
        FilterNoise {
            h13_px: 0.5,
            h33: 0.01,
            psi: 0.3f64.to_radians(),
            drift_h13_px: 1.0,
            drift_h33: 0.002,
            drift_psi: 0.1f64.to_radians(),
            gate: 4.0,
            gate_reset_s: 1.0,
        }
    }
}

/// The outputs the model moves: u = h13/αx, h33, and ψ where known.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outputs {
    /// h13/αx.
    pub u: f64,
    /// h33.
    pub h33: f64,
    /// ψ, rad.
    pub psi: Option<f64>,
}

/// Closest to the target, m, at which ψ is still moved by the model (nearer, the line of
/// sight turns as fast as the robot passes it and ψ is left as measured).
pub const PSI_MODEL_MIN_DISTANCE_M: f64 = 0.05;

/// Longest step of ψ's integration, s.
pub const PSI_STEP_S: f64 = 0.01;

/// ψ̇ = −v sin(φ − ψ)/ρ from the outputs: with (u, h33) = r (sin θ, cos θ) the line of sight's
/// condition x/(−z) = tan ψ reads r sin(θ − (φ − ψ)) = sin ψ, which gives φ − ψ; then
/// A = u sin φ + h33 cos φ = 1 + k z and B = u cos φ − h33 sin φ = k x give ρ. `None` where ρ
/// is below [`PSI_MODEL_MIN_DISTANCE_M`] or the outputs admit no line of sight.
pub fn psi_rate(o: &Outputs, v: f64, k: f64) -> Option<f64> {
    let (beta, rho) = line_of_sight(o, k)?;
    (rho >= PSI_MODEL_MIN_DISTANCE_M).then(|| -v * beta.sin() / rho)
}

/// φ − ψ and the distance ρ to the target, m, from the outputs ([`psi_rate`]); `None` where
/// ψ is unknown or the outputs admit no line of sight.
fn line_of_sight(o: &Outputs, k: f64) -> Option<(f64, f64)> {
    let psi = o.psi?;
    let r = o.u.hypot(o.h33);
    let ratio = psi.sin() / r;
    if !(r > 0.0 && ratio.abs() <= 1.0) {
        return None;
    }
    let beta = o.u.atan2(o.h33) - ratio.asin();
    let phi = psi + beta;
    let (s, c) = phi.sin_cos();
    let a = o.u * s + o.h33 * c;
    let b = o.u * c - o.h33 * s;
    let rho = b.hypot(a - 1.0) / k.abs();
    rho.is_finite().then_some((beta, rho))
}

/// Closest to the target, m, at which a measured ψ is gated: five times the distance below
/// which the model stops moving ψ ([`PSI_MODEL_MIN_DISTANCE_M`]), where ψ turns slowly enough
/// for the model to follow it.
pub const PSI_GATE_MIN_DISTANCE_M: f64 = 5.0 * PSI_MODEL_MIN_DISTANCE_M;

/// The outputs after `dt` seconds under the constant command `cmd` (the exact solution for u and
/// h33, ψ by steps of at most [`PSI_STEP_S`]).
pub fn propagate(o: &Outputs, cmd: &Command, dt: f64, k: f64) -> Outputs {
    if dt <= 0.0 {
        return *o;
    }
    let steps = (dt / PSI_STEP_S).ceil().max(1.0) as usize;
    let h = dt / steps as f64;
    let mut x = *o;
    for _ in 0..steps {
        let rate = psi_rate(&x, cmd.v, k);
        let th = cmd.omega * h;
        let (s, c) = th.sin_cos();
        // (1 − cos θ)/ω and sin θ/ω, without dividing by a small ω.
        let (one_minus_cos, sin_over) = if th.abs() < 1e-4 {
            (cmd.omega * h * h / 2.0, h * (1.0 - th * th / 6.0))
        } else {
            ((1.0 - c) / cmd.omega, s / cmd.omega)
        };
        let kv = k * cmd.v;
        let u = x.u * c + x.h33 * s + kv * one_minus_cos;
        let h33 = -x.u * s + x.h33 * c + kv * sin_over;
        x = Outputs {
            u,
            h33,
            psi: x.psi.map(|p| p + rate.unwrap_or(0.0) * h),
        };
    }
    x
}

/// The commands in force, each from its time on, kept as far back as the oldest image that
/// may still come.
#[derive(Debug, Clone, Default)]
struct CommandLog {
    entries: VecDeque<(f64, Command)>,
}

impl CommandLog {
    fn push(&mut self, t: f64, cmd: Command) {
        if let Some(&(_, last)) = self.entries.back() {
            if last == cmd {
                return;
            }
        }
        self.entries.push_back((t, cmd));
    }

    /// Only the command in force now (nothing older is needed).
    fn keep_last(&mut self, t: f64, cmd: Command) {
        match self.entries.len() {
            1 => self.entries[0] = (t, cmd),
            _ => {
                self.entries.clear();
                self.entries.push_back((t, cmd));
            }
        }
    }

    /// Forgets what was in force only before `t`.
    fn forget_before(&mut self, t: f64) {
        while self.entries.len() > 1 && self.entries[1].0 <= t {
            self.entries.pop_front();
        }
    }

    /// The commands in force from time `from` to `to`, each with how long (before the first
    /// entry, the robot stood).
    fn segments(&self, from: f64, to: f64) -> Vec<(Command, f64)> {
        let mut out = Vec::new();
        let mut t = from;
        let mut cmd = Command::STOP;
        for &(since, c) in &self.entries {
            if since > t {
                let end = since.min(to);
                out.push((cmd, end - t));
                t = end;
                if t >= to {
                    return out;
                }
            }
            cmd = c;
        }
        out.push((cmd, (to - t).max(0.0)));
        out
    }

    /// The outputs moved from time `from` to `to` under the commands in force then.
    fn propagate(&self, o: &Outputs, from: f64, to: f64, k: f64) -> Outputs {
        self.segments(from, to)
            .iter()
            .fold(*o, |x, (cmd, dt)| propagate(&x, cmd, *dt, k))
    }

    /// The angle the robot turned from `from` to `to` under the commands in force then.
    fn turn(&self, from: f64, to: f64) -> f64 {
        self.segments(from, to)
            .iter()
            .map(|(cmd, dt)| cmd.omega * dt)
            .sum()
    }
}

/// The Kalman filter's state: the outputs at `t` and their variances (u and h33 jointly, ψ on
/// its own).
#[derive(Debug, Clone, Copy)]
struct FilterState {
    t: f64,
    x: Outputs,
    /// Covariance of (u, h33).
    p: Matrix2<f64>,
    /// Variance of ψ.
    p_psi: f64,
    /// Since when the gate has refused every measurement of (u, h33), and of ψ.
    refused_since: (Option<f64>, Option<f64>),
}

/// What the gate makes of a measurement whose squared distance from the prediction, in standard
/// deviations, is `d2`, at `t`, when it has refused every one since `since`.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Gated {
    /// Within the gate: the measurement corrects the prediction.
    Taken,
    /// Beyond it: the prediction stands, refused since the time held.
    Refused(f64),
    /// Beyond it, but refused for `gate_reset_s` already: the filter starts again from it.
    Restart,
}

fn gated(d2: f64, t: f64, since: Option<f64>, noise: &FilterNoise) -> Gated {
    if noise.gate <= 0.0 || d2 <= noise.gate * noise.gate {
        return Gated::Taken;
    }
    match since {
        Some(t0) if t - t0 >= noise.gate_reset_s - 1e-9 => Gated::Restart,
        Some(t0) => Gated::Refused(t0),
        None => Gated::Refused(t),
    }
}

/// What the filter's innovation gate did over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct GateTally {
    /// Measurements of (h13, h33) refused (the prediction stood for them).
    pub refused: usize,
    /// Measurements of ψ refused.
    pub refused_psi: usize,
    /// Times the filter started again from a measurement after refusing for the reset time.
    pub restarts: usize,
}

/// The estimator: the command log, and the filter's state if filtering.
#[derive(Debug, Clone)]
pub struct Estimator {
    config: EstimatorConfig,
    model: LawModel,
    log: CommandLog,
    state: Option<FilterState>,
    gate: GateTally,
    /// The largest latency (now − stamp) seen, s: how far back the log must reach.
    latency: f64,
}

impl Estimator {
    /// An estimator for `config` with the controller's model (αx, nz/d).
    pub fn new(config: EstimatorConfig, model: LawModel) -> Self {
        Estimator {
            config,
            model,
            log: CommandLog::default(),
            state: None,
            gate: GateTally::default(),
            latency: 0.0,
        }
    }

    /// What the innovation gate has done so far.
    pub fn gate_tally(&self) -> GateTally {
        self.gate
    }

    /// Whether it changes anything: a filter, or a prediction over a latency.
    #[inline(always)]
    pub fn acts(&self, now: f64, stamp: f64) -> bool {
        self.config.filter.is_some() || (self.config.predict && now > stamp)
    }

    /// The command in force from `t` on.
    #[inline(always)]
    pub fn commanded(&mut self, t: f64, cmd: Command) {
        if self.config.filter.is_none() && self.latency == 0.0 {
            // Nothing is predicted: the log needs no past.
            self.log.keep_last(t, cmd);
        } else {
            self.log.push(t, cmd);
            let oldest = self
                .state
                .map_or(t - self.latency, |s| s.t.min(t - self.latency));
            self.log.forget_before(oldest - self.latency);
        }
    }

    /// The measurement `m` of an image taken at `stamp`, filtered (if asked) and predicted to
    /// `now` (if asked).
    pub fn estimate(&mut self, now: f64, stamp: f64, m: &Measurement) -> Measurement {
        let ax = self.model.alpha_x;
        let k = self.model.nz_over_d;
        let measured = Outputs {
            u: m.h[(0, 2)] / ax,
            h33: m.h[(2, 2)],
            psi: m.psi,
        };
        let at_stamp = match self.config.filter {
            None => measured,
            Some(noise) => self.filter(stamp, &measured, &noise),
        };
        let out = if self.config.predict && now > stamp {
            self.latency = self.latency.max(now - stamp);
            self.log.propagate(&at_stamp, stamp, now, k)
        } else {
            at_stamp
        };
        let mut m = m.clone();
        m.h[(0, 2)] = out.u * ax;
        m.h[(2, 2)] = out.h33;
        m.psi = out.psi;
        m
    }

    /// One predict–correct step of the filter to the measurement at `t`.
    fn filter(&mut self, t: f64, z: &Outputs, noise: &FilterNoise) -> Outputs {
        let ax = self.model.alpha_x;
        let r = Matrix2::from_diagonal(&Vector2::new(
            (noise.h13_px / ax).powi(2),
            noise.h33.powi(2),
        ));
        let r_psi = noise.psi.powi(2);
        let Some(s) = self.state.filter(|s| t >= s.t) else {
            self.state = Some(FilterState {
                t,
                x: *z,
                p: r,
                p_psi: r_psi,
                refused_since: (None, None),
            });
            return *z;
        };
        // Predict: the outputs by the model; the covariance turned with them (over a step the
        // map of (u, h33) is a rotation by the robot's turn plus the command's part), plus the
        // drift.
        let dt = t - s.t;
        let predicted = self.log.propagate(&s.x, s.t, t, self.model.nz_over_d);
        let (sn, cs) = self.log.turn(s.t, t).sin_cos();
        let f = Matrix2::new(cs, sn, -sn, cs);
        let q = Matrix2::from_diagonal(&Vector2::new(
            (noise.drift_h13_px / ax).powi(2),
            noise.drift_h33.powi(2),
        ));
        let p = f * s.p * f.transpose() + q * dt;
        let p_psi = s.p_psi + noise.drift_psi.powi(2) * dt;
        // Correct with the measurement (H = I): K = P (P + R)⁻¹, x += K (z − x), P = (I − K) P,
        // if the innovation y = z − x passes the gate (yᵀ (P + R)⁻¹ y within its square).
        let s_inv = (p + r).try_inverse().unwrap_or_else(Matrix2::zeros);
        let y = Vector2::new(z.u - predicted.u, z.h33 - predicted.h33);
        let (x, p, since_uv) = match gated(y.dot(&(s_inv * y)), t, s.refused_since.0, noise) {
            Gated::Taken => {
                let gain = p * s_inv;
                (
                    Vector2::new(predicted.u, predicted.h33) + gain * y,
                    (Matrix2::identity() - gain) * p,
                    None,
                )
            }
            Gated::Refused(t0) => {
                self.gate.refused += 1;
                (Vector2::new(predicted.u, predicted.h33), p, Some(t0))
            }
            Gated::Restart => {
                self.gate.restarts += 1;
                (Vector2::new(z.u, z.h33), r, None)
            }
        };
        let (psi, p_psi, since_psi) = match (predicted.psi, z.psi) {
            (Some(pp), Some(zp)) => {
                // Gated only from PSI_GATE_MIN_DISTANCE_M out: nearer, the model leaves ψ as
                // measured while it turns fastest, and a gate refuses the true ψ
                // (BENCHMARKS.md).
                let far = line_of_sight(&predicted, self.model.nz_over_d)
                    .is_some_and(|(_, rho)| rho >= PSI_GATE_MIN_DISTANCE_M);
                let d2 = (zp - pp).powi(2) / (p_psi + r_psi);
                let verdict = if far {
                    gated(d2, t, s.refused_since.1, noise)
                } else {
                    Gated::Taken
                };
                match verdict {
                    Gated::Taken => {
                        let g = p_psi / (p_psi + r_psi);
                        (Some(pp + g * (zp - pp)), p_psi * (1.0 - g), None)
                    }
                    Gated::Refused(t0) => {
                        self.gate.refused_psi += 1;
                        (Some(pp), p_psi, Some(t0))
                    }
                    Gated::Restart => {
                        self.gate.restarts += 1;
                        (Some(zp), r_psi, None)
                    }
                }
            }
            (None, Some(zp)) => (Some(zp), r_psi, None),
            // ψ undetermined in this image: the model's, as the hold of the trajectories would.
            (pp, None) => (pp, p_psi, s.refused_since.1),
        };
        let state = FilterState {
            t,
            x: Outputs {
                u: x.x,
                h33: x.y,
                psi,
            },
            p,
            p_psi,
            refused_since: (since_uv, since_psi),
        };
        self.state = Some(state);
        state.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::geometry::Plane;
    use crate::measurement::AnalyticSensor;
    use crate::pose::Pose;
    use crate::robot::step;

    fn outputs(m: &Measurement, ax: f64) -> Outputs {
        Outputs {
            u: m.h[(0, 2)] / ax,
            h33: m.h[(2, 2)],
            psi: m.psi,
        }
    }

    /// The model against an independent computation: the analytic measurement at the pose the
    /// unicycle reaches under the command, for turns, drives and arcs.
    #[test]
    fn propagation_is_the_measurement_of_the_moved_robot() {
        let cam = Camera::seed();
        let sensor = AnalyticSensor::new(cam, Plane::seed(), cam, None);
        let k = Plane::seed().nz_over_d();
        for (start, cmd) in [
            (
                Pose::from_degrees(-2.0, -8.0, 5.0),
                Command { v: 0.4, omega: 0.0 },
            ),
            (
                Pose::from_degrees(1.5, -6.0, -10.0),
                Command { v: 0.0, omega: 0.3 },
            ),
            (
                Pose::from_degrees(3.0, -12.0, 20.0),
                Command {
                    v: 0.5,
                    omega: -0.2,
                },
            ),
            (
                Pose::from_degrees(-0.5, -2.0, 2.0),
                Command {
                    v: 0.3,
                    omega: 1e-6,
                },
            ),
        ] {
            let m0 = sensor.exact(&start).unwrap();
            for dt in [0.01, 0.1, 0.5] {
                let moved = step(&start, &cmd, dt);
                let truth = outputs(&sensor.exact(&moved).unwrap(), cam.alpha_x);
                let p = propagate(&outputs(&m0, cam.alpha_x), &cmd, dt, k);
                assert!((p.u - truth.u).abs() < 1e-9, "{start:?} {cmd:?} {dt}: u");
                assert!(
                    (p.h33 - truth.h33).abs() < 1e-9,
                    "{start:?} {cmd:?} {dt}: h33"
                );
                let dpsi = (p.psi.unwrap() - truth.psi.unwrap()).abs();
                assert!(
                    dpsi < 1e-4 * dt.max(0.01),
                    "{start:?} {cmd:?} {dt}: ψ off by {dpsi}"
                );
            }
        }
    }

    /// The command log moves the outputs through a change of command as two propagations do.
    #[test]
    fn the_log_propagates_piecewise() {
        let k = -0.1;
        let o = Outputs {
            u: 0.2,
            h33: 1.5,
            psi: Some(0.1),
        };
        let (a, b) = (
            Command { v: 0.3, omega: 0.1 },
            Command {
                v: 0.1,
                omega: -0.2,
            },
        );
        let mut log = CommandLog::default();
        log.push(0.0, a);
        log.push(1.0, b);
        let direct = propagate(&propagate(&o, &a, 0.4, k), &b, 0.3, k);
        let via = log.propagate(&o, 0.6, 1.3, k);
        assert!((direct.u - via.u).abs() < 1e-12 && (direct.h33 - via.h33).abs() < 1e-12);
        // Before the first command the robot stood.
        let still = log.propagate(&o, -1.0, 0.0, k);
        assert_eq!((still.u, still.h33), (o.u, o.h33));
    }

    /// Filtering a standing robot's noisy measurements: the estimate's error is well below the
    /// measurement's (σ/√n for a model without drift).
    #[test]
    fn the_filter_averages_noise_out() {
        let noise = FilterNoise {
            h13_px: 2.0,
            h33: 0.05,
            psi: 0.01,
            drift_h13_px: 0.0,
            drift_h33: 0.0,
            drift_psi: 0.0,
            ..FilterNoise::default()
        };
        let mut e = still_filter(noise);
        let mut rng = crate::rng::Rng::new(5);
        let truth = (40.0, 1.3, 0.2);
        let mut last = None;
        for i in 0..400 {
            let t = 0.1 * i as f64;
            let m = measured(
                truth.0 + noise.h13_px * rng.gaussian(),
                truth.1 + noise.h33 * rng.gaussian(),
                truth.2 + noise.psi * rng.gaussian(),
            );
            last = Some(e.estimate(t, t, &m));
        }
        let m = last.unwrap();
        assert!((m.h[(0, 2)] - truth.0).abs() < 0.5, "{}", m.h[(0, 2)]);
        assert!((m.h[(2, 2)] - truth.1).abs() < 0.0125, "{}", m.h[(2, 2)]);
        assert!((m.psi.unwrap() - truth.2).abs() < 0.0025);
    }

    /// A filter with `noise` for a robot that stands still (αx = 800 px, nz/d = −0.1 /m).
    fn still_filter(noise: FilterNoise) -> Estimator {
        let model = LawModel {
            alpha_x: 800.0,
            nz_over_d: -0.1,
        };
        let config = EstimatorConfig {
            predict: true,
            filter: Some(noise),
        };
        let mut e = Estimator::new(config, model);
        e.commanded(0.0, Command::STOP);
        e
    }

    /// A measurement of h13 (px), h33 and ψ (rad), the rest of H the identity.
    fn measured(h13: f64, h33: f64, psi: f64) -> Measurement {
        let mut h = nalgebra::Matrix3::identity();
        h[(0, 2)] = h13;
        h[(2, 2)] = h33;
        Measurement {
            h,
            e_target: None,
            e_current: None,
            psi: Some(psi),
            plane_margin: None,
        }
    }

    /// A measurement of (h13, h33) far from the prediction is refused, one that persists past
    /// the reset time is taken whole, and without the gate the same measurement pulls the
    /// estimate.
    #[test]
    fn the_gate_refuses_a_stray_measurement_and_takes_a_lasting_one() {
        let run = |gate: f64, strays: usize| {
            let mut e = still_filter(FilterNoise {
                gate,
                gate_reset_s: 1.0,
                ..FilterNoise::default()
            });
            let mut out = Vec::new();
            for i in 0..30 {
                let t = 0.2 * i as f64;
                // From frame 10 on, `strays` frames of another plane (h33 25 % off, h13 40 px
                // off) with a ψ 5° off; the truth again after them.
                let m = if (10..10 + strays).contains(&i) {
                    measured(60.0, 1.625, 0.2 + 5f64.to_radians())
                } else {
                    measured(20.0, 1.3, 0.2)
                };
                out.push(e.estimate(t, t, &m));
            }
            (out, e.gate_tally())
        };
        // One stray frame: refused with the gate; without it, a pull of a tenth of its error.
        let ((gated, one), (open, none)) = (run(4.0, 1), run(0.0, 1));
        assert_eq!(
            (one, none),
            (
                GateTally {
                    refused: 1,
                    refused_psi: 1,
                    restarts: 0
                },
                GateTally::default()
            )
        );
        let (g, o) = (&gated[10], &open[10]);
        assert!((g.h[(2, 2)] - 1.3).abs() < 1e-9, "{}", g.h[(2, 2)]);
        assert!((g.h[(0, 2)] - 20.0).abs() < 1e-9, "{}", g.h[(0, 2)]);
        assert!((o.h[(2, 2)] - 1.3).abs() > 0.03, "{}", o.h[(2, 2)]);
        assert!((o.h[(0, 2)] - 20.0).abs() > 4.0, "{}", o.h[(0, 2)]);
        assert!((g.psi.unwrap() - 0.2).abs() < 1e-9, "{:?}", g.psi);
        assert!(
            (o.psi.unwrap() - 0.2).abs() > 0.5f64.to_radians(),
            "{:?}",
            o.psi
        );
        // Strays that last 2 s (frames 10–19): refused for the first second (frames 10–14),
        // taken whole at 1 s; then the truth, refused for a second as well, taken at frame 25.
        let (lasting, tally) = run(4.0, 10);
        assert_eq!(
            tally,
            GateTally {
                refused: 10,
                refused_psi: 10,
                restarts: 4
            }
        );
        let h33 = |i: usize| lasting[i].h[(2, 2)];
        for i in (10..15).chain(25..30) {
            assert!((h33(i) - 1.3).abs() < 1e-9, "frame {i}: {}", h33(i));
        }
        for i in 15..25 {
            assert!((h33(i) - 1.625).abs() < 1e-9, "frame {i}: {}", h33(i));
        }
        assert!((lasting[15].h[(0, 2)] - 60.0).abs() < 1e-9);
    }

    /// Within [`PSI_GATE_MIN_DISTANCE_M`] of the target a ψ far off is taken, not refused: the
    /// model no longer follows ψ there.
    #[test]
    fn near_the_target_psi_is_not_gated() {
        // The robot 0.1 m to the side and 0.05 m short of the target, facing it (nz/d = −0.1):
        // u = k x, h33 = 1 + k z, tan ψ = x / (−z); ρ = 0.11 m.
        let (u, h33, psi) = (-0.01, 1.005, 0.1f64.atan2(0.05));
        let mut e = still_filter(FilterNoise::default());
        let truth = measured(800.0 * u, h33, psi);
        for i in 0..10 {
            e.estimate(0.2 * i as f64, 0.2 * i as f64, &truth);
        }
        let off = measured(800.0 * u, h33, psi + 5f64.to_radians());
        let m = e.estimate(2.0, 2.0, &off);
        assert!(
            (m.psi.unwrap() - psi).abs() > 0.5f64.to_radians(),
            "{:?}",
            m.psi
        );
        assert_eq!(e.gate_tally(), GateTally::default());
    }
}
