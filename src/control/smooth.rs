//! A desired trajectory that always arrives (method §14), in two phases:
//!
//! 1. **Turn onto the manifold** (0 ≤ t ≤ T1). A turn in place keeps (h13/αx, h33) on a circle
//!    (method §4: h13/αx = A sin φ + B cos φ, h33 = A cos φ − B sin φ with A = 1 + z nz/d,
//!    B = x nz/d, so the point rotates by exactly the turn angle). (h13ᵈ/αx, h33ᵈ) moves along
//!    that circle, by a quintic in time, from the measured start to the angle θ* at which the
//!    manifold condition below holds: v stays near 0 while the robot turns.
//! 2. **Approach along the manifold** (T1 < t ≤ T2). h33ᵈ is a quintic from h33(T1) to 1 at
//!    T2 (zero slope at both ends), and h13ᵈ the manifold value from the measured ψ and h33, so
//!    that tracking it keeps the robot on φ = ψ + δ(ψ), δ = arctan(γ ψ). Any mismatch left at T1
//!    decays by a quintic over the first quarter of the approach. After T2, h13ᵈ goes to 0
//!    from its value at T2 by a quintic over T2/10 (ψ means nothing at the goal itself).
//!
//! **Why it arrives.** With the target at the origin, distance ρ and ψ the direction of the line
//! of sight (method §6; with the robot at (x, z) = ρ (sin ψ, −cos ψ)), the unicycle gives
//! ρ̇ = −v cos(φ − ψ) and ψ̇ = −(v/ρ) sin(φ − ψ), so dψ/dρ = tan(φ − ψ)/ρ. On the manifold
//! tan(φ − ψ) = γ ψ, hence dψ/dρ = γ ψ/ρ and ψ = ψ(0) (ρ/ρ(0))^γ exactly, whatever the speed
//! profile: ψ → 0 with the γ-th power of the distance, and φ = ψ + δ → 0 with it. The law makes
//! the output error decay as e^(−k13 t) (method §8), so the robot converges onto the manifold. On the manifold
//! h33 = cos φ + ρ (|nz|/d) cos δ → 1 only as ρ → 0, so h33 = h33ᵈ(T) = 1 is the goal pose itself,
//! not the one-parameter family of the seed.
//!
//! **The output on the manifold (method §4).** With a = x cos φ + z sin φ = −ρ sin δ and
//! b = −x sin φ + z cos φ = −ρ cos δ: h13/αx = sin φ + a nz/d and h33 = cos φ + b nz/d, so
//! eliminating ρ nz/d gives h13ᵈ = αx [sin φ + (h33 − cos φ) tan δ] with φ = ψ + δ — measurable:
//! ψ from the epipole, h33 from the homography, αx the controller's. It is odd in ψ (either side
//! of the target), 0 at ψ = 0 (no division: ψ(0) = 0 needs no special case), and continuous with
//! continuous derivatives everywhere, including T, after which h33ᵈ = 1 and the same formula
//! holds.

use super::controller::Limits;
use super::trajectory::{Case, Desired, DesiredTrajectory, PsiTracker, Stage, TrajectoryError};
use crate::measurement::Measurement;

/// What the smooth trajectory needs to keep the plane patch in view, all in pixels
/// centred on the controller's principal point, horizontal only (the vertical margin is
/// smallest at the goal itself, where the target image shows it).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ViewKeep {
    /// Left and right edges of the patch in the target image.
    pub patch_u: [f64; 2],
    /// Left and right borders of the image (−x0 and width − x0).
    pub image_u: [f64; 2],
    /// Margin to keep between the patch and the border.
    pub margin: f64,
}

/// Smallest γ the view keeping may choose: below 1/3, ω near the goal grows without bound (on
/// the manifold φ ∝ ρ^γ, and the quintic gives ρ ∝ (T − t)³, so φ̇ ∝ (T − t)^(3γ − 1)).
pub const GAMMA_MIN: f64 = 0.4;

/// The normalised distance ρ/D to the target (D = d/|nz|, the plane's distance along the target
/// axis) from the measured radius r = |(h13/αx, h33)| and ψ: the point is R(φ) (−ρ̃ sin ψ,
/// 1 + ρ̃ cos ψ) (method §4 with nz/d = −1/D), so r² = ρ̃² + 2ρ̃ cos ψ + 1.
pub fn normalised_distance(radius: f64, psi: f64) -> Option<f64> {
    let (s, c) = psi.sin_cos();
    let disc = radius * radius - s * s;
    (disc >= 0.0)
        .then(|| -c + disc.sqrt())
        .filter(|r| *r >= 0.0)
}

/// What the manifold path from a start predicts (see [`predict_path`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPrediction {
    /// The patch's smallest margin to the image border along the path, px (with a view).
    pub margin: Option<f64>,
    /// Whether h33 falls monotonically to 1 along the path, so that the quintic h33ᵈ from h33*
    /// to 1 asks for forward motion only. Far to the side with a large γ the manifold heading
    /// passes 70°, cos φ is small and h33* < 1: h33ᵈ rising to 1 would drive the robot backwards,
    /// away from the goal.
    pub h33_monotone: bool,
}

