//! Fundamental matrix x_bᵀ F x_a = 0: normalised 8-point with rank 2 enforced (method §6,
//! thesis B.2–B.3), Sampson error and the epipoles as its null vectors.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::linalg::{null_vector_8x9, smallest_eigenvector};
use super::{fit_normalised, Correspondence};

fn row(c: &Correspondence) -> [f64; 9] {
    let (x, y, u, v) = (c.0.x, c.0.y, c.1.x, c.1.y);
    [u * x, u * y, u, v * x, v * y, v, x, y, 1.0]
}

fn to_matrix(f: &[f64]) -> Matrix3<f64> {
    Matrix3::new(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8])
}

/// Closest rank-2 matrix (smallest singular value set to zero, method §6).
pub fn enforce_rank2(f: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = f.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    // nalgebra sorts singular values in decreasing order.
    s[2] = 0.0;
    Some(u * Matrix3::from_diagonal(&s) * vt)
}

/// The 8-point solution through exactly eight normalised correspondences, rank 2 enforced.
pub fn minimal_fundamental(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    debug_assert_eq!(c.len(), 8);
    let a: [[f64; 9]; 8] = std::array::from_fn(|i| row(&c[i]));
    enforce_rank2(&to_matrix(&null_vector_8x9(a)?))
}

/// Least-squares 8-point on normalised correspondences (n ≥ 8), rank 2 enforced.
pub fn eight_point_normalised(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    if c.len() < 8 {
        return None;
    }
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for m in c {
        let v = SVector::<f64, 9>::from_row_slice(&row(m));
        ata += v * v.transpose();
    }
    enforce_rank2(&to_matrix(smallest_eigenvector(&ata)?.as_slice()))
}

/// The normalised 8-point fundamental matrix of pixel correspondences (n ≥ 8), unit norm.
pub fn fit_fundamental(c: &[Correspondence]) -> Option<Matrix3<f64>> {
    fit_normalised(c, eight_point_normalised, denormalise)
}

/// F = T_bᵀ Fn T_a, unit norm.
pub fn denormalise(
    fn_: &Matrix3<f64>,
    ta: &Matrix3<f64>,
    tb: &Matrix3<f64>,
) -> Option<Matrix3<f64>> {
    let f = tb.transpose() * fn_ * ta;
    let n = f.norm();
    (n > 0.0 && n.is_finite()).then(|| f / n)
}

/// Squared Sampson distance of a correspondence to F, pixels².
#[inline]
pub fn sampson_error(f: &Matrix3<f64>, c: &Correspondence) -> f64 {
    let a = Vector3::new(c.0.x, c.0.y, 1.0);
    let b = Vector3::new(c.1.x, c.1.y, 1.0);
    let fa = f * a;
    let ftb = f.transpose() * b;
    let e = b.dot(&fa);
    let d = fa.x * fa.x + fa.y * fa.y + ftb.x * ftb.x + ftb.y * ftb.y;
    if d <= 0.0 {
        return f64::INFINITY;
    }
    e * e / d
}

/// The epipoles of F as homogeneous unit vectors: e_a with F e_a = 0 (image a) and e_b with
/// Fᵀ e_b = 0 (image b) (method §6).
pub fn epipoles(f: &Matrix3<f64>) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let svd = f.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let e_a = vt.row(2).transpose().into_owned();
    let e_b = u.column(2).into_owned();
    Some((e_a, e_b))
}

