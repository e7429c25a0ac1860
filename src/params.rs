//! Every number of a run as data, with the paper-mode defaults of docs/paper_mode.md, and a
//! flat name registry (`plant.m`, `ctrl.Kv`, ...) shared by the command line, the
//! Python API and the RL environment.

use crate::cables::CableModel;
use crate::error::{CdprError, Result};
use crate::geometry::{wrench_closure, Cables, Geometry, Pose};
use nalgebra::Vector2;

/// Inertial and kinematic description of a planar 4-cable robot. Used twice: for
/// the true plant and for the controller's nominal model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RobotParams {
    /// Platform mass `m` (kg).
    pub m: f64,
    /// Platform inertia about its centre of mass `Iz` (kg m^2).
    pub iz: f64,
    /// Motor and drum inertia `Im_i` (kg m^2).
    pub im: Cables,
    /// Drum radius `r` (m).
    pub r: f64,
    /// Anchors and attachment points (m).
    pub geometry: Geometry,
    /// Viscous friction `Fd` on `[x, y, phi]` (N s/m, N m s).
    pub fd: Pose,
    /// Gravity (m/s^2), acting along `-y`.
    pub g: f64,
    // Rectangle parameters kept so that `xA`, `yA` and `R_B` can be set one at a time.
    xa: f64,
    ya: f64,
    rb: f64,
}

impl RobotParams {
    /// Table 1 nominal values (the controller's model in paper mode).
    pub fn nominal() -> Self {
        Self::with(2.5, 0.03, 0.6, 2.0, 2.0)
    }

    /// Paper-mode true plant (docs/paper_mode.md): inside Table 1's uncertainty ranges.
    pub fn paper_plant() -> Self {
        Self::with(3.0, 0.04, 0.7, 2.2, 2.2)
    }

    fn with(m: f64, iz: f64, im: f64, xa: f64, ya: f64) -> Self {
        let rb = 0.15;
        RobotParams {
            m,
            iz,
            im: Cables::repeat(im),
            r: 0.035,
            geometry: Geometry::rectangle(xa, ya, rb),
            fd: Pose::zeros(),
            g: 9.81,
            xa,
            ya,
            rb,
        }
    }

    /// Gravity wrench `G = [0, m g, 0]` (the paper's sign: it sits on the left).
    pub fn gravity(&self) -> Pose {
        Pose::new(0.0, self.m * self.g, 0.0)
    }
}

/// Effects that only the true plant has.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlantExtras {
    /// Coulomb friction level `Fs` on `[x, y, phi]`, smoothed as `Fs tanh(xd / v_s)`.
    pub fs: Pose,
    /// Smoothing speed `v_s` of the Coulomb friction (m/s or rad/s).
    pub fs_vel: f64,
    /// Constant part of the external wrench `Td` (N, N, N m).
    pub td: Pose,
    /// Amplitude of the sinusoidal part of `Td`.
    pub td_amp: Pose,
    /// Frequency of the sinusoidal part of `Td` (Hz).
    pub td_freq: f64,
}

impl PlantExtras {
    /// `Td(t) = td + td_amp sin(2 pi td_freq t)`.
    pub fn disturbance(&self, t: f64) -> Pose {
        self.td + self.td_amp * (2.0 * std::f64::consts::PI * self.td_freq * t).sin()
    }
}

/// Controller gains. Every entry is a runtime parameter.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gains {
    /// Fast-term gain `Kv` (N m s/m), one per motor.
    pub kv: Cables,
    /// Sliding surface slope `Lambda` (1/s).
    pub lambda: Pose,
    /// Fixed part `k` of `K_D = diag(k + rho)`.
    pub k: Pose,
    /// Adaptation constant `Gamma` of law (9).
    pub gamma: Pose,
    /// Boundary-layer width `eps` of `tanh(S / eps)`.
    pub eps: Pose,
    /// Initial adaptive gain `rho(0)`.
    pub rho0: Pose,
    /// Projection bounds of `rho` (unbounded in paper mode).
    pub rho_min: Pose,
    pub rho_max: Pose,
    /// Smallest commanded tension kept by the internal-force step (N).
    pub t_min: f64,
    /// Speed-dependent raise of `t_min`, `[c_v, c_w]` (1/s, m/s): the floor is
    /// `t_min + max(Kv) (c_v s(|v|) + c_w s(|phi_dot|))`
    /// ([`crate::control::speed_floor`]); zero in paper mode.
    pub floor_rate: [f64; 2],
    /// Fastest fall of the internal force (N/s of the commanded tensions'
    /// null-space coordinate); `inf` (the paper's) lets it drop within one
    /// period. The cables' common mode behind the drums is lightly damped at
    /// high stiffness and small `Kv`, and a fast release undershoots into slack.
    #[serde(default = "infinite")]
    pub release_rate: f64,
    /// Largest boundary-layer gain `(k + rho) / eps` per axis: where `k + rho`
    /// would exceed `slope_cap eps`, the layer widens to
    /// `eps = (k + rho) / slope_cap` instead ([`crate::law::widened_layer`]);
    /// `inf` (the paper's) leaves `eps` as it is.
    #[serde(default = "infinite_pose")]
    pub slope_cap: Pose,
    /// Robust PID gains of `composite_pid`.
    pub pid_kp: Pose,
    pub pid_ki: Pose,
    pub pid_kd: Pose,
    /// Outer-loop gains of `composite_ctc` (1/s^2 and 1/s).
    pub ctc_kp: Pose,
    pub ctc_kd: Pose,
    /// Cartesian correction added to `F` before the internal-force step (drum-side
    /// units, N m); zero except when an RL agent drives it.
    pub residual: Pose,
}

