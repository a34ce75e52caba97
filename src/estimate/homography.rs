//! Homography x_b ≅ H x_a: normalised DLT (method §5.3, thesis 5.5–5.7), transfer error and a
//! Levenberg–Marquardt refinement.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2};

use super::linalg::{null_vector_8x9, smallest_eigenvector};
use super::{fit_normalised, Correspondence};

fn dlt_rows(a: &Vector2<f64>, b: &Vector2<f64>) -> [[f64; 9]; 2] {
    let (x, y, u, v) = (a.x, a.y, b.x, b.y);
    [
        [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
        [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
    ]
}

fn to_matrix(h: &[f64]) -> Matrix3<f64> {
    Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8])
}

/// The homography through exactly four correspondences (already normalised); `None` for a
/// degenerate sample (three collinear points in either image).
pub fn minimal_homography(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    debug_assert_eq!(c.len(), 4);
    for (i, j, k) in [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)] {
        for side in 0..2 {
            let p = |n: usize| if side == 0 { c[n].0 } else { c[n].1 };
            let (a, b, q) = (p(i), p(j), p(k));
            let area = (b - a).perp(&(q - a));
            if area.abs() < 1e-6 {
                return None;
            }
        }
    }
    let mut a = [[0.0; 9]; 8];
    for (n, (p, q)) in c.iter().enumerate() {
        let r = dlt_rows(p, q);
        a[2 * n] = r[0];
        a[2 * n + 1] = r[1];
    }
    null_vector_8x9(a).map(|h| to_matrix(&h))
}

/// Least-squares DLT on normalised correspondences (n ≥ 4).
pub fn dlt_normalised(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    if c.len() < 4 {
        return None;
    }
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (p, q) in c {
        for r in dlt_rows(p, q) {
            let v = SVector::<f64, 9>::from_row_slice(&r);
            ata += v * v.transpose();
        }
    }
    smallest_eigenvector(&ata).map(|h| to_matrix(h.as_slice()))
}

/// The Hartley-normalised DLT homography of pixel correspondences (method §5.3): normalise each
/// image, solve, denormalise; scaled so that ‖H‖ = 1 with h33 ≥ 0.
pub fn fit_homography(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    fit_normalised(c, dlt_normalised, denormalise)
}

/// H = T_b⁻¹ Hn T_a, scaled to unit norm.
pub fn denormalise(
    hn: &Matrix3<f64>,
    ta: &Matrix3<f64>,
    tb: &Matrix3<f64>,
) -> Option<Matrix3<f64>> {
    let h = tb.try_inverse()? * hn * ta;
    let n = h.norm();
    if n <= 0.0 || !n.is_finite() {
        return None;
    }
    let h = h / n;
    Some(if h[(2, 2)] < 0.0 { -h } else { h })
}

/// Squared one-way transfer error ‖π(H x_a) − x_b‖² in image b, pixels².
#[inline]
pub fn transfer_error(h: &Matrix3<f64>, c: &Correspondence) -> f64 {
    let w = h[(2, 0)] * c.0.x + h[(2, 1)] * c.0.y + h[(2, 2)];
    if w.abs() < 1e-12 {
        return f64::INFINITY;
    }
    let u = (h[(0, 0)] * c.0.x + h[(0, 1)] * c.0.y + h[(0, 2)]) / w;
    let v = (h[(1, 0)] * c.0.x + h[(1, 1)] * c.0.y + h[(1, 2)]) / w;
    (u - c.1.x).powi(2) + (v - c.1.y).powi(2)
}

/// Levenberg–Marquardt on the one-way transfer error over `c` (pixels), with h33 fixed to 1
/// (the parametrisation is skipped, and `h` returned unchanged, when h33 is near 0).
pub fn refine_homography(
    h: &Matrix3<f64>,
    c: &[Correspondence],
    iterations: usize,
) -> Matrix3<f64> {
    refine_homography_weighted(h, c, None, iterations)
}

/// The non-zero entries of the transfer error's Jacobian rows at (x, y), with H's denominator
/// `w` there and the mapped point (u, v): j_u = (x/w, y/w, 1/w, 0, 0, 0, −u x/w, −u y/w) and
/// j_v = (0, 0, 0, x/w, y/w, 1/w, −v x/w, −v y/w), each entry computed as written.
#[inline(always)]
fn jacobian_rows(x: f64, y: f64, w: f64, u: f64, v: f64) -> ([f64; 5], [f64; 5]) {
    (
        [x / w, y / w, 1.0 / w, -u * x / w, -u * y / w],
        [x / w, y / w, 1.0 / w, -v * x / w, -v * y / w],
    )
}

