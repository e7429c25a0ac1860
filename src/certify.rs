//! Linearised stability of the sampled-data closed loop inside the boundary
//! layer, the basis of `CableRobot-v1`'s certified gain set (docs/certified_gains.md).
//!
//! Inside the boundary layer `|S_i| < eps_i` the robust term is, to first order,
//! the linear feedback `-(K_D / eps) S`, so the composite loop near a hold is a
//! linear sampled-data system: platform, drums and cables integrated over one
//! 1 ms period under the zero-order-held torques. Its one-period map is
//! linearised here by central differences around its fixed point, with `rho`
//! frozen (law (9) only lowers `rho` inside the layer), and its spectral radius
//! tells whether the cable modes stay damped under the slow loop's gain: the
//! singular-perturbation requirement that the paper's continuous-time argument
//! takes for granted.

use crate::control::ControllerKind;
use crate::dynamics::State;
use crate::error::Result;
use crate::geometry::{Cables, Pose};
use crate::params::{Gains, SimConfig};
use crate::sim::Simulation;
use crate::trajectory::Trajectory;
use nalgebra::{SMatrix, SVector};

type Vec14 = SVector<f64, 14>;
type Mat14 = SMatrix<f64, 14, 14>;

fn to_vec(s: &State) -> Vec14 {
    Vec14::from_column_slice(&s.to_array())
}

fn from_vec(v: &Vec14) -> State {
    State {
        pose: Pose::new(v[0], v[1], v[2]),
        twist: Pose::new(v[3], v[4], v[5]),
        q: Cables::new(v[6], v[7], v[8], v[9]),
        qd: Cables::new(v[10], v[11], v[12], v[13]),
    }
}

/// The closed loop holding the origin with `gains` and `rho` frozen.
struct HoldLoop {
    sim: Simulation,
}

impl HoldLoop {
    fn new(config: &SimConfig, gains: &Gains, rho: Pose) -> Result<Self> {
        let mut c = *config;
        c.gains = *gains;
        c.gains.rho0 = rho;
        c.gains.rho_min = Pose::zeros();
        c.gains.rho_max = Pose::repeat(f64::INFINITY);
        let mut sim = Simulation::new(
            c,
            ControllerKind::Composite,
            Trajectory::Setpoint {
                pose: Pose::zeros(),
            },
        )?;
        // An infinite Gamma freezes law (9): the rate is |S| sgn(.) rho / Gamma.
        let mut g = c.gains;
        g.gamma = Pose::repeat(f64::INFINITY);
        sim.controller.set_gains(g);
        Ok(HoldLoop { sim })
    }

    /// One control period from state `x` (the reference is the origin, constant).
    fn map(&self, x: &Vec14) -> Vec14 {
        let mut s = self.sim.clone();
        s.state = from_vec(x);
        s.advance();
        to_vec(&s.state)
    }

    fn jacobian(&self, x: &Vec14) -> Mat14 {
        let mut j = Mat14::zeros();
        for i in 0..14 {
            let h = 1e-7 * x[i].abs().max(1.0);
            let mut a = *x;
            let mut b = *x;
            a[i] += h;
            b[i] -= h;
            j.set_column(i, &((self.map(&a) - self.map(&b)) / (2.0 * h)));
        }
        j
    }
}

/// Spectral radius of the linearised one-period map of the composite loop
/// holding the origin, `rho` frozen at `rho`, around its fixed point (found by
/// Newton's method from the pretensioned rest state). Below 1: the hold is
/// exponentially stable inside the boundary layer. `NaN` if no fixed point is
/// found (the loop cannot hold the origin).
pub fn hold_spectral_radius(config: &SimConfig, gains: &Gains, rho: Pose) -> Result<f64> {
    let lp = HoldLoop::new(config, gains, rho)?;
    let mut x = to_vec(&lp.sim.state);
    let eye = Mat14::identity();
    let mut converged = false;
    for _ in 0..12 {
        let r = lp.map(&x) - x;
        if r.norm() < 1e-12 {
            converged = true;
            break;
        }
        match (lp.jacobian(&x) - eye).lu().solve(&r) {
            Some(dx) => x -= dx,
            None => break,
        }
    }
    if !converged && (lp.map(&x) - x).norm() > 1e-9 {
        return Ok(f64::NAN);
    }
    let j = lp.jacobian(&x);
    let n = j.nrows();
    Ok(spectral_radius(nalgebra::DMatrix::from_column_slice(
        n,
        n,
        j.as_slice(),
    )))
}