impl Default for Gains {
    fn default() -> Self {
        Gains {
            kv: Cables::repeat(600.0),
            lambda: Pose::repeat(10.0),
            k: Pose::new(2.0, 2.0, 1.0),
            gamma: Pose::new(25e-2, 25e-2, 5e-2),
            eps: Pose::new(5e-2, 5e-2, 10e-2),
            rho0: Pose::new(0.1, 0.1, 0.01),
            rho_min: Pose::zeros(),
            rho_max: Pose::repeat(f64::INFINITY),
            t_min: 5.0,
            floor_rate: [0.0; 2],
            release_rate: f64::INFINITY,
            slope_cap: Pose::repeat(f64::INFINITY),
            // F is a drum-side force (N m): the equivalent mass is about 35 on x/y
            // and 0.8 on phi, so these put the PD poles near 8 rad/s with a slow
            // integrator (Ki/Kp = 0.5 1/s), without model feedforward (ref. 26).
            pid_kp: Pose::new(2000.0, 2000.0, 50.0),
            pid_ki: Pose::new(1000.0, 1000.0, 25.0),
            pid_kd: Pose::new(500.0, 500.0, 12.0),
            // Critically damped outer loop at 10 rad/s, the same bandwidth as Lambda.
            ctc_kp: Pose::repeat(100.0),
            ctc_kd: Pose::repeat(20.0),
            residual: Pose::zeros(),
        }
    }
}

/// A complete run description.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimConfig {
    pub plant: RobotParams,
    pub model: RobotParams,
    pub cable: CableModel,
    pub extras: PlantExtras,
    pub gains: Gains,
    /// Integration step (s); 0 picks it from the stiffest mode at reset (see
    /// [`crate::sim::auto_substeps`]).
    pub dt: f64,
    /// Control period, a whole multiple of `dt` (s).
    pub control_dt: f64,
    /// Smallest cable tension of the initial pretensioned state (N).
    pub init_min_tension: f64,
}

/// Paper-mode defaults with stiffness `k` (N/m) on every cable.
impl SimConfig {
    pub fn paper(k: f64) -> Self {
        SimConfig {
            plant: RobotParams::paper_plant(),
            model: RobotParams::nominal(),
            cable: CableModel {
                stiffness: Cables::repeat(k),
                damping: Cables::zeros(),
                bilateral: false,
            },
            extras: PlantExtras {
                fs: Pose::zeros(),
                fs_vel: 1e-3,
                td: Pose::zeros(),
                td_amp: Pose::zeros(),
                td_freq: 0.0,
            },
            gains: Gains::default(),
            dt: 0.0,
            control_dt: 1e-3,
            init_min_tension: 20.0,
        }
    }

    /// Integration substeps per control period for an explicit `dt` (None: auto).
    pub fn substeps(&self) -> Option<usize> {
        (self.dt > 0.0).then(|| (self.control_dt / self.dt).round() as usize)
    }
}

/// Every name `SimConfig::set` accepts, in [`PARAMETER_INFO`]'s order (the
/// table is the one list kept by hand).
pub const PARAMETER_NAMES: &[&str] = &table_names::<{ PARAMETER_INFO.len() }>();

const fn table_names<const L: usize>() -> [&'static str; L] {
    let mut out = [""; L];
    let mut i = 0;
    while i < L {
        out[i] = PARAMETER_INFO[i].name;
        i += 1;
    }
    out
}

fn infinite() -> f64 {
    f64::INFINITY
}

fn infinite_pose() -> Pose {
    Pose::repeat(f64::INFINITY)
}

