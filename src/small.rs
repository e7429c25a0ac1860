//! Products of small fixed-size matrices, always inlined, in nalgebra's own
//! order of operations, so that their results are nalgebra's to the bit
//! (all but [`norm_quick`], which says so); and an `L D L^T` factor of a
//! small symmetric matrix ([`Ldlt`]).
//!
//! Why: where nalgebra's product is not inlined it is a call of its own,
//! compiled for the baseline x86-64 even when its caller is one of the AVX2
//! copies of [`crate::simd`] (a target feature does not cross a call). These
//! run inside their caller and take its instructions. Measured on a Case S
//! period (callgrind), the tension distribution's products alone were two
//! such calls of about 400 instructions each.

use nalgebra::{SMatrix, SVector};

/// `SVector::from_fn(|i, _| f(i))`, inlined.
#[inline(always)]
pub fn vector_of<const M: usize>(mut f: impl FnMut(usize) -> f64) -> SVector<f64, M> {
    let mut v = SVector::<f64, M>::zeros();
    for i in 0..M {
        v[i] = f(i);
    }
    v
}

/// `a * x` in nalgebra's order (`gemv`): the columns of `a` scaled by the
/// entries of `x` and summed from the first.
#[inline(always)]
pub fn mul_mv<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    x: &SVector<f64, C>,
) -> SVector<f64, R> {
    let mut y = SVector::<f64, R>::zeros();
    if C == 0 {
        return y;
    }
    for i in 0..R {
        y[i] = a[(i, 0)] * x[0];
    }
    for k in 1..C {
        for i in 0..R {
            y[i] += a[(i, k)] * x[k];
        }
    }
    y
}

/// `a * b` in nalgebra's order (`gemm`): each column [`mul_mv`].
#[inline(always)]
pub fn mul_mm<const R: usize, const K: usize, const C: usize>(
    a: &SMatrix<f64, R, K>,
    b: &SMatrix<f64, K, C>,
) -> SMatrix<f64, R, C> {
    let mut y = SMatrix::<f64, R, C>::zeros();
    for j in 0..C {
        y.set_column(j, &mul_mv(a, &b.column(j).into_owned()));
    }
    y
}

/// A symmetric positive definite matrix factored as `L D L^T` (`L` unit
/// lower triangular, `D` diagonal): a Cholesky factor without its square
/// roots, and solves without divisions. Not nalgebra's: its own order of
/// operations (tested against nalgebra's Cholesky solve to round-off).
///
/// Why: the tension distribution factors a 6 x 6 Gram matrix every period,
/// and the factor and its two triangular solves are one chain of dependent
/// operations. A square root and a division per column, and a division per
/// row of each solve, made most of its time; here a column costs one
/// division, and the solves multiply by the pivots' inverses.
#[derive(Debug, Clone, Copy)]
pub struct Ldlt<const N: usize> {
    /// `L` below the diagonal (the diagonal and above are not used).
    l: SMatrix<f64, N, N>,
    /// The pivots, `D`'s diagonal, and their inverses.
    d: SVector<f64, N>,
    inv_d: SVector<f64, N>,
}

impl<const N: usize> Ldlt<N> {
    /// The factor of `a` (its lower triangle is read); `None` where a pivot
    /// is zero, negative or NaN (not positive definite).
    #[inline(always)]
    pub fn new(a: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut l = *a;
        let mut d = SVector::<f64, N>::zeros();
        let mut inv_d = SVector::<f64, N>::zeros();
        for j in 0..N {
            // Column j less the earlier columns, each scaled by its pivot
            // and row j's entry: below the diagonal L_ij d_j, on it d_j.
            for k in 0..j {
                let factor = l[(j, k)] * d[k];
                for i in j..N {
                    l[(i, j)] -= factor * l[(i, k)];
                }
            }
            let dj = l[(j, j)];
            if dj.is_nan() || dj <= 0.0 {
                return None;
            }
            d[j] = dj;
            inv_d[j] = 1.0 / dj;
            for i in j + 1..N {
                l[(i, j)] *= inv_d[j];
            }
        }
        Some(Ldlt { l, d, inv_d })
    }

    /// The pivots `D` (the squares of the Cholesky factor's diagonal).
    pub fn pivots(&self) -> &SVector<f64, N> {
        &self.d
    }

