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
//! small redundancy, `d <= MAX_REDUNDANCY`; beyond it [`min_norm_warm`] hands
//! the same problem to [`min_norm_dual`], Goldfarb and Idnani's dual
//! active-set method (exact too, at most `MAX_CABLES` cables), so any
//! redundancy is solved.
//!
//! A second method, [`closed_form`], is the improved closed-form method (A.
//! Pott, "An improved force distribution algorithm for over-constrained
//! cable-driven parallel robots", Computational Kinematics 2013), the default
//! of CASPR and WireX: it is cheaper (at most `m - n + 1` solves of an
//! `n x n` system) but neither exact nor complete: its tensions lie closest
//! to the middle of the bounds, not to zero, and it can report no solution
//! where one exists.
//!
//! A third, [`null_shift`], is the paper's internal-force step for one degree
//! of redundancy (paper mode's). [`TensionMethod`] selects one by name.

use nalgebra::{SMatrix, SVector};

use crate::small;

/// Largest redundancy `m - n` the enumeration handles (face sets of at most
/// this many bounds); [`min_norm_dual`] takes larger ones.
pub const MAX_REDUNDANCY: usize = 4;

/// Most cables handled.
pub const MAX_CABLES: usize = 16;

/// Relative tolerance on the bounds when a candidate is tested for feasibility.
const FEAS_TOL: f64 = 1e-9;
/// How far (N) a held bound's multiplier may have the wrong sign in the
/// enumeration's KKT test.
const KKT_TOL: f64 = 1e-9;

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
    /// `m - n` is not positive, or `m` above [`MAX_CABLES`].
    Redundancy,
    /// [`closed_form`] was given an infinite bound.
    Unbounded,
}

/// `W W^T` as good as singular: its pivots span more than 1e14 (the
/// Cholesky factor's diagonal more than 1e7; a condition number above
/// 1e14), where a solve is round-off.
fn ill_conditioned<const N: usize>(f: &small::Ldlt<N>) -> bool {
    let (mx, mn) = f
        .pivots()
        .iter()
        .fold((0.0f64, f64::INFINITY), |(a, b), &v| (a.max(v), b.min(v)));
    // No NaN gets here: the factor refuses a pivot that is not positive.
    mn <= 1e-14 * mx
}

/// The `L D L^T` factor of `a` (a Gram matrix `W W^T`), `None` where it
/// has none or is [`ill_conditioned`].
#[inline(always)]
fn factor<const N: usize>(a: SMatrix<f64, N, N>) -> Option<small::Ldlt<N>> {
    small::Ldlt::new(&a).filter(|f| !ill_conditioned(f))
}

/// `W W^T` factored and the minimum-norm particular solution
/// `t_p = W^T (W W^T)^-1 f`; an error when the cables do not span every
/// wrench direction.
fn particular<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
) -> Result<(small::Ldlt<N>, SVector<f64, M>), TensionError> {
    let gram = factor(small::mul_mm(w, &w.transpose())).ok_or(TensionError::Singular)?;
    let tp = w.transpose() * gram.solve(f);
    if !tp.iter().all(|v| v.is_finite()) {
        return Err(TensionError::Singular);
    }
    Ok((gram, tp))
}

/// The feasibility tolerance on the bounds. Round-off scales with the
/// tensions involved (the floor and the particular solution), not with a
/// ceiling that may be far above them.
fn bound_tolerance<const M: usize>(lo: &SVector<f64, M>, tp: &SVector<f64, M>) -> f64 {
    let scale = lo
        .iter()
        .filter(|v| v.is_finite())
        .fold(1.0f64 + tp.amax(), |s, v| s.max(v.abs()));
    FEAS_TOL * scale
}

/// `t` clamped to the bounds: round-off may leave a bound crossed by ~1e-12.
/// `f64::clamp`'s comparisons, without its panic on a NaN bound (a law fed
/// a non-finite state has one; the run's divergence check ends it).
#[inline(always)]
fn clamped<const M: usize>(
    t: &SVector<f64, M>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> SVector<f64, M> {
    t.zip_zip_map(lo, hi, |v, a, b| {
        let b = b.max(a);
        if v < a {
            a
        } else if v > b {
            b
        } else {
            v
        }
    })
}

/// A solution found, clamped to the bounds and feasible only where the clamp
/// left the wrench met (bounds far narrower than the tolerance would not).
#[inline(always)]
fn solution<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    t: &SVector<f64, M>,
) -> Distribution<M> {
    let tensions = clamped(t, lo, hi);
    Distribution {
        feasible: supplies(w, &tensions, f),
        tensions,
    }
}

/// No solution: `t` clamped to the bounds, reported infeasible.
fn no_solution<const M: usize>(
    t: &SVector<f64, M>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> Distribution<M> {
    Distribution {
        tensions: clamped(t, lo, hi),
        feasible: false,
    }
}

/// The wrench is met by `t` to round-off (relative to `|f| + |W| |t|`).
/// `|W|` by [`small::norm_quick`], four entries at a time: it only scales
/// the tolerance, and nalgebra's order adds the squares one at a time (as
/// nalgebra's call, compiled for the baseline CPU, or written out inline,
/// both measurably slower in a Case S run).
#[inline(always)]
fn supplies<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    t: &SVector<f64, M>,
    f: &SVector<f64, N>,
) -> bool {
    let wn = small::norm_quick(w);
    (small::mul_mv(w, t) - f).norm() <= 1e-7 * (f.norm() + wn * t.norm()) + 1e-9 * wn
}

/// The tension distribution a controller uses, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum TensionMethod {
    /// [`min_norm_warm`]: the exact minimum 2-norm tensions.
    #[default]
    MinNorm,
    /// [`closed_form`]: Pott's improved closed-form method.
    ClosedForm,
    /// [`null_shift`]: the paper's internal-force step (one degree of
    /// redundancy only).
    NullShift,
}

/// Names accepted by [`TensionMethod::from_name`].
pub const TENSION_METHOD_NAMES: &str = "min_norm, closed_form, null_shift";

impl TensionMethod {
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "min_norm" => Some(TensionMethod::MinNorm),
            "closed_form" => Some(TensionMethod::ClosedForm),
            "null_shift" => Some(TensionMethod::NullShift),
            _ => None,
        }
    }

    /// Why this method cannot distribute over `m` cables on an `n`-DOF
    /// platform, if it cannot.
    pub fn refuse(self, n: usize, m: usize) -> Option<String> {
        (self == TensionMethod::NullShift && m != n + 1).then(|| {
            format!(
                "null_shift is the paper's step along the one null vector and needs one \
                 degree of redundancy (m = n + 1), got {m} cables on {n} DOF"
            )
        })
    }

    /// [`Self::from_name`], or the error that names the choices.
    pub fn parse(name: &str) -> crate::error::Result<Self> {
        Self::from_name(name).ok_or_else(|| crate::error::CdprError::UnknownChoice {
            what: "tension_method".into(),
            name: name.into(),
            expected: TENSION_METHOD_NAMES.into(),
        })
    }
}

