//! Tension distribution for a fully constrained robot of any redundancy: the
//! minimum 2-norm tensions `t` with `W t = f` and `lo <= t <= hi`, where `W` is
//! the `n x m` structure matrix (`J^T`) and `f` the wrench the cables must
//! supply.
//!
//! Method (exact, bounded, allocation-free): every solution is `t = t_p + N l`
//! with `t_p = W^T (W W^T)^-1 f` the minimum-norm particular solution and `N`
//! an orthonormal basis of the null space of `W` (`d = m - n` columns). As
//! `t_p` is orthogonal to the null space, `|t|^2 = |t_p|^2 + |l|^2`, so the
//! problem is the projection of the origin onto the polytope
//! `lo - t_p <= N l <= hi - t_p` in `d` dimensions. The optimum is the
//! projection of the origin onto the affine hull of some face, fixed by at
//! most `d` linearly independent active bounds; the method projects onto every
//! such set of at most `d` bounds and keeps the feasible point of least norm
//! (for `d = 2` and `m = 8`: 137 projections of at most 2 x 2). It is meant for
//! small redundancy, `d <= MAX_REDUNDANCY`.

use nalgebra::{SMatrix, SVector};

/// Largest redundancy `m - n` handled (face sets of at most this many bounds).
pub const MAX_REDUNDANCY: usize = 4;

/// Relative tolerance on the bounds when a candidate is tested for feasibility.
const FEAS_TOL: f64 = 1e-9;

/// The distribution found, or the nearest bounded one when none is feasible.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Distribution<const M: usize> {
    /// Tensions (N).
    pub tensions: SVector<f64, M>,
    /// `false` when no tensions in `[lo, hi]` supply the wrench: `tensions`
    /// is then the minimum-norm solution clamped to the bounds, which supplies
    /// a different wrench.
    pub feasible: bool,
}

/// Why no distribution could be computed at all.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TensionError {
    /// `W W^T` is singular: the cables do not span every wrench direction.
    Singular,
    /// `m - n` is larger than [`MAX_REDUNDANCY`] or not positive.
    Redundancy,
}

