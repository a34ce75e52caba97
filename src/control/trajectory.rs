//! Desired trajectories of the outputs h13 and h33 (method §9, thesis §5.3.3, following
//! Sagüés and López-Nicolás).

use serde::Serialize;

use crate::measurement::Measurement;

/// Smallest |ψ| by which the seed's trajectory may divide (method §12: ψ(0) = 0 is a division by
/// zero in case 1).
pub const PSI_MIN: f64 = 1e-9;

/// Desired values of the outputs and their time derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Desired {
    /// h13ᵈ.
    pub h13: f64,
    /// ḣ13ᵈ, 1/s.
    pub h13_dot: f64,
    /// h33ᵈ.
    pub h33: f64,
    /// ḣ33ᵈ, 1/s.
    pub h33_dot: f64,
}

impl Desired {
    /// The goal: h13ᵈ = 0, h33ᵈ = 1, at rest.
    pub const GOAL: Desired = Desired {
        h13: 0.0,
        h13_dot: 0.0,
        h33: 1.0,
        h33_dot: 0.0,
    };

    /// Whether all four values are finite.
    pub fn is_finite(&self) -> bool {
        [self.h13, self.h13_dot, self.h33, self.h33_dot]
            .iter()
            .all(|v| v.is_finite())
    }
}

/// The seed's case test on the signs of the epipoles at the start (method §9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Case {
    /// e_cx(0)·e_tx(0) ≤ 0: h13ᵈ follows ψ directly.
    #[serde(rename = "two-step")]
    TwoStep,
    /// e_cx(0)·e_tx(0) > 0: first turn to h13ᵈ(T1) = −(2/3) h13(0), then follow ψ.
    #[serde(rename = "three-step")]
    ThreeStep,
    /// The smooth trajectory, which has no case test.
    #[serde(rename = "smooth")]
    Smooth,
    /// A law that tracks no desired trajectory (IBVS, PBVS).
    #[serde(rename = "none")]
    NoTrajectory,
}

impl Case {
    /// The name used in summaries: `"two-step"`, `"three-step"`, `"smooth"` or `"none"`.
    pub fn name(&self) -> &'static str {
        match self {
            Case::TwoStep => "two-step",
            Case::ThreeStep => "three-step",
            Case::Smooth => "smooth",
            Case::NoTrajectory => "none",
        }
    }

    /// The case from the x coordinates of the current and target epipoles at the start.
    pub fn from_epipoles(e_cx: f64, e_tx: f64) -> Case {
        if e_cx * e_tx <= 0.0 {
            Case::TwoStep
        } else {
            Case::ThreeStep
        }
    }
}

/// Why a desired trajectory cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    /// The measurement carries no ψ (epipole undetermined) where the trajectory needs it.
    #[error("ψ is not available from the measurement at t = {t:.3} s")]
    PsiUndefined {
        /// Time of the measurement.
        t: f64,
    },
    /// The seed's trajectory divides by ψ(0) or ψ(T1) and it is zero (method §12).
    #[error(
        "ψ({at}) = {psi:.3e} is zero: the seed's ψ-proportional h13ᵈ divides by it (method §12)"
    )]
    PsiZero {
        /// "0" or "T1".
        at: &'static str,
        /// The value of ψ there.
        psi: f64,
    },
    /// The epipole x coordinates at the start are not available for the case test.
    #[error("the epipoles at the start are undetermined: the case test of method §9 needs them")]
    EpipolesUndefined,
    /// No heading reachable by turning in place puts the robot on the smooth trajectory's
    /// manifold (within ±90° of the current one).
    #[error("no heading within ±90° puts the robot on the smooth trajectory's manifold")]
    NoManifold,
    /// T1 and T2 are not 0 < T1 < T2.
    #[error("trajectory times must satisfy 0 < T1 < T2 (got T1 = {t1}, T2 = {t2})")]
    BadTimes {
        /// T1 in s.
        t1: f64,
        /// T2 in s.
        t2: f64,
    },
}