/// The two rates `[c_v, c_w]` of `ctrl.floor_rate`, or a wrong-length error
/// (their signs are checked with the other gains).
pub(crate) fn floor_rate(name: &str, v: &[f64]) -> Result<[f64; 2]> {
    match v {
        [a, b] => Ok([*a, *b]),
        _ => Err(CdprError::WrongLength {
            name: name.into(),
            expected: "2 (c_v, c_w)".into(),
            got: v.len(),
        }),
    }
}

/// The single value of setting `name`, or a wrong-length error.
pub(crate) fn scalar(name: &str, v: &[f64]) -> Result<f64> {
    match v {
        [x] => Ok(*x),
        _ => Err(CdprError::WrongLength {
            name: name.into(),
            expected: "1".into(),
            got: v.len(),
        }),
    }
}

fn pose(name: &str, v: &[f64]) -> Result<Pose> {
    match v {
        [x] => Ok(Pose::repeat(*x)),
        [a, b, c] => Ok(Pose::new(*a, *b, *c)),
        _ => Err(CdprError::WrongLength {
            name: name.into(),
            expected: "1 or 3".into(),
            got: v.len(),
        }),
    }
}

fn cables(name: &str, v: &[f64]) -> Result<Cables> {
    match v {
        [x] => Ok(Cables::repeat(*x)),
        [a, b, c, d] => Ok(Cables::new(*a, *b, *c, *d)),
        _ => Err(CdprError::WrongLength {
            name: name.into(),
            expected: "1 or 4".into(),
            got: v.len(),
        }),
    }
}

fn points(name: &str, v: &[f64]) -> Result<[Vector2<f64>; 4]> {
    if v.len() != 8 {
        return Err(CdprError::WrongLength {
            name: name.into(),
            expected: "8 (x1,y1,...,x4,y4)".into(),
            got: v.len(),
        });
    }
    Ok(std::array::from_fn(|i| {
        Vector2::new(v[2 * i], v[2 * i + 1])
    }))
}

/// A setting's value type: how [`SimConfig::set`] reads it from the values
/// given and [`SimConfig::get`] gives them back.
trait Field: Sized {
    fn read(name: &str, v: &[f64]) -> Result<Self>;
    fn values(&self) -> Vec<f64>;
}

impl Field for f64 {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        scalar(name, v)
    }
    fn values(&self) -> Vec<f64> {
        vec![*self]
    }
}

impl Field for Pose {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        pose(name, v)
    }
    fn values(&self) -> Vec<f64> {
        self.as_slice().to_vec()
    }
}

impl Field for Cables {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        cables(name, v)
    }
    fn values(&self) -> Vec<f64> {
        self.as_slice().to_vec()
    }
}

impl Field for [Vector2<f64>; 4] {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        points(name, v)
    }
    fn values(&self) -> Vec<f64> {
        self.iter().flat_map(|a| [a.x, a.y]).collect()
    }
}

/// `ctrl.floor_rate`'s two rates.
impl Field for [f64; 2] {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        floor_rate(name, v)
    }
    fn values(&self) -> Vec<f64> {
        self.to_vec()
    }
}

/// `plant.bilateral`: nonzero is true.
impl Field for bool {
    fn read(name: &str, v: &[f64]) -> Result<Self> {
        Ok(scalar(name, v)? != 0.0)
    }
    fn values(&self) -> Vec<f64> {
        vec![f64::from(u8::from(*self))]
    }
}

/// The settings that are one field of the config each: `set_field` and
/// `get_field` come from the one list, and `FIELD_SETTINGS` names them.
macro_rules! field_settings {
    ($($name:literal => $($field:ident).+;)*) => {
        /// [`SimConfig::set`] of a setting that is one field; `None` for another name.
        fn set_field(c: &mut SimConfig, name: &str, v: &[f64]) -> Option<Result<()>> {
            Some(match name {
                $($name => Field::read(name, v).map(|x| c.$($field).+ = x),)*
                _ => return None,
            })
        }

        /// [`SimConfig::get`] of a setting that is one field.
        fn get_field(c: &SimConfig, name: &str) -> Option<Vec<f64>> {
            Some(match name {
                $($name => Field::values(&c.$($field).+),)*
                _ => return None,
            })
        }

        #[cfg(test)]
        const FIELD_SETTINGS: &[&str] = &[$($name),*];
    };
}