/// Minimum 2-norm tensions with `W t = f` and `lo <= t <= hi`.
pub fn min_norm<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> Result<Distribution<M>, TensionError> {
    if M <= N || M - N > MAX_REDUNDANCY {
        return Err(TensionError::Redundancy);
    }
    let d = M - N;
    let wwt = w * w.transpose();
    let chol = wwt.cholesky().ok_or(TensionError::Singular)?;
    let tp = w.transpose() * chol.solve(f);
    if !tp.iter().all(|v| v.is_finite()) {
        return Err(TensionError::Singular);
    }
    // Null-space basis: pivoted Gram-Schmidt on the columns of the projector
    // I - W^T (W W^T)^-1 W, whose range is the null space (rank d).
    let proj = SMatrix::<f64, M, M>::identity() - w.transpose() * chol.solve(w);
    let mut basis = [SVector::<f64, M>::zeros(); MAX_REDUNDANCY];
    for k in 0..d {
        let mut best = (0.0, SVector::<f64, M>::zeros());
        for j in 0..M {
            let mut c = proj.column(j).into_owned();
            for b in basis.iter().take(k) {
                c -= b * b.dot(&c);
            }
            let n = c.norm();
            if n > best.0 {
                best = (n, c / n);
            }
        }
        if best.0 < 1e-9 {
            return Err(TensionError::Singular);
        }
        basis[k] = best.1;
    }
    // Constraint j < M: N_j l <= hi_j - tp_j; j >= M: -N_j l <= tp_j - lo_j.
    let row = |j: usize| -> [f64; MAX_REDUNDANCY] {
        let (i, sign) = if j < M { (j, 1.0) } else { (j - M, -1.0) };
        let mut a = [0.0; MAX_REDUNDANCY];
        for (k, ak) in a.iter_mut().enumerate().take(d) {
            *ak = sign * basis[k][i];
        }
        a
    };
    let rhs = |j: usize| -> f64 {
        if j < M {
            hi[j] - tp[j]
        } else {
            tp[j - M] - lo[j - M]
        }
    };
    let scale = lo
        .iter()
        .chain(hi.iter())
        .filter(|v| v.is_finite())
        .fold(1.0f64, |s, v| s.max(v.abs()));
    let feasible = |l: &[f64; MAX_REDUNDANCY]| -> bool {
        (0..2 * M).all(|j| {
            let a = row(j);
            let lhs: f64 = (0..d).map(|k| a[k] * l[k]).sum();
            lhs <= rhs(j) + FEAS_TOL * scale
        })
    };
    let mut best: Option<([f64; MAX_REDUNDANCY], f64)> = None;
    let mut set = [0usize; MAX_REDUNDANCY];
    for k in 0..=d {
        // Every increasing k-subset of the 2M bounds.
        for (s, v) in set.iter_mut().enumerate().take(k) {
            *v = s;
        }
        loop {
            if let Some(l) = project(&set[..k], &row, &rhs, d) {
                let norm: f64 = l.iter().map(|v| v * v).sum();
                if best.is_none_or(|(_, b)| norm < b) && feasible(&l) {
                    best = Some((l, norm));
                }
            }
            if !next_subset(&mut set[..k], 2 * M) {
                break;
            }
        }
    }
    match best {
        Some((l, _)) => {
            let mut t = tp;
            for k in 0..d {
                t += basis[k] * l[k];
            }
            // Round-off may leave a bound crossed by ~1e-12.
            Ok(Distribution {
                tensions: t.zip_zip_map(lo, hi, |v, a, b| v.clamp(a, b.max(a))),
                feasible: true,
            })
        }
        None => Ok(Distribution {
            tensions: tp.zip_zip_map(lo, hi, |v, a, b| v.clamp(a, b.max(a))),
            feasible: false,
        }),
    }
}

/// Projection of the origin onto `{l : a_j l = b_j, j in set}` (`None` when
/// the bounds in `set` are linearly dependent).
fn project(
    set: &[usize],
    row: &dyn Fn(usize) -> [f64; MAX_REDUNDANCY],
    rhs: &dyn Fn(usize) -> f64,
    d: usize,
) -> Option<[f64; MAX_REDUNDANCY]> {
    let k = set.len();
    let mut l = [0.0; MAX_REDUNDANCY];
    if k == 0 {
        return Some(l);
    }
    let rows: [[f64; MAX_REDUNDANCY]; MAX_REDUNDANCY] = std::array::from_fn(|i| {
        if i < k {
            row(set[i])
        } else {
            [0.0; MAX_REDUNDANCY]
        }
    });
    // Gram matrix of the active rows, padded with the identity to 4 x 4.
    let mut g = SMatrix::<f64, MAX_REDUNDANCY, MAX_REDUNDANCY>::identity();
    let mut b = SVector::<f64, MAX_REDUNDANCY>::zeros();
    for i in 0..k {
        b[i] = rhs(set[i]);
        for j in 0..k {
            g[(i, j)] = (0..d).map(|c| rows[i][c] * rows[j][c]).sum();
        }
    }
    // Dependent rows (for instance one cable's upper and lower bound) give a
    // singular Gram matrix; the 1e-12 guards against nearly parallel ones.
    let lu = g.lu();
    if lu.determinant().abs() < 1e-12 {
        return None;
    }
    let mu = lu.solve(&b)?;
    for (i, r) in rows.iter().enumerate().take(k) {
        for c in 0..d {
            l[c] += r[c] * mu[i];
        }
    }
    Some(l)
}