/// Adds one correspondence's term to the Gauss–Newton normal equations of the transfer error:
/// jtj += wᵢ (j_u j_uᵀ + j_v j_vᵀ) and jtr += wᵢ (j_u (u − b_x) + j_v (v − b_y)), from the
/// rows' non-zero entries ([`jacobian_rows`]; j_u's sit at 0, 1, 2, 6, 7 and j_v's at 3, 4, 5,
/// 6, 7). Only the entries that are not zero by construction are formed; each is the same
/// expression the dense outer products give (a product plus an exact zero is the product), so
/// the sums are the same bits.
#[inline(always)]
fn accumulate_normal(
    jtj: &mut SMatrix<f64, 8, 8>,
    jtr: &mut SVector<f64, 8>,
    rows: (&[f64; 5], &[f64; 5]),
    uv: [f64; 2],
    b: &Vector2<f64>,
    wi: f64,
) {
    let [u, v] = uv;
    let (ju, jv) = rows;
    // Where each of the five entries sits in the 8-vector.
    const U: [usize; 5] = [0, 1, 2, 6, 7];
    const V: [usize; 5] = [3, 4, 5, 6, 7];
    for r in 0..3 {
        for c in 0..5 {
            // Rows 0–2 see only j_u; rows 3–5 only j_v.
            jtj[(U[r], U[c])] += (ju[r] * ju[c]) * wi;
            jtj[(V[r], V[c])] += (jv[r] * jv[c]) * wi;
        }
        jtr[U[r]] += (ju[r] * (u - b.x)) * wi;
        jtr[V[r]] += (jv[r] * (v - b.y)) * wi;
    }
    for r in 3..5 {
        for c in 0..3 {
            jtj[(U[r], U[c])] += (ju[r] * ju[c]) * wi;
            jtj[(V[r], V[c])] += (jv[r] * jv[c]) * wi;
        }
        for c in 3..5 {
            jtj[(U[r], U[c])] += (ju[r] * ju[c] + jv[r] * jv[c]) * wi;
        }
        jtr[U[r]] += (ju[r] * (u - b.x) + jv[r] * (v - b.y)) * wi;
    }
}

