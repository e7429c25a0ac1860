//! The certified gain set of `CableRobot-v1` on a spatial robot: the planar
//! analysis of [`crate::certify`] (docs/certified_gains.md) on the spatial
//! composite loop. Inside the boundary layer the robust term is, to first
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

use nalgebra::{DMatrix, DVector, UnitQuaternion, Vector3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{CdprError, Result};
use crate::platform::Platform;
use crate::robot_env::CONTROL_DT;
use crate::robot_file::RobotFile;
use crate::spatial::{self, Quat, Spatial, SpatialPlant, SpatialRobot, SpatialState};
use crate::spatial_control::{SpatialComposite, SpatialGains, SpatialLaw};
use crate::spatial_trajectory::SpatialTrajectory;

/// The closed loop holding home with the gains given and `rho` frozen.
struct Hold<const M: usize> {
    plant: SpatialPlant<M>,
    ctrl: SpatialComposite<M>,
    home: Vector3<f64>,
    substeps: usize,
}

fn unit(q: &Quat) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
}

impl<const M: usize> Hold<M> {
    fn new(
        truth: SpatialRobot<M>,
        nominal: SpatialRobot<M>,
        gains: &SpatialGains,
        rho: &nalgebra::Vector6<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Result<(Self, SpatialState<M>)> {
        let plant = SpatialPlant::new(truth)?;
        let mut g = *gains;
        g.rho0 = *rho;
        g.rho_min = nalgebra::Vector6::zeros();
        g.rho_max = nalgebra::Vector6::repeat(f64::INFINITY);
        // An infinite Gamma freezes law (9).
        g.gamma = nalgebra::Vector6::repeat(f64::INFINITY);
        let ctrl = SpatialComposite::new(
            nominal,
            g,
            SpatialLaw::Adaptive { fast_term: true },
            t_min,
            t_max,
        );
        let (s, _) = plant.equilibrium(&Spatial::pose_at(&truth.home), t_min)?;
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

    fn to_vec(&self, s: &SpatialState<M>) -> DVector<f64> {
        // Tangent coordinates about the home orientation (the identity).
        let d = unit(&s.pose.quat).scaled_axis();
        let mut v = DVector::zeros(12 + 2 * M);
        for i in 0..3 {
            v[i] = s.pose.p[i];
            v[3 + i] = d[i];
            v[6 + i] = s.v()[i];
            v[9 + i] = s.w()[i];
        }
        for i in 0..M {
            v[12 + i] = s.q[i];
            v[12 + M + i] = s.qd[i];
        }
        v
    }

    fn state_of(&self, v: &DVector<f64>) -> SpatialState<M> {
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(v[3], v[4], v[5]));
        SpatialState::new(
            Vector3::new(v[0], v[1], v[2]),
            Quat::new(q.w, q.i, q.j, q.k),
            Vector3::new(v[6], v[7], v[8]),
            Vector3::new(v[9], v[10], v[11]),
            nalgebra::SVector::from_fn(|i, _| v[12 + i]),
            nalgebra::SVector::from_fn(|i, _| v[12 + M + i]),
        )
    }

    /// One control period from tangent state `x`, the reference held at home.
    fn map(&self, x: &DVector<f64>) -> DVector<f64> {
        let mut s = self.state_of(x);
        let r = SpatialTrajectory::Setpoint { pose: [0.0; 6] }.eval(0.0, &self.home);
        let mut c = self.ctrl;
        let o = c.update(&s, &r, CONTROL_DT);
        let h = CONTROL_DT / self.substeps as f64;
        for _ in 0..self.substeps {
            // The plant is time-invariant here (no disturbance).
            s = spatial::rk4_step(&self.plant, 0.0, &s, &o.u, h);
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

/// Spectral radius of the linearised one-period map of the spatial composite
/// loop holding home with `gains`, `rho` frozen, around its fixed point
/// (Newton from the pretensioned rest state). `NaN` when no fixed point is
/// found (the loop cannot hold home).
pub fn spatial_hold_radius<const M: usize>(
    truth: SpatialRobot<M>,
    nominal: SpatialRobot<M>,
    gains: &SpatialGains,
    rho: &nalgebra::Vector6<f64>,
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
    let e_p = s.pose.p - hold.home;
    let e_r = spatial::orientation_error(&s.pose.quat, &Quat::new(1.0, 0.0, 0.0, 0.0));
    let g = &hold.ctrl.gains;
    let outside = (0..3).any(|i| {
        (g.lambda[i] * e_p[i]).abs() > g.eps[i] || (g.lambda[3 + i] * e_r[i]).abs() > g.eps[3 + i]
    });
    if outside {
        return Ok(f64::NAN);
    }
    let ev = hold.jacobian(&x).complex_eigenvalues();
    Ok(ev.iter().map(|z| z.norm()).fold(0.0, f64::max))
}

/// Gains scaled as a `gains` action scales them: `Lambda * m_lambda`,
/// `Kv * m_kv`, and the boundary-layer gain `(k + rho) / eps` times `m_gain`
/// (carried by the frozen `rho`, `k` set to 0, `eps` kept).
pub fn scaled(
    base: &SpatialGains,
    m_lambda: f64,
    m_kv: f64,
    m_gain: f64,
) -> (SpatialGains, nalgebra::Vector6<f64>) {
    let mut g = *base;
    g.lambda *= m_lambda;
    g.kv *= m_kv;
    let total = (base.k + base.rho0) * m_gain;
    g.k = nalgebra::Vector6::zeros();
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
fn configs<const M: usize>(
    file: &RobotFile,
    stiffnesses: usize,
) -> Result<Vec<(SpatialRobot<M>, SpatialRobot<M>)>> {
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
            out.push(f.spatial::<M>()?);
        }
    }
    Ok(out)
}

/// The certified table of `file` with the default `gains` (see the module docs).
pub fn certify(
    file: &RobotFile,
    gains: &SpatialGains,
    scan: &ScanSettings,
) -> Result<SpatialCertificate> {
    crate::with_spatial_cables!(file, certify_m(file, gains, scan))
}

fn certify_m<const M: usize>(
    file: &RobotFile,
    gains: &SpatialGains,
    scan: &ScanSettings,
) -> Result<SpatialCertificate> {
    let cfgs = configs::<M>(file, scan.stiffnesses)?;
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

    #[test]
    fn the_speed_floor_leaves_the_hold_radius_alone() {
        // Flat at rest, so the linearised hold and the table do not see it.
        let file = RobotFile::shipped("ipanema2").unwrap();
        let (t, n) = file.spatial::<8>().unwrap();
        let (mut g, rho) = scaled(&SpatialGains::ipanema2(), 1.0, 1.0, 1.0);
        let r0 = spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max).unwrap();
        g.floor_rate = [1.6, 0.8];
        let r1 = spatial_hold_radius(t, n, &g, &rho, file.t_min, file.t_max).unwrap();
        assert!((r0 - r1).abs() < 1e-6 && r0 < 1.0, "{r0} {r1}");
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
}