/// `det A`: nalgebra's closed form for 2 x 2 and 3 x 3 (the planar robot's
/// numbers are those to the bit), Gaussian elimination with partial pivoting
/// above.
fn determinant<const N: usize>(a: &SMatrix<f64, N, N>) -> f64 {
    match N {
        2 => nalgebra::Matrix2::from_fn(|i, j| a[(i, j)]).determinant(),
        3 => nalgebra::Matrix3::from_fn(|i, j| a[(i, j)]).determinant(),
        _ => {
            let mut m = *a;
            let mut det = 1.0;
            for c in 0..N {
                let mut p = c;
                for i in c + 1..N {
                    if m[(i, c)].abs() > m[(p, c)].abs() {
                        p = i;
                    }
                }
                if m[(p, c)] == 0.0 {
                    return 0.0;
                }
                if p != c {
                    m.swap_rows(p, c);
                    det = -det;
                }
                det *= m[(c, c)];
                for i in c + 1..N {
                    let f = m[(i, c)] / m[(c, c)];
                    for j in c..N {
                        m[(i, j)] -= f * m[(c, j)];
                    }
                }
            }
            det
        }
    }
}

/// The unit null vector `n` of `J^T` for `m = n + 1` cables, by cofactors
/// (`n_i = (-1)^i det J_i`, `J_i` the Jacobian without row `i`), oriented so
/// that its entries sum to a positive number; `None` where `J` is rank
/// deficient (the cofactors vanish).
#[inline]
pub fn null_vector<const N: usize, const M: usize>(
    jac: &SMatrix<f64, M, N>,
) -> Option<SVector<f64, M>> {
    if M != N + 1 {
        return None;
    }
    let mut n = SVector::<f64, M>::zeros();
    for i in 0..M {
        // Every row but row i, in order (no filter: a loop that unrolls).
        let minor = SMatrix::<f64, N, N>::from_fn(|r, c| jac[(r + usize::from(r >= i), c)]);
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        n[i] = sign * determinant(&minor);
    }
    let norm = n.norm();
    if norm.is_nan() || norm <= 1e-12 {
        return None;
    }
    n /= norm;
    if n.sum() < 0.0 {
        n = -n;
    }
    Some(n)
}

/// The paper's internal-force step for one degree of redundancy, in the
/// paper's own terms: the drum-side force `F` (N m, as `u = J^T`-side
/// torques) maps to torques `u_F = J^+ F` with `J^+ = J (J^T J)^-1`, the
/// commanded tensions `t_c = -u_F / r` are shifted along the unit null
/// vector `n` by the smallest `alpha >= max(alpha_min, 0)` that lifts every
/// cable with `n_i > 0` to `lo` (N), and the result is `t = t_c + alpha n`.
/// Returns the distribution and `alpha`.
///
/// Inside wrench closure (every `n_i > 0`) and wherever `hi` is not reached
/// this is the minimum-norm solution of [`min_norm`] (with one null
/// direction, the smallest shift that meets the floor); it is computed in
/// this order because the planar reproduction's numbers are this
/// computation's to the last bit. The shift is never negative, so it never
/// lowers a tension. Tensions above `hi` are cut to it, reported infeasible.
/// Outside wrench closure (a null vector of mixed signs) the cables with
/// `n_i <= 0` are not raised and may stay below `lo`, unclamped and reported
/// infeasible, where [`min_norm`] may still find a negative shift that
/// meets the floor. A singular `J` gives `J^+ = 0` and `n = 0`: zero
/// tensions, infeasible. `None` unless `m = n + 1`.
#[inline]
pub fn null_shift<const N: usize, const M: usize>(
    jac: &SMatrix<f64, M, N>,
    f: &SVector<f64, N>,
    r: f64,
    lo: f64,
    hi: f64,
    alpha_min: f64,
) -> Option<(Distribution<M>, f64)> {
    if M != N + 1 {
        return None;
    }
    let jdag = (jac.transpose() * jac)
        .try_inverse()
        .map(|inv| jac * inv)
        .unwrap_or_else(SMatrix::<f64, M, N>::zeros);
    let null = null_vector(jac);
    let tc = -(jdag * f) / r;
    let mut alpha: f64 = alpha_min.max(0.0);
    let n = null.unwrap_or_else(SVector::<f64, M>::zeros);
    let mut raised = 0;
    for i in 0..M {
        if n[i] > 1e-12 {
            alpha = alpha.max((lo - tc[i]) / n[i]);
            raised += 1;
        }
    }
    let mut t = tc + n * alpha;
    let tol = || FEAS_TOL * lo.abs().max(1.0 + t.amax());
    let mut feasible = null.is_some() && t.iter().all(|v| v.is_finite());
    if raised < M {
        // Every cable with n_i > 0 is at lo or above by construction; only
        // the others need the test.
        feasible &= (0..M).all(|i| n[i] > 1e-12 || t[i] >= lo - tol());
    }
    if t.iter().any(|&v| v > hi) {
        // Round-off above the ceiling is cut without a report.
        feasible &= t.iter().all(|&v| v <= hi + tol());
        t = t.map(|v| v.min(hi.max(lo)));
    }
    Some((
        Distribution {
            tensions: t,
            feasible,
        },
        alpha,
    ))
}

/// Pott's improved closed-form tension distribution for `W t = f`,
/// `lo <= t <= hi` (finite bounds):
///
/// 1. with the free cables' mid-range tensions `t_m = (lo + hi) / 2`, take
///    `t = t_m + W^+ (f - W t_m)` (the solution nearest `t_m`);
/// 2. if every free tension is within its bounds, stop;
/// 3. otherwise fix the cable that violates its bounds the most at that
///    bound, move its force to the right-hand side, and repeat with one cable
///    fewer, as long as more cables than DOF remain.
///
/// At most `m - n + 1` rounds, each an `n x n` `L D L^T` solve; no
/// allocation. When the rounds run out, or the remaining cables no longer
/// span the wrench space, the result is not feasible: the last round's
/// tensions clamped to the bounds.
// Kept out of line: inlined into a law that may not call it, it bloats
// the law (the planar core's update ran 5 % slower).
#[inline(never)]
pub fn closed_form<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> Result<Distribution<M>, TensionError> {
    if M <= N || M > MAX_CABLES {
        return Err(TensionError::Redundancy);
    }
    if !lo.iter().chain(hi.iter()).all(|v| v.is_finite()) {
        // The mid-range tensions it starts from need finite bounds.
        return Err(TensionError::Unbounded);
    }
    let scale = lo
        .iter()
        .chain(hi.iter())
        .filter(|v| v.is_finite())
        .fold(1.0f64, |s, v| s.max(v.abs()));
    let tol = FEAS_TOL * scale;
    let mut fixed = [false; MAX_CABLES];
    let mut t = (lo + hi) * 0.5;
    let mut rhs = *f;
    let mut free = M;
    loop {
        // W_free W_free^T and the residual the free cables must supply.
        let mut a = SMatrix::<f64, N, N>::zeros();
        let mut r = rhs;
        for i in (0..M).filter(|&i| !fixed[i]) {
            let c = w.column(i);
            a += c * c.transpose();
            r -= c * (0.5 * (lo[i] + hi[i]));
        }
        let Some(gram) = factor(a) else {
            return if free == M {
                Err(TensionError::Singular)
            } else {
                Ok(no_solution(&t, lo, hi))
            };
        };
        let y = gram.solve(&r);
        if !y.iter().all(|v| v.is_finite()) {
            return Err(TensionError::Singular);
        }
        let mut worst: Option<(usize, f64)> = None;
        for i in (0..M).filter(|&i| !fixed[i]) {
            t[i] = 0.5 * (lo[i] + hi[i]) + w.column(i).dot(&y);
            let v = (lo[i] - t[i]).max(t[i] - hi[i]);
            if v > tol && worst.is_none_or(|(_, b)| v > b) {
                worst = Some((i, v));
            }
        }
        let Some((i, _)) = worst else {
            return Ok(solution(w, f, lo, hi, &t));
        };
        if free == N {
            return Ok(no_solution(&t, lo, hi));
        }
        t[i] = if t[i] < lo[i] { lo[i] } else { hi[i] };
        rhs -= w.column(i) * t[i];
        fixed[i] = true;
        free -= 1;
    }
}