field_settings! {
    "plant.m" => plant.m;
    "plant.Iz" => plant.iz;
    "plant.Im" => plant.im;
    "plant.r" => plant.r;
    "plant.anchors" => plant.geometry.anchors;
    "plant.attach" => plant.geometry.attach;
    "plant.Fd" => plant.fd;
    "plant.g" => plant.g;
    "plant.K" => cable.stiffness;
    "plant.damping" => cable.damping;
    "plant.bilateral" => cable.bilateral;
    "plant.Fs" => extras.fs;
    "plant.Fs_vel" => extras.fs_vel;
    "plant.Td" => extras.td;
    "plant.Td_amp" => extras.td_amp;
    "plant.Td_freq" => extras.td_freq;
    "model.m" => model.m;
    "model.Iz" => model.iz;
    "model.Im" => model.im;
    "model.r" => model.r;
    "model.anchors" => model.geometry.anchors;
    "model.attach" => model.geometry.attach;
    "model.Fd" => model.fd;
    "model.g" => model.g;
    "ctrl.Kv" => gains.kv;
    "ctrl.Lambda" => gains.lambda;
    "ctrl.k" => gains.k;
    "ctrl.Gamma" => gains.gamma;
    "ctrl.eps" => gains.eps;
    "ctrl.rho0" => gains.rho0;
    "ctrl.rho_min" => gains.rho_min;
    "ctrl.rho_max" => gains.rho_max;
    "ctrl.t_min" => gains.t_min;
    "ctrl.floor_rate" => gains.floor_rate;
    "ctrl.release_rate" => gains.release_rate;
    "pid.Kp" => gains.pid_kp;
    "pid.Ki" => gains.pid_ki;
    "pid.Kd" => gains.pid_kd;
    "ctc.Kp" => gains.ctc_kp;
    "ctc.Kd" => gains.ctc_kd;
    "sim.dt" => dt;
    "sim.control_dt" => control_dt;
    "init.min_tension" => init_min_tension;
}

/// The anchor rectangle's width `xA` and height `yA` and the platform's
/// half-length `R_B` of `p`, which set the anchors or attachment points of
/// a rectangle (the other two kept): `field` is one of the three.
fn set_rectangle(p: &mut RobotParams, name: &str, field: &str, v: &[f64]) -> Result<()> {
    let x = scalar(name, v)?;
    match field {
        "xA" => p.xa = x,
        "yA" => p.ya = x,
        _ => p.rb = x,
    }
    let rect = Geometry::rectangle(p.xa, p.ya, p.rb);
    if field == "R_B" {
        p.geometry.attach = rect.attach;
    } else {
        p.geometry.anchors = rect.anchors;
    }
    Ok(())
}

impl SimConfig {
    /// Set one parameter by its registry name. Scalars broadcast to every axis or
    /// cable. Values are checked for finiteness here and for range in
    /// [`SimConfig::validate`].
    pub fn set(&mut self, name: &str, v: &[f64]) -> Result<()> {
        // Infinity is meaningful only as an upper bound (a projection bound,
        // or no limit on the internal force's release).
        let allow_inf = name == "ctrl.rho_max" || name == "ctrl.release_rate";
        if let Some(bad) = v
            .iter()
            .find(|x| x.is_nan() || (!allow_inf && x.is_infinite()))
        {
            return Err(CdprError::invalid(name, format!("{bad} is not finite")));
        }
        if let Some(done) = set_field(self, name, v) {
            return done;
        }
        match name.split_once('.') {
            Some(("plant", f @ ("xA" | "yA" | "R_B"))) => {
                set_rectangle(&mut self.plant, name, f, v)
            }
            Some(("model", f @ ("xA" | "yA" | "R_B"))) => {
                set_rectangle(&mut self.model, name, f, v)
            }
            _ => Err(unknown(name)),
        }
    }

