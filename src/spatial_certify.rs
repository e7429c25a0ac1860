//! The certified gain set of `CableRobot-v1` on a robot file (spatial, or
//! planar beyond the planar core): the planar core's analysis of
//! [`crate::certify`] (docs/certified_gains.md) on the composite loop written
//! once over the platform ([`crate::law`], [`crate::robot_env`]). Inside the boundary layer the robust term is, to first
//! order, the linear feedback `-(K_D / eps) S`, so the 1 kHz sampled-data
//! loop holding the home pose is a linear map over one period (platform,
//! drums and cables integrated under the held torques); its spectral radius,
//! from central differences around its fixed point with `rho` frozen, says
//! whether the cable modes stay damped under the slow loop's gain.
//!
//! The table ([`SpatialCertificate`]) keeps, for each `(a_Lambda, a_Kv)` on a
//! grid over the action box, the range `[lo, hi]` of boundary-layer gain
//! multipliers `((k + rho) / eps) / ((k0 + rho0) / eps0)` stable at every
//! vertex of the robot file's randomisation box (mass, inertia scale, drum
//! inertia, frame scale) at every stiffness of a log grid over its range. The
//! plant is built as the env builds it (the true anchors the nominal ones
//! scaled), so the kinematic error is part of every config.

use nalgebra::{DMatrix, DVector, SVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{CdprError, Result};
use crate::law::{Composite, Law, LawGains};
use crate::plant::{Plant, Robot, State};
use crate::robot_env::{EnvPlatform, CONTROL_DT};
use crate::robot_file::RobotFile;

/// The closed loop holding home with the gains given and `rho` frozen.
struct Hold<P: EnvPlatform<N>, const N: usize, const M: usize> {
    plant: Plant<P, N, M>,
    ctrl: Composite<P, N, M>,
    home: P::Point,
    substeps: usize,
}

impl<P: EnvPlatform<N>, const N: usize, const M: usize> Hold<P, N, M> {
    fn new(
        truth: Robot<P, N, M>,
        nominal: Robot<P, N, M>,
        gains: &LawGains<N>,
        rho: &SVector<f64, N>,
        t_min: f64,
        t_max: f64,
    ) -> Result<(Self, State<P, N, M>)> {
        let plant = Plant::new(truth)?;
        let mut g = *gains;
        g.rho0 = *rho;
        g.rho_min = SVector::zeros();
        g.rho_max = SVector::repeat(f64::INFINITY);
        // An infinite Gamma freezes law (9).
        g.gamma = SVector::repeat(f64::INFINITY);
        let ctrl = Composite::new(nominal, g, Law::Adaptive { fast_term: true }, t_min, t_max);
        let (s, _) = plant.equilibrium(&P::pose_at(&truth.home), t_min)?;
        let substeps = crate::open_loop::substeps(None, plant.stiffest_mode(&s), CONTROL_DT)?;
        Ok((
            Hold {
                plant,
                ctrl,
                home: truth.home,
                substeps,
            },
            s,
        ))
    }

    /// Tangent coordinates `[pose (N), twist (N), q (M), qd (M)]`, the
    /// orientation as a rotation vector about the home orientation.
    fn to_vec(&self, s: &State<P, N, M>) -> DVector<f64> {
        let d = P::to_tangent(&s.pose);
        let mut v = DVector::zeros(2 * N + 2 * M);
        for i in 0..N {
            v[i] = d[i];
            v[N + i] = s.twist[i];
        }
        for i in 0..M {
            v[2 * N + i] = s.q[i];
            v[2 * N + M + i] = s.qd[i];
        }
        v
    }

    fn state_of(&self, v: &DVector<f64>) -> State<P, N, M> {
        State {
            pose: P::from_tangent(&SVector::from_fn(|i, _| v[i])),
            twist: SVector::from_fn(|i, _| v[N + i]),
            q: SVector::from_fn(|i, _| v[2 * N + i]),
            qd: SVector::from_fn(|i, _| v[2 * N + M + i]),
        }
    }

    /// One control period from tangent state `x`, the reference held at home.
    fn map(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut s = self.state_of(x);
        let r = P::reference(Some(&P::hold()), 0.0, &self.home);
        let mut c = self.ctrl;
        let o = c.update(&s, &r, CONTROL_DT);
        let h = CONTROL_DT / self.substeps as f64;
        for _ in 0..self.substeps {
            // The plant is time-invariant here (no disturbance).
            s = crate::plant::rk4_step(&self.plant, 0.0, &s, &o.u, h);
        }
        self.to_vec(&s)
    }

    fn jacobian(&self, x: &DVector<f64>) -> DMatrix<f64> {
        let n = x.len();
        let mut j = DMatrix::zeros(n, n);
        for i in 0..n {
            let h = 1e-7 * x[i].abs().max(1.0);
            let (mut a, mut b) = (x.clone(), x.clone());
            a[i] += h;
            b[i] -= h;
            j.set_column(i, &((self.map(&a) - self.map(&b)) / (2.0 * h)));
        }
        j
    }
}

/// Spectral radius of the linearised one-period map of the composite loop
/// holding home with `gains`, `rho` frozen, around its fixed point (Newton
/// from the pretensioned rest state). `NaN` when no fixed point is found
/// (the loop cannot hold home).
pub fn spatial_hold_radius<P: EnvPlatform<N>, const N: usize, const M: usize>(
    truth: Robot<P, N, M>,
    nominal: Robot<P, N, M>,
    gains: &LawGains<N>,
    rho: &SVector<f64, N>,
    t_min: f64,
    t_max: f64,
) -> Result<f64> {
    let (hold, s0) = Hold::new(truth, nominal, gains, rho, t_min, t_max)?;
    let mut x = hold.to_vec(&s0);
    let n = x.len();
    let eye = DMatrix::<f64>::identity(n, n);
    let mut converged = false;
    // Chord iterations: the one-period map is nearly linear near the hold, so
    // one Jacobian serves every Newton step.
    let lu = (hold.jacobian(&x) - &eye).lu();
    for _ in 0..30 {
        let r = hold.map(&x) - &x;
        if !r.iter().all(|v| v.is_finite()) {
            break;
        }
        if r.norm() < 1e-12 {
            converged = true;
            break;
        }
        match lu.solve(&r) {
            Some(dx) => x -= dx,
            None => break,
        }
    }
    if !converged && (hold.map(&x) - &x).norm() > 1e-9 {
        return Ok(f64::NAN);
    }
    // A fixed point outside the boundary layer (|S_i| > eps_i at rest: the
    // platform sagged until the saturated robust term balances) does not
    // hold home: the linearisation is not the certificate's.
    let s = hold.state_of(&x);
    let home = P::reference(Some(&P::hold()), 0.0, &hold.home);
    // The observed pose error without noise (which draws nothing).
    let (e, _) = P::observed_errors(
        &s.pose,
        &SVector::zeros(),
        &home,
        0.0,
        &mut crate::rng::Rng::new(0),
    );
    let g = &hold.ctrl.gains;
    let outside = (0..N).any(|i| (g.lambda[i] * e[i]).abs() > g.eps[i]);
    if outside {
        return Ok(f64::NAN);
    }
    Ok(crate::certify::spectral_radius(hold.jacobian(&x)))
}

/// Gains scaled as a `gains` action scales them: `Lambda * m_lambda`,
/// `Kv * m_kv`, and the boundary-layer gain `(k + rho) / eps` times `m_gain`
/// (carried by the frozen `rho`, `k` set to 0, `eps` kept).
pub fn scaled<const N: usize>(
    base: &LawGains<N>,
    m_lambda: f64,
    m_kv: f64,
    m_gain: f64,
) -> (LawGains<N>, SVector<f64, N>) {
    let mut g = *base;
    g.lambda *= m_lambda;
    g.kv *= m_kv;
    let total = (base.k + base.rho0) * m_gain;
    g.k = SVector::zeros();
    (g, total)
}

/// A shipped (or computed) certified table for one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialCertificate {
    /// Action values of the grid (both axes).
    pub grid: Vec<f64>,
    /// `lo[i][j]`, `hi[i][j]`: the range at `(a_Lambda = grid[i], a_Kv = grid[j])`;
    /// `hi = 0`: nothing certified there.
    pub lo: Vec<Vec<f64>>,
    pub hi: Vec<Vec<f64>>,
    /// Stiffness range (N/m) and plant box the table covers.
    pub stiffness: (f64, f64),
    pub box_: [(f64, f64); 4],
    /// [`RobotFile::model_digest`] of the file it was computed on (`None`
    /// in a table written without one).
    pub digest: Option<String>,
}