/// Advance `set` to the next increasing subset of `0..n`; `false` after the last.
fn next_subset(set: &mut [usize], n: usize) -> bool {
    let k = set.len();
    for i in (0..k).rev() {
        if set[i] < n - k + i {
            set[i] += 1;
            for j in i + 1..k {
                set[j] = set[j - 1] + 1;
            }
            return true;
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_problem(rng: &mut Rng) -> (SMatrix<f64, 6, 8>, SVector<f64, 6>) {
        let w = SMatrix::<f64, 6, 8>::from_fn(|_, _| rng.range(-1.0, 1.0));
        // A wrench that a positive combination supplies, so that some bounds are
        // feasible and the lower bound is active for some cables.
        let t = SVector::<f64, 8>::from_fn(|_, _| rng.range(0.0, 100.0));
        (w, w * t)
    }

    #[test]
    fn optimum_satisfies_the_wrench_and_bounds_and_no_feasible_point_is_shorter() {
        let mut rng = Rng::new(7);
        let mut checked = 0;
        for _ in 0..40 {
            let (w, f) = random_problem(&mut rng);
            let lo = SVector::<f64, 8>::repeat(10.0);
            let hi = SVector::<f64, 8>::repeat(400.0);
            let d = min_norm(&w, &f, &lo, &hi).unwrap();
            if !d.feasible {
                continue;
            }
            checked += 1;
            let t = d.tensions;
            assert!((w * t - f).norm() < 1e-8 * f.norm().max(1.0));
            assert!(t.iter().all(|&v| (10.0..=400.0).contains(&v)));
            // Random feasible points in the null space are never shorter.
            let wwt = (w * w.transpose()).cholesky().unwrap();
            let proj = SMatrix::<f64, 8, 8>::identity() - w.transpose() * wwt.solve(&w);
            for _ in 0..2000 {
                let dir = proj * SVector::<f64, 8>::from_fn(|_, _| rng.range(-1.0, 1.0));
                let cand = t + dir * rng.range(0.0, 50.0);
                if cand.iter().all(|&v| (10.0..=400.0).contains(&v)) {
                    assert!(
                        cand.norm() >= t.norm() - 1e-9,
                        "{} < {}",
                        cand.norm(),
                        t.norm()
                    );
                }
            }
        }
        assert!(checked >= 10, "only {checked} feasible problems");
    }

    #[test]
    fn unconstrained_optimum_is_the_particular_solution() {
        let mut rng = Rng::new(3);
        let (w, f) = random_problem(&mut rng);
        let lo = SVector::<f64, 8>::repeat(f64::NEG_INFINITY);
        let hi = SVector::<f64, 8>::repeat(f64::INFINITY);
        let d = min_norm(&w, &f, &lo, &hi).unwrap();
        let tp = w.transpose() * (w * w.transpose()).cholesky().unwrap().solve(&f);
        assert!(d.feasible && (d.tensions - tp).norm() < 1e-9);
    }

    #[test]
    fn infeasible_bounds_are_reported_not_hidden() {
        let mut rng = Rng::new(5);
        let (w, f) = random_problem(&mut rng);
        // A ceiling far below what the wrench needs.
        let lo = SVector::<f64, 8>::repeat(0.0);
        let hi = SVector::<f64, 8>::repeat(1e-3);
        let d = min_norm(&w, &f, &lo, &hi).unwrap();
        assert!(!d.feasible);
        assert!(d.tensions.iter().all(|&v| (0.0..=1e-3).contains(&v)));
    }

    #[test]
    fn singular_structure_and_bad_redundancy_are_errors() {
        let w = SMatrix::<f64, 6, 8>::zeros();
        let z8 = SVector::<f64, 8>::zeros();
        assert_eq!(
            min_norm(&w, &SVector::<f64, 6>::zeros(), &z8, &z8),
            Err(TensionError::Singular)
        );
        let sq = SMatrix::<f64, 3, 3>::identity();
        let z3 = SVector::<f64, 3>::zeros();
        assert_eq!(min_norm(&sq, &z3, &z3, &z3), Err(TensionError::Redundancy));
    }

    #[test]
    fn subsets_are_enumerated_once_each() {
        let mut set = [0, 1];
        let mut n = 1;
        while next_subset(&mut set, 5) {
            n += 1;
        }
        assert_eq!(n, 10);
    }
}