    /// `x` with `L D L^T x = b`.
    #[inline(always)]
    pub fn solve(&self, b: &SVector<f64, N>) -> SVector<f64, N> {
        let l = &self.l;
        let mut x = *b;
        for k in 0..N {
            for i in k + 1..N {
                x[i] -= l[(i, k)] * x[k];
            }
        }
        for i in 0..N {
            x[i] *= self.inv_d[i];
        }
        for k in (0..N).rev() {
            for i in 0..k {
                x[i] -= l[(k, i)] * x[k];
            }
        }
        x
    }

    /// [`Self::solve`] for each column of `b`.
    pub fn solve_columns<const C: usize>(&self, b: &SMatrix<f64, N, C>) -> SMatrix<f64, N, C> {
        let mut x = *b;
        for j in 0..C {
            x.set_column(j, &self.solve(&b.column(j).into_owned()));
        }
        x
    }
}

/// `a.tr_mul(x)` in nalgebra's order: each entry the dot product of a
/// column of `a` with `x` ([`dot`]). (`a.transpose() * x` is a different
/// order: [`mul_mv`] of the transpose.)
#[inline(always)]
pub fn tr_mul_v<const R: usize, const C: usize>(
    a: &SMatrix<f64, R, C>,
    x: &SVector<f64, R>,
) -> SVector<f64, C> {
    vector_of(|j| dot::<R>(|i| a[(i, j)] * x[i]))
}

/// The Frobenius norm of `a`, its squares summed in four running sums over
/// the entries in storage order: not nalgebra's order, so its last bits may
/// differ, for a norm that only scales a tolerance. It runs four entries at
/// a time in an AVX2 copy, where nalgebra's order (each column summed on its
/// own, then the columns in turn) adds one entry at a time.
#[inline(always)]
pub fn norm_quick<const R: usize, const C: usize>(a: &SMatrix<f64, R, C>) -> f64 {
    let x = a.as_slice();
    let mut acc = [0.0; 4];
    let whole = x.len() / 4 * 4;
    for c in (0..whole).step_by(4) {
        for l in 0..4 {
            acc[l] += x[c + l] * x[c + l];
        }
    }
    for (l, v) in x[whole..].iter().enumerate() {
        acc[l] += v * v;
    }
    ((acc[0] + acc[1]) + (acc[2] + acc[3])).sqrt()
}