/// The scan's settings.
#[derive(Debug, Clone, Copy)]
pub struct ScanSettings {
    /// Grid points per action axis.
    pub grid_points: usize,
    /// Stiffnesses of the log grid over the range.
    pub stiffnesses: usize,
    /// Multipliers `m_lo * step^j` up to `m_hi`.
    pub gains: (f64, f64, f64),
    /// Multiplier of `Lambda` and `Kv` at action +-1.
    pub lambda_range: f64,
    pub kv_range: f64,
    pub radius_max: f64,
}

impl Default for ScanSettings {
    fn default() -> Self {
        ScanSettings {
            grid_points: 9,
            stiffnesses: 5,
            gains: (1.0 / 16.0, 16.0, 2f64.powf(0.25)),
            lambda_range: 3.0,
            kv_range: 3.0,
            radius_max: 1.0 - 1e-9,
        }
    }
}

/// The randomisation box's vertices at each stiffness, as (true, nominal) robots.
#[allow(clippy::type_complexity)]
fn configs<P: EnvPlatform<N>, const N: usize, const M: usize>(
    file: &RobotFile,
    stiffnesses: usize,
) -> Result<Vec<(Robot<P, N, M>, Robot<P, N, M>)>> {
    let r = file.randomize;
    let (klo, khi) = r.stiffness;
    let mut out = Vec::new();
    for j in 0..stiffnesses {
        let k = if stiffnesses == 1 {
            klo
        } else {
            klo * (khi / klo).powf(j as f64 / (stiffnesses - 1) as f64)
        };
        for v in 0..16u32 {
            let pick = |bit: u32, (lo, hi): (f64, f64)| if v >> bit & 1 == 1 { hi } else { lo };
            let mut f = file.clone();
            f.truth.mass = pick(0, r.mass);
            let s = pick(1, r.inertia_scale);
            f.truth.inertia = f.nominal.inertia.iter().map(|x| x * s).collect();
            f.truth.drum_inertia = vec![pick(2, r.drum_inertia); M];
            let fs = pick(3, r.frame_scale);
            for (t, n) in f.truth.anchors.iter_mut().zip(&f.nominal.anchors) {
                t[0] = n[0] * fs;
                t[1] = n[1] * fs;
            }
            f.truth.stiffness = vec![k; M];
            f.truth.axial = vec![0.0; M];
            out.push(f.robots::<P, N, M>()?);
        }
    }
    Ok(out)
}

