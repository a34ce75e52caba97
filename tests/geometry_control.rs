//! The geometry and the law against independent computations (method §4–§8).

use homing::control::{decoupling_matrix, LawModel};
use homing::geometry::{homography_entries, Plane};
use homing::pose::Pose;
use homing::robot::{step, velocity, Command};
use nalgebra::{Matrix3, Vector3};

fn planes() -> Vec<Plane> {
    let mut v = vec![Plane::seed()];
    for &(t, tilt, d) in &[(0.3, 0.1, 7.0), (-0.5, -0.2, 15.0), (0.1, 0.3, 4.0)] {
        let n = Vector3::new(
            f64::sin(t) * f64::cos(tilt),
            f64::sin(tilt),
            -f64::cos(t) * f64::cos(tilt),
        );
        v.push(Plane { normal: n, d });
    }
    v
}

/// Central differences of h13 and h33 along the unicycle's exact motion equal
/// ḣ13 = αx h33 ω and ḣ33 = (nz/d) v − (h13/αx) ω (method §7), for any plane.
#[test]
fn finite_difference_rates_equal_spec_formulas() {
    let ax = 800.0;
    let eps = 1e-5;
    for plane in planes() {
        for &(x, z, phi_deg, v, w) in &[
            (-5.0, -15.0, 5.0, 0.4, 0.05),
            (10.0, -25.0, -35.0, -0.7, -0.2),
            (-0.25, -1.2, -20.0, 0.1, 0.3),
            (3.0, -8.0, 60.0, 1.1, -0.02),
        ] {
            let q = Pose::from_degrees(x, z, phi_deg);
            let u = Command { v, omega: w };
            let fwd = step(&q, &u, eps);
            let back = step(&q, &u, -eps);
            let h = homography_entries(&q, &plane, ax, ax);
            let hf = homography_entries(&fwd, &plane, ax, ax);
            let hb = homography_entries(&back, &plane, ax, ax);
            let d13 = (hf[(0, 2)] - hb[(0, 2)]) / (2.0 * eps);
            let d33 = (hf[(2, 2)] - hb[(2, 2)]) / (2.0 * eps);
            let model = LawModel {
                alpha_x: ax,
                nz_over_d: plane.normal.z / plane.d,
            };
            let l = decoupling_matrix(h[(0, 2)], h[(2, 2)], &model);
            let r = l * nalgebra::Vector2::new(v, w);
            assert!(
                (d13 - ax * h[(2, 2)] * w).abs() < 1e-5 * (1.0 + d13.abs()),
                "{d13} vs formula"
            );
            assert!((d13 - r.x).abs() < 1e-5 * (1.0 + d13.abs()));
            let f33 = plane.normal.z / plane.d * v - h[(0, 2)] / ax * w;
            assert!(
                (d33 - f33).abs() < 1e-6 * (1.0 + d33.abs()),
                "{d33} vs {f33}"
            );
            assert!((d33 - r.y).abs() < 1e-6 * (1.0 + d33.abs()));
        }
    }
}

/// rank{g1, g2, [g1, g2]} = 3 everywhere (method §7), with the Lie bracket computed from
/// finite-difference Jacobians of the vector fields, not from its closed form.
#[test]
fn accessibility_distribution_has_rank_three() {
    let g1 = |q: [f64; 3]| {
        velocity(
            &Pose {
                x: q[0],
                z: q[1],
                phi: q[2],
            },
            &Command { v: 1.0, omega: 0.0 },
        )
    };
    let g2 = |q: [f64; 3]| {
        velocity(
            &Pose {
                x: q[0],
                z: q[1],
                phi: q[2],
            },
            &Command { v: 0.0, omega: 1.0 },
        )
    };
    let jac = |g: &dyn Fn([f64; 3]) -> [f64; 3], q: [f64; 3]| {
        let mut j = Matrix3::zeros();
        let h = 1e-6;
        for c in 0..3 {
            let mut a = q;
            let mut b = q;
            a[c] += h;
            b[c] -= h;
            let (ga, gb) = (g(a), g(b));
            for r in 0..3 {
                j[(r, c)] = (ga[r] - gb[r]) / (2.0 * h);
            }
        }
        j
    };
    for &q in &[
        [0.0, 0.0, 0.0],
        [-5.0, -15.0, 0.3],
        [2.0, -1.0, -1.4],
        [1.0, 3.0, 2.9],
    ] {
        let v1 = Vector3::from(g1(q));
        let v2 = Vector3::from(g2(q));
        // method §7's sign convention: [g1, g2] = (∂g1/∂q) g2 − (∂g2/∂q) g1.
        let bracket = jac(&g1, q) * v2 - jac(&g2, q) * v1;
        // Closed form of method §7 as a cross-check of the numbers.
        let expect = Vector3::new(-q[2].cos(), -q[2].sin(), 0.0);
        assert!((bracket - expect).norm() < 1e-6, "{bracket} vs {expect}");
        let m = Matrix3::from_columns(&[v1, v2, bracket]);
        let sv = m.svd(false, false).singular_values;
        assert!(sv.min() > 0.5, "singular values {sv}");
    }
}

/// The homography at a pose on the family h13 = 0, h33 = 1 (method §12): sin φ = −x nz/d, with
/// the sign the thesis's (5.26) drops.
#[test]
fn equilibrium_family_has_the_corrected_sign() {
    let plane = Plane::seed();
    let nd = plane.normal.z / plane.d;
    for &x in &[-2.0f64, -0.5, 0.7, 3.0] {
        // Find φ, z with h13 = 0 and h33 = 1 given x: sin φ = −x nz/d, then z from h33 = 1.
        let phi = (-x * nd).asin();
        let (s, c) = phi.sin_cos();
        // h33 = cos φ + b nz/d = 1 with b = −x sin φ + z cos φ.
        let b = (1.0 - c) / nd;
        let z = (b + x * s) / c;
        let h = homography_entries(&Pose { x, z, phi }, &plane, 800.0, 800.0);
        assert!(
            h[(0, 2)].abs() < 1e-9 && (h[(2, 2)] - 1.0).abs() < 1e-12,
            "{h}"
        );
        // With the thesis's sign, sin φ = x nz/d, the same construction is off the family.
        let phi_t = (x * nd).asin();
        let (st, ct) = phi_t.sin_cos();
        let zt = ((1.0 - ct) / nd + x * st) / ct;
        let ht = homography_entries(
            &Pose {
                x,
                z: zt,
                phi: phi_t,
            },
            &plane,
            800.0,
            800.0,
        );
        assert!(ht[(0, 2)].abs() > 1.0, "{ht}");
    }
}