    /// Check every range; the first violation names its parameter.
    pub fn validate(&self) -> Result<()> {
        // Static names: validation runs at every reset and must not allocate.
        const NAMES: [[&str; 6]; 2] = [
            [
                "plant.m",
                "plant.Iz",
                "plant.Im",
                "plant.r",
                "plant.Fd",
                "plant.anchors",
            ],
            [
                "model.m",
                "model.Iz",
                "model.Im",
                "model.r",
                "model.Fd",
                "model.anchors",
            ],
        ];
        for (names, p) in NAMES.iter().zip([&self.plant, &self.model]) {
            // Ranges beyond any cable robot: they keep the pretensioned state
            // and every derived quantity finite (1e308 kg gives NaN drum angles).
            in_range(names[0], &[p.m], 1e-6, 1e6)?;
            in_range(names[1], &[p.iz], 1e-9, 1e6)?;
            in_range(names[2], p.im.as_slice(), 1e-9, 1e6)?;
            in_range(names[3], &[p.r], 1e-6, 1e3)?;
            non_negative(names[4], p.fd.as_slice())?;
            let (x0, x1, y0, y1) = p.geometry.anchor_box();
            if !(x1 - x0 > 0.0 && y1 - y0 > 0.0) {
                return Err(CdprError::SingularGeometry {
                    name: names[5].into(),
                    detail: "the anchors are collinear (they span no area)".into(),
                });
            }
            let k = p.geometry.kinematics(&Pose::zeros());
            if k.lengths.iter().any(|&l| l.is_nan() || l <= 1e-9) {
                return Err(CdprError::SingularGeometry {
                    name: names[5].into(),
                    detail: "a cable has zero length at x = 0".into(),
                });
            }
            if !wrench_closure(&k.jac, 1e-9) {
                return Err(CdprError::SingularGeometry {
                    name: names[5].into(),
                    detail: "no wrench closure at x = 0: the Jacobian is rank-deficient \
                             or no strictly positive internal force exists"
                        .into(),
                });
            }
        }
        positive("plant.K", self.cable.stiffness.as_slice())?;
        non_negative("plant.damping", self.cable.damping.as_slice())?;
        non_negative("plant.Fs", self.extras.fs.as_slice())?;
        positive("plant.Fs_vel", &[self.extras.fs_vel])?;
        non_negative("plant.Td_freq", &[self.extras.td_freq])?;
        let g = &self.gains;
        non_negative("ctrl.Kv", g.kv.as_slice())?;
        positive("ctrl.Lambda", g.lambda.as_slice())?;
        non_negative("ctrl.k", g.k.as_slice())?;
        positive("ctrl.Gamma", g.gamma.as_slice())?;
        positive("ctrl.eps", g.eps.as_slice())?;
        non_negative("ctrl.rho0", g.rho0.as_slice())?;
        non_negative("ctrl.rho_min", g.rho_min.as_slice())?;
        // +inf (unbounded) is allowed, NaN is not.
        if (0..3).any(|i| g.rho_max[i].is_nan() || g.rho_max[i] < g.rho_min[i]) {
            return Err(CdprError::invalid(
                "ctrl.rho_max",
                "must be >= ctrl.rho_min",
            ));
        }
        non_negative("ctrl.t_min", &[g.t_min])?;
        non_negative("ctrl.floor_rate", &g.floor_rate)?;
        if g.release_rate.is_nan() || g.release_rate <= 0.0 {
            return Err(CdprError::invalid(
                "ctrl.release_rate",
                "must be > 0 (inf: no limit)",
            ));
        }
        non_negative("pid.Kp", g.pid_kp.as_slice())?;
        non_negative("pid.Ki", g.pid_ki.as_slice())?;
        non_negative("pid.Kd", g.pid_kd.as_slice())?;
        non_negative("ctc.Kp", g.ctc_kp.as_slice())?;
        non_negative("ctc.Kd", g.ctc_kd.as_slice())?;
        non_negative("sim.dt", &[self.dt])?;
        positive("sim.control_dt", &[self.control_dt])?;
        let ratio = if self.dt == 0.0 {
            1.0
        } else {
            self.control_dt / self.dt
        };
        if !(0.5..=1e6).contains(&ratio) || (ratio - ratio.round()).abs() > 1e-6 * ratio {
            return Err(CdprError::invalid(
                "sim.control_dt",
                format!(
                    "must be a whole multiple of sim.dt ({} / {} = {ratio})",
                    self.control_dt, self.dt
                ),
            ));
        }
        positive("init.min_tension", &[self.init_min_tension])?;
        Ok(())
    }
}

fn unknown(name: &str) -> CdprError {
    CdprError::UnknownParameter {
        name: name.into(),
        known: PARAMETER_NAMES.join(", "),
    }
}

fn positive(name: &str, v: &[f64]) -> Result<()> {
    match v.iter().find(|&&x| !(x > 0.0 && x.is_finite())) {
        Some(x) => Err(CdprError::invalid(name, format!("must be > 0, got {x:?}"))),
        None => Ok(()),
    }
}

fn in_range(name: &str, v: &[f64], lo: f64, hi: f64) -> Result<()> {
    match v.iter().find(|&&x| !(lo..=hi).contains(&x)) {
        Some(x) => Err(CdprError::invalid(
            name,
            format!("must be in [{lo:e}, {hi:e}], got {x:?}"),
        )),
        None => Ok(()),
    }
}