/// Which part of its plan a desired trajectory is in: its times T1 and T2 (method §9, §14) are
/// where the stage changes, on the clock the trajectory keeps (slowed by re-timing, say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Up to T1: the turn (the seed's three-step case, the smooth trajectory's turn in place).
    Turn,
    /// Up to T2: the approach.
    Approach,
    /// After T2: the desired values at (or settling to) the goal's.
    Goal,
}

/// A desired trajectory for (h13, h33), evaluated on-line from the measurements.
pub trait DesiredTrajectory: Send {
    /// The desired values and derivatives at time `t` given the measurement taken at `t`.
    /// Called once per control period with non-decreasing `t`.
    fn evaluate(&mut self, t: f64, m: &Measurement) -> Result<Desired, TrajectoryError>;

    /// Which case of method §9 the start fell into.
    fn case(&self) -> Case;

    /// Slows the trajectory's clock to `rate` ∈ (0, 1] of real time from the next evaluation on
    /// (re-timing under robot limits). Trajectories without a clock ignore it.
    fn set_rate(&mut self, _rate: f64) {}

    /// The γ of a manifold trajectory and the patch margin predicted for its path when it keeps
    /// the view, px; `None` for trajectories without one.
    fn gamma(&self) -> Option<(f64, Option<f64>)> {
        None
    }

    /// Whether the desired values have reached the goal's (h13ᵈ = 0, h33ᵈ = 1) and stay there:
    /// from then on only the feedback acts, and a robot within the arrival tolerance has arrived.
    fn finished(&self) -> bool;

    /// The stage of the last evaluation.
    fn stage(&self) -> Stage;
}

/// The seed's desired trajectories (method §9):
/// h33ᵈ(t) = (h33(0)+1)/2 + (h33(0)−1)/2 · cos(πt/T2) for t ≤ T2, 1 after; h13ᵈ by the case test:
/// two steps h13(0) ψ(t)/ψ(0) up to T2, or three steps, a cosine from h13(0) to −(2/3) h13(0)
/// up to T1 then h13(T1) ψ(t)/ψ(T1) up to T2; 0 after T2. ψ̇ is a backward difference of
/// consecutive measurements, as in the seed.
#[derive(Debug, Clone)]
pub struct SeedTrajectory {
    t1: f64,
    t2: f64,
    h13_0: f64,
    h33_0: f64,
    case: Case,
    /// (h13, ψ) at the start of the ψ-proportional phase: (h13(0), ψ(0)) in case 1, set at the
    /// first sample after T1 in case 2.
    anchor: Option<(f64, f64)>,
    psi: PsiTracker,
    /// The time of the last evaluation.
    last_t: f64,
}

/// ψ and its rate from the stream of measurements: ψ̇ by the seed's backward difference or a
/// least-squares slope over a window, and a bounded hold of the last ψ when a measurement has
/// none. Shared by the desired trajectories.
#[derive(Debug, Clone, Default)]
pub struct PsiTracker {
    /// The samples (t, ψ) the rate is taken from, oldest first: the last two for the backward
    /// difference, those within the window (and at least two) for the slope.
    history: std::collections::VecDeque<(f64, f64)>,
    /// The last two samples when the rate window is 0, newest second (`recent` of them valid):
    /// the backward difference needs no more, and no queue.
    last_two: [(f64, f64); 2],
    recent: usize,
    rate_window: f64,
    hold: f64,
}

impl PsiTracker {
    /// A tracker with a rate window and a hold time, in seconds (0, 0: the seed's behaviour).
    pub fn new(rate_window: f64, hold: f64) -> Self {
        PsiTracker {
            rate_window: rate_window.max(0.0),
            hold: hold.max(0.0),
            ..PsiTracker::default()
        }
    }