/// The manifold path from the normalised distance `rho0` (ρ/D, D = d/|nz|) and `psi0` to the
/// goal with this γ (ψ = ψ0 (ρ/ρ0)^γ, φ = ψ + arctan(γψ); positions in units of D, the patch at
/// depth 1; h33 = cos φ + ρ cos δ, method §4), sampled from the end of the turn to the goal.
pub fn predict_path(
    view: Option<&ViewKeep>,
    alpha_x: f64,
    rho0: f64,
    psi0: f64,
    gamma: f64,
) -> PathPrediction {
    const N: usize = 400;
    let mut worst = f64::INFINITY;
    let mut monotone = true;
    let mut last_h33 = f64::INFINITY;
    for j in 0..=N {
        // Denser near the goal, where the patch is largest in the image.
        let f = ((N - j) as f64 / N as f64).powi(3);
        let rho = rho0 * f;
        let psi = psi0 * f.powf(gamma);
        let delta = (gamma * psi).atan();
        let phi = psi + delta;
        let (s, c) = phi.sin_cos();
        let h33 = c + rho * delta.cos();
        monotone &= h33 <= last_h33 + 1e-12;
        last_h33 = h33;
        let Some(view) = view else { continue };
        let (x, z) = (rho * psi.sin(), -rho * psi.cos());
        for u_edge in view.patch_u {
            let (dx, dz) = (u_edge / alpha_x - x, 1.0 - z);
            let zc = -s * dx + c * dz;
            let margin = if zc <= 0.0 {
                f64::NEG_INFINITY
            } else {
                let u = alpha_x * (c * dx + s * dz) / zc;
                (u - view.image_u[0]).min(view.image_u[1] - u)
            };
            worst = worst.min(margin);
        }
    }
    PathPrediction {
        margin: view.map(|_| worst),
        h33_monotone: monotone,
    }
}

/// The patch's smallest margin to the image border along the manifold path, px
/// ([`predict_path`] with a view).
pub fn predicted_margin(view: &ViewKeep, alpha_x: f64, rho0: f64, psi0: f64, gamma: f64) -> f64 {
    predict_path(Some(view), alpha_x, rho0, psi0, gamma)
        .margin
        .unwrap_or(f64::NEG_INFINITY)
}

/// γ for a start: the largest of `gamma_max`, 0.9 `gamma_max`, … down to [`GAMMA_MIN`] whose
/// path asks for forward motion only ([`PathPrediction::h33_monotone`]), for which `feasible`
/// holds (the turn can reach the manifold) and, with a view, that keeps its margin. If no γ keeps
/// the margin, the forward one that loses the least of it (the largest margin; the larger γ of
/// equals): on images a patch partly out of view still gives matches, one far out does not. If
/// none is forward, `gamma_max`. Returns γ and the margin predicted for it (with a view).
pub fn choose_gamma(
    view: Option<&ViewKeep>,
    alpha_x: f64,
    rho0: f64,
    psi0: f64,
    gamma_max: f64,
    feasible: impl Fn(f64) -> bool,
) -> (f64, Option<f64>) {
    let mut fallback: Option<(f64, Option<f64>)> = None;
    let mut gamma = gamma_max;
    loop {
        let pred = predict_path(view, alpha_x, rho0, psi0, gamma);
        if pred.h33_monotone && feasible(gamma) {
            let keeps = match (view, pred.margin) {
                (Some(v), Some(m)) => m >= v.margin,
                _ => true,
            };
            if keeps {
                return (gamma, pred.margin);
            }
            let better = fallback
                .is_none_or(|(_, m)| m.zip(pred.margin).is_some_and(|(best, this)| this > best));
            if better {
                fallback = Some((gamma, pred.margin));
            }
        }
        if gamma <= GAMMA_MIN {
            break;
        }
        gamma = (gamma * 0.9).max(GAMMA_MIN);
    }
    fallback.unwrap_or_else(|| {
        (
            gamma_max,
            predict_path(view, alpha_x, rho0, psi0, gamma_max).margin,
        )
    })
}

/// After T, h13ᵈ decays to 0 over this fraction of T.
const FINAL_DECAY: f64 = 0.1;

/// The fraction of each limit a paced trajectory plans for (the feedback and the re-timing,
/// which acts above 0.8 of a limit, keep the rest).
pub const PACE_FRACTION: f64 = 0.85;

/// Shortest turn a paced trajectory plans, s.
const PACE_MIN_TURN_S: f64 = 2.0;

/// What a paced smooth trajectory times its phases against: the robot's limits, the plane's
/// distance D = d/|nz| that turns the measured normalised distance into metres, and the time
/// the feedback needs to settle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pace {
    /// The limits.
    pub limits: Limits,
    /// D = d/|nz| (the controller's estimate), m.
    pub plane_distance: f64,
    /// The shortest fall of the approach speed to 0, s: [`SETTLE_TIME_CONSTANTS`] / the
    /// smaller gain.
    pub settle: f64,
}

/// The approach's speed falls to 0 over at least this many time constants of the feedback.
pub const SETTLE_TIME_CONSTANTS: f64 = 10.0;

/// The approach's progress σ(t) ∈ [0, 1] along the manifold with a smooth trapezoidal speed:
/// σ̇ rises from 0 to its cruise value by a quintic over `ramp_up` seconds, cruises, and falls
/// back to 0 by the mirrored quintic over the last `ramp_down` seconds (so that ρ ∝ (T − t)⁴ at
/// the end, and ω stays bounded for γ ≥ 1/4).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cruise {
    /// Duration of the approach, s.
    span: f64,
    /// Duration of the speed's rise, s.
    ramp_up: f64,
    /// Duration of its fall, s.
    ramp_down: f64,
}