/// Schur sweeps before [`spectral_radius`] falls back on its bound: far
/// more than the few per eigenvalue a converging iteration takes.
const SCHUR_SWEEPS: usize = 10_000;

/// Squarings of the fallback bound: `||J^k||^(1/k)` at `k = 2^30`.
const GELFAND_SQUARINGS: u32 = 30;

/// Largest eigenvalue modulus of a one-period map's Jacobian; `NaN` where
/// the Jacobian is not finite.
pub(crate) fn spectral_radius(j: nalgebra::DMatrix<f64>) -> f64 {
    spectral_radius_within(j, SCHUR_SWEEPS)
}

/// [`spectral_radius`] with `sweeps` of the Schur iteration.
///
/// nalgebra's `complex_eigenvalues` iterates without a bound, and on some
/// matrices its deflation never lets it finish (nalgebra issues 611, 764,
/// 1528). It did not return on Jacobians of the six-cable planar robot's
/// scan, whose six drum modes cluster near 1 (one took about 10^5 sweeps).
/// So the iteration is bounded (the plain matrix first, so every table
/// computed before stays as it was), and where it does not finish the radius
/// is Gelfand's bound `||J^k||_F^(1/k)` at `k = 2^30`, by repeated squaring
/// with the norm carried in logarithms. That bound is never below the
/// radius, so a point it decides is never certified wrongly. It exceeds the
/// radius by a factor of about `(k^(s-1) C)^(1/k)`, for Jordan blocks of size
/// `s` and eigenvector condition `C`: about 1e-8 here, far below the table's
/// resolution.
pub(crate) fn spectral_radius_within(j: nalgebra::DMatrix<f64>, sweeps: usize) -> f64 {
    use nalgebra::linalg::Schur;
    if !j.iter().all(|v| v.is_finite()) {
        return f64::NAN;
    }
    if let Some(s) = Schur::try_new(j.clone(), f64::EPSILON, sweeps) {
        return s
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
    }
    // J^(2^i) = e^(c_i) B_i with ||B_i||_F = 1.
    let norm = j.norm();
    if norm == 0.0 {
        return 0.0;
    }
    let mut b = j / norm;
    let mut c = norm.ln();
    for _ in 0..GELFAND_SQUARINGS {
        let sq = &b * &b;
        let n = sq.norm();
        if n == 0.0 {
            return 0.0; // nilpotent
        }
        c = 2.0 * c + n.ln();
        b = sq / n;
    }
    (c / 2f64.powi(GELFAND_SQUARINGS as i32)).exp()
}

/// Gains scaled by the multipliers of a `gains` action: `Lambda * m_lambda`,
/// `Kv * m_kv`, and the boundary-layer gain `(k + rho) / eps` scaled by
/// `m_gain` (as `rho`, with `k` and `eps` kept). Returns the gains and the
/// frozen `rho` to analyse.
pub fn scaled(base: &Gains, m_lambda: f64, m_kv: f64, m_gain: f64) -> (Gains, Pose) {
    let mut g = *base;
    g.lambda *= m_lambda;
    g.kv *= m_kv;
    let total = (base.k + base.rho0) * m_gain;
    g.k = Pose::zeros();
    (g, total)
}