    /// Takes the measurement's ψ at time `t`; returns (ψ, ψ̇), with the last ψ and ψ̇ = 0 when
    /// the measurement has none and the hold allows, or `None`.
    pub fn update(&mut self, t: f64, psi: Option<f64>) -> Option<(f64, f64)> {
        if self.rate_window == 0.0 {
            return self.update_two_point(t, psi);
        }
        match psi {
            Some(p) => {
                if self.history.back().is_none_or(|(tp, _)| *tp < t) {
                    self.history.push_back((t, p));
                }
                while self.history.len() > 2 && t - self.history[0].0 > self.rate_window + 1e-9 {
                    self.history.pop_front();
                }
                Some((p, self.slope()))
            }
            None => match self.history.back() {
                Some(&(tl, pl)) if t - tl <= self.hold + 1e-9 => Some((pl, 0.0)),
                _ => None,
            },
        }
    }

    /// [`PsiTracker::update`] with the seed's backward difference of the last two samples.
    #[inline]
    fn update_two_point(&mut self, t: f64, psi: Option<f64>) -> Option<(f64, f64)> {
        let newest = self.last_two[1];
        match psi {
            Some(p) => {
                if self.recent == 0 || newest.0 < t {
                    self.last_two = [newest, (t, p)];
                    self.recent = (self.recent + 1).min(2);
                }
                if self.recent < 2 {
                    return Some((p, 0.0));
                }
                let [(t_prev, p_prev), (t_last, p_last)] = self.last_two;
                // The reciprocal of the time step does not wait for ψ (latency of the loop).
                let inv_dt = 1.0 / (t_last - t_prev);
                Some((p, (p_last - p_prev) * inv_dt))
            }
            None if self.recent > 0 && t - newest.0 <= self.hold + 1e-9 => Some((newest.1, 0.0)),
            None => None,
        }
    }

    /// ψ̇ as the slope of a least-squares line through the samples within the window.
    fn slope(&self) -> f64 {
        let n = self.history.len();
        if n < 2 {
            return 0.0;
        }
        let (t_last, _) = self.history[n - 1];
        let (mut m, mut st, mut sp, mut stt, mut stp) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (i, &(t, p)) in self.history.iter().enumerate() {
            if i + 2 >= n || t_last - t <= self.rate_window + 1e-9 {
                let dt = t - t_last;
                m += 1.0;
                st += dt;
                sp += p;
                stt += dt * dt;
                stp += dt * p;
            }
        }
        let den = m * stt - st * st;
        if den > 0.0 {
            (m * stp - st * sp) / den
        } else {
            0.0
        }
    }
}

impl SeedTrajectory {
    /// Builds the trajectory from the first measurement (t = 0).
    pub fn new(t1: f64, t2: f64, m0: &Measurement) -> Result<Self, TrajectoryError> {
        if !(t1 > 0.0 && t2 > t1 && t2.is_finite()) {
            return Err(TrajectoryError::BadTimes { t1, t2 });
        }
        let (e_cx, e_tx) = match (m0.e_cx(), m0.e_tx()) {
            (Some(c), Some(t)) => (c, t),
            _ => return Err(TrajectoryError::EpipolesUndefined),
        };
        let case = Case::from_epipoles(e_cx, e_tx);
        let anchor = match case {
            Case::TwoStep => {
                let psi0 = m0.psi.ok_or(TrajectoryError::PsiUndefined { t: 0.0 })?;
                if psi0.abs() < PSI_MIN {
                    return Err(TrajectoryError::PsiZero { at: "0", psi: psi0 });
                }
                Some((m0.h13(), psi0))
            }
            Case::ThreeStep | Case::Smooth | Case::NoTrajectory => None,
        };
        Ok(SeedTrajectory {
            t1,
            t2,
            h13_0: m0.h13(),
            h33_0: m0.h33(),
            case,
            anchor,
            psi: PsiTracker::default(),
            last_t: 0.0,
        })
    }

    /// How ψ̇ is estimated and how long a missing ψ may be bridged (see [`PsiTracker`]).
    pub fn set_psi_tracker(&mut self, tracker: PsiTracker) {
        self.psi = tracker;
    }