/// The epipoles of F with their signs, from the cheirality of the matches (Hartley and
/// Zisserman 2004, §9.6.3): with both images taken by cameras of intrinsics `k`, E = Kᵀ F K is
/// split into the four motions (R, ±t), x_b-frame = R x_a-frame + t, and the one that puts the
/// most of the points `c` in front of both cameras is taken. Returns (e_a, e_b) = (K c_b, K c_a),
/// each camera centre as seen from the other camera, homogeneous, with the sign that says whether
/// it lies in front (third component > 0) or behind: what the null vectors of
/// [`epipoles`] leave open, and what a bearing over the full circle needs (method §6, §10).
/// `None` when `k` is singular or fewer than two thirds of the points agree on a motion.
pub fn oriented_epipoles(
    f: &Matrix3<f64>,
    k: &Matrix3<f64>,
    c: &[Correspondence],
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let k_inv = k.try_inverse()?;
    let svd = (k.transpose() * f * k).svd(true, true);
    let (mut u, mut vt) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if vt.determinant() < 0.0 {
        vt = -vt;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t0: Vector3<f64> = u.column(2).into_owned();
    let rays: Vec<(Vector3<f64>, Vector3<f64>)> = c
        .iter()
        .map(|(a, b)| {
            (
                k_inv * Vector3::new(a.x, a.y, 1.0),
                k_inv * Vector3::new(b.x, b.y, 1.0),
            )
        })
        .collect();
    let in_front = |r: &Matrix3<f64>, t: &Vector3<f64>| {
        rays.iter()
            .filter(|(a, b)| {
                // λ_b b = λ_a R a + t, solved by cross products.
                let ra = r * a;
                let n = b.cross(&ra);
                let n2 = n.norm_squared();
                let lambda_a = -b.cross(t).dot(&n) / n2;
                let lambda_b = t.cross(&ra).dot(&n) / n2;
                n2 > 0.0 && lambda_a > 0.0 && lambda_b > 0.0
            })
            .count()
    };
    let mut best: Option<(usize, Matrix3<f64>, Vector3<f64>)> = None;
    for r in [u * w * vt, u * w.transpose() * vt] {
        for t in [t0, -t0] {
            let n = in_front(&r, &t);
            if best.as_ref().is_none_or(|(m, _, _)| n > *m) {
                best = Some((n, r, t));
            }
        }
    }
    let (n, r, t) = best?;
    if 3 * n < 2 * c.len() {
        return None;
    }
    Some((k * -(r.transpose() * t), k * t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn oriented_epipoles_carry_the_sign_of_the_motion() {
        // Camera b ahead of, beside and behind camera a, turned either way: the oriented
        // epipoles are K t and −K Rᵀ t up to a positive factor, whatever F's sign.
        let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
        for (yaw, t) in [
            (0.15, Vector3::new(0.6, 0.05, 0.2)),
            (-0.3, Vector3::new(-0.4, 0.0, -1.5)),
            (0.05, Vector3::new(0.2, 0.02, 2.0)),
            (0.4, Vector3::new(1.0, 0.0, -0.1)),
        ] {
            let r = nalgebra::Rotation3::from_euler_angles(0.0, yaw, 0.0).into_inner();
            let mut rng = crate::rng::Rng::new(3);
            let mut c = Vec::new();
            while c.len() < 60 {
                let p = Vector3::new(
                    rng.uniform_in(-3.0, 3.0),
                    rng.uniform_in(-1.5, 1.5),
                    rng.uniform_in(6.0, 14.0),
                );
                let q = r * p + t;
                if q.z <= 0.5 {
                    continue;
                }
                let (pa, pb) = (k * p, k * q);
                let noise = |rng: &mut crate::rng::Rng| 0.3 * rng.gaussian();
                c.push((
                    Vector2::new(pa.x / pa.z + noise(&mut rng), pa.y / pa.z + noise(&mut rng)),
                    Vector2::new(pb.x / pb.z + noise(&mut rng), pb.y / pb.z + noise(&mut rng)),
                ));
            }
            let f = fit_fundamental(&c).unwrap();
            let (ca, cb) = (k * -(r.transpose() * t), k * t);
            for f in [f, -f] {
                let (ea, eb) = oriented_epipoles(&f, &k, &c).expect("oriented");
                for (e, truth) in [(ea, ca), (eb, cb)] {
                    let cos = e.normalize().dot(&truth.normalize());
                    assert!(cos > 0.999, "yaw {yaw}, t {t:?}: {e:?} against {truth:?}");
                }
            }
        }
        // A singular K gives none.
        let f = Matrix3::new(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0);
        assert!(oriented_epipoles(&f, &Matrix3::zeros(), &[]).is_none());
    }

    #[test]
    fn eight_point_on_exact_data_and_rank_two() {
        // Two cameras looking at a 3-D cloud; F from the known motion.
        let k = Matrix3::new(800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.02, 0.15, -0.01).into_inner();
        let t = Vector3::new(0.6, 0.05, 0.2);
        let mut c = Vec::new();
        for i in 0..40 {
            let p = Vector3::new(
                ((i * 37) % 17) as f64 * 0.3 - 2.5,
                ((i * 11) % 13) as f64 * 0.2 - 1.2,
                4.0 + ((i * 7) % 19) as f64 * 0.4,
            );
            let q = r * p + t;
            let pa = k * p;
            let pb = k * q;
            c.push((
                Vector2::new(pa.x / pa.z, pa.y / pa.z),
                Vector2::new(pb.x / pb.z, pb.y / pb.z),
            ));
        }
        let f = fit_fundamental(&c).unwrap();
        assert!(f.determinant().abs() < 1e-12);
        for m in &c {
            assert!(sampson_error(&f, m) < 1e-12);
        }
        let (ea, eb) = epipoles(&f).unwrap();
        // e_a is the image of camera b's centre (−Rᵀt) in a, e_b that of a's centre in b (t).
        let ca = k * (-(r.transpose() * t));
        let cb = k * t;
        assert!((ea.x / ea.z - ca.x / ca.z).abs() < 1e-6);
        assert!((eb.x / eb.z - cb.x / cb.z).abs() < 1e-6);
    }
}