impl Cruise {
    /// The plan for a normalised distance `rho` (ρ/D) from ψ = `psi` with γ = `gamma` under
    /// `pace`: the cruise speed at [`PACE_FRACTION`] of v_max (and of the ω the start of the
    /// approach asks for), the rise at that fraction of a_max, the fall over at least
    /// [`Pace::settle`] (the feedback has to bring the robot onto the manifold's end before T:
    /// after T the output h = (0, 1) no longer fixes the pose). A short approach never reaches
    /// the cruise speed.
    fn plan(pace: &Pace, rho: f64, psi: f64, gamma: f64) -> Option<Cruise> {
        let l = &pace.limits;
        let f = PACE_FRACTION;
        // Metres per unit of σ, and the speed factor of the curved path (v = |ρ̇| √(1 + γ²ψ²),
        // largest at the start, where |ψ| is).
        let length = rho * pace.plane_distance * (1.0 + (gamma * psi).powi(2)).sqrt();
        // φ̇ at the start of the approach: φ = ψ + atan(γψ), ψ̇ = −γ ψ σ̇ there.
        let turn = (1.0 + gamma / (1.0 + (gamma * psi).powi(2))) * gamma * psi.abs();
        let mut rate = f * l.v_max / length;
        if turn > 0.0 {
            rate = rate.min(f * l.omega_max / turn);
        }
        // The quintic ramp's peak acceleration is 15/8 × the speed change / its duration:
        // ramp_up = c × rate.
        let c = 1.875 * length / (f * l.a_max);
        let settle = pace.settle;
        if rate * (c * rate + (c * rate).max(settle)) > 2.0 {
            // Too short to cruise: the ramps alone cover σ = rate (ramp_up + ramp_down) / 2.
            rate = (-settle + (settle * settle + 8.0 * c).sqrt()) / (2.0 * c);
            if c * rate > settle {
                rate = (1.0 / c).sqrt();
            }
        }
        let ramp_up = c * rate;
        let ramp_down = ramp_up.max(settle);
        let span = 1.0 / rate + 0.5 * (ramp_up + ramp_down);
        (span.is_finite() && span > 0.0).then_some(Cruise {
            span,
            ramp_up,
            ramp_down,
        })
    }

    /// σ and σ̇ at time `t` into the approach.
    fn progress(&self, t: f64) -> (f64, f64) {
        let Cruise {
            span,
            ramp_up,
            ramp_down,
        } = *self;
        let rate = 1.0 / (span - 0.5 * (ramp_up + ramp_down));
        // ∫ s(τ) dτ of the quintic smoothstep, from 0 to τ.
        let integral = |tau: f64| {
            let tau = tau.clamp(0.0, 1.0);
            tau.powi(4) * (2.5 - 3.0 * tau + tau * tau)
        };
        if t <= 0.0 {
            return (0.0, 0.0);
        }
        if t >= span {
            return (1.0, 0.0);
        }
        let left = span - t;
        if left < ramp_down {
            let (s, _) = smoothstep5(left / ramp_down);
            return (
                1.0 - rate * ramp_down * integral(left / ramp_down),
                rate * s,
            );
        }
        if t < ramp_up {
            let (s, _) = smoothstep5(t / ramp_up);
            return (rate * ramp_up * integral(t / ramp_up), rate * s);
        }
        (rate * (t - 0.5 * ramp_up), rate)
    }
}

/// The turn's duration under `pace` for a rotation of the circle's point by `angle` (the
/// robot's own turn, method §4): the quintic's peak rate 15/8 × angle / T1 and peak
/// acceleration 10/√3 × angle / T1² at [`PACE_FRACTION`] of ω_max and α_max.
fn paced_turn(pace: &Pace, angle: f64) -> f64 {
    let (l, f, a) = (&pace.limits, PACE_FRACTION, angle.abs());
    (1.875 * a / (f * l.omega_max))
        .max((10.0 / 3f64.sqrt() * a / (f * l.alpha_max)).sqrt())
        .max(PACE_MIN_TURN_S)
}

/// h33 on the manifold at the normalised distance ρ̃ = ρ̃* u, with ψ = ψ* u^γ (method §4:
/// h33 = cos φ + ρ̃ cos δ, φ = ψ + δ, δ = arctan γψ), and its derivative with respect to u.
fn manifold_h33(rho_star: f64, psi_star: f64, gamma: f64, u: f64) -> (f64, f64) {
    let psi = psi_star * u.powf(gamma);
    let dpsi = if u > 0.0 { gamma * psi / u } else { 0.0 };
    let delta = (gamma * psi).atan();
    let ddelta = gamma / (1.0 + (gamma * psi).powi(2)) * dpsi;
    let phi = psi + delta;
    let rho = rho_star * u;
    (
        phi.cos() + rho * delta.cos(),
        -phi.sin() * (dpsi + ddelta) + rho_star * delta.cos() - rho * delta.sin() * ddelta,
    )
}