/// `sum_i p(i)` for `i < L` in the order of nalgebra's `dot`: closed forms
/// for 2, 3 and 4 terms, otherwise eight running sums per block of eight,
/// folded in pairs, then the remainder one by one.
#[inline(always)]
pub fn dot<const L: usize>(p: impl Fn(usize) -> f64) -> f64 {
    match L {
        2 => p(0) + p(1),
        3 => p(0) + p(1) + p(2),
        4 => {
            let (a, b) = (p(0) + p(2), p(1) + p(3));
            a + b
        }
        _ => {
            let mut acc = [0.0; 8];
            let mut i = 0;
            while L - i >= 8 {
                for (j, a) in acc.iter_mut().enumerate() {
                    *a += p(i + j);
                }
                i += 8;
            }
            let mut res = 0.0;
            res += acc[0] + acc[4];
            res += acc[1] + acc[5];
            res += acc[2] + acc[6];
            res += acc[3] + acc[7];
            for k in i..L {
                res += p(k);
            }
            res
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random<const R: usize, const C: usize>(rng: &mut Rng) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| rng.range(-1.0, 1.0) * 10f64.powf(rng.range(-3.0, 3.0)))
    }

    /// Bit for bit against nalgebra, at every size the robots use.
    fn same_bits<const R: usize, const C: usize>(rng: &mut Rng) {
        for _ in 0..200 {
            let a = random::<R, C>(rng);
            let x = random::<C, 1>(rng);
            let z = random::<R, 1>(rng);
            assert_eq!(mul_mv(&a, &x).map(f64::to_bits), (a * x).map(f64::to_bits));
            assert_eq!(
                tr_mul_v(&a, &z).map(f64::to_bits),
                a.tr_mul(&z).map(f64::to_bits)
            );
            let b = random::<C, 5>(rng);
            assert_eq!(mul_mm(&a, &b).map(f64::to_bits), (a * b).map(f64::to_bits));
            let v: SVector<f64, C> = vector_of(|i| x[i] * 2.0);
            assert_eq!(v, x * 2.0);
        }
    }

    #[test]
    fn ldlt_solves_as_nalgebras_cholesky_does() {
        let mut rng = Rng::new(5);
        for _ in 0..500 {
            // Gram matrices of the robots' sizes, scaled over six decades.
            let scale = 10f64.powf(rng.range(-3.0, 3.0));
            let w = SMatrix::<f64, 6, 8>::from_fn(|_, _| rng.range(-1.0, 1.0) * scale);
            let g = w * w.transpose();
            let b = random::<6, 1>(&mut rng);
            let want = g.cholesky().unwrap().solve(&b);
            let f = Ldlt::new(&g).unwrap();
            let got = f.solve(&b);
            // Relative to what round-off in a solve of this condition allows.
            let cond = g.norm() * g.try_inverse().unwrap().norm();
            let err = (got - want).norm() / want.norm();
            assert!(err < 1e-15 * cond, "{err} at condition {cond}");
            assert!((g * got - b).norm() <= 1e-12 * g.norm() * got.norm());
            // The pivots are the squared diagonal of the Cholesky factor.
            let l = g.cholesky().unwrap().l();
            for i in 0..6 {
                let c = l[(i, i)] * l[(i, i)];
                assert!((f.pivots()[i] - c).abs() <= 1e-15 * cond * c);
            }
            let cols = f.solve_columns(&SMatrix::<f64, 6, 2>::from_columns(&[b, b * 2.0]));
            assert_eq!(cols.column(0), got);
            assert_eq!(cols.column(1), f.solve(&(b * 2.0)));
            // Only the lower triangle is read: garbage above changes nothing.
            let mut dirty = g;
            for i in 0..6 {
                for j in i + 1..6 {
                    dirty[(i, j)] = f64::NAN;
                }
            }
            assert_eq!(Ldlt::new(&dirty).unwrap().solve(&b), got);
        }
        // Not positive definite: a zero row and column, a NaN, a negative pivot.
        let mut bad = SMatrix::<f64, 3, 3>::identity();
        bad[(1, 1)] = 0.0;
        assert!(Ldlt::new(&bad).is_none());
        bad[(1, 1)] = f64::NAN;
        assert!(Ldlt::new(&bad).is_none());
        bad[(1, 1)] = -1.0;
        assert!(Ldlt::new(&bad).is_none());
        assert!(Ldlt::new(&SMatrix::<f64, 3, 3>::identity()).is_some());
    }

    #[test]
    fn the_quick_norm_is_nalgebras_to_round_off() {
        let mut rng = Rng::new(9);
        fn check<const R: usize, const C: usize>(rng: &mut Rng) {
            for _ in 0..200 {
                let a = random::<R, C>(rng);
                let (got, want) = (norm_quick(&a), a.norm());
                assert!(
                    (got - want).abs() <= 4.0 * f64::EPSILON * want,
                    "{got} {want}"
                );
            }
        }
        // The robots' wrench matrices, and sizes whose entries do not fill
        // whole groups of four.
        check::<6, 8>(&mut rng);
        check::<3, 4>(&mut rng);
        check::<3, 3>(&mut rng);
        check::<6, 7>(&mut rng);
        check::<1, 1>(&mut rng);
        check::<3, 5>(&mut rng);
        assert_eq!(norm_quick(&SMatrix::<f64, 6, 8>::zeros()), 0.0);
        let mut a = SMatrix::<f64, 3, 3>::identity();
        a[(2, 1)] = f64::NAN;
        assert!(norm_quick(&a).is_nan());
        a[(2, 1)] = f64::INFINITY;
        assert_eq!(norm_quick(&a), f64::INFINITY);
        // In the entries after the last whole group of four too.
        let mut a = SMatrix::<f64, 3, 5>::zeros();
        a[(2, 4)] = f64::NAN;
        assert!(norm_quick(&a).is_nan());
    }

    #[test]
    fn products_are_nalgebras_to_the_bit() {
        let mut rng = Rng::new(3);
        same_bits::<3, 4>(&mut rng);
        same_bits::<4, 3>(&mut rng);
        same_bits::<3, 8>(&mut rng);
        same_bits::<8, 3>(&mut rng);
        same_bits::<6, 7>(&mut rng);
        same_bits::<7, 6>(&mut rng);
        same_bits::<6, 8>(&mut rng);
        same_bits::<8, 6>(&mut rng);
        same_bits::<12, 6>(&mut rng);
        same_bits::<6, 12>(&mut rng);
        same_bits::<2, 2>(&mut rng);
        same_bits::<17, 3>(&mut rng);
    }
}