/// The certified table of `file` about its law gains: the platform's
/// defaults (the IPAnema 2's, the paper's Table 1; see the module docs) with
/// the file's `[gains]` over them.
pub fn certify(file: &RobotFile, scan: &ScanSettings) -> Result<SpatialCertificate> {
    crate::with_robot!(file, certify_m(file, scan))
}

fn certify_m<P: EnvPlatform<N>, const N: usize, const M: usize>(
    file: &RobotFile,
    scan: &ScanSettings,
) -> Result<SpatialCertificate> {
    let gains = &file.law_gains(P::default_gains())?;
    let cfgs = configs::<P, N, M>(file, scan.stiffnesses)?;
    let n = scan.grid_points;
    if !(2..=33).contains(&n) {
        return Err(CdprError::invalid(
            "grid_points",
            format!("must be in [2, 33], got {n}"),
        ));
    }
    if !(1..=20).contains(&scan.stiffnesses) {
        return Err(CdprError::invalid(
            "stiffnesses",
            format!("must be in [1, 20], got {}", scan.stiffnesses),
        ));
    }
    let grid: Vec<f64> = (0..n)
        .map(|i| -1.0 + 2.0 * i as f64 / (n - 1) as f64)
        .collect();
    let cells: Vec<(usize, usize)> = (0..n).flat_map(|i| (0..n).map(move |j| (i, j))).collect();
    let (t_min, t_max) = (file.t_min, file.t_max);
    let results: Vec<Result<(f64, f64)>> = cells
        .par_iter()
        .map(|&(i, j)| {
            let ml = scan.lambda_range.powf(grid[i]);
            let mk = scan.kv_range.powf(grid[j]);
            // The configs' stable runs, intersected: each config is scanned
            // only inside the interval the earlier ones left.
            let (mut lo, mut hi) = (scan.gains.0, scan.gains.1 * (1.0 + 1e-12));
            for (truth, nominal) in &cfgs {
                let (mut first, mut last) = (0.0, 0.0);
                let mut m = scan.gains.0;
                while m <= hi {
                    if m >= lo * (1.0 - 1e-12) {
                        let (g, rho) = scaled(gains, ml, mk, m);
                        let r = spatial_hold_radius(*truth, *nominal, &g, &rho, t_min, t_max)?;
                        if r < scan.radius_max {
                            if first == 0.0 {
                                first = m;
                            }
                            last = m;
                        } else if first > 0.0 {
                            break;
                        }
                    }
                    m *= scan.gains.2;
                }
                if first == 0.0 {
                    return Ok((0.0, 0.0));
                }
                lo = first;
                hi = last;
            }
            Ok((lo, hi))
        })
        .collect();
    let mut lo = vec![vec![0.0; n]; n];
    let mut hi = vec![vec![0.0; n]; n];
    for (&(i, j), r) in cells.iter().zip(results) {
        let (a, b) = r?;
        lo[i][j] = a;
        hi[i][j] = b;
    }
    let r = file.randomize;
    Ok(SpatialCertificate {
        grid,
        lo,
        hi,
        stiffness: r.stiffness,
        box_: [r.mass, r.inertia_scale, r.drum_inertia, r.frame_scale],
        digest: Some(file.model_digest()),
    })
}