    /// h33ᵈ and ḣ33ᵈ (method §9).
    fn h33(&self, t: f64) -> (f64, f64) {
        if t > self.t2 {
            return (1.0, 0.0);
        }
        let w = std::f64::consts::PI / self.t2;
        let half = 0.5 * (self.h33_0 - 1.0);
        let (s, c) = crate::geometry::trig::sin_cos(w * t);
        (0.5 * (self.h33_0 + 1.0) + half * c, -half * w * s)
    }

    /// The first step of case 2: a cosine from h13(0) to −(2/3) h13(0) in T1.
    fn h13_turn(&self, t: f64) -> (f64, f64) {
        let end = -2.0 / 3.0 * self.h13_0;
        let w = std::f64::consts::PI / self.t1;
        let half = 0.5 * (self.h13_0 - end);
        let (s, c) = crate::geometry::trig::sin_cos(w * t);
        (0.5 * (self.h13_0 + end) + half * c, -half * w * s)
    }
}

impl DesiredTrajectory for SeedTrajectory {
    fn evaluate(&mut self, t: f64, m: &Measurement) -> Result<Desired, TrajectoryError> {
        let tracked = self.psi.update(t, m.psi);
        self.last_t = t;
        let (h33, h33_dot) = self.h33(t);
        let (h13, h13_dot) = if t > self.t2 {
            (0.0, 0.0)
        } else if self.case == Case::ThreeStep && t <= self.t1 {
            self.h13_turn(t)
        } else {
            let (psi, psi_dot) = tracked.ok_or(TrajectoryError::PsiUndefined { t })?;
            let (h13_a, psi_a) = match self.anchor {
                Some(a) => a,
                None => {
                    if psi.abs() < PSI_MIN {
                        return Err(TrajectoryError::PsiZero { at: "T1", psi });
                    }
                    let a = (m.h13(), psi);
                    self.anchor = Some(a);
                    a
                }
            };
            let gain = h13_a / psi_a;
            (gain * psi, gain * psi_dot)
        };
        Ok(Desired {
            h13,
            h13_dot,
            h33,
            h33_dot,
        })
    }

    fn case(&self) -> Case {
        self.case
    }

    fn finished(&self) -> bool {
        self.last_t > self.t2
    }