fn non_negative(name: &str, v: &[f64]) -> Result<()> {
    match v.iter().find(|&&x| !(x >= 0.0 && x.is_finite())) {
        Some(x) => Err(CdprError::invalid(name, format!("must be >= 0, got {x:?}"))),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_registered_name_is_settable() {
        for name in PARAMETER_NAMES {
            let mut c = SimConfig::paper(1000.0);
            let v: Vec<f64> = match *name {
                "plant.anchors" | "model.anchors" => {
                    vec![-1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0]
                }
                "plant.attach" | "model.attach" => vec![-0.1, 0.0, 0.1, 0.0, 0.1, 0.0, -0.1, 0.0],
                "sim.dt" => vec![1e-4],
                "sim.control_dt" => vec![1e-3],
                "ctrl.floor_rate" => vec![1.0, 0.5],
                _ => vec![1.0],
            };
            c.set(name, &v).unwrap_or_else(|e| panic!("{name}: {e}"));
        }
    }

    #[test]
    fn bad_values_name_their_parameter() {
        let mut c = SimConfig::paper(1000.0);
        c.set("plant.m", &[-1.0]).unwrap();
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains("plant.m"), "{e}");
        let mut c = SimConfig::paper(1000.0);
        let e = c.set("plant.K", &[f64::NAN]).unwrap_err();
        assert!(e.to_string().contains("plant.K"));
        let e = c.set("plant.nope", &[1.0]).unwrap_err();
        assert!(matches!(e, CdprError::UnknownParameter { .. }));
        let e = c.set("ctrl.Lambda", &[1.0, 2.0]).unwrap_err();
        assert!(matches!(e, CdprError::WrongLength { .. }));
    }

    #[test]
    fn collinear_anchors_are_rejected() {
        let mut c = SimConfig::paper(1000.0);
        c.set("plant.yA", &[0.0]).unwrap();
        let e = c.validate().unwrap_err();
        assert!(
            matches!(e, CdprError::SingularGeometry { ref name, .. } if name == "plant.anchors")
        );
    }

    #[test]
    fn control_period_must_be_a_multiple_of_the_step() {
        let mut c = SimConfig::paper(1000.0);
        c.set("sim.dt", &[3e-4]).unwrap();
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("sim.control_dt"));
    }
}

/// What `cdpr-sim params` prints for each name of [`PARAMETER_NAMES`], in
/// the same order: unit, the range [`SimConfig::validate`] enforces (a test
/// sets a value below each lower bound and checks it is refused), meaning.
pub struct ParamInfo {
    pub name: &'static str,
    pub unit: &'static str,
    /// Lower bound and whether it is included (`None`: no bound checked here).
    pub lower: Option<(f64, bool)>,
    pub range: &'static str,
    pub meaning: &'static str,
}

macro_rules! p {
    ($n:expr, $u:expr, $lo:expr, $r:expr, $m:expr) => {
        ParamInfo {
            name: $n,
            unit: $u,
            lower: $lo,
            range: $r,
            meaning: $m,
        }
    };
}

const GT0: Option<(f64, bool)> = Some((0.0, false));
const GE0: Option<(f64, bool)> = Some((0.0, true));