/// Parameters of the smooth trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothParams {
    /// Time over which h13ᵈ blends from h13(0) onto the manifold value (a quintic, so that
    /// h13ᵈ starts at the measured value with zero slope), s. Chosen from the start with a
    /// [`Pace`].
    pub t_blend: f64,
    /// Time T at which h33ᵈ reaches 1, s. Chosen from the start with a [`Pace`].
    pub t_end: f64,
    /// Time the phases against the robot's limits: the turn at their turn rate, the approach
    /// at their speed ([`PACE_FRACTION`] of each), h33ᵈ following the predicted manifold path
    /// at a cruise speed, instead of `t_blend`, `t_end` and a quintic h33ᵈ.
    pub pace: Option<Pace>,
    /// γ > 0: ψ decays as (ρ/ρ0)^γ. With `view`, the largest γ up to this one that keeps the
    /// patch in view ([`choose_gamma`]).
    pub gamma: f64,
    /// The controller's αx, px.
    pub alpha_x: f64,
    /// Keep the plane patch in view, if given.
    pub view: Option<ViewKeep>,
}

/// The smooth desired trajectory (see the module documentation).
#[derive(Debug, Clone)]
pub struct SmoothTrajectory {
    p: SmoothParams,
    /// The γ in use (chosen for the view when [`SmoothParams::view`] is given).
    gamma: f64,
    /// The patch margin predicted for the path when the view is kept, px.
    predicted_margin: Option<f64>,
    /// Radius √C of the circle (h13/αx, h33) keeps under a turn in place.
    radius: f64,
    /// Angle θ = atan2(h13/αx, h33) at the start and at the manifold.
    theta_0: f64,
    theta_star: f64,
    /// h33 on reaching the manifold (start of the approach).
    h33_star: f64,
    /// The paced approach: its progress plan, ρ̃* and ψ* at its start, and h33* minus the
    /// predicted manifold h33 there (decays with the progress, so h33ᵈ starts at h33*).
    cruise: Option<(Cruise, f64, f64, f64)>,
    /// h13ᵈ of the turn minus the manifold value at the first sample of the approach; decays
    /// to 0 over the first quarter of the approach (keeps h13ᵈ continuous at T1).
    approach_offset: Option<f64>,
    /// h13ᵈ at the first sample after T, decaying to 0 (ψ means nothing at the goal itself).
    final_offset: Option<f64>,
    /// The last h13ᵈ of the approach.
    last_h13d: f64,
    /// The trajectory's own clock ϑ (advances at `rate` × real time) and the last real time.
    clock: f64,
    last_t: Option<f64>,
    rate: f64,
    psi: PsiTracker,
}

/// The angle θ on the circle of radius r, (h13/αx, h33) = r (sin θ, cos θ), nearest to θ0 where
/// the manifold condition h13/αx = f(ψ, h33) holds; `None` if there is none within ±π/2.
fn manifold_angle(r: f64, theta0: f64, psi: f64, gamma: f64) -> Option<f64> {
    let g = |th: f64| r * th.sin() - manifold_output(psi, r * th.cos(), gamma).0;
    let n = 720;
    let step = std::f64::consts::FRAC_PI_2 / n as f64;
    if g(theta0) == 0.0 {
        return Some(theta0);
    }
    for k in 0..n {
        for dir in [1.0, -1.0] {
            let (a, b) = (
                theta0 + dir * k as f64 * step,
                theta0 + dir * (k + 1) as f64 * step,
            );
            let (ga, gb) = (g(a), g(b));
            if ga == 0.0 {
                return Some(a);
            }
            if ga * gb < 0.0 {
                let (mut lo, mut hi, mut glo) = (a, b, ga);
                for _ in 0..80 {
                    let mid = 0.5 * (lo + hi);
                    let gm = g(mid);
                    if (gm < 0.0) == (glo < 0.0) {
                        lo = mid;
                        glo = gm;
                    } else {
                        hi = mid;
                    }
                }
                return Some(0.5 * (lo + hi));
            }
        }
    }
    None
}

/// The quintic smoothstep s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and its derivative; constant
/// outside.
pub fn smoothstep5(tau: f64) -> (f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0);
    }
    if tau >= 1.0 {
        return (1.0, 0.0);
    }
    let t2 = tau * tau;
    (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
    )
}

/// h13ᵈ/αx on the manifold and its partial derivatives with respect to ψ and h33.
pub fn manifold_output(psi: f64, h33: f64, gamma: f64) -> (f64, f64, f64) {
    let delta = (gamma * psi).atan();
    let d_delta = gamma / (1.0 + gamma * gamma * psi * psi);
    let phi = psi + delta;
    let (sp, cp) = phi.sin_cos();
    let (sd, cd) = delta.sin_cos();
    let td = sd / cd;
    let f = sp + (h33 - cp) * td;
    let df_dpsi = (cp + sp * td) * (1.0 + d_delta) + (h33 - cp) * d_delta / (cd * cd);
    (f, df_dpsi, td)
}

