//! Products of small fixed-size matrices and a Cholesky factor, always
//! inlined, in nalgebra's own order of operations, so that their results
//! are nalgebra's to the bit.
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

/// `a.cholesky()` in nalgebra's order (its `Cholesky::new`): column by
/// column, each less the earlier columns scaled by its row's entries, then
/// divided by the square root of its diagonal; `None` where a diagonal is
/// zero, negative or NaN. The strictly upper triangle keeps `a`'s entries,
/// as nalgebra's does.
#[inline(always)]
pub fn cholesky<const N: usize>(
    mut a: SMatrix<f64, N, N>,
) -> Option<nalgebra::Cholesky<f64, nalgebra::Const<N>>> {
    for j in 0..N {
        for k in 0..j {
            let factor = -a[(j, k)];
            for i in j..N {
                a[(i, j)] += factor * a[(i, k)];
            }
        }
        let diag = a[(j, j)];
        // nalgebra refuses zero, and `try_sqrt` a negative number or NaN.
        if diag.is_nan() || diag <= 0.0 {
            return None;
        }
        let denom = diag.sqrt();
        a[(j, j)] = denom;
        for i in j + 1..N {
            a[(i, j)] /= denom;
        }
    }
    Some(nalgebra::Cholesky::pack_dirty(a))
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
            // Symmetric positive definite (and not quite: a row of zeros).
            let g = a * a.transpose() + SMatrix::<f64, R, R>::identity() * 1e-9;
            let bits = |c: Option<nalgebra::Cholesky<f64, nalgebra::Const<R>>>| {
                c.map(|c| c.l_dirty().map(f64::to_bits))
            };
            assert_eq!(bits(cholesky(g)), bits(g.cholesky()));
            let mut bad = g;
            bad.row_mut(R / 2).fill(0.0);
            bad.column_mut(R / 2).fill(0.0);
            assert!(cholesky(bad).is_none() && bad.cholesky().is_none());
            bad[(R / 2, R / 2)] = f64::NAN;
            assert!(cholesky(bad).is_none() && bad.cholesky().is_none());
            assert_eq!(v, x * 2.0);
        }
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