/// The parameter table (names, units, ranges, meanings).
pub const PARAMETER_INFO: &[ParamInfo] = &[
    p!(
        "plant.m",
        "kg",
        Some((1e-6, true)),
        "[1e-6, 1e6]",
        "true platform mass"
    ),
    p!(
        "plant.Iz",
        "kg m^2",
        Some((1e-9, true)),
        "[1e-9, 1e6]",
        "true platform inertia about its centre"
    ),
    p!(
        "plant.Im",
        "kg m^2",
        Some((1e-9, true)),
        "[1e-9, 1e6] per cable",
        "true motor and drum inertia"
    ),
    p!(
        "plant.r",
        "m",
        Some((1e-6, true)),
        "[1e-6, 1e3]",
        "true drum radius"
    ),
    p!(
        "plant.xA",
        "m",
        None,
        "> 0 (wrench closure at home)",
        "width of the true anchor rectangle"
    ),
    p!(
        "plant.yA",
        "m",
        None,
        "> 0 (wrench closure at home)",
        "height of the true anchor rectangle"
    ),
    p!(
        "plant.R_B",
        "m",
        None,
        "wrench closure at home",
        "half-length of the true platform (attachment points)"
    ),
    p!(
        "plant.anchors",
        "m",
        None,
        "wrench closure at home",
        "true anchors, x1 y1 ... x4 y4"
    ),
    p!(
        "plant.attach",
        "m",
        None,
        "wrench closure at home",
        "true attachment points (platform frame), x1 y1 ... x4 y4"
    ),
    p!(
        "plant.Fd",
        "N s/m, N m s",
        GE0,
        ">= 0 per axis",
        "true viscous friction on x, y, phi"
    ),
    p!(
        "plant.g",
        "m/s^2",
        None,
        "finite",
        "gravity on the true plant, along -y"
    ),
    p!("plant.K", "N/m", GT0, "> 0 per cable", "cable stiffness"),
    p!(
        "plant.damping",
        "N s/m",
        GE0,
        ">= 0 per cable",
        "viscous damping of the cable stretch rate"
    ),
    p!(
        "plant.bilateral",
        "0/1",
        None,
        "0 or 1",
        "1: the paper's linear spring that may push; 0: slack cables carry nothing"
    ),
    p!(
        "plant.Fs",
        "N, N m",
        GE0,
        ">= 0 per axis",
        "Coulomb friction level on x, y, phi"
    ),
    p!(
        "plant.Fs_vel",
        "m/s",
        GT0,
        "> 0",
        "smoothing speed of the Coulomb friction"
    ),
    p!(
        "plant.Td",
        "N, N m",
        None,
        "finite",
        "constant external wrench on x, y, phi"
    ),
    p!(
        "plant.Td_amp",
        "N, N m",
        None,
        "finite",
        "amplitude of the sinusoidal external wrench"
    ),
    p!(
        "plant.Td_freq",
        "Hz",
        GE0,
        ">= 0",
        "frequency of the sinusoidal external wrench"
    ),
    p!(
        "model.m",
        "kg",
        Some((1e-6, true)),
        "[1e-6, 1e6]",
        "nominal platform mass (the controller's)"
    ),
    p!(
        "model.Iz",
        "kg m^2",
        Some((1e-9, true)),
        "[1e-9, 1e6]",
        "nominal platform inertia"
    ),
    p!(
        "model.Im",
        "kg m^2",
        Some((1e-9, true)),
        "[1e-9, 1e6] per cable",
        "nominal motor and drum inertia"
    ),
    p!(
        "model.r",
        "m",
        Some((1e-6, true)),
        "[1e-6, 1e3]",
        "nominal drum radius"
    ),
    p!(
        "model.xA",
        "m",
        None,
        "> 0 (wrench closure at home)",
        "width of the nominal anchor rectangle"
    ),
    p!(
        "model.yA",
        "m",
        None,
        "> 0 (wrench closure at home)",
        "height of the nominal anchor rectangle"
    ),
    p!(
        "model.R_B",
        "m",
        None,
        "wrench closure at home",
        "half-length of the nominal platform"
    ),
    p!(
        "model.anchors",
        "m",
        None,
        "wrench closure at home",
        "nominal anchors, x1 y1 ... x4 y4"
    ),
    p!(
        "model.attach",
        "m",
        None,
        "wrench closure at home",
        "nominal attachment points"
    ),
    p!(
        "model.Fd",
        "N s/m, N m s",
        GE0,
        ">= 0 per axis",
        "nominal viscous friction"
    ),
    p!(
        "model.g",
        "m/s^2",
        None,
        "finite",
        "gravity in the nominal model"
    ),
    p!(
        "ctrl.Kv",
        "N m s/m",
        GE0,
        ">= 0 per drum",
        "fast-term gain of Kv (L1dot - L2dot)"
    ),
    p!(
        "ctrl.Lambda",
        "1/s",
        GT0,
        "> 0 per axis",
        "sliding-surface slope"
    ),
    p!(
        "ctrl.k",
        "N m",
        GE0,
        ">= 0 per axis",
        "fixed part of the robust gain k + rho"
    ),
    p!(
        "ctrl.Gamma",
        "1",
        GT0,
        "> 0 per axis",
        "adaptation constant of law (9)"
    ),
    p!(
        "ctrl.eps",
        "m/s, rad/s",
        GT0,
        "> 0 per axis",
        "boundary-layer width of tanh(S / eps)"
    ),
    p!(
        "ctrl.rho0",
        "N m",
        GE0,
        ">= 0 per axis",
        "initial adaptive gain"
    ),
    p!(
        "ctrl.rho_min",
        "N m",
        GE0,
        ">= 0 per axis",
        "lower projection bound of rho"
    ),
    p!(
        "ctrl.rho_max",
        "N m",
        None,
        ">= ctrl.rho_min (inf: unbounded)",
        "upper projection bound of rho"
    ),
    p!(
        "ctrl.t_min",
        "N",
        GE0,
        ">= 0",
        "internal-force floor of every commanded tension"
    ),
    p!(
        "ctrl.floor_rate",
        "1/s, m/s",
        GE0,
        "2 values >= 0",
        "speed-dependent raise of the floor: t_min + max(Kv) (c_v s(|v|) + c_w s(|phi_dot|))"
    ),
    p!(
        "ctrl.release_rate",
        "N/s",
        GT0,
        "> 0 (inf: no limit)",
        "fastest fall of the internal force"
    ),
    p!(
        "pid.Kp",
        "N m per m or rad",
        GE0,
        ">= 0 per axis",
        "composite_pid proportional gain"
    ),
    p!(
        "pid.Ki",
        "N m per m s",
        GE0,
        ">= 0 per axis",
        "composite_pid integral gain"
    ),
    p!(
        "pid.Kd",
        "N m per m/s",
        GE0,
        ">= 0 per axis",
        "composite_pid derivative gain"
    ),
    p!(
        "ctc.Kp",
        "1/s^2",
        GE0,
        ">= 0 per axis",
        "composite_ctc outer-loop stiffness"
    ),
    p!(
        "ctc.Kd",
        "1/s",
        GE0,
        ">= 0 per axis",
        "composite_ctc outer-loop damping"
    ),
    p!(
        "sim.dt",
        "s",
        GE0,
        ">= 0; control_dt / dt a whole number",
        "RK4 step (0: from the stiffest mode)"
    ),
    p!(
        "sim.control_dt",
        "s",
        GT0,
        "> 0",
        "control period (zero-order hold)"
    ),
    p!(
        "init.min_tension",
        "N",
        GT0,
        "> 0",
        "smallest tension of the pretensioned initial state"
    ),
];