impl SmoothTrajectory {
    /// The trajectory from the first measurement.
    pub fn new(
        p: SmoothParams,
        m0: &Measurement,
        psi: PsiTracker,
    ) -> Result<Self, TrajectoryError> {
        if !(p.t_blend > 0.0 && p.t_end > p.t_blend && p.t_end.is_finite()) {
            return Err(TrajectoryError::BadTimes {
                t1: p.t_blend,
                t2: p.t_end,
            });
        }
        let psi0 = m0.psi.ok_or(TrajectoryError::PsiUndefined { t: 0.0 })?;
        let u = m0.h13() / p.alpha_x;
        let radius = u.hypot(m0.h33());
        let theta_0 = u.atan2(m0.h33());
        let rho0 = normalised_distance(radius, psi0).filter(|r| *r > 0.0);
        let (gamma, predicted_margin) = match rho0 {
            Some(rho0) => choose_gamma(p.view.as_ref(), p.alpha_x, rho0, psi0, p.gamma, |g| {
                manifold_angle(radius, theta_0, psi0, g).is_some()
            }),
            None => (p.gamma, None),
        };
        let theta_star =
            manifold_angle(radius, theta_0, psi0, gamma).ok_or(TrajectoryError::NoManifold)?;
        let h33_star = radius * theta_star.cos();
        let mut p = p;
        let cruise = match (p.pace, rho0) {
            (Some(pace), Some(rho0)) => Cruise::plan(&pace, rho0, psi0, gamma).map(|c| {
                p.t_blend = paced_turn(&pace, theta_star - theta_0);
                p.t_end = p.t_blend + c.span;
                let (h33_m, _) = manifold_h33(rho0, psi0, gamma, 1.0);
                (c, rho0, psi0, h33_star - h33_m)
            }),
            _ => None,
        };
        Ok(SmoothTrajectory {
            p,
            cruise,
            gamma,
            predicted_margin,
            radius,
            theta_0,
            theta_star,
            h33_star,
            approach_offset: None,
            final_offset: None,
            last_h13d: 0.0,
            clock: 0.0,
            last_t: None,
            rate: 1.0,
            psi,
        })
    }
}

impl DesiredTrajectory for SmoothTrajectory {
    fn set_rate(&mut self, rate: f64) {
        self.rate = rate.clamp(1e-3, 1.0);
    }

    fn evaluate(&mut self, real_t: f64, m: &Measurement) -> Result<Desired, TrajectoryError> {
        // The trajectory's clock: ϑ̇ = rate; every time derivative below is d/dϑ × rate.
        if let Some(tl) = self.last_t {
            self.clock += self.rate * (real_t - tl).max(0.0);
        }
        self.last_t = Some(real_t);
        let t = self.clock;
        let r = self.rate;
        let d = self.evaluate_at(t, real_t, m)?;
        Ok(Desired {
            h13_dot: d.h13_dot * r,
            h33_dot: d.h33_dot * r,
            ..d
        })
    }

    fn case(&self) -> Case {
        Case::Smooth
    }

    fn gamma(&self) -> Option<(f64, Option<f64>)> {
        Some((self.gamma, self.predicted_margin))
    }

    fn finished(&self) -> bool {
        self.clock > self.p.t_end + self.final_decay()
    }

    fn stage(&self) -> Stage {
        if self.clock <= self.p.t_blend {
            Stage::Turn
        } else if self.clock <= self.p.t_end {
            Stage::Approach
        } else {
            Stage::Goal
        }
    }
}

impl SmoothTrajectory {
    /// How long h13ᵈ takes after T to decay to 0, s: [`FINAL_DECAY`] × T, or with a pace (whose
    /// h13ᵈ at T is nearly 0 already) at most a fifth of its settling fall.
    fn final_decay(&self) -> f64 {
        let fixed = FINAL_DECAY * self.p.t_end;
        match &self.p.pace {
            Some(pace) if self.cruise.is_some() => fixed.min(0.2 * pace.settle),
            _ => fixed,
        }
    }

