//! Unicycle (differential-drive) kinematics and its integrator (method §2, thesis 5.10).
//!
//! ẋ = −v sin φ, ż = v cos φ, φ̇ = ω.
//!
//! **Integrator.** The controller is digital: it holds (v, ω) constant between two commands
//! (zero-order hold), as a real robot's velocity loop does. For constant inputs the unicycle's
//! motion over a step is an exact circular arc, so the integrator here is that exact
//! discretisation ([`step`]): it adds no truncation error at any step size, keeps the heading
//! and the position consistent, and costs one `sin_cos` per step. Tests compare it with a
//! fine RK4 integration of the same ODE.

use crate::pose::{wrap_angle, Pose};

/// Velocity command for the unicycle: forward speed v in m/s and turn rate ω in rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Command {
    /// Forward speed v in m/s.
    pub v: f64,
    /// Turn rate ω in rad/s.
    pub omega: f64,
}

impl Command {
    /// The zero command (stop).
    pub const STOP: Command = Command { v: 0.0, omega: 0.0 };

    /// Whether both components are finite.
    pub fn is_finite(&self) -> bool {
        self.v.is_finite() && self.omega.is_finite()
    }
}

/// The kinematic vector field f(q, u) = (−v sin φ, v cos φ, ω) (method §2).
pub fn velocity(q: &Pose, u: &Command) -> [f64; 3] {
    let (s, c) = q.phi.sin_cos();
    [-u.v * s, u.v * c, u.omega]
}

/// Advances the pose by `dt` seconds under a constant command: the exact arc
/// Δx = −v dt sinc(ω dt/2) sin(φ + ω dt/2), Δz = v dt sinc(ω dt/2) cos(φ + ω dt/2), Δφ = ω dt.
pub fn step(q: &Pose, u: &Command, dt: f64) -> Pose {
    let (s, c) = q.phi.sin_cos();
    step_with_heading(q, s, c, u, dt).0
}

/// [`step`] with `sin_phi`, `cos_phi` of the pose's heading given, returning also sin and cos
/// of the new heading: the arc's mid-heading and the new heading are the given one rotated by
/// the half turn ω dt/2 once and twice (its sine and cosine by their series for small turns), so
/// that a caller who carries them (the simulator, for its sensor and view check) needs no
/// `sin_cos` per step. Rounding makes the carried values drift from sin φ, cos φ by about an ulp
/// per step; the simulator takes them afresh from φ every [`HEADING_RESYNC_STEPS`] steps.
#[inline]
pub fn step_with_heading(
    q: &Pose,
    sin_phi: f64,
    cos_phi: f64,
    u: &Command,
    dt: f64,
) -> (Pose, f64, f64) {
    let half = 0.5 * u.omega * dt;
    let chord = u.v * dt * sinc(half);
    let (sh, ch) = small_sin_cos(half);
    let (s, c) = (sin_phi * ch + cos_phi * sh, cos_phi * ch - sin_phi * sh);
    let next = Pose {
        x: q.x - chord * s,
        z: q.z + chord * c,
        phi: wrap_angle(q.phi + u.omega * dt),
    };
    (next, s * ch + c * sh, c * ch - s * sh)
}

/// How often a caller of [`step_with_heading`] should take sin φ, cos φ afresh from φ.
pub const HEADING_RESYNC_STEPS: usize = 64;

/// (sin a, cos a), by their Taylor series where |a| < 0.05 (truncation below 1e-19).
fn small_sin_cos(a: f64) -> (f64, f64) {
    if a.abs() < 0.05 {
        let (a2, s) = (a * a, sinc(a));
        let a4 = a2 * a2;
        // 1 − a²/2! + a⁴/4! − a⁶/6! + a⁸/8!, in pairs (a shorter dependency chain than Horner).
        let lo = 1.0 - a2 * 0.5;
        let hi = (1.0 / 24.0 - a2 * (1.0 / 720.0)) + a4 * (1.0 / 40_320.0);
        (a * s, lo + a4 * hi)
    } else {
        a.sin_cos()
    }
}