/// Minimum 2-norm tensions with `W t = f` and `lo <= t <= hi`.
pub fn min_norm<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> Result<Distribution<M>, TensionError> {
    min_norm_warm(w, f, lo, hi, &mut ActiveSet::default())
}

/// The bounds active at a solution: tried first by [`min_norm_warm`], which
/// replaces it with the new solution's (a controller keeps one across
/// periods, where the active set seldom changes).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ActiveSet {
    len: usize,
    /// Bound `j < m` is cable `j`'s ceiling, `j >= m` cable `j - m`'s floor.
    idx: [usize; MAX_CABLES],
}

/// As [`min_norm`], trying the bounds of `hint` first. A candidate that is
/// feasible and whose multipliers all have the sign of an active inequality
/// satisfies the KKT conditions of this strictly convex problem, so it is the
/// optimum: the search stops there (and the result does not depend on
/// `hint`, up to round-off in the last bits).
// Kept out of line: inlined into a law that may not call it, it bloats
// the law (the planar core's update ran 5 % slower).
#[inline(never)]
pub fn min_norm_warm<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    hint: &mut ActiveSet,
) -> Result<Distribution<M>, TensionError> {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::wide::<N>() {
        // SAFETY: the CPU has AVX2 and FMA (detected at run time).
        return unsafe { min_norm_warm_avx2(w, f, lo, hi, hint) };
    }
    min_norm_warm_of(w, f, lo, hi, hint)
}

/// [`min_norm_warm`] compiled for AVX2 ([`crate::simd`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn min_norm_warm_avx2<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    hint: &mut ActiveSet,
) -> Result<Distribution<M>, TensionError> {
    min_norm_warm_of(w, f, lo, hi, hint)
}

#[inline(always)]
fn min_norm_warm_of<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    hint: &mut ActiveSet,
) -> Result<Distribution<M>, TensionError> {
    if M > N && M - N > MAX_REDUNDANCY {
        // Beyond the enumeration's range: the dual active-set method.
        return min_norm_dual_warm(w, f, lo, hi, hint);
    }
    if M <= N || M > MAX_CABLES {
        return Err(TensionError::Redundancy);
    }
    let d = M - N;
    // The previous period's bounds first, straight from the wrench equations
    // (the particular solution and null-space basis below cost more): the
    // optimum wherever they give the KKT point, as they do in almost every
    // period of a smooth run.
    if hint.len > 0 {
        // The multipliers to the enumeration's own KKT tolerance (`kkt` below).
        if let Some(t) = try_active_set(w, f, lo, hi, hint, None, KKT_TOL) {
            return Ok(solution(w, f, lo, hi, &t));
        }
    }
    let (gram, tp) = particular(w, f)?;
    let tol = bound_tolerance(lo, &tp);
    if (0..M).all(|i| tp[i] >= lo[i] - tol && tp[i] <= hi[i] + tol) {
        // No bound binds: the particular solution itself.
        *hint = ActiveSet::default();
        return Ok(solution(w, f, lo, hi, &tp));
    }
    // Null-space basis: pivoted Gram-Schmidt on the columns of the projector
    // I - W^T (W W^T)^-1 W, whose range is the null space (rank d).
    let proj = SMatrix::<f64, M, M>::identity() - w.transpose() * gram.solve_columns(w);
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
    // Rows and right-hand sides are laid out once; 2 M <= 2 * MAX_CABLES.
    assert!(M <= MAX_CABLES, "at most {MAX_CABLES} cables");
    let mut rows = [[0.0; MAX_REDUNDANCY]; 2 * MAX_CABLES];
    let mut rhs = [0.0; 2 * MAX_CABLES];
    for i in 0..M {
        for k in 0..d {
            rows[i][k] = basis[k][i];
            rows[i + M][k] = -basis[k][i];
        }
        rhs[i] = hi[i] - tp[i];
        rhs[i + M] = tp[i] - lo[i];
    }
    let feasible = |l: &[f64; MAX_REDUNDANCY]| -> bool {
        (0..2 * M).all(|j| {
            let lhs: f64 = (0..d).map(|k| rows[j][k] * l[k]).sum();
            lhs <= rhs[j] + tol
        })
    };
    let mut best: Option<([f64; MAX_REDUNDANCY], f64)> = None;
    // Multipliers of active inequalities must be >= 0, i.e. mu <= 0 here
    // (l = A_S^T mu and l + A_S^T nu = 0).
    let kkt = |mu: &[f64; MAX_REDUNDANCY], k: usize| mu.iter().take(k).all(|&m| m <= KKT_TOL);
    let mut found: Option<[f64; MAX_REDUNDANCY]> = None;
    let mut set = [0usize; MAX_REDUNDANCY];
    'search: for k in 1..=d {
        if found.is_some() {
            break;
        }
        // Every increasing k-subset of the 2M bounds.
        for (s, v) in set.iter_mut().enumerate().take(k) {
            *v = s;
        }
        loop {
            if let Some((l, mu)) = project(&set[..k], &rows, &rhs, d) {
                let norm: f64 = l.iter().map(|v| v * v).sum();
                if best.is_none_or(|(_, b)| norm < b) && feasible(&l) {
                    best = Some((l, norm));
                    if kkt(&mu, k) {
                        hint.len = k;
                        hint.idx[..k].copy_from_slice(&set[..k]);
                        found = Some(l);
                        break 'search;
                    }
                }
            }
            if !next_subset(&mut set[..k], 2 * M) {
                break;
            }
        }
    }
    if let Some(l) = found {
        best = Some((l, 0.0));
    }
    match best {
        Some((l, _)) => {
            let mut t = tp;
            for k in 0..d {
                t += basis[k] * l[k];
            }
            Ok(solution(w, f, lo, hi, &t))
        }
        None => Ok(no_solution(&tp, lo, hi)),
    }
}

/// Most constraint additions and drops [`min_norm_dual`] makes before it
/// gives up (a bound on its cost; it ends far sooner on any problem seen).
const DUAL_MAX_STEPS: usize = 8 * MAX_CABLES;

