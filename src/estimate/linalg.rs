//! Small dense solvers for the estimators.

use nalgebra::{SMatrix, SVector};

/// The null vector of an 8×9 matrix by Gaussian elimination with complete pivoting (the
/// minimal solvers of the homography and the 8-point fundamental matrix); `None` when the rank
/// is below 8 (a degenerate sample).
pub fn null_vector_8x9(mut a: [[f64; 9]; 8]) -> Option<[f64; 9]> {
    let mut cols: [usize; 9] = std::array::from_fn(|i| i);
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale == 0.0 || !scale.is_finite() {
        return None;
    }
    for k in 0..8 {
        // Largest pivot in the remaining block.
        let (mut pr, mut pc, mut best) = (k, k, 0.0);
        for (r, row) in a.iter().enumerate().skip(k) {
            for (c, v) in row.iter().enumerate().skip(k) {
                if v.abs() > best {
                    best = v.abs();
                    pr = r;
                    pc = c;
                }
            }
        }
        if best < 1e-10 * scale {
            return None;
        }
        a.swap(k, pr);
        if pc != k {
            for row in a.iter_mut() {
                row.swap(k, pc);
            }
            cols.swap(k, pc);
        }
        let piv = a[k][k];
        for r in 0..8 {
            if r != k {
                let f = a[r][k] / piv;
                if f != 0.0 {
                    let pivot_row = a[k];
                    for (v, p) in a[r].iter_mut().zip(pivot_row.iter()).skip(k) {
                        *v -= f * p;
                    }
                }
            }
        }
    }
    // Reduced form: a[k][k] x_k + a[k][8] x_8 = 0 with x_8 = 1.
    let mut y = [0.0; 9];
    y[8] = 1.0;
    for k in 0..8 {
        y[k] = -a[k][8] / a[k][k];
    }
    let mut x = [0.0; 9];
    for (i, &c) in cols.iter().enumerate() {
        x[c] = y[i];
    }
    let n = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    x.iter_mut().for_each(|v| *v /= n);
    Some(x)
}

/// The unit vector minimising ‖A h‖ given the normal matrix AᵀA (9×9): the eigenvector of its
/// smallest eigenvalue (the DLT least-squares solution, method §5.3).
pub fn smallest_eigenvector(ata: &SMatrix<f64, 9, 9>) -> Option<SVector<f64, 9>> {
    if !ata.iter().all(|v| v.is_finite()) {
        return None;
    }
    let eig = ata.symmetric_eigen();
    let (i, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    Some(eig.eigenvectors.column(i).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn null_vector_of_a_rank_8_matrix() {
        let x: [f64; 9] = [0.3, -0.1, 0.7, 0.2, 0.5, -0.4, 0.05, 0.01, 0.9];
        // Rows orthogonal to x.
        let mut a = [[0.0; 9]; 8];
        let mut rng = crate::rng::Rng::new(11);
        for row in a.iter_mut() {
            for v in row.iter_mut() {
                *v = rng.uniform_in(-1.0, 1.0);
            }
            let d: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum::<f64>()
                / x.iter().map(|v| v * v).sum::<f64>();
            for (v, xv) in row.iter_mut().zip(&x) {
                *v -= d * xv;
            }
        }
        let n = null_vector_8x9(a).unwrap();
        let xn = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let dot: f64 = n.iter().zip(&x).map(|(a, b)| a * b / xn).sum();
        assert!((dot.abs() - 1.0).abs() < 1e-9, "{dot}");
        let mut degenerate = a;
        degenerate[7] = degenerate[6];
        assert!(null_vector_8x9(degenerate).is_none());
    }
}