/// sin(a)/a. For |a| < 0.05 (every step of a robot turning under 10 rad/s at a 10 ms step) its
/// Taylor series to a⁸, whose truncation error a¹⁰/11! < 1e-20 is below double precision.
fn sinc(a: f64) -> f64 {
    if a.abs() < 0.05 {
        let a2 = a * a;
        let a4 = a2 * a2;
        // 1 − a²/3! + a⁴/5! − a⁶/7! + a⁸/9!, in pairs (a shorter dependency chain than Horner).
        let lo = 1.0 - a2 * (1.0 / 6.0);
        let hi = (1.0 / 120.0 - a2 * (1.0 / 5040.0)) + a4 * (1.0 / 362_880.0);
        lo + a4 * hi
    } else {
        a.sin() / a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn rk4(q: &Pose, u: &Command, dt: f64, n: usize) -> Pose {
        let h = dt / n as f64;
        let mut s = [q.x, q.z, q.phi];
        let f = |s: [f64; 3]| {
            velocity(
                &Pose {
                    x: s[0],
                    z: s[1],
                    phi: s[2],
                },
                u,
            )
        };
        for _ in 0..n {
            let k1 = f(s);
            let k2 = f(std::array::from_fn(|i| s[i] + 0.5 * h * k1[i]));
            let k3 = f(std::array::from_fn(|i| s[i] + 0.5 * h * k2[i]));
            let k4 = f(std::array::from_fn(|i| s[i] + h * k3[i]));
            s = std::array::from_fn(|i| {
                s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            });
        }
        Pose {
            x: s[0],
            z: s[1],
            phi: s[2],
        }
    }

    #[test]
    fn exact_arc_matches_fine_rk4() {
        let q = Pose::from_degrees(-5.0, -15.0, 5.0);
        for &(v, w, dt) in &[
            (0.3, 0.2, 1.0),
            (1.2, -0.7, 2.5),
            (0.5, 0.0, 3.0),
            (-0.4, 1e-7, 0.7),
        ] {
            let u = Command { v, omega: w };
            let a = step(&q, &u, dt);
            let b = rk4(&q, &u, dt, 2000);
            assert_relative_eq!(a.x, b.x, epsilon = 1e-10);
            assert_relative_eq!(a.z, b.z, epsilon = 1e-10);
            assert_relative_eq!(a.phi, b.phi, epsilon = 1e-10);
        }
    }

    #[test]
    fn sinc_series_matches_the_quotient() {
        for &a in &[1e-8, 1e-3, 0.01, 0.03, 0.0499, -0.0499, 0.05, 0.2] {
            assert_relative_eq!(sinc(a), f64::sin(a) / a, epsilon = 1e-15);
        }
    }

    #[test]
    fn step_size_does_not_matter_under_constant_input() {
        let q = Pose::from_degrees(1.0, -2.0, -30.0);
        let u = Command { v: 0.8, omega: 0.3 };
        let one = step(&q, &u, 2.0);
        // The returned heading's sine and cosine are those of the new φ, and carrying them
        // over many steps drifts by rounding only.
        let (s0, c0) = q.phi.sin_cos();
        for (om, dt) in [(0.3, 0.01), (-2.0, 0.04), (5.0, 0.5)] {
            let u = Command { v: 1.0, omega: om };
            let (p, s, c) = step_with_heading(&q, s0, c0, &u, dt);
            assert!((s - p.phi.sin()).abs() < 1e-15 && (c - p.phi.cos()).abs() < 1e-15);
            assert_eq!(p, step(&q, &u, dt));
            let (mut p, mut s, mut c) = (q, s0, c0);
            for _ in 0..HEADING_RESYNC_STEPS {
                (p, s, c) = step_with_heading(&p, s, c, &u, dt);
            }
            assert!((s - p.phi.sin()).abs() < 1e-13 && (c - p.phi.cos()).abs() < 1e-13);
        }
        let mut many = q;
        for _ in 0..200 {
            many = step(&many, &u, 0.01);
        }
        assert_relative_eq!(one.x, many.x, epsilon = 1e-11);
        assert_relative_eq!(one.z, many.z, epsilon = 1e-11);
        assert_relative_eq!(one.phi, many.phi, epsilon = 1e-11);
    }
}