/// The exact minimum 2-norm tensions for any redundancy `1 <= m - n` with
/// `m <= MAX_CABLES`: the dual active-set method of Goldfarb and Idnani
/// ("A numerically stable dual method for solving strictly convex quadratic
/// programs", Math. Programming 27, 1983) on `min |t|^2 / 2`, `W t = f`,
/// `lo <= t <= hi`, whose Hessian is the identity.
///
/// From the unconstrained minimum `t = 0` it adds the `n` wrench equations,
/// then, while a bound is violated, the most violated one, each time
/// stepping along the part of its normal orthogonal to the active
/// constraints and dropping an active bound whose multiplier would change
/// sign. The dual objective grows at every step, so no active set repeats;
/// the search stops at `DUAL_MAX_STEPS` additions and drops (then reported
/// infeasible). A constraint that cannot be added without dropping none
/// (its normal in the span of the active ones with no multiplier to give)
/// proves the bounds infeasible. The result then is the minimum-norm
/// particular solution clamped to the bounds, as in [`min_norm_warm`]. Fixed
/// sizes, no allocation; each step solves a Gram system of the active
/// normals (at most `m`).
pub fn min_norm_dual<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
) -> Result<Distribution<M>, TensionError> {
    min_norm_dual_warm(w, f, lo, hi, &mut ActiveSet::default())
}

/// The optimum with the bounds of `hint` held, if it is the optimum: the
/// tensions with `W t = f` and those cables at their bounds of least norm,
/// accepted when every other tension is within its bounds and the
/// multipliers of the held bounds have the KKT signs.
#[inline(always)]
fn try_active_set<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    hint: &ActiveSet,
    tol: Option<f64>,
    kkt_tol: f64,
) -> Option<SVector<f64, M>> {
    if hint.len > M - N || hint.idx[..hint.len].iter().any(|&j| j >= 2 * M) {
        return None;
    }
    let mut held = SVector::<f64, M>::zeros();
    let mut free = SVector::<f64, M>::repeat(1.0);
    let mut ceiling = [false; MAX_CABLES];
    for &j in &hint.idx[..hint.len] {
        let (i, v) = if j < M {
            (j, hi[j])
        } else {
            (j - M, lo[j - M])
        };
        if free[i] == 0.0 || !v.is_finite() {
            return None;
        }
        free[i] = 0.0;
        held[i] = v;
        ceiling[i] = j < M;
    }
    // t = W_F^T lambda + held with W_F W_F^T lambda = f - W held.
    let wf = SMatrix::<f64, N, M>::from_fn(|r, c| w[(r, c)] * free[c]);
    let gram = factor(small::mul_mm(&wf, &wf.transpose()))?;
    let lambda = gram.solve(&(f - small::mul_mv(w, &held)));
    let t = small::mul_mv(&wf.transpose(), &lambda) + held;
    // Without a bound tolerance given: one scaled by these tensions, as
    // [`bound_tolerance`] scales by the particular solution's. The held
    // bounds' multipliers, `t_i - w_i . lambda`, have their sign checked to
    // `kkt_tol` (only theirs: a free cable's is zero).
    let tol = tol.unwrap_or_else(|| bound_tolerance(lo, &t));
    let ok = (0..M).all(|i| {
        if free[i] == 1.0 {
            return t[i] >= lo[i] - tol && t[i] <= hi[i] + tol;
        }
        let mu = t[i] - small::dot::<N>(|r| w[(r, i)] * lambda[r]);
        if ceiling[i] {
            mu <= kkt_tol
        } else {
            mu >= -kkt_tol
        }
    });
    ok.then_some(t)
}

/// As [`min_norm_dual`], trying the bounds of `hint` first (accepted only
/// where they give the KKT point, so the result does not depend on `hint`
/// beyond round-off) and leaving the solution's active bounds there.
pub fn min_norm_dual_warm<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: &SVector<f64, M>,
    hi: &SVector<f64, M>,
    hint: &mut ActiveSet,
) -> Result<Distribution<M>, TensionError> {
    if M <= N || M > MAX_CABLES {
        return Err(TensionError::Redundancy);
    }
    let (_, tp) = particular(w, f)?;
    let infeasible = Ok(no_solution(&tp, lo, hi));
    // Constraint c, as n_c . t >= b_c: c < N the wrench equation c (its sign
    // chosen when it is added), then t_i >= lo_i (c = N + i) and
    // -t_i >= -hi_i (c = N + M + i); infinite bounds never bind.
    let mut flip = [1.0f64; MAX_CABLES];
    let normal = |c: usize, flip: &[f64; MAX_CABLES]| -> SVector<f64, M> {
        if c < N {
            w.row(c).transpose() * flip[c]
        } else if c < N + M {
            SVector::from_fn(|i, _| if i == c - N { 1.0 } else { 0.0 })
        } else {
            SVector::from_fn(|i, _| if i == c - N - M { -1.0 } else { 0.0 })
        }
    };
    let bound = |c: usize, flip: &[f64; MAX_CABLES]| -> f64 {
        if c < N {
            f[c] * flip[c]
        } else if c < N + M {
            lo[c - N]
        } else {
            -hi[c - N - M]
        }
    };
    let tol = bound_tolerance(lo, &tp);
    if let Some(t) = try_active_set(w, f, lo, hi, hint, Some(tol), tol) {
        return Ok(solution(w, f, lo, hi, &t));
    }
    // The active set (at most M independent normals) and its multipliers.
    let mut act = [0usize; MAX_CABLES];
    let mut u = [0.0f64; MAX_CABLES];
    let mut q = 0usize;
    let mut t = SVector::<f64, M>::zeros();
    // z = (I - A G^-1 A^T) n and r = G^-1 A^T n for the active normals A.
    let directions = |act: &[usize], flip: &[f64; MAX_CABLES], n: &SVector<f64, M>| {
        let q = act.len();
        let mut g = SMatrix::<f64, M, M>::identity();
        let mut b = SVector::<f64, M>::zeros();
        for i in 0..q {
            let ni = normal(act[i], flip);
            b[i] = ni.dot(n);
            for j in 0..=i {
                let v = ni.dot(&normal(act[j], flip));
                g[(i, j)] = v;
                g[(j, i)] = v;
            }
        }
        let r = g.cholesky()?.solve(&b);
        let mut z = *n;
        for i in 0..q {
            z -= normal(act[i], flip) * r[i];
        }
        Some((z, r))
    };
    let mut steps = 0;
    let mut next = 0usize;
    loop {
        // The next constraint: the wrench equations in turn, then the most
        // violated bound.
        let p = if next < N {
            let c = next;
            next += 1;
            if normal(c, &flip).dot(&t) - bound(c, &flip) > 0.0 {
                flip[c] = -1.0;
            }
            c
        } else {
            let mut worst = (-tol, usize::MAX);
            for c in N..N + 2 * M {
                let s = normal(c, &flip).dot(&t) - bound(c, &flip);
                if s < worst.0 && bound(c, &flip).is_finite() {
                    worst = (s, c);
                }
            }
            if worst.1 == usize::MAX {
                break;
            }
            worst.1
        };
        let np = normal(p, &flip);
        let mut up = 0.0;
        loop {
            steps += 1;
            if steps > DUAL_MAX_STEPS {
                return infeasible;
            }
            let Some((z, r)) = directions(&act[..q], &flip, &np) else {
                return infeasible;
            };
            // The dual step: the largest before an active bound's
            // multiplier reaches zero (the equations' multipliers are free).
            let mut t1 = (f64::INFINITY, usize::MAX);
            for i in 0..q {
                if act[i] >= N && r[i] > 0.0 && u[i] / r[i] < t1.0 {
                    t1 = (u[i] / r[i], i);
                }
            }
            let zn = z.dot(&np);
            // Independent of the active normals (M of them span everything).
            let full = q < M && zn > 1e-10 * np.norm_squared();
            let t2 = if full {
                -(np.dot(&t) - bound(p, &flip)) / zn
            } else {
                f64::INFINITY
            };
            let step = t1.0.min(t2);
            if !step.is_finite() {
                // The normal is in the span of the active ones and none can go.
                return infeasible;
            }
            if full {
                t += z * step;
            }
            for i in 0..q {
                u[i] -= step * r[i];
            }
            up += step;
            if step == t2 {
                act[q] = p;
                u[q] = up;
                q += 1;
                break;
            }
            // Drop active bound k, keeping the order of the rest.
            let k = t1.1;
            for i in k..q - 1 {
                act[i] = act[i + 1];
                u[i] = u[i + 1];
            }
            q -= 1;
        }
    }
    // The bounds held, for the next call.
    hint.len = 0;
    for &c in act[..q].iter().filter(|&&c| c >= N) {
        hint.idx[hint.len] = if c < N + M { c - N + M } else { c - N - M };
        hint.len += 1;
    }
    Ok(solution(w, f, lo, hi, &t))
}

