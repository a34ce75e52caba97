//! Fundamental matrix x_bᵀ F x_a = 0: normalised 8-point with rank 2 enforced (method §6,
//! thesis B.2–B.3), Sampson error and the epipoles as its null vectors.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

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

/// The parallax, pixels, under which a point counts as on the plane in
/// [`plane_parallax_epipoles`]: no line can be drawn through it (rounding, not noise: the
/// caller picks the points off the plane).
pub const MIN_PARALLAX_PX: f64 = 1e-9;

/// A line that misses the epipole by more than this many times the median line is left out of
/// [`plane_parallax_epipoles`]'s next fit.
const OUTLYING_LINE: f64 = 4.0;
/// The most fits again without outlying lines in [`plane_parallax_epipoles`].
const OUTLIER_ROUNDS: usize = 3;

/// The unit vector e that minimises Σ (lᵀ e)² over `lines`: the point they pass nearest.
/// `None` when they do not fix one (the two smallest eigenvalues of Σ l lᵀ within a factor
/// of 4, or the second negligible: one line, or none).
fn smallest_line_residual<'a>(
    lines: impl Iterator<Item = &'a Vector3<f64>>,
) -> Option<Vector3<f64>> {
    let scatter: Matrix3<f64> = lines.map(|l| l * l.transpose()).sum();
    let eig = scatter.symmetric_eigen();
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let [smallest, second, largest] = order.map(|i| eig.eigenvalues[i]);
    (second > 4.0 * smallest.max(0.0) && second > 1e-12 * largest)
        .then(|| eig.eigenvectors.column(order[0]).into_owned())
}