    /// The desired values at clock time `t` (derivatives with respect to the clock).
    fn evaluate_at(
        &mut self,
        t: f64,
        real_t: f64,
        m: &Measurement,
    ) -> Result<Desired, TrajectoryError> {
        // ψ is tracked on every call (its hold and rate need the whole sequence) but needed only
        // on the approach: the turn and the time after T do without it, and at the goal, where
        // the baseline is too short for the epipoles, it is undetermined for good.
        let psi = self.psi.update(real_t, m.psi);
        if t <= self.p.t_blend {
            // Turn in place onto the manifold: along the circle of (h13/αx, h33) that a pure
            // rotation keeps, from θ0 to θ* (a quintic in time), so that v stays near 0.
            let (s, ds) = smoothstep5(t / self.p.t_blend);
            let th = self.theta_0 + (self.theta_star - self.theta_0) * s;
            let dth = (self.theta_star - self.theta_0) * ds / self.p.t_blend;
            let (st, ct) = th.sin_cos();
            return Ok(Desired {
                h13: self.p.alpha_x * self.radius * st,
                h13_dot: self.p.alpha_x * self.radius * ct * dth,
                h33: self.radius * ct,
                h33_dot: -self.radius * st * dth,
            });
        }
        let span = self.p.t_end - self.p.t_blend;
        if t > self.p.t_end {
            // At the goal ψ is undetermined: h13ᵈ goes smoothly to 0 from its value at T.
            let start = *self.final_offset.get_or_insert(self.last_h13d);
            let tau = self.final_decay();
            let (s, ds) = smoothstep5((t - self.p.t_end) / tau);
            return Ok(Desired {
                h13: start * (1.0 - s),
                h13_dot: -start * ds / tau,
                h33: 1.0,
                h33_dot: 0.0,
            });
        }
        // Approach along the manifold: h33ᵈ a quintic from h33* to 1 at T, h13ᵈ its value on
        // the manifold from the measured ψ and h33, plus the decaying offset from the turn.
        let (psi, _psi_dot) = psi.ok_or(TrajectoryError::PsiUndefined { t: real_t })?;
        let (h33, h33_dot, planned_psi_dot) = match self.cruise {
            None => {
                let (s, ds) = smoothstep5((t - self.p.t_blend) / span);
                (
                    self.h33_star + (1.0 - self.h33_star) * s,
                    (1.0 - self.h33_star) * ds / span,
                    0.0,
                )
            }
            Some((plan, rho_star, psi_star, offset)) => {
                // Along the predicted manifold path at the planned progress σ (u = 1 − σ);
                // ψ̇ of the plan, ψ = ψ* u^γ, for the feed-forward.
                let (sigma, dsigma) = plan.progress(t - self.p.t_blend);
                let u = 1.0 - sigma;
                let (h, dh_du) = manifold_h33(rho_star, psi_star, self.gamma, u);
                let psi_dot = if u > 0.0 {
                    -self.gamma * psi_star * u.powf(self.gamma - 1.0) * dsigma
                } else {
                    0.0
                };
                (
                    h + offset * (1.0 - sigma),
                    -(dh_du + offset) * dsigma,
                    psi_dot,
                )
            }
        };
        let (f, df_dpsi, df_dh33) = manifold_output(psi, m.h33(), self.gamma);
        let on = self.p.alpha_x * f;
        let turn_end = self.p.alpha_x * self.radius * self.theta_star.sin();
        let offset = *self.approach_offset.get_or_insert(turn_end - on);
        let tau = 0.25 * span;
        let (b, db) = smoothstep5((t - self.p.t_blend) / tau);
        let h13 = on + offset * (1.0 - b);
        self.last_h13d = h13;
        Ok(Desired {
            h13,
            // The ψ̇ part of the feed-forward, αx ∂f/∂ψ ψ̇, takes ψ̇ from the plan (paced) or
            // leaves it out: with ψ̇ from differences of measurements it closes a fast loop
            // whose gain grows like 1/ρ, which went unstable at a 10 ms step near the goal
            // (preset vi); the feedback k13 e13 absorbs what is left out.
            h13_dot: self.p.alpha_x * (df_dh33 * h33_dot + df_dpsi * planned_psi_dot)
                - offset * db / tau,
            h33,
            h33_dot,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{homography_entries, psi_from_pose, Plane};
    use crate::pose::Pose;

    fn pace() -> Pace {
        Pace {
            limits: Limits::default(),
            plane_distance: 10.0,
            settle: 10.0,
        }
    }

    /// The paced approach's progress: 0 → 1 over its span, σ̇ its derivative (by central
    /// differences), inside the planned fraction of the speed and acceleration limits, for a
    /// long approach that cruises and a short one that does not.
    #[test]
    fn cruise_progress_is_smooth_and_inside_the_limits() {
        let p = pace();
        let l = p.limits;
        for (rho, psi, gamma) in [(2.0, 0.3, 1.0), (0.05, 0.1, 0.5), (0.3, -0.6, 2.0)] {
            let c = Cruise::plan(&p, rho, psi, gamma).unwrap();
            let length = rho * p.plane_distance * (1.0 + (gamma * psi).powi(2)).sqrt();
            assert_eq!(c.progress(0.0), (0.0, 0.0));
            assert_eq!(c.progress(c.span), (1.0, 0.0));
            assert!(c.ramp_down >= p.settle - 1e-9, "{c:?}");
            let h = 1e-5;
            let n = 2000;
            let mut last_rate = 0.0;
            for k in 1..n {
                let t = c.span * k as f64 / n as f64;
                let (s, ds) = c.progress(t);
                let numeric = (c.progress(t + h).0 - c.progress(t - h).0) / (2.0 * h);
                assert!((numeric - ds).abs() < 1e-6 * (1.0 + ds), "{c:?} at {t}");
                assert!((0.0..=1.0).contains(&s));
                let v = ds * length;
                assert!(v <= PACE_FRACTION * l.v_max + 1e-9, "{c:?}: v = {v} at {t}");
                let dt = c.span / n as f64;
                if k > 1 {
                    let a = (ds - last_rate) * length / dt;
                    assert!(
                        a.abs() <= PACE_FRACTION * l.a_max * 1.01,
                        "{c:?}: a = {a} at {t}"
                    );
                }
                last_rate = ds;
            }
        }
        // A long approach cruises at the planned speed.
        let c = Cruise::plan(&p, 2.0, 0.0, 1.0).unwrap();
        let (_, ds) = c.progress(0.5 * c.span);
        assert!((ds * 20.0 - PACE_FRACTION * p.limits.v_max).abs() < 1e-9);
    }

    /// h33 along the predicted manifold: its derivative with respect to u by central
    /// differences, 1 at the goal, and the value predict_path's formula gives at the start.
    #[test]
    fn manifold_h33_and_its_derivative() {
        for (rho, psi, gamma) in [(1.5, 0.4, 1.0), (0.8, -0.3, 0.5), (3.0, 0.2, 2.0)] {
            assert!((manifold_h33(rho, psi, gamma, 0.0).0 - 1.0).abs() < 1e-15);
            let delta = (gamma * psi).atan();
            let start = (psi + delta).cos() + rho * delta.cos();
            assert!((manifold_h33(rho, psi, gamma, 1.0).0 - start).abs() < 1e-12);
            for u in [0.05, 0.3, 0.7, 0.99] {
                let h = 1e-6;
                let numeric = (manifold_h33(rho, psi, gamma, u + h).0
                    - manifold_h33(rho, psi, gamma, u - h).0)
                    / (2.0 * h);
                let d = manifold_h33(rho, psi, gamma, u).1;
                assert!(
                    (numeric - d).abs() < 1e-6,
                    "{rho} {psi} {gamma} {u}: {numeric} {d}"
                );
            }
        }
    }

    /// The paced turn takes the quintic's peak rate and acceleration to the planned fraction of
    /// the limits (whichever binds), and at least the shortest turn.
    #[test]
    fn paced_turn_meets_the_limits() {
        let p = pace();
        for angle in [0.0, 0.05, 0.5, 1.5, -2.0] {
            let t1 = paced_turn(&p, angle);
            let mut peak_rate = 0.0f64;
            let mut peak_acc = 0.0f64;
            let n = 4000;
            for k in 0..=n {
                let tau = k as f64 / n as f64;
                let (_, ds) = smoothstep5(tau);
                peak_rate = peak_rate.max(angle.abs() * ds / t1);
                let acc = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau * tau);
                peak_acc = peak_acc.max(angle.abs() * acc.abs() / (t1 * t1));
            }
            let (w, a) = (
                PACE_FRACTION * p.limits.omega_max,
                PACE_FRACTION * p.limits.alpha_max,
            );
            assert!(peak_rate <= w * (1.0 + 1e-6) && peak_acc <= a * (1.0 + 1e-4));
            assert!(
                t1 == PACE_MIN_TURN_S
                    || (peak_rate - w).abs() < 1e-3 * w
                    || (peak_acc - a).abs() < 1e-3 * a,
                "{angle}: T1 = {t1}"
            );
        }
    }

    #[test]
    fn predicted_margin_is_the_patch_margin_along_the_manifold() {
        // An independent computation: real poses on the manifold, the patch margin by
        // PlanePatch (a patch short enough that its vertical margin never binds).
        use crate::camera::Camera;
        use crate::geometry::PlanePatch;
        let cam = Camera::seed();
        let plane = Plane::seed();
        let patch = PlanePatch::centred_on_axis(&plane, 4.0, 0.5);
        let view = ViewKeep {
            patch_u: [-160.0, 160.0],
            image_u: [-320.0, 320.0],
            margin: 20.0,
        };
        for &(rho, psi_deg, gamma) in &[(15.8, -18.4, 0.5), (30.0, 12.0, 1.0), (8.0, 5.0, 0.4)] {
            let psi0 = f64::to_radians(psi_deg);
            let d = 10.0;
            let predicted = predicted_margin(&view, 800.0, rho / d, psi0, gamma);
            let mut direct = f64::INFINITY;
            for j in 0..=400 {
                let f = ((400 - j) as f64 / 400.0).powi(3);
                let (r, psi) = (rho * f, psi0 * f.powf(gamma));
                let q = Pose {
                    x: r * psi.sin(),
                    z: -r * psi.cos(),
                    phi: psi + (gamma * psi).atan(),
                };
                direct = direct.min(patch.view_margin(&q, &cam));
            }
            assert!((predicted - direct).abs() < 1e-6, "{predicted} vs {direct}");
        }
        // The distance from the measured radius and ψ.
        let q = Pose::from_degrees(-5.0, -15.0, 5.0);
        let h = homography_entries(&q, &plane, 800.0, 800.0);
        let r = (h[(0, 2)] / 800.0).hypot(h[(2, 2)]);
        let rho = normalised_distance(r, psi_from_pose(&q)).unwrap();
        assert!((rho * 10.0 - q.x.hypot(q.z)).abs() < 1e-9);
        // γ is the largest tried that keeps the margin; without such a γ, the default.
        let psi = f64::to_radians(-18.4);
        let any = |_: f64| true;
        let (g, m) = choose_gamma(Some(&view), 800.0, 1.58, psi, 1.0, any);
        assert!((GAMMA_MIN..1.0).contains(&g) && m.unwrap() >= 20.0);
        assert!(predicted_margin(&view, 800.0, 1.58, psi, g / 0.9) < 20.0);
        // Close behind the goal no γ keeps the margin: the forward one that loses the least of
        // it is taken (of the γ tried, computed here independently).
        let near = f64::to_radians(-11.8);
        let (g, m) = choose_gamma(Some(&view), 800.0, 0.12, near, 1.0, any);
        assert!(m.unwrap() < 20.0 && predict_path(None, 800.0, 0.12, near, g).h33_monotone);
        let tried = std::iter::successors(Some(1.0f64), |g| {
            (*g > GAMMA_MIN).then(|| (g * 0.9).max(GAMMA_MIN))
        });
        let best = tried
            .filter(|&t| predict_path(None, 800.0, 0.12, near, t).h33_monotone)
            .map(|t| predicted_margin(&view, 800.0, 0.12, near, t))
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(m.unwrap(), best);
        assert!(best > predicted_margin(&view, 800.0, 0.12, near, 1.0));
        // Without a view: γ itself where the path is forward; close and far to the side
        // (ψ0 = −40°, ρ = 0.84 D) γ = 1 would put h33* below 1, and a smaller γ is taken.
        assert_eq!(choose_gamma(None, 800.0, 1.58, psi, 1.0, any), (1.0, None));
        let side = f64::to_radians(-40.0);
        assert!(!predict_path(None, 800.0, 0.84, side, 1.0).h33_monotone);
        let (g, _) = choose_gamma(None, 800.0, 0.84, side, 1.0, any);
        assert!(g < 1.0 && predict_path(None, 800.0, 0.84, side, g).h33_monotone);
        // h33 on the predicted path is method §4's at the corresponding pose.
        let (rho, psi_s) = (8.4, side);
        let q = Pose {
            x: rho * psi_s.sin(),
            z: -rho * psi_s.cos(),
            phi: psi_s + (g * psi_s).atan(),
        };
        let h = homography_entries(&q, &plane, 800.0, 800.0);
        let delta = (g * psi_s).atan();
        assert!((h[(2, 2)] - (q.phi.cos() + 0.84 * delta.cos())).abs() < 1e-12);
    }

    #[test]
    fn psi_is_needed_on_the_approach_only() {
        // At the goal the baseline is too short for the epipoles: ψ stays undetermined past
        // its hold time, and the trajectory after T must not fail for it (it did, and the
        // switching rule then handed a robot at the goal to the epipole law).
        let cam = crate::camera::Camera::seed();
        let sensor = crate::measurement::AnalyticSensor::new(cam, Plane::seed(), cam, None);
        let m0 = sensor.exact(&Pose::from_degrees(-2.0, -8.0, 5.0)).unwrap();
        let p = SmoothParams {
            t_blend: 5.0,
            t_end: 40.0,
            gamma: 1.0,
            alpha_x: cam.alpha_x,
            view: None,
            pace: None,
        };
        let fresh = || SmoothTrajectory::new(p, &m0, PsiTracker::new(1.0, 2.0)).unwrap();
        let goal = sensor.exact(&Pose::ORIGIN).unwrap();
        let no_psi = |m: &Measurement| Measurement { psi: None, ..*m };
        let mut tr = fresh();
        assert!(tr.evaluate(0.0, &m0).is_ok());
        // The turn needs no ψ.
        assert!(tr.evaluate(4.0, &no_psi(&m0)).is_ok());
        // The approach does, once the hold (2 s) has run out.
        assert!(matches!(
            tr.evaluate(20.0, &no_psi(&m0)),
            Err(TrajectoryError::PsiUndefined { .. })
        ));
        // After T it does not: h13ᵈ goes to 0, h33ᵈ stays 1.
        let mut tr = fresh();
        for k in 0..=40 {
            tr.evaluate(k as f64, &m0).unwrap();
        }
        for t in [41.0, 50.0, 200.0] {
            let d = tr.evaluate(t, &no_psi(&goal)).expect("no ψ needed after T");
            assert_eq!(d.h33, 1.0);
            if t >= 50.0 {
                assert!(d.h13.abs() < 1e-12 && d.h13_dot.abs() < 1e-12, "{d:?}");
            }
        }
    }

    #[test]
    fn smoothstep_is_c1_at_its_ends() {
        let (s0, d0) = smoothstep5(0.0);
        let (s1, d1) = smoothstep5(1.0);
        assert_eq!((s0, d0, s1, d1), (0.0, 0.0, 1.0, 0.0));
        let h = 1e-6;
        for &tau in &[1e-3, 0.2, 0.5, 0.8, 0.999] {
            let num = (smoothstep5(tau + h).0 - smoothstep5(tau - h).0) / (2.0 * h);
            assert!((num - smoothstep5(tau).1).abs() < 1e-6);
        }
        // Derivatives continuous across the ends.
        assert!(smoothstep5(1e-9).1 < 1e-12 && smoothstep5(1.0 - 1e-9).1 < 1e-12);
    }

    #[test]
    fn on_the_manifold_the_formula_is_the_homography() {
        // Place the robot on φ = ψ + atan(γψ) and compare with method §4's h13.
        let plane = Plane::seed();
        for &(rho, psi_deg, gamma) in &[(12.0, 15.0, 1.0), (5.0, -20.0, 2.0), (0.7, 3.0, 0.5)] {
            let psi = f64::to_radians(psi_deg);
            let (x, z) = (rho * psi.sin(), -rho * psi.cos());
            let phi = psi + (gamma * psi).atan();
            let q = Pose { x, z, phi };
            assert!((psi_from_pose(&q) - psi).abs() < 1e-12);
            let h = homography_entries(&q, &plane, 800.0, 800.0);
            let (f, dpsi, dh33) = manifold_output(psi, h[(2, 2)], gamma);
            assert!(
                (800.0 * f - h[(0, 2)]).abs() < 1e-9,
                "{} vs {}",
                800.0 * f,
                h[(0, 2)]
            );
            // Partial derivatives against finite differences.
            let e = 1e-7;
            let num = (manifold_output(psi + e, h[(2, 2)], gamma).0
                - manifold_output(psi - e, h[(2, 2)], gamma).0)
                / (2.0 * e);
            assert!((num - dpsi).abs() < 1e-6);
            let num = (manifold_output(psi, h[(2, 2)] + e, gamma).0
                - manifold_output(psi, h[(2, 2)] - e, gamma).0)
                / (2.0 * e);
            assert!((num - dh33).abs() < 1e-6);
        }
        // Odd in ψ and zero at ψ = 0.
        assert_eq!(manifold_output(0.0, 1.7, 1.0).0, 0.0);
        let (a, _, _) = manifold_output(0.2, 1.3, 1.0);
        let (b, _, _) = manifold_output(-0.2, 1.3, 1.0);
        assert!((a + b).abs() < 1e-15);
    }
}