/// Projection of the origin onto `{l : a_j l = b_j, j in set}` (`None` when
/// the bounds in `set` are linearly dependent). One and two bounds (every set
/// for redundancy two) in closed form, more through a small LU.
fn project(
    set: &[usize],
    rows: &[[f64; MAX_REDUNDANCY]; 2 * MAX_CABLES],
    rhs: &[f64; 2 * MAX_CABLES],
    d: usize,
) -> Option<([f64; MAX_REDUNDANCY], [f64; MAX_REDUNDANCY])> {
    let dot = |a: &[f64; MAX_REDUNDANCY], b: &[f64; MAX_REDUNDANCY]| -> f64 {
        (0..d).map(|c| a[c] * b[c]).sum()
    };
    let mut l = [0.0; MAX_REDUNDANCY];
    let mut m = [0.0; MAX_REDUNDANCY];
    match set.len() {
        0 => Some((l, m)),
        1 => {
            let a = &rows[set[0]];
            let n = dot(a, a);
            if n < 1e-12 {
                return None;
            }
            let mu = rhs[set[0]] / n;
            for c in 0..d {
                l[c] = a[c] * mu;
            }
            m[0] = mu;
            Some((l, m))
        }
        2 => {
            let (a, b) = (&rows[set[0]], &rows[set[1]]);
            let (g11, g12, g22) = (dot(a, a), dot(a, b), dot(b, b));
            let det = g11 * g22 - g12 * g12;
            // Dependent rows (one cable's upper and lower bound, or parallel
            // ones) give a vanishing Gram determinant.
            if det.abs() < 1e-12 * (g11 * g22).max(1e-300) {
                return None;
            }
            let (r1, r2) = (rhs[set[0]], rhs[set[1]]);
            let mu1 = (g22 * r1 - g12 * r2) / det;
            let mu2 = (g11 * r2 - g12 * r1) / det;
            for c in 0..d {
                l[c] = a[c] * mu1 + b[c] * mu2;
            }
            m[0] = mu1;
            m[1] = mu2;
            Some((l, m))
        }
        k => {
            let mut g = SMatrix::<f64, MAX_REDUNDANCY, MAX_REDUNDANCY>::identity();
            let mut b = SVector::<f64, MAX_REDUNDANCY>::zeros();
            for i in 0..k {
                b[i] = rhs[set[i]];
                for j in 0..k {
                    g[(i, j)] = dot(&rows[set[i]], &rows[set[j]]);
                }
            }
            let lu = g.lu();
            if lu.determinant().abs() < 1e-12 {
                return None;
            }
            let mu = lu.solve(&b)?;
            for i in 0..k {
                m[i] = mu[i];
                for c in 0..d {
                    l[c] += rows[set[i]][c] * mu[i];
                }
            }
            Some((l, m))
        }
    }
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

    /// An independent optimality certificate for `min |t|`, `W t = f`,
    /// `lo <= t <= hi`: `t` feasible and `t = W^T lambda + mu` with
    /// `mu_i >= 0` where `t_i` sits on its floor, `<= 0` on its ceiling and
    /// zero in between (lambda by least squares on the free cables).
    fn kkt_holds<const N: usize, const M: usize>(
        w: &SMatrix<f64, N, M>,
        f: &SVector<f64, N>,
        lo: f64,
        hi: f64,
        t: &SVector<f64, M>,
    ) -> bool {
        let tol = 1e-7 * t.amax().max(1.0);
        if (w * t - f).norm() > 1e-7 * f.norm().max(1.0)
            || t.iter().any(|&v| v < lo - tol || v > hi + tol)
        {
            return false;
        }
        let free: Vec<usize> = (0..M)
            .filter(|&i| t[i] > lo + tol && t[i] < hi - tol)
            .collect();
        // t_free = W_free^T lambda: solve the normal equations.
        let wf = nalgebra::DMatrix::from_fn(free.len(), N, |r, c| w[(c, free[r])]);
        let tf = nalgebra::DVector::from_fn(free.len(), |r, _| t[free[r]]);
        let lambda = (wf.transpose() * &wf).pseudo_inverse(1e-12).unwrap() * (wf.transpose() * &tf);
        let lambda = SVector::<f64, N>::from_column_slice(lambda.as_slice());
        let mu = t - w.transpose() * lambda;
        (0..M).all(|i| {
            let slack = 1e-6 * t.amax().max(1.0);
            if free.contains(&i) {
                mu[i].abs() < slack
            } else if t[i] <= lo + tol {
                mu[i] > -slack
            } else {
                mu[i] < slack
            }
        })
    }

    /// `null_shift` on a random `n x (n + 1)` problem against `min_norm`:
    /// the same tensions wherever the ceiling is not reached.
    fn null_shift_against_min_norm<const N: usize, const M: usize>(rng: &mut Rng) -> usize {
        let mut compared = 0;
        for i in 0..300 {
            let mut jac = SMatrix::<f64, M, N>::from_fn(|_, _| rng.range(-1.0, 1.0));
            if i % 3 != 0 {
                // Most random Jacobians of 7 cables have a null vector of
                // mixed signs: project one out along a positive vector.
                let n = SVector::<f64, M>::from_fn(|_, _| rng.range(0.1, 1.0)).normalize();
                jac -= n * (n.transpose() * jac);
            }
            let (r, lo) = (0.035, 5.0);
            let t_true = SVector::<f64, M>::from_fn(|_, _| rng.range(0.0, 80.0));
            // F with J^T t = -F / r for some nonnegative t.
            let f = -(jac.transpose() * t_true) * r;
            let (d, alpha) = null_shift(&jac, &f, r, lo, f64::INFINITY, f64::NEG_INFINITY).unwrap();
            let exact = min_norm(
                &jac.transpose(),
                &(-f / r),
                &SVector::repeat(lo),
                &SVector::repeat(f64::INFINITY),
            )
            .unwrap();
            let Some(n) = null_vector(&jac) else { continue };
            assert!((jac.transpose() * n).norm() < 1e-12 && (n.norm() - 1.0).abs() < 1e-12);
            assert!(alpha >= 0.0);
            // Every cable it can raise is at the floor or above, and the
            // wrench is the one asked for.
            let tol = 1e-9 * d.tensions.amax().max(1.0);
            assert!((jac.transpose() * d.tensions + f / r).norm() < 1e-9 * (f.norm() / r).max(1.0));
            if n.iter().all(|&v| v > 1e-12) {
                assert!(d.feasible && d.tensions.min() >= lo - tol, "{}", d.tensions);
                assert!(exact.feasible);
                assert!(
                    (d.tensions - exact.tensions).norm() < 1e-9 * exact.tensions.norm(),
                    "{} vs {}",
                    d.tensions,
                    exact.tensions
                );
                compared += 1;
            } else if d.tensions.min() < lo - tol {
                // Outside wrench closure: the cables it cannot raise stay low.
                assert!(!d.feasible);
            }
        }
        compared
    }

    #[test]
    fn null_shift_is_the_minimum_norm_distribution_with_one_degree_of_redundancy() {
        let mut rng = Rng::new(41);
        let planar = null_shift_against_min_norm::<3, 4>(&mut rng);
        let spatial = null_shift_against_min_norm::<6, 7>(&mut rng);
        assert!(planar > 150 && spatial > 150, "{planar} {spatial}");
    }

    #[test]
    fn null_shift_clamps_at_the_ceiling_and_takes_one_degree_of_redundancy_only() {
        let jac = SMatrix::<f64, 4, 3>::new(
            0.7, 0.7, 0.1, -0.7, 0.7, -0.1, -0.7, -0.7, 0.1, 0.7, -0.7, -0.1,
        );
        let f = SVector::<f64, 3>::new(0.0, -10.0, 0.0);
        let (free, _) = null_shift(&jac, &f, 0.035, 5.0, f64::INFINITY, f64::NEG_INFINITY).unwrap();
        assert!(
            free.feasible && free.tensions.max() > 100.0,
            "{}",
            free.tensions
        );
        let (capped, _) = null_shift(&jac, &f, 0.035, 5.0, 100.0, f64::NEG_INFINITY).unwrap();
        assert!(!capped.feasible);
        assert_eq!(capped.tensions, free.tensions.map(|v| v.min(100.0)));
        // The release limit: the internal force starts no lower than asked.
        let (held, alpha) = null_shift(&jac, &f, 0.035, 5.0, f64::INFINITY, 1e4).unwrap();
        assert_eq!(alpha, 1e4);
        assert!(held.tensions.min() > free.tensions.min() + 1e3);
        // A singular Jacobian: zero tensions, reported, never NaN.
        let (zero, _) = null_shift(
            &SMatrix::<f64, 4, 3>::zeros(),
            &f,
            0.035,
            5.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
        )
        .unwrap();
        assert!(!zero.feasible && zero.tensions == SVector::<f64, 4>::zeros());
        let wide = SMatrix::<f64, 5, 3>::from_fn(|i, j| (i + 2 * j) as f64);
        assert!(null_shift(&wide, &f, 0.035, 5.0, f64::INFINITY, 0.0).is_none());
        assert!(null_vector(&wide).is_none());
        assert!(TensionMethod::NullShift
            .refuse(3, 5)
            .unwrap()
            .contains("m = n + 1"));
        assert!(TensionMethod::NullShift.refuse(6, 7).is_none());
        assert!(TensionMethod::MinNorm.refuse(3, 5).is_none());
    }

    #[test]
    fn the_eliminations_determinant_is_lus() {
        let mut rng = Rng::new(43);
        for _ in 0..50 {
            let a = nalgebra::Matrix4::<f64>::from_fn(|_, _| rng.range(-1.0, 1.0));
            let d = determinant(&a);
            assert!((d - a.lu().determinant()).abs() < 1e-12, "{d}");
            let b = SMatrix::<f64, 6, 6>::from_fn(|_, _| rng.range(-1.0, 1.0));
            let want = nalgebra::DMatrix::from_fn(6, 6, |i, j| b[(i, j)]).determinant();
            assert!((determinant(&b) - want).abs() < 1e-12 * want.abs().max(1.0));
        }
        // Zero pivots on the diagonal: permutations, whose determinant is
        // their sign.
        let swap = nalgebra::Matrix4::<f64>::from_fn(|i, j| f64::from(u8::from(i + j == 3)));
        assert_eq!(determinant(&swap), 1.0);
        let cycle = SMatrix::<f64, 6, 6>::from_fn(|i, j| f64::from(u8::from(j == (i + 1) % 6)));
        assert_eq!(determinant(&cycle), -1.0);
        assert_eq!(determinant(&SMatrix::<f64, 5, 5>::zeros()), 0.0);
    }

    #[test]
    fn null_shift_never_shifts_down_where_min_norm_would() {
        // Outside wrench closure: n ∝ (0.6, 0.5, -0.4, -0.1), and commanded
        // tensions orthogonal to it with the fourth cable below the floor.
        // Shifts in [-156, -10] meet the floor (min_norm takes -10); the
        // paper's step does not shift down, and says so.
        let n = SVector::<f64, 4>::new(0.6, 0.5, -0.4, -0.1).normalize();
        let tc = SVector::<f64, 4>::new(100.0, 100.0, 273.75, 5.0);
        assert!(tc.dot(&n).abs() < 1e-12);
        // J with J^T n = 0: Gram-Schmidt of the unit vectors against n.
        let mut cols: Vec<SVector<f64, 4>> = Vec::new();
        for k in 0..3 {
            let mut c = SVector::<f64, 4>::zeros();
            c[k] = 1.0;
            c -= n * n.dot(&c);
            for b in &cols {
                c -= b * b.dot(&c);
            }
            cols.push(c.normalize());
        }
        let jac = SMatrix::<f64, 4, 3>::from_columns(&cols);
        let r = 0.035;
        let f = -(jac.transpose() * tc) * r;
        let (d, alpha) = null_shift(&jac, &f, r, 6.0, f64::INFINITY, f64::NEG_INFINITY).unwrap();
        assert!((null_vector(&jac).unwrap() - n).norm() < 1e-12);
        assert_eq!(alpha, 0.0);
        assert!(
            !d.feasible && (d.tensions - tc).norm() < 1e-9,
            "{}",
            d.tensions
        );
        let exact = min_norm(
            &jac.transpose(),
            &(-f / r),
            &SVector::repeat(6.0),
            &SVector::repeat(f64::INFINITY),
        )
        .unwrap();
        assert!(exact.feasible, "{}", exact.tensions);
        let shift = (exact.tensions - tc).dot(&n);
        assert!((shift - (5.0 - 6.0) / n[3].abs()).abs() < 1e-9, "{shift}");
    }

    #[test]
    fn the_dual_method_equals_the_enumeration_where_both_apply() {
        let mut rng = Rng::new(17);
        let (lo, hi) = (
            SVector::<f64, 8>::repeat(10.0),
            SVector::<f64, 8>::repeat(400.0),
        );
        let mut feasible = 0;
        for _ in 0..300 {
            let (w, f) = random_problem(&mut rng);
            let a = min_norm(&w, &f, &lo, &hi).unwrap();
            let b = min_norm_dual(&w, &f, &lo, &hi).unwrap();
            assert_eq!(a.feasible, b.feasible);
            if a.feasible {
                feasible += 1;
                assert!((a.tensions - b.tensions).norm() < 1e-9 * a.tensions.norm());
            }
        }
        assert!(feasible > 50, "{feasible}");
        // Planar size, redundancy 4 (3 x 7), with a one-sided floor.
        let inf = SVector::<f64, 7>::repeat(f64::INFINITY);
        for _ in 0..200 {
            let w = SMatrix::<f64, 3, 7>::from_fn(|_, _| rng.range(-1.0, 1.0));
            let f = w * SVector::<f64, 7>::from_fn(|_, _| rng.range(0.0, 50.0));
            let lo = SVector::<f64, 7>::repeat(5.0);
            let a = min_norm(&w, &f, &lo, &inf).unwrap();
            let b = min_norm_dual(&w, &f, &lo, &inf).unwrap();
            assert_eq!(a.feasible, b.feasible);
            assert!((a.tensions - b.tensions).norm() < 1e-9 * a.tensions.norm().max(1.0));
        }
    }

    #[test]
    fn the_dual_method_is_optimal_at_every_redundancy_up_to_sixteen_cables() {
        fn check<const M: usize>(rng: &mut Rng) -> usize {
            let mut ok = 0;
            for _ in 0..100 {
                let w = SMatrix::<f64, 6, M>::from_fn(|_, _| rng.range(-1.0, 1.0));
                let f = w * SVector::<f64, M>::from_fn(|_, _| rng.range(0.0, 100.0));
                let (lo, hi) = (10.0, 150.0);
                let d = min_norm_dual(&w, &f, &SVector::repeat(lo), &SVector::repeat(hi)).unwrap();
                if d.feasible {
                    assert!(
                        kkt_holds(&w, &f, lo, hi, &d.tensions),
                        "M = {M}: {}",
                        d.tensions
                    );
                    ok += 1;
                } else {
                    // The bounds are honoured even so.
                    assert!(d.tensions.iter().all(|&v| (lo..=hi).contains(&v)));
                }
            }
            ok
        }
        let mut rng = Rng::new(23);
        for (m, ok) in [
            (11, check::<11>(&mut rng)),
            (12, check::<12>(&mut rng)),
            (16, check::<16>(&mut rng)),
        ] {
            assert!(ok > 20, "M = {m}: only {ok} feasible");
        }
        // The certificate is not vacuous: a feasible but longer point fails it.
        let w = SMatrix::<f64, 6, 12>::from_fn(|_, _| rng.range(-1.0, 1.0));
        let t = SVector::<f64, 12>::from_fn(|i, _| 20.0 + 5.0 * i as f64);
        let f = w * t;
        let best = min_norm_dual(&w, &f, &SVector::repeat(10.0), &SVector::repeat(150.0)).unwrap();
        assert!(best.feasible && best.tensions.norm() < t.norm() - 1.0);
        assert!(!kkt_holds(&w, &f, 10.0, 150.0, &t));
        assert!(kkt_holds(&w, &f, 10.0, 150.0, &best.tensions));
    }

    #[test]
    fn any_hint_gives_the_cold_optimum_and_a_right_one_skips_the_search() {
        // The enumeration's warm start takes the hint straight from the
        // wrench equations: whatever bounds it names, the result is the cold
        // optimum, and the optimum's own bounds are kept as the next hint.
        let mut rng = Rng::new(31);
        let (lo, hi) = (
            SVector::<f64, 8>::repeat(5.0),
            SVector::<f64, 8>::repeat(60.0),
        );
        let mut kept = 0;
        for _ in 0..300 {
            let (w, f) = random_problem(&mut rng);
            let cold = min_norm(&w, &f, &lo, &hi).unwrap();
            let mut hint = ActiveSet {
                len: 1 + (rng.range(0.0, 2.0) as usize).min(1),
                idx: [0; MAX_CABLES],
            };
            for j in 0..hint.len {
                hint.idx[j] = (rng.range(0.0, 16.0) as usize).min(15);
            }
            let warm = min_norm_warm(&w, &f, &lo, &hi, &mut hint).unwrap();
            assert_eq!(cold.feasible, warm.feasible);
            assert!((cold.tensions - warm.tensions).norm() < 1e-9 * (1.0 + cold.tensions.norm()));
            if warm.feasible {
                // Called again with what it left: the same tensions.
                let again = min_norm_warm(&w, &f, &lo, &hi, &mut hint).unwrap();
                assert!(
                    (again.tensions - cold.tensions).norm() < 1e-9 * (1.0 + cold.tensions.norm())
                );
                if hint.len > 0 && try_active_set(&w, &f, &lo, &hi, &hint, None, KKT_TOL).is_some()
                {
                    kept += 1;
                }
            }
        }
        assert!(
            kept > 10,
            "the optimum's bounds were a usable hint {kept} times"
        );
    }

    #[test]
    fn the_dual_method_warm_started_finds_the_same_optimum() {
        let mut rng = Rng::new(29);
        let (lo, hi) = (
            SVector::<f64, 12>::repeat(10.0),
            SVector::<f64, 12>::repeat(150.0),
        );
        let mut hint = ActiveSet::default();
        let w0 = SMatrix::<f64, 6, 12>::from_fn(|_, _| rng.range(-1.0, 1.0));
        let t0 = SVector::<f64, 12>::from_fn(|_, _| rng.range(0.0, 100.0));
        let mut reused = 0;
        for k in 0..200 {
            // A slowly moving problem (as a controller's), now and then a jump.
            let w = if k % 50 == 49 {
                SMatrix::<f64, 6, 12>::from_fn(|_, _| rng.range(-1.0, 1.0))
            } else {
                w0 + SMatrix::<f64, 6, 12>::from_fn(|_, _| 1e-3 * rng.range(-1.0, 1.0))
            };
            let f = w * t0;
            let cold = min_norm_dual(&w, &f, &lo, &hi).unwrap();
            let before = hint;
            let warm = min_norm_dual_warm(&w, &f, &lo, &hi, &mut hint).unwrap();
            assert_eq!(cold.feasible, warm.feasible);
            assert!((cold.tensions - warm.tensions).norm() < 1e-9 * cold.tensions.norm());
            if cold.feasible
                && try_active_set(&w, &f, &lo, &hi, &before, Some(1e-6), 1e-6).is_some()
            {
                reused += 1;
            }
        }
        assert!(reused > 100, "the hint was reused {reused} times");
    }

    #[test]
    fn the_dual_method_reports_infeasible_bounds_and_errors() {
        let mut rng = Rng::new(5);
        let w = SMatrix::<f64, 6, 12>::from_fn(|_, _| rng.range(-1.0, 1.0));
        let f = w * SVector::<f64, 12>::repeat(50.0);
        let d = min_norm_dual(&w, &f, &SVector::repeat(0.0), &SVector::repeat(1e-3)).unwrap();
        assert!(!d.feasible && d.tensions.iter().all(|&v| (0.0..=1e-3).contains(&v)));
        let z = SMatrix::<f64, 6, 12>::zeros();
        assert_eq!(
            min_norm_dual(&z, &SVector::zeros(), &SVector::zeros(), &SVector::zeros()),
            Err(TensionError::Singular)
        );
        let sq = SMatrix::<f64, 3, 3>::identity();
        let z3 = SVector::<f64, 3>::zeros();
        assert_eq!(
            min_norm_dual(&sq, &z3, &z3, &z3),
            Err(TensionError::Redundancy)
        );
    }

    #[test]
    fn warm_start_finds_the_same_optimum() {
        let mut rng = Rng::new(11);
        let lo = SVector::<f64, 8>::repeat(10.0);
        let hi = SVector::<f64, 8>::repeat(400.0);
        let mut hint = ActiveSet::default();
        for _ in 0..200 {
            let (w, f) = random_problem(&mut rng);
            let cold = min_norm(&w, &f, &lo, &hi).unwrap();
            // A stale hint from the previous, unrelated problem.
            let warm = min_norm_warm(&w, &f, &lo, &hi, &mut hint).unwrap();
            assert_eq!(cold.feasible, warm.feasible);
            assert!((cold.tensions - warm.tensions).norm() < 1e-9 * cold.tensions.norm());
            // And the hint now holds this problem's active set.
            let again = min_norm_warm(&w, &f, &lo, &hi, &mut hint).unwrap();
            assert!((again.tensions - cold.tensions).norm() < 1e-9 * cold.tensions.norm());
        }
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
    fn closed_form_balances_the_wrench_within_bounds_or_says_it_cannot() {
        let mut rng = Rng::new(21);
        let lo = SVector::<f64, 8>::repeat(10.0);
        let hi = SVector::<f64, 8>::repeat(400.0);
        let (mut both, mut cf_only_fails) = (0, 0);
        for _ in 0..300 {
            let (w, f) = random_problem(&mut rng);
            let cf = closed_form(&w, &f, &lo, &hi).unwrap();
            let qp = min_norm(&w, &f, &lo, &hi).unwrap();
            assert!(cf.tensions.iter().all(|&v| (10.0..=400.0).contains(&v)));
            if cf.feasible {
                // Only where a solution exists, and it is one.
                assert!(qp.feasible);
                assert!((w * cf.tensions - f).norm() < 1e-8 * f.norm().max(1.0));
                // Never shorter than the exact minimum-norm optimum.
                assert!(cf.tensions.norm() >= qp.tensions.norm() - 1e-9);
                both += 1;
            } else if qp.feasible {
                cf_only_fails += 1;
            }
        }
        assert!(both >= 50, "only {both} feasible");
        // Incomplete, as Pott says: some feasible problems it misses (counted,
        // not asserted, beyond being a minority).
        assert!(
            cf_only_fails < both,
            "{cf_only_fails} misses against {both}"
        );
    }

    #[test]
    fn closed_form_without_active_bounds_is_the_mid_range_projection() {
        let mut rng = Rng::new(4);
        let w = SMatrix::<f64, 6, 8>::from_fn(|_, _| rng.range(-1.0, 1.0));
        let lo = SVector::<f64, 8>::repeat(0.0);
        let hi = SVector::<f64, 8>::repeat(200.0);
        // The wrench of a tension near the middle: no bound becomes active.
        let t0 = SVector::<f64, 8>::from_fn(|_, _| rng.range(90.0, 110.0));
        let f = w * t0;
        let d = closed_form(&w, &f, &lo, &hi).unwrap();
        let tm = SVector::<f64, 8>::repeat(100.0);
        let expect = tm + w.pseudo_inverse(1e-12).unwrap() * (f - w * tm);
        assert!(d.feasible && (d.tensions - expect).norm() < 1e-9);
    }

    #[test]
    fn closed_form_errors_and_infeasible_ceiling() {
        let w = SMatrix::<f64, 6, 8>::zeros();
        let z8 = SVector::<f64, 8>::zeros();
        assert_eq!(
            closed_form(&w, &SVector::<f64, 6>::zeros(), &z8, &z8),
            Err(TensionError::Singular)
        );
        let mut rng = Rng::new(5);
        let (w, f) = random_problem(&mut rng);
        let hi = SVector::<f64, 8>::repeat(1e-3);
        let d = closed_form(&w, &f, &z8, &hi).unwrap();
        assert!(!d.feasible && d.tensions.iter().all(|&v| (0.0..=1e-3).contains(&v)));
        assert_eq!(
            TensionMethod::from_name("closed_form"),
            Some(TensionMethod::ClosedForm)
        );
        assert_eq!(TensionMethod::from_name("pott"), None);
        let inf = SVector::<f64, 8>::repeat(f64::INFINITY);
        assert_eq!(closed_form(&w, &f, &z8, &inf), Err(TensionError::Unbounded));
        // The exact method takes a ceiling far above the tensions.
        let lo = SVector::<f64, 8>::repeat(10.0);
        let d = min_norm(&w, &f, &lo, &SVector::<f64, 8>::repeat(1e12)).unwrap();
        let d0 = min_norm(&w, &f, &lo, &inf).unwrap();
        assert!(d.feasible && (d.tensions - d0.tensions).norm() < 1e-6);
    }

    #[test]
    fn a_structure_matrix_of_round_off_is_never_called_feasible() {
        // What the fuzz target found: W with entries near 1e-91 passed the
        // Cholesky test, and bounds far narrower than the feasibility
        // tolerance let a clamped solution that misses the wrench through.
        let mut rng = Rng::new(9);
        let (w, _) = random_problem(&mut rng);
        let tiny = w * 1e-91;
        let f = SVector::<f64, 6>::new(0.0, 0.0, 0.0, 0.0, 0.0, 14.6);
        let lo = SVector::<f64, 8>::zeros();
        let hi = SVector::<f64, 8>::repeat(4.5e-91);
        for d in [
            min_norm(&tiny, &f, &lo, &hi),
            closed_form(&tiny, &f, &lo, &hi),
        ] {
            assert!(matches!(d, Err(TensionError::Singular)) || !d.unwrap().feasible);
        }
        // A sound W with bounds narrower than the tolerance: feasible only
        // if the wrench is met.
        let f = w * SVector::<f64, 8>::repeat(1e-12);
        let hi = SVector::<f64, 8>::repeat(1e-13);
        for d in [min_norm(&w, &f, &lo, &hi), closed_form(&w, &f, &lo, &hi)] {
            let d = d.unwrap();
            assert!(!d.feasible || (w * d.tensions - f).norm() <= 1e-6 * f.norm() + 1e-9);
        }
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