/// The stable boundary-layer gains common to every config of `configs`: on the
/// grid `m_lo * step^j` (up to `m_hi`), for each config the first run of grid
/// multipliers with `spectral radius < radius_max`, and the intersection
/// `(lo, hi)` of those runs over the configs. `(0, 0)` when it is empty.
///
/// Both edges matter. Above `hi` the slow loop's gain undamps a cable mode (the
/// unstable eigenvalue turns at the cable-mode frequency); below `lo` the gain
/// is too small to hold a plant whose true anchors differ from the model's,
/// because the internal force then acts as a negative stiffness.
pub fn gain_interval(
    configs: &[SimConfig],
    base: &Gains,
    m_lambda: f64,
    m_kv: f64,
    (m_lo, m_hi, step): (f64, f64, f64),
    radius_max: f64,
) -> Result<(f64, f64)> {
    let (mut lo, mut hi) = (0.0f64, f64::INFINITY);
    for c in configs {
        let (mut first, mut last) = (0.0, 0.0);
        let mut m = m_lo;
        while m <= m_hi * (1.0 + 1e-12) {
            let (g, rho) = scaled(base, m_lambda, m_kv, m);
            if hold_spectral_radius(c, &g, rho)? < radius_max {
                if first == 0.0 {
                    first = m;
                }
                last = m;
            } else if first > 0.0 {
                break;
            }
            m *= step;
        }
        if first == 0.0 {
            return Ok((0.0, 0.0));
        }
        lo = lo.max(first);
        hi = hi.min(last);
    }
    Ok(if lo <= hi { (lo, hi) } else { (0.0, 0.0) })
}

/// The certified boundary-layer gain range `(lo, hi)` (multipliers of the
/// Table 1 value `(k + rho0) / eps`) at the gain action `(a_lambda, a_kv)`, from
/// the shipped table. On a grid node it is the node's; between nodes, the
/// intersection over the four nodes of the cell (a point is certified only if
/// its whole cell is). `None` when that range is empty.
pub fn certified_interval(a_lambda: f64, a_kv: f64) -> Option<(f64, f64)> {
    use crate::certified_table::{GRID, HI, LO};
    table_interval(&GRID, &LO, &HI, a_lambda, a_kv)
}

/// The range `(lo, hi)` of a certified table (`lo[i][j]`, `hi[i][j]` at
/// `(grid[i], grid[j])`; `hi = 0`: none) at `(a_lambda, a_kv)`: on a node the
/// node's, between nodes the intersection over the four nodes of the cell.
pub fn table_interval<R: AsRef<[f64]>>(
    grid: &[f64],
    lo: &[R],
    hi: &[R],
    a_lambda: f64,
    a_kv: f64,
) -> Option<(f64, f64)> {
    let n = grid.len();
    let locate = |a: f64| -> (usize, usize) {
        let a = a.clamp(grid[0], grid[n - 1]);
        match grid.iter().position(|&g| g == a) {
            Some(i) => (i, i),
            None => {
                let i = grid.iter().rposition(|&g| g < a).unwrap_or(0).min(n - 2);
                (i, i + 1)
            }
        }
    };
    let (l0, l1) = locate(a_lambda);
    let (k0, k1) = locate(a_kv);
    let (mut a, mut b) = (0.0f64, f64::INFINITY);
    for i in [l0, l1] {
        for j in [k0, k1] {
            a = a.max(lo[i].as_ref()[j]);
            b = b.min(hi[i].as_ref()[j]);
        }
    }
    (b > 0.0 && a <= b).then_some((a, b))
}

/// The largest `t` in `[0, 1]` (20 bisection steps) with `certified(t)`,
/// given `certified(0)`: how far along the segment from the default gains to
/// an uncertified `(a_Lambda, a_Kv)` the action may go.
pub fn pull_fraction(certified: impl Fn(f64) -> bool) -> f64 {
    let (mut ok, mut bad) = (0.0, 1.0);
    for _ in 0..20 {
        let t = 0.5 * (ok + bad);
        if certified(t) {
            ok = t;
        } else {
            bad = t;
        }
    }
    ok
}