impl SimConfig {
    /// The value of setting `name` (as `set` takes it: one value per axis,
    /// cable or coordinate).
    pub fn get(&self, name: &str) -> Result<Vec<f64>> {
        if let Some(v) = get_field(self, name) {
            return Ok(v);
        }
        let p = match name.split_once('.') {
            Some(("plant", _)) => &self.plant,
            Some(("model", _)) => &self.model,
            _ => return Err(unknown(name)),
        };
        match name.split_once('.').map(|(_, f)| f) {
            Some("xA") => Ok(vec![p.xa]),
            Some("yA") => Ok(vec![p.ya]),
            Some("R_B") => Ok(vec![p.rb]),
            _ => Err(unknown(name)),
        }
    }
}

#[cfg(test)]
mod table_tests {
    use super::*;

    #[test]
    fn the_table_names_each_parameter_once_and_the_refusal_lists_them() {
        let mut names: Vec<&str> = PARAMETER_NAMES.to_vec();
        assert_eq!(names.len(), PARAMETER_INFO.len());
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), PARAMETER_INFO.len(), "a name listed twice");
        let e = SimConfig::paper(1e3).set("plant.nope", &[1.0]).unwrap_err();
        assert!(e.to_string().contains(&PARAMETER_NAMES.join(", ")), "{e}");
    }

    #[test]
    fn the_field_settings_and_the_rectangles_are_the_table() {
        let mut listed: Vec<String> = FIELD_SETTINGS.iter().map(|n| n.to_string()).collect();
        for body in ["plant", "model"] {
            for f in ["xA", "yA", "R_B"] {
                listed.push(format!("{body}.{f}"));
            }
        }
        let mut table: Vec<String> = PARAMETER_NAMES.iter().map(|n| n.to_string()).collect();
        listed.sort();
        table.sort();
        assert_eq!(listed, table);
    }

    #[test]
    fn get_returns_what_set_stored_for_every_name() {
        let c = SimConfig::paper(1e3);
        for name in PARAMETER_NAMES {
            let v = c.get(name).unwrap();
            let mut d = c;
            d.set(name, &v).unwrap();
            assert_eq!(d.get(name).unwrap(), v, "{name}");
            assert_eq!(d, c, "{name}: setting the value it had changed the config");
        }
        assert!(c.get("plant.nope").is_err());
    }

    #[test]
    fn every_lower_bound_in_the_table_is_enforced() {
        for p in PARAMETER_INFO {
            let Some((lo, inclusive)) = p.lower else {
                continue;
            };
            let below = if inclusive {
                lo - lo.abs().max(1e-12) * 0.5
            } else {
                lo
            };
            let below = if inclusive && lo == 0.0 { -1e-9 } else { below };
            let mut c = SimConfig::paper(1e3);
            let n = c.get(p.name).unwrap().len();
            c.set(p.name, &vec![below; n]).unwrap();
            let e = c.validate().expect_err(p.name);
            assert!(e.to_string().contains(p.name), "{}: {e}", p.name);
            // The lowest value the table allows passes (where the bound is
            // inclusive and the value alone decides).
            if inclusive && !p.name.starts_with("sim.") {
                let mut ok = SimConfig::paper(1e3);
                ok.set(p.name, &vec![lo.max(1e-9); n]).unwrap();
                ok.validate().unwrap_or_else(|e| panic!("{}: {e}", p.name));
            }
        }
    }
}