impl SpatialCertificate {
    /// The certified range at `(a_lambda, a_kv)`: on a node the node's, else
    /// the intersection over the four nodes of its cell; `None` when empty.
    pub fn interval(&self, a_lambda: f64, a_kv: f64) -> Option<(f64, f64)> {
        crate::certify::table_interval(&self.grid, &self.lo, &self.hi, a_lambda, a_kv)
    }
}

#[cfg(test)]
mod tests {

    use crate::spatial_control::SpatialGains;

    #[test]
    fn the_speed_floor_leaves_the_hold_radius_alone() {
        // Flat at rest, so the linearised hold and the table do not see it.
        // Nor its release limit: each evaluation of the hold's map starts
        // from a fresh law, and in a run at the hold the floor is constant,
        // so the held value (last period's less `floor_release * dt`) is
        // below it and the plain floor is the bound.
        let file = RobotFile::shipped("ipanema2").unwrap();
        let (t, n) = file.spatial::<8>().unwrap();
        let (mut g, rho) = scaled(&SpatialGains::ipanema2(), 1.0, 1.0, 1.0);
        let r0 = spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max).unwrap();
        g.floor_rate = [1.6, 0.8];
        let r1 = spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max).unwrap();
        assert!((r0 - r1).abs() < 1e-6 && r0 < 1.0, "{r0} {r1}");
        g.floor_release = 30.0;
        let r2 = spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max).unwrap();
        assert!((r2 - r1).abs() < 1e-9, "{r1} {r2}");
    }

    use super::*;

    #[test]
    fn default_gains_hold_is_stable_and_a_large_gain_is_not() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let (t, n) = f.spatial::<8>().unwrap();
        let g = SpatialGains::ipanema2();
        let (g1, rho1) = scaled(&g, 1.0, 1.0, 1.0);
        let r = spatial_hold_radius(t, n, &g1, &rho1, f.t_min, f.t_max).unwrap();
        assert!(r < 1.0, "{r}");
        let (g2, rho2) = scaled(&g, 3.0, 1.0 / 3.0, 64.0);
        let r2 = spatial_hold_radius(t, n, &g2, &rho2, f.t_min, f.t_max).unwrap();
        assert!(r2.is_nan() || r2 >= 1.0, "{r2}");
    }

    #[test]
    fn a_planar_file_needs_a_larger_kv_than_the_papers_to_hold_home() {
        // The paper's gains are for its robot: on the six-cable test robot
        // the linearised hold is unstable at them (radius about 1.0055) and
        // stable with three times their Kv.
        use crate::platform::Planar;
        let f = RobotFile::parse(
            include_str!("../tests/robots/planar_six.toml"),
            "planar_six.toml",
        )
        .unwrap();
        let (t, n) = f.robots::<Planar, 3, 6>().unwrap();
        let g = crate::law::LawGains::<3>::paper();
        let radius = |ml: f64, mk: f64, mg: f64| {
            let (g1, rho1) = scaled(&g, ml, mk, mg);
            spatial_hold_radius(t, n, &g1, &rho1, f.t_min, f.t_max).unwrap()
        };
        let r = radius(1.0, 1.0, 1.0);
        assert!(r > 1.0 && r < 1.02, "{r}");
        let r3 = radius(1.0, 3.0, 1.0);
        assert!(r3 < 1.0, "{r3}");
        let big = radius(3.0, 1.0 / 3.0, 64.0);
        assert!(big.is_nan() || big >= 1.0, "{big}");
    }

    #[test]
    fn a_matrix_the_schur_iteration_stalls_on_gets_a_bound_on_its_radius_never_a_hang() {
        use crate::certify::{spectral_radius, spectral_radius_within};
        use crate::platform::Planar;
        use nalgebra::linalg::Schur;
        assert!(spectral_radius(nalgebra::DMatrix::from_element(4, 4, f64::NAN)).is_nan());
        // A vertex of the six-cable robot's box (light, small drums, a wide
        // frame, K = 3000 N/m) at three times the paper's Kv and a quarter of
        // its boundary-layer gain: six drum modes cluster near 1.
        let mut f = RobotFile::parse(
            include_str!("../tests/robots/planar_six.toml"),
            "planar_six.toml",
        )
        .unwrap();
        let r = f.randomize;
        f.truth.mass = r.mass.0;
        f.truth.inertia = f
            .nominal
            .inertia
            .iter()
            .map(|x| x * r.inertia_scale.0)
            .collect();
        f.truth.drum_inertia = vec![r.drum_inertia.0; 6];
        for (t, n) in f.truth.anchors.iter_mut().zip(&f.nominal.anchors) {
            t[0] = n[0] * r.frame_scale.1;
            t[1] = n[1] * r.frame_scale.1;
        }
        f.truth.stiffness = vec![3000.0; 6];
        f.truth.axial = vec![0.0; 6];
        let (t, n) = f.robots::<Planar, 3, 6>().unwrap();
        let (g, rho) = scaled(&crate::law::LawGains::<3>::paper(), 1.0, 3.0, 0.25);
        let (hold, s0) = Hold::new(t, n, &g, &rho, f.t_min, f.t_max).unwrap();
        let j = hold.jacobian(&hold.to_vec(&s0));
        // Whether the plain iteration stalls on this Jacobian within the
        // bounded sweeps depends on its last bits (it stalled at 10,000 and
        // finished only after 1e6 to 2e6; after 1e5 before the Gram factor
        // became L D L^T), so the bound is forced (one sweep) and checked
        // against the converged radius: at or above it and within 1e-7, on
        // a non-normal matrix whose six drum modes cluster near 1. The
        // converged radius still needs the iteration to finish within 5e6
        // sweeps, which the same last bits decide. The stall itself is
        // tested on an exact matrix below.
        let slow = Schur::try_new(j.clone(), f64::EPSILON, 5_000_000)
            .unwrap()
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        let forced = spectral_radius_within(j.clone(), 1);
        assert!(
            forced >= slow - 1e-12 && forced - slow < 1e-7,
            "{forced} {slow}"
        );
        let r = spectral_radius(j.clone());
        assert!(
            r >= slow - 1e-12 && r - slow < 1e-7 && r < 1.0,
            "{r} {slow}"
        );
        // A cyclic shift of eight states scaled by 0.9 (eigenvalues 0.9
        // times the eighth roots of unity): its entries are exact, the
        // iteration's shifts leave it where it is, and it never finishes,
        // with any number of sweeps (checked here for 1e6, a hundred times
        // the bound). Its bound is at or above 0.9 and within 1e-7 of it.
        let shift =
            nalgebra::DMatrix::<f64>::from_fn(
                8,
                8,
                |i, k| if i == (k + 1) % 8 { 0.9 } else { 0.0 },
            );
        assert!(
            Schur::try_new(shift.clone(), f64::EPSILON, 1_000_000).is_none(),
            "the plain iteration stalls on the cyclic shift: the bound is what is tested"
        );
        let bound = spectral_radius(shift);
        assert!((0.9..0.9 + 1e-7).contains(&bound), "{bound}");
        // On a matrix the iteration does finish, the bound (forced with too
        // few sweeps) agrees with the eigenvalues too.
        let mut m = nalgebra::DMatrix::<f64>::identity(5, 5) * 0.25;
        m[(0, 0)] = 0.0;
        m[(1, 1)] = 0.0;
        m[(0, 1)] = -0.5;
        m[(1, 0)] = 0.5;
        assert!((spectral_radius(m.clone()) - 0.5).abs() < 1e-12);
        let bound = spectral_radius_within(m, 1);
        assert!((0.5 - 1e-12..0.5 + 1e-7).contains(&bound), "{bound}");
    }
}