    fn stage(&self) -> Stage {
        if self.last_t > self.t2 {
            Stage::Goal
        } else if self.case == Case::ThreeStep && self.last_t <= self.t1 {
            Stage::Turn
        } else {
            Stage::Approach
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed's two-point rate written as a queue (the tracker's first form): the fast path
    /// must give the same numbers, bit for bit.
    fn reference(
        history: &mut Vec<(f64, f64)>,
        t: f64,
        psi: Option<f64>,
        hold: f64,
    ) -> Option<(f64, f64)> {
        match psi {
            Some(p) => {
                if history.last().is_none_or(|(tp, _)| *tp < t) {
                    history.push((t, p));
                }
                while history.len() > 2 && t - history[0].0 > 1e-9 {
                    history.remove(0);
                }
                let n = history.len();
                if n < 2 {
                    return Some((p, 0.0));
                }
                let ((t0, p0), (t1, p1)) = (history[n - 2], history[n - 1]);
                Some((p, (p1 - p0) * (1.0 / (t1 - t0))))
            }
            None => match history.last() {
                Some(&(tl, pl)) if t - tl <= hold + 1e-9 => Some((pl, 0.0)),
                _ => None,
            },
        }
    }

    #[test]
    fn the_two_point_rate_equals_the_queue_it_replaced() {
        let mut rng = crate::rng::Rng::new(5);
        for hold in [0.0, 0.3] {
            let mut tracker = PsiTracker::new(0.0, hold);
            let mut history = Vec::new();
            let mut t = 0.0;
            for _ in 0..2000 {
                // Repeated times and missing ψ included.
                if rng.uniform_in(0.0, 1.0) > 0.1 {
                    t += 0.1 * rng.uniform_in(0.0, 1.0);
                }
                let psi = (rng.uniform_in(0.0, 1.0) > 0.2).then(|| rng.uniform_in(-1.0, 1.0));
                let a = tracker.update(t, psi);
                let b = reference(&mut history, t, psi, hold);
                assert_eq!(
                    a.map(|(p, r)| (p.to_bits(), r.to_bits())),
                    b.map(|(p, r)| (p.to_bits(), r.to_bits())),
                    "at t = {t}"
                );
            }
        }
    }
    use crate::camera::Camera;
    use crate::geometry::Plane;
    use crate::measurement::AnalyticSensor;
    use crate::pose::Pose;
    use approx::assert_relative_eq;

    fn measure(q: Pose) -> Measurement {
        let c = Camera::seed();
        AnalyticSensor::new(c, Plane::seed(), c, None)
            .exact(&q)
            .unwrap()
    }

    #[test]
    fn boundary_values_of_the_seed_trajectories() {
        // Configuration i is a three-step start (method §9).
        let m0 = measure(Pose::from_degrees(-5.0, -15.0, 5.0));
        let mut tr = SeedTrajectory::new(40.0, 80.0, &m0).unwrap();
        assert_eq!(tr.case(), Case::ThreeStep);
        let d0 = tr.evaluate(0.0, &m0).unwrap();
        assert_relative_eq!(d0.h13, m0.h13(), epsilon = 1e-12);
        assert_relative_eq!(d0.h33, m0.h33(), epsilon = 1e-12);
        assert_relative_eq!(d0.h13_dot, 0.0);
        assert_relative_eq!(d0.h33_dot, 0.0);
        let d1 = tr.evaluate(40.0, &m0).unwrap();
        assert_relative_eq!(d1.h13, -2.0 / 3.0 * m0.h13(), epsilon = 1e-9);
        let d2 = tr.evaluate(80.0, &m0).unwrap();
        assert_relative_eq!(d2.h33, 1.0, epsilon = 1e-12);
        // h13ᵈ = h13(T1) ψ/ψ(T1): the same measurement gives h13ᵈ = its h13.
        assert_relative_eq!(d2.h13, m0.h13(), epsilon = 1e-9);
        let after = tr.evaluate(80.5, &m0).unwrap();
        assert_eq!(after, Desired::GOAL);
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let m0 = measure(Pose::from_degrees(-5.0, -15.0, 5.0));
        let tr = SeedTrajectory::new(40.0, 80.0, &m0).unwrap();
        for &t in &[3.0, 17.0, 33.0, 61.0] {
            let h = 1e-5;
            let (a, da) = tr.h33(t);
            let num = (tr.h33(t + h).0 - tr.h33(t - h).0) / (2.0 * h);
            assert_relative_eq!(da, num, epsilon = 1e-7);
            if t < 40.0 {
                let (_, db) = tr.h13_turn(t);
                let num = (tr.h13_turn(t + h).0 - tr.h13_turn(t - h).0) / (2.0 * h);
                assert_relative_eq!(db, num, epsilon = 1e-6 * (1.0 + db.abs()));
            }
            assert!(a.is_finite());
        }
    }

    #[test]
    fn two_step_case_and_psi_zero() {
        let m0 = measure(Pose::from_degrees(-8.0, -20.0, -45.0));
        let tr = SeedTrajectory::new(40.0, 80.0, &m0).unwrap();
        assert_eq!(tr.case(), Case::TwoStep);
        let behind = measure(Pose::from_degrees(0.0, -15.0, 0.0));
        assert!(matches!(
            SeedTrajectory::new(40.0, 80.0, &behind),
            Err(TrajectoryError::PsiZero { .. })
        ));
        assert!(matches!(
            SeedTrajectory::new(80.0, 40.0, &m0),
            Err(TrajectoryError::BadTimes { .. })
        ));
    }
}