/// The epipoles of two views and their fundamental matrix F = \[e_b\]× H, given the homography
/// `h` induced by a plane (x_b ≈ H x_a) and correspondences `c` off that plane (plane and
/// parallax, Hartley and Zisserman 2004, §13.3; method §6). A point off the plane, mapped by H,
/// lands on the line through its match and the epipole e_b: its parallax line
/// l = H x_a × x_b. e_b is the unit vector that minimises Σ (lᵀ e)², in coordinates normalised
/// on the matches in image b, where the residual of a line is its distance from e_b times the
/// parallax's length (a long parallax fixes its line's direction better), and e_a = H⁻¹ e_b.
/// Two degrees of freedom, where the 8-point algorithm fits seven: on a scene mostly of one
/// plane the rest of F is set by H, and only the points off it say where the epipole is.
/// Returns (e_a, e_b, F), unit vectors and a unit-norm F, or `None` with fewer than two lines
/// (points whose parallax is under [`MIN_PARALLAX_PX`] give none) or lines that do not meet in
/// one point (all one line to within the data: the two smallest eigenvalues of Σ l lᵀ within a
/// factor of 4).
pub fn plane_parallax_epipoles(
    h: &Matrix3<f64>,
    c: &[Correspondence],
) -> Option<(Vector3<f64>, Vector3<f64>, Matrix3<f64>)> {
    let tb = super::normalising_transform(c.iter().map(|m| m.1));
    let tb_inv = tb.try_inverse()?;
    // Each line through H x_a and x_b, in normalised coordinates, with x_b.
    let lines: Vec<(Vector3<f64>, Vector2<f64>)> = c
        .iter()
        .filter_map(|(a, b)| {
            let mapped = h * Vector3::new(a.x, a.y, 1.0);
            let mapped = mapped.xy() / mapped.z;
            // A point on the plane gives no line (and a point mapped to infinity no parallax).
            ((mapped - b).norm() > MIN_PARALLAX_PX).then(|| {
                let (p, q) = (super::apply(&tb, &mapped), super::apply(&tb, b));
                (
                    Vector3::new(p.x, p.y, 1.0).cross(&Vector3::new(q.x, q.y, 1.0)),
                    q,
                )
            })
        })
        .collect();
    if lines.len() < 2 {
        return None;
    }
    let mut kept: Vec<&(Vector3<f64>, Vector2<f64>)> = lines.iter().collect();
    let mut e = smallest_line_residual(kept.iter().map(|(l, _)| l))?;
    // Lines that miss that point by far more than the rest (a wrong match, or a keypoint on an
    // occluding edge, consistent with F within its threshold) are left out and the rest fitted
    // again. A line's miss is measured as the distance of H x_a from the line through x_b and
    // e (|lᵀe| over x_b's distance from e): the same for every line under the same pixel noise,
    // where lᵀe grows with the distance from the epipole.
    for _ in 0..OUTLIER_ROUNDS {
        let miss = |(l, q): &(Vector3<f64>, Vector2<f64>)| {
            l.dot(&e).abs() / (e.xy() - e.z * q).norm().max(f64::MIN_POSITIVE)
        };
        let mut misses: Vec<f64> = kept.iter().map(|x| miss(x)).collect();
        misses.sort_by(f64::total_cmp);
        let bound = OUTLYING_LINE * misses[misses.len() / 2];
        let before = kept.len();
        kept.retain(|x| miss(x) <= bound);
        if kept.len() == before {
            break;
        }
        e = smallest_line_residual(kept.iter().map(|(l, _)| l))?;
    }
    let e_b = (tb_inv * e).normalize();
    let e_a = (h.try_inverse()? * e_b).normalize();
    let f = e_b.cross_matrix() * h;
    let n = f.norm();
    (n > 0.0 && e_a.iter().chain(e_b.iter()).all(|v| v.is_finite())).then(|| (e_a, e_b, f / n))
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

    /// A wall (the plane z = 10 in camera a's frame) and boards in front of it seen by two
    /// cameras of intrinsics `k`, camera b at x_b = R x_a + t: the homography of the wall
    /// (x_b ≈ H x_a), the wall's matches and the boards', with Gaussian pixel noise `sigma`.
    #[allow(clippy::type_complexity)]
    fn wall_and_boards(
        k: &Matrix3<f64>,
        r: &Matrix3<f64>,
        t: &Vector3<f64>,
        sigma: f64,
        seed: u64,
    ) -> (Matrix3<f64>, Vec<Correspondence>, Vec<Correspondence>) {
        let n = Vector3::new(0.0, 0.0, 1.0);
        let h = k * (r + t * n.transpose() / 10.0) * k.try_inverse().unwrap();
        let mut rng = crate::rng::Rng::new(seed);
        let project = |p: Vector3<f64>, rng: &mut crate::rng::Rng| {
            let (pa, pb) = (k * p, k * (r * p + t));
            let mut noise = || sigma * rng.gaussian();
            (
                Vector2::new(pa.x / pa.z + noise(), pa.y / pa.z + noise()),
                Vector2::new(pb.x / pb.z + noise(), pb.y / pb.z + noise()),
            )
        };
        let wall = (0..200)
            .map(|_| {
                let p = Vector3::new(rng.uniform_in(-3.0, 3.0), rng.uniform_in(-2.0, 2.0), 10.0);
                project(p, &mut rng)
            })
            .collect();
        // Two boards, 5 and 6.5 m in front of the wall, to either side.
        let boards = (0..40)
            .map(|i| {
                let (x0, z) = if i % 2 == 0 { (-1.5, 5.0) } else { (0.8, 3.5) };
                let p = Vector3::new(x0 + rng.uniform_in(0.0, 0.8), rng.uniform_in(-0.5, 0.5), z);
                project(p, &mut rng)
            })
            .collect();
        (h, wall, boards)
    }

    /// The difference of the bearings (in the camera's x–z plane, ψ's) of two homogeneous
    /// points as seen from the camera of `k`, rad, up to the points' signs.
    fn bearing_between(k: &Matrix3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let k_inv = k.try_inverse().unwrap();
        let (ra, rb) = (k_inv * a, k_inv * b);
        let d = (ra.x.atan2(ra.z) - rb.x.atan2(rb.z)).rem_euclid(std::f64::consts::PI);
        d.min(std::f64::consts::PI - d)
    }

    /// The angle between two homogeneous points as seen from the camera of `k`, rad.
    fn angle_between(k: &Matrix3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let k_inv = k.try_inverse().unwrap();
        let (ra, rb) = ((k_inv * a).normalize(), (k_inv * b).normalize());
        ra.dot(&rb).abs().min(1.0).acos()
    }

    #[test]
    fn plane_and_parallax_give_the_epipoles_and_f_of_the_motion() {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        for (yaw, t) in [
            (0.1f64, Vector3::new(0.3, 0.0, -2.0)),
            (-0.2, Vector3::new(-0.5, 0.0, 0.4)),
            // Sideways: the epipoles at infinity, the parallax lines parallel.
            (0.0, Vector3::new(1.0, 0.0, 0.0)),
        ] {
            let r = nalgebra::Rotation3::from_euler_angles(0.0, yaw, 0.0).into_inner();
            let (h, wall, boards) = wall_and_boards(&k, &r, &t, 0.0, 5);
            let (ea, eb, f) = plane_parallax_epipoles(&h, &boards).expect("determined");
            let (ca, cb) = (k * -(r.transpose() * t), k * t);
            assert!(
                angle_between(&k, &ea, &ca) < 1e-9,
                "yaw {yaw}: {ea:?} {ca:?}"
            );
            assert!(
                angle_between(&k, &eb, &cb) < 1e-9,
                "yaw {yaw}: {eb:?} {cb:?}"
            );
            for m in wall.iter().chain(&boards) {
                assert!(sampson_error(&f, m) < 1e-12, "yaw {yaw}: {m:?}");
            }
        }
    }

    /// Over 40 draws of 0.3 px noise at 0.4 m from the goal, the median error of ψ (the target
    /// epipole's bearing) of the 8-point F of all matches and of plane and parallax with H
    /// fitted to the noisy wall, with `wrong` of the boards' matches moved 6 px at right angles
    /// to their parallax (a keypoint at an occluding edge).
    fn short_baseline_errors(wrong: usize) -> (f64, f64) {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.05, 0.0).into_inner();
        let t = Vector3::new(0.1, 0.0, -0.4);
        let truth = k * -(r.transpose() * t);
        let (mut ours, mut eight) = (Vec::new(), Vec::new());
        for seed in 0..40 {
            let (_, wall, mut boards) = wall_and_boards(&k, &r, &t, 0.3, seed);
            let h = crate::estimate::fit_homography(&wall).unwrap();
            for (a, b) in boards.iter_mut().take(wrong) {
                let mapped = h * Vector3::new(a.x, a.y, 1.0);
                let along = (*b - mapped.xy() / mapped.z).normalize();
                *b += 6.0 * Vector2::new(-along.y, along.x);
            }
            let (ea, _, _) = plane_parallax_epipoles(&h, &boards).expect("determined");
            ours.push(bearing_between(&k, &ea, &truth).to_degrees());
            let all: Vec<Correspondence> = wall.iter().chain(&boards).copied().collect();
            let (e8, _) = epipoles(&fit_fundamental(&all).unwrap()).unwrap();
            eight.push(bearing_between(&k, &e8, &truth).to_degrees());
        }
        let median = |v: &mut Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        (median(&mut ours), median(&mut eight))
    }

    #[test]
    fn plane_and_parallax_beat_eight_points_at_a_short_baseline_and_leave_wrong_lines_out() {
        let (ours, eight) = short_baseline_errors(0);
        assert!(
            ours < eight,
            "plane and parallax {ours}°, 8 points {eight}°"
        );
        // Three wrong lines of forty are left out: the error stays that of the clean data,
        // where the 8-point F's grows several times.
        let (wrong, eight_wrong) = short_baseline_errors(3);
        assert!(
            eight_wrong > 3.0 * eight,
            "8 points: {eight_wrong}° against {eight}°"
        );
        assert!(
            wrong < 1.2 * ours,
            "{wrong}° with three wrong lines, {ours}° without"
        );
    }

    #[test]
    fn plane_and_parallax_refuse_lines_that_do_not_meet_in_a_point() {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let r = Matrix3::identity();
        let t = Vector3::new(0.2, 0.0, -1.0);
        let (h, _, boards) = wall_and_boards(&k, &r, &t, 0.0, 2);
        // One point off the plane is one line; the same line twice does not fix a point.
        assert!(plane_parallax_epipoles(&h, &boards[..1]).is_none());
        assert!(plane_parallax_epipoles(&h, &[boards[0], boards[0]]).is_none());
        // Points on the plane have no parallax: no lines at all.
        let on_plane: Vec<Correspondence> = boards
            .iter()
            .map(|(a, _)| {
                let b = h * Vector3::new(a.x, a.y, 1.0);
                (*a, Vector2::new(b.x / b.z, b.y / b.z))
            })
            .collect();
        assert!(plane_parallax_epipoles(&h, &on_plane).is_none());
    }
}