/// [`refine_homography`] with a weight per correspondence (the inverse variance of its
/// keypoints' position, up to a common factor); `None`: all 1.
pub fn refine_homography_weighted(
    h: &Matrix3<f64>,
    c: &[Correspondence],
    weights: Option<&[f64]>,
    iterations: usize,
) -> Matrix3<f64> {
    let weight = |i: usize| weights.map_or(1.0, |w| w[i]);
    if c.len() < 5 || h[(2, 2)].abs() < 1e-8 * h.norm() {
        return *h;
    }
    let mut p: SVector<f64, 8> = {
        let s = h / h[(2, 2)];
        SVector::<f64, 8>::from_row_slice(&[
            s[(0, 0)],
            s[(0, 1)],
            s[(0, 2)],
            s[(1, 0)],
            s[(1, 1)],
            s[(1, 2)],
            s[(2, 0)],
            s[(2, 1)],
        ])
    };
    let mat =
        |p: &SVector<f64, 8>| Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 1.0);
    let cost = |p: &SVector<f64, 8>| {
        c.iter()
            .enumerate()
            .map(|(i, m)| weight(i) * transfer_error(&mat(p), m))
            .sum::<f64>()
    };
    let mut lambda = 1e-3;
    let mut current = cost(&p);
    for _ in 0..iterations {
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        for (i, (a, b)) in c.iter().enumerate() {
            let wi = weight(i);
            let (x, y) = (a.x, a.y);
            let w = p[6] * x + p[7] * y + 1.0;
            if w.abs() < 1e-12 {
                continue;
            }
            let u = (p[0] * x + p[1] * y + p[2]) / w;
            let v = (p[3] * x + p[4] * y + p[5]) / w;
            let (ju, jv) = jacobian_rows(x, y, w, u, v);
            accumulate_normal(&mut jtj, &mut jtr, (&ju, &jv), [u, v], b, wi);
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut a = jtj;
            for i in 0..8 {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = p + step;
            let cc = cost(&cand);
            if cc.is_finite() && cc < current {
                p = cand;
                let rel = (current - cc) / current.max(1e-300);
                current = cc;
                lambda = (lambda * 0.3).max(1e-12);
                improved = rel > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    let out = mat(&p);
    let n = out.norm();
    out / n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::apply;

    #[test]
    fn the_normal_equations_are_the_dense_outer_products_bit_for_bit() {
        let mut rng = crate::rng::Rng::new(3);
        let zeros = || (SMatrix::<f64, 8, 8>::zeros(), SVector::<f64, 8>::zeros());
        let ((mut sparse, mut sparse_r), (mut dense, mut dense_r)) = (zeros(), zeros());
        for _ in 0..50 {
            let [x, y, u, v, bx, by] = [0; 6].map(|_| rng.uniform_in(-500.0, 500.0));
            let (w, wi) = (rng.uniform_in(0.5, 2.0), rng.uniform_in(0.0, 3.0));
            let b = Vector2::new(bx, by);
            let (ju, jv) = jacobian_rows(x, y, w, u, v);
            accumulate_normal(&mut sparse, &mut sparse_r, (&ju, &jv), [u, v], &b, wi);
            // The dense form, as the fit formed it before.
            #[rustfmt::skip]
            let ju = SVector::<f64, 8>::from_row_slice(&[
                x / w, y / w, 1.0 / w, 0.0, 0.0, 0.0, -u * x / w, -u * y / w,
            ]);
            #[rustfmt::skip]
            let jv = SVector::<f64, 8>::from_row_slice(&[
                0.0, 0.0, 0.0, x / w, y / w, 1.0 / w, -v * x / w, -v * y / w,
            ]);
            dense += (ju * ju.transpose() + jv * jv.transpose()) * wi;
            dense_r += (ju * (u - b.x) + jv * (v - b.y)) * wi;
        }
        let bits = |m: &[f64]| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(sparse.as_slice()), bits(dense.as_slice()));
        assert_eq!(bits(sparse_r.as_slice()), bits(dense_r.as_slice()));
    }

    fn truth() -> Matrix3<f64> {
        Matrix3::new(1.1, 0.05, 12.0, -0.03, 0.95, -7.0, 2e-4, -1e-4, 1.0)
    }

    fn grid() -> Vec<Correspondence> {
        let h = truth();
        let mut v = Vec::new();
        for i in 0..6 {
            for j in 0..5 {
                let a = Vector2::new(40.0 + 100.0 * i as f64, 30.0 + 90.0 * j as f64);
                v.push((a, apply(&h, &a)));
            }
        }
        v
    }

    fn same(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let a = a / a[(2, 2)];
        let b = b / b[(2, 2)];
        (a - b).norm()
    }

    #[test]
    fn dlt_recovers_an_exact_homography() {
        let h = fit_homography(&grid()).unwrap();
        assert!(same(&h, &truth()) < 1e-9, "{h}");
        let four: Vec<Correspondence> = [0usize, 5, 24, 29].iter().map(|&i| grid()[i]).collect();
        let m = minimal_homography(&four).unwrap();
        assert!(same(&m, &truth()) < 1e-7, "{m}");
    }

    #[test]
    fn collinear_samples_are_rejected() {
        let v: Vec<Correspondence> = (0..4)
            .map(|i| {
                let a = Vector2::new(i as f64 * 10.0, i as f64 * 5.0);
                (a, a)
            })
            .collect();
        assert!(minimal_homography(&v).is_none());
    }

    #[test]
    fn weights_follow_the_noise() {
        // Half the points 4× noisier (coarse-scale keypoints): weighting by the inverse variance
        // brings the estimate closer to the truth than equal weights; unit weights change nothing.
        let h = truth();
        let err = |m: &Matrix3<f64>| {
            [(0.0, 0.0), (639.0, 0.0), (639.0, 479.0), (0.0, 479.0)]
                .iter()
                .map(|&(x, y)| {
                    let p = Vector2::new(x, y);
                    (apply(m, &p) - apply(&h, &p)).norm()
                })
                .sum::<f64>()
        };
        let (mut e_plain, mut e_weighted) = (0.0, 0.0);
        for seed in 0..30 {
            let mut rng = crate::rng::Rng::new(seed);
            let (mut c, mut w) = (Vec::new(), Vec::new());
            for i in 0..20 {
                for j in 0..15 {
                    let a = Vector2::new(20.0 + 30.0 * i as f64, 20.0 + 30.0 * j as f64);
                    let s = if (i + j) % 2 == 0 { 0.3 } else { 1.2 };
                    let b = apply(&h, &a) + Vector2::new(rng.gaussian(), rng.gaussian()) * s;
                    c.push((a, b));
                    w.push(1.0 / (s * s));
                }
            }
            let h0 = fit_homography(&c).unwrap();
            let plain = refine_homography(&h0, &c, 30);
            let weighted = refine_homography_weighted(&h0, &c, Some(&w), 30);
            if seed == 0 {
                let ones = refine_homography_weighted(&h0, &c, Some(&vec![1.0; c.len()]), 30);
                assert_eq!(plain, ones);
            }
            e_plain += err(&plain);
            e_weighted += err(&weighted);
        }
        // Over 30 draws the weighted fit is clearly the better one (in theory its variance is
        // that of 150 precise points against an equal-weight mix).
        assert!(e_weighted < 0.8 * e_plain, "{e_weighted} vs {e_plain}");
    }

    #[test]
    fn lm_reduces_the_error_on_noisy_points() {
        let mut c = grid();
        for (k, m) in c.iter_mut().enumerate() {
            m.1.x += ((k * 37) % 11) as f64 * 0.05 - 0.25;
            m.1.y += ((k * 53) % 7) as f64 * 0.07 - 0.2;
        }
        let h0 = fit_homography(&c).unwrap();
        let e0: f64 = c.iter().map(|m| transfer_error(&h0, m)).sum();
        let h1 = refine_homography(&h0, &c, 20);
        let e1: f64 = c.iter().map(|m| transfer_error(&h1, m)).sum();
        assert!(e1 <= e0 + 1e-12, "{e1} > {e0}");
    }
}