/// One axis of the certified mapping: with the default boundary-layer gain
/// `g0 = (k0 + rho0) / eps0` and the certified range `[lo, hi] g0`, cap `k`
/// and bound law (9) to `[rho_min, rho_max]` (`floor`: the default rho_min,
/// `rho_cap`: the default rho_max). Returns `(k, rho_min, rho_max)`.
pub fn bound_axis(
    k: f64,
    eps: f64,
    g0: f64,
    floor: f64,
    rho_cap: f64,
    (lo, hi): (f64, f64),
) -> (f64, f64, f64) {
    let (g_lo, g_hi) = (lo * g0, hi * g0);
    let k_max = g_hi * eps - floor;
    let k = if k > k_max { k_max.max(1e-9) } else { k };
    let top = (g_hi * eps - k).max(floor);
    let rho_max = rho_cap.min(top);
    let rho_min = floor.max(g_lo * eps - k).min(rho_max);
    (k, rho_min, rho_max)
}

/// One axis of the certified mapping under either rule: [`bound_axis`]
/// (`widen: false`, v1-v3) or, with `widen` (`env.widen_layer`, v4), the
/// boundary layer widened instead of the gain capped: `k` and `rho_max`
/// stay as asked, the slope cap `hi g0` goes to the controller
/// ([`crate::law::widened_layer`]), and law (9) keeps
/// the lower edge of [`bound_axis`]. Returns `(k, rho_min, rho_max,
/// slope_cap)`, the cap infinite without `widen`.
pub fn certified_axis(
    widen: bool,
    k: f64,
    eps: f64,
    g0: f64,
    (floor, rho_cap): (f64, f64),
    (lo, hi): (f64, f64),
) -> (f64, f64, f64, f64) {
    if widen {
        let rho_min = floor.max(lo * g0 * eps - k).min(rho_cap);
        (k, rho_min, rho_cap, hi * g0)
    } else {
        let (k, rho_min, rho_max) = bound_axis(k, eps, g0, floor, rho_cap, (lo, hi));
        (k, rho_min, rho_max, f64::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn widening_keeps_what_capping_keeps_below_the_cap_and_lifts_the_force_above_it() {
        let (g0, floor, cap, range) = (10.1, 1e-3, 5.0, (0.12, 1.19));
        // The paper's phi gains: the cap does not bind on k, and both rules
        // give law (9) the same lower edge.
        let (k, lo_c, hi_c, inf) = certified_axis(false, 1.0, 0.1, g0, (floor, cap), range);
        assert_eq!((k, lo_c, hi_c), bound_axis(1.0, 0.1, g0, floor, cap, range));
        assert_eq!(inf, f64::INFINITY);
        let (kw, lo_w, hi_w, slope) = certified_axis(true, 1.0, 0.1, g0, (floor, cap), range);
        assert_eq!((k, lo_c), (kw, lo_w));
        assert_eq!((hi_w, slope), (cap, 1.19 * g0));
        // A narrow layer with a large k (the corner eps /4, k x4): capping
        // leaves a force of at most hi g0 eps; widening keeps k and rho_max.
        let (k, _, rho_max) = bound_axis(4.0, 0.025, g0, floor, cap, range);
        assert!(k + rho_max <= 1.19 * g0 * 0.025 + 1e-12, "{k} {rho_max}");
        let (kw, _, hi_w, _) = certified_axis(true, 4.0, 0.025, g0, (floor, cap), range);
        assert_eq!((kw, hi_w), (4.0, cap));
    }

    #[test]
    fn shipped_table_certifies_the_paper_gains_and_not_the_bad_corner() {
        let (lo, hi) = certified_interval(0.0, 0.0).unwrap();
        assert!(lo <= 1.0 && hi >= 1.0, "{lo} {hi}");
        assert!(certified_interval(1.0, -1.0).is_none());
        // Between nodes, never more than either neighbouring node allows.
        let (_, h) = certified_interval(0.1, 0.1).unwrap();
        assert!(h <= hi);
    }

    #[test]
    fn paper_gains_hold_is_stable_and_large_gain_is_not() {
        let c = SimConfig::paper(1000.0);
        let g = Gains::default();
        let r = hold_spectral_radius(&c, &g, g.rho0).unwrap();
        assert!(r < 1.0, "paper gains: {r}");
        // Lambda x3 with Kv / 3: the cable mode loses its damping.
        let (g2, rho) = scaled(&g, 3.0, 1.0 / 3.0, 1.0);
        let r2 = hold_spectral_radius(&c, &g2, rho).unwrap();
        assert!(r2 > 1.0, "Lambda x3, Kv /3: {r2}");
    }

    #[test]
    fn the_linearisation_predicts_growth_in_simulation() {
        // From a 0.1 mm kick, the loop the analysis calls unstable grows and the
        // stable one decays (rho frozen in both, as in the analysis).
        let c = SimConfig::paper(10000.0);
        let base = Gains::default();
        for (ml, mk, unstable) in [(1.0, 1.0, false), (3.0, 1.0 / 3.0, true)] {
            let (g, rho) = scaled(&base, ml, mk, 1.0);
            assert_eq!(hold_spectral_radius(&c, &g, rho).unwrap() > 1.0, unstable);
            let lp = HoldLoop::new(&c, &g, rho).unwrap();
            let mut x = to_vec(&lp.sim.state);
            for _ in 0..3000 {
                x = lp.map(&x);
            }
            let x0 = x;
            x[0] += 1e-4;
            let mut late: f64 = 0.0;
            for i in 0..1000 {
                x = lp.map(&x);
                if i >= 800 {
                    late = late.max((x[0] - x0[0]).abs());
                }
            }
            assert_eq!(late > 1e-4, unstable, "{ml} {mk}: {late}");
        }
    }

    #[test]
    fn anchor_error_undamps_small_lambda_with_large_kv() {
        // Plant anchors 10 % off the model's, in opposite directions per axis:
        // the fast term's stretch-rate estimate and the internal force push the
        // platform. Lambda /3 with Kv x3 runs away at every boundary-layer gain
        // the matched analysis allows; the paper's gains hold.
        let mut c = SimConfig::paper(1e5);
        c.set("plant.xA", &[1.8]).unwrap();
        c.set("plant.yA", &[2.2]).unwrap();
        c.set("ctrl.t_min", &[20.0]).unwrap();
        let g = Gains::default();
        for m in [0.25, 1.0, 4.0] {
            let (g2, rho) = scaled(&g, 1.0 / 3.0, 3.0, m);
            let r = hold_spectral_radius(&c, &g2, rho).unwrap();
            assert!(r > 1.001, "gain x{m}: {r}");
        }
        let (g0, rho0) = scaled(&g, 1.0, 1.0, 1.0);
        assert!(hold_spectral_radius(&c, &g0, rho0).unwrap() < 1.0);
        assert!(certified_interval(-1.0, 1.0).is_none());
        assert!(certified_interval(-1.0, -1.0).is_some());
    }

    #[test]
    fn bound_is_monotone_in_kv() {
        let mut c = SimConfig::paper(10000.0);
        c.set("model.xA", &[2.2]).unwrap();
        c.set("model.yA", &[2.2]).unwrap();
        let c = [c];
        let g = Gains::default();
        let grid = (1.0 / 16.0, 16.0, 2f64.sqrt());
        let (lo1, hi1) = gain_interval(&c, &g, 1.0, 1.0 / 3.0, grid, 1.0).unwrap();
        let (lo2, hi2) = gain_interval(&c, &g, 1.0, 3.0, grid, 1.0).unwrap();
        assert!(
            lo1 > 0.0 && lo2 > 0.0 && hi2 > hi1,
            "{lo1} {hi1} {lo2} {hi2}"
        );
        // The paper's gains are inside.
        assert!(lo1 <= 1.0 && hi2 >= 1.0);
    }
}
