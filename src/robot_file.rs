//! Robot files: a TOML description of a fully constrained cable robot
//! (docs/robot_files.md), with a nominal section (the controller's model) and
//! a true one (what is simulated). Shipped: `kntu_planar` (the paper's robot,
//! paper mode) and `ipanema2` (the spatial reference robot).
//!
//! Parsing checks every field and reports the file, the field and what is
//! wrong. The description holds runtime sizes; [`RobotFile::spatial`] and
//! [`RobotFile::planar_config`] turn it into the concrete models.

use nalgebra::{Matrix3, SVector};
use serde::{Deserialize, Serialize};

use crate::error::{CdprError, Result};
use crate::params::SimConfig;
use crate::plant::{Plant, Robot};
use crate::platform::{Platform, Spatial};
use crate::spatial::SpatialRobot;

/// The shipped robots, by name.
pub const SHIPPED: [(&str, &str); 2] = [
    (
        "kntu_planar",
        include_str!("../cdpr_env/robots/kntu_planar.toml"),
    ),
    ("ipanema2", include_str!("../cdpr_env/robots/ipanema2.toml")),
];

/// Planar (3 DOF: `x, y, phi`) or spatial (6 DOF: position and orientation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Planar,
    Spatial,
}

impl Kind {
    pub fn dof(self) -> usize {
        match self {
            Kind::Planar => 3,
            Kind::Spatial => 6,
        }
    }

    fn point_dim(self) -> usize {
        match self {
            Kind::Planar => 2,
            Kind::Spatial => 3,
        }
    }
}

/// A number or one number per cable (or per axis).
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum OneOrMany {
    One(f64),
    Many(Vec<f64>),
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    mass: f64,
    inertia: OneOrMany,
    drum_radius: f64,
    drum_inertia: OneOrMany,
    #[serde(default)]
    stiffness: Option<OneOrMany>,
    #[serde(default)]
    axial_stiffness: Option<OneOrMany>,
    #[serde(default)]
    damping: Option<OneOrMany>,
    anchors: Vec<Vec<f64>>,
    attach: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHome {
    position: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLimits {
    t_min: f64,
    t_max: f64,
    #[serde(default)]
    pretension: Option<f64>,
}

/// Ranges an environment draws a randomised true plant from (`[lo, hi]` each).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRandomize {
    mass: Option<[f64; 2]>,
    inertia_scale: Option<[f64; 2]>,
    drum_inertia: Option<[f64; 2]>,
    frame_scale: Option<[f64; 2]>,
    stiffness: Option<[f64; 2]>,
}

/// A certified gain table (`python -m cdpr_env.certify --robot ... --write`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCertified {
    stiffness: [f64; 2],
    mass: [f64; 2],
    inertia_scale: [f64; 2],
    drum_inertia: [f64; 2],
    frame_scale: [f64; 2],
    grid: Vec<f64>,
    lo: Vec<Vec<f64>>,
    hi: Vec<Vec<f64>>,
    #[serde(default)]
    digest: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    name: String,
    kind: Kind,
    gravity: f64,
    home: RawHome,
    limits: RawLimits,
    #[serde(default)]
    randomize: Option<RawRandomize>,
    #[serde(default)]
    certified: Option<RawCertified>,
    #[serde(default)]
    gains: Option<toml::Table>,
    nominal: RawBody,
    #[serde(rename = "true")]
    truth: RawBody,
}

/// One body section, checked: per-cable values expanded to `m` entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub mass: f64,
    /// Planar: `[Iz]`; spatial: the 3 x 3 inertia, row by row.
    pub inertia: Vec<f64>,
    pub drum_radius: f64,
    pub drum_inertia: Vec<f64>,
    /// `K_i` (N/m); for a cable given by `axial`, `EA_i / L0_i` at home.
    pub stiffness: Vec<f64>,
    /// `EA_i` (N), 0 where the cable is given by `stiffness`.
    pub axial: Vec<f64>,
    pub damping: Vec<f64>,
    pub anchors: Vec<Vec<f64>>,
    pub attach: Vec<Vec<f64>>,
}

impl Body {
    /// A cable given by EA reports `K = EA / L0`, its stiffness at the home
    /// position (home orientation: the identity).
    fn axial_k_at_home(&mut self, home: &[f64]) {
        for i in 0..self.axial.len() {
            if self.axial[i] > 0.0 {
                let l0 = (0..home.len())
                    .map(|j| (home[j] + self.attach[i][j] - self.anchors[i][j]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                self.stiffness[i] = self.axial[i] / l0.max(1e-9);
            }
        }
    }
}

/// Uniform ranges `(lo, hi)` of a randomised true plant (the `[randomize]`
/// section; defaults in [`Randomize::around`]): platform mass (kg), a scale
/// of the nominal inertia, drum inertia (kg m^2), a scale of the nominal
/// anchors' horizontal coordinates, and the cable stiffness (N/m, drawn
/// log-uniformly).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Randomize {
    pub mass: (f64, f64),
    pub inertia_scale: (f64, f64),
    pub drum_inertia: (f64, f64),
    pub frame_scale: (f64, f64),
    pub stiffness: (f64, f64),
}

/// Names of [`Randomize`]'s ranges, in order (the env's `plant_ranges` keys).
pub const RANDOMIZE_NAMES: [&str; 5] = [
    "mass",
    "inertia_scale",
    "drum_inertia",
    "frame_scale",
    "stiffness",
];

impl Randomize {
    /// Defaults for a file without the section: mass and inertia up to 30%
    /// above the nominal, drum inertia up to 40% above, the frame up to 10%
    /// wider, the stiffness from a fifth to five times the true plant's.
    pub fn around(nominal: &Body, truth: &Body) -> Self {
        let k = truth.stiffness.iter().sum::<f64>() / truth.stiffness.len() as f64;
        let im = nominal.drum_inertia[0];
        Randomize {
            mass: (nominal.mass, 1.3 * nominal.mass),
            inertia_scale: (1.0, 1.3),
            drum_inertia: (im, 1.4 * im),
            frame_scale: (1.0, 1.1),
            stiffness: (0.2 * k, 5.0 * k),
        }
    }

    pub fn as_array(&self) -> [(f64, f64); 5] {
        [
            self.mass,
            self.inertia_scale,
            self.drum_inertia,
            self.frame_scale,
            self.stiffness,
        ]
    }

    pub fn from_array(a: [(f64, f64); 5]) -> Self {
        Randomize {
            mass: a[0],
            inertia_scale: a[1],
            drum_inertia: a[2],
            frame_scale: a[3],
            stiffness: a[4],
        }
    }

    /// Every range finite, positive and ordered; `what` names the source.
    pub fn check(&self, what: &str) -> Result<()> {
        for (name, (lo, hi)) in RANDOMIZE_NAMES.iter().zip(self.as_array()) {
            if !(lo > 0.0 && lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(CdprError::invalid(
                    &format!("{what}.{name}"),
                    format!("expected finite 0 < lo <= hi, got [{lo:?}, {hi:?}]"),
                ));
            }
        }
        Ok(())
    }
}

/// A checked robot file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotFile {
    /// Where it came from (a shipped name or a path), for messages.
    pub source: String,
    pub name: String,
    pub kind: Kind,
    pub gravity: f64,
    pub home: Vec<f64>,
    pub t_min: f64,
    pub t_max: f64,
    /// The lowest tension of the state runs start from (N); `None`: `t_min`.
    pub pretension: Option<f64>,
    pub nominal: Body,
    pub truth: Body,
    /// Ranges of a randomised true plant.
    pub randomize: Randomize,
    /// The certified gain table of `CableRobot-v1` on this robot, if computed.
    pub certificate: Option<crate::spatial_certify::SpatialCertificate>,
    /// The `[gains]` section: law gains by their setting names (`ctrl.Kv`,
    /// ...), over the platform's defaults.
    pub gains: Vec<(String, Vec<f64>)>,
}

impl RobotFile {
    /// Number of cables.
    pub fn cables(&self) -> usize {
        self.truth.anchors.len()
    }

    /// A shipped robot by name.
    pub fn shipped(name: &str) -> Result<Self> {
        // Parsed and checked once per process: parsing took about 0.2 ms, 1 %
        // of a whole 20 s spatial run.
        static PARSED: [std::sync::OnceLock<Result<RobotFile>>; SHIPPED.len()] =
            [const { std::sync::OnceLock::new() }; SHIPPED.len()];
        match SHIPPED.iter().position(|(n, _)| *n == name) {
            Some(i) => {
                let (n, text) = SHIPPED[i];
                PARSED[i].get_or_init(|| Self::parse(text, n)).clone()
            }
            None => Err(CdprError::UnknownChoice {
                what: "robot".into(),
                name: name.into(),
                expected: SHIPPED
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
                    + ", or a path to a robot file",
            }),
        }
    }

    /// Parse and check the text of a robot file; `source` names it in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            // toml's message names the key; keep it on one line, and add
            // the table and line the error's span starts in (a missing
            // field's span is its table's header).
            let msg = e.message().replace('\n', " ");
            let Some(s) = e.span() else {
                return CdprError::invalid(source, msg);
            };
            let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
            let parameter = match text.lines().take(line).filter_map(table_header).last() {
                Some(table) => format!("{source}: {table}"),
                None => source.to_string(),
            };
            CdprError::invalid(&parameter, format!("{msg} (line {line})"))
        })?;
        let field = |f: &str| format!("{source}: {f}");
        let positive = |f: &str, v: f64| -> Result<f64> {
            if v > 0.0 && v.is_finite() {
                Ok(v)
            } else {
                Err(CdprError::invalid(
                    &field(f),
                    format!("must be a finite number > 0, got {v:?}"),
                ))
            }
        };
        let kind = raw.kind;
        let dim = kind.point_dim();
        let m = raw.truth.anchors.len();
        if m <= kind.dof() {
            return Err(CdprError::invalid(
                &field("true.anchors"),
                format!(
                    "{m} cables for {} DOF: a fully constrained robot needs more cables than degrees of freedom",
                    kind.dof()
                ),
            ));
        }
        let body = |sec: &str, b: &RawBody| -> Result<Body> {
            let f = |k: &str| format!("{sec}.{k}");
            let points = |k: &str, pts: &Vec<Vec<f64>>| -> Result<Vec<Vec<f64>>> {
                if pts.len() != m {
                    return Err(CdprError::invalid(
                        &field(&f(k)),
                        format!("{} points, expected {m} (one per cable)", pts.len()),
                    ));
                }
                for (i, p) in pts.iter().enumerate() {
                    if p.len() != dim {
                        return Err(CdprError::invalid(
                            &field(&format!("{}[{i}]", f(k))),
                            format!("{} coordinates, expected {dim}", p.len()),
                        ));
                    }
                    if let Some(v) = p.iter().find(|v| !v.is_finite()) {
                        return Err(CdprError::invalid(
                            &field(&format!("{}[{i}]", f(k))),
                            format!("must be finite, got {v:?}"),
                        ));
                    }
                }
                Ok(pts.clone())
            };
            let per_cable = |k: &str, v: &OneOrMany, allow_zero: bool| -> Result<Vec<f64>> {
                let vals = match v {
                    OneOrMany::One(x) => vec![*x; m],
                    OneOrMany::Many(xs) if xs.len() == m => xs.clone(),
                    OneOrMany::Many(xs) => {
                        return Err(CdprError::invalid(
                            &field(&f(k)),
                            format!("{} values, expected 1 or {m} (one per cable)", xs.len()),
                        ))
                    }
                };
                for &x in &vals {
                    let ok = x.is_finite() && (x > 0.0 || (allow_zero && x == 0.0));
                    if !ok {
                        let need = if allow_zero { ">= 0" } else { "> 0" };
                        return Err(CdprError::invalid(
                            &field(&f(k)),
                            format!("must be a finite number {need}, got {x:?}"),
                        ));
                    }
                }
                Ok(vals)
            };
            let inertia = match (&b.inertia, kind) {
                (OneOrMany::One(x), Kind::Planar) => vec![positive(&f("inertia"), *x)?],
                (OneOrMany::Many(xs), Kind::Spatial) if xs.len() == 3 => {
                    for &x in xs {
                        positive(&f("inertia"), x)?;
                    }
                    vec![xs[0], 0.0, 0.0, 0.0, xs[1], 0.0, 0.0, 0.0, xs[2]]
                }
                (OneOrMany::Many(xs), Kind::Spatial) if xs.len() == 9 => {
                    let i = Matrix3::from_row_slice(xs);
                    let sym = (i - i.transpose()).amax() <= 1e-12 * i.amax();
                    let pd = sym && i.cholesky().is_some();
                    if !pd || xs.iter().any(|x| !x.is_finite()) {
                        return Err(CdprError::invalid(
                            &field(&f("inertia")),
                            "must be symmetric positive definite",
                        ));
                    }
                    xs.clone()
                }
                (_, Kind::Planar) => {
                    return Err(CdprError::invalid(
                        &field(&f("inertia")),
                        "a planar robot takes one value, Iz (kg m^2)",
                    ))
                }
                (_, Kind::Spatial) => {
                    return Err(CdprError::invalid(
                        &field(&f("inertia")),
                        "a spatial robot takes 3 values (the diagonal) or 9 (row by row)",
                    ))
                }
            };
            let (stiffness, axial) =
                match (&b.stiffness, &b.axial_stiffness) {
                    (Some(k), None) => (per_cable("stiffness", k, false)?, vec![0.0; m]),
                    (None, Some(ea)) => {
                        let ea = per_cable("axial_stiffness", ea, false)?;
                        // K at home is filled in once the home pose is checked.
                        let k = vec![0.0; m];
                        (k, ea)
                    }
                    _ => return Err(CdprError::invalid(
                        &field(&f("stiffness")),
                        "give exactly one of 'stiffness' (K, N/m) and 'axial_stiffness' (EA, N)",
                    )),
                };
            Ok(Body {
                mass: positive(&f("mass"), b.mass)?,
                inertia,
                drum_radius: positive(&f("drum_radius"), b.drum_radius)?,
                drum_inertia: per_cable("drum_inertia", &b.drum_inertia, false)?,
                stiffness,
                axial,
                damping: per_cable(
                    "damping",
                    b.damping.as_ref().unwrap_or(&OneOrMany::One(0.0)),
                    true,
                )?,
                anchors: points("anchors", &b.anchors)?,
                attach: points("attach", &b.attach)?,
            })
        };
        let mut truth = body("true", &raw.truth)?;
        let mut nominal = body("nominal", &raw.nominal)?;
        if raw.home.position.len() != dim || raw.home.position.iter().any(|v| !v.is_finite()) {
            return Err(CdprError::invalid(
                &field("home.position"),
                format!(
                    "expected {dim} finite coordinates, got {:?}",
                    raw.home.position
                ),
            ));
        }
        truth.axial_k_at_home(&raw.home.position);
        nominal.axial_k_at_home(&raw.home.position);
        positive("gravity", raw.gravity)?;
        if !(raw.limits.t_min >= 0.0 && raw.limits.t_min.is_finite()) {
            return Err(CdprError::invalid(
                &field("limits.t_min"),
                format!("must be a finite number >= 0, got {:?}", raw.limits.t_min),
            ));
        }
        if raw.limits.t_max.is_nan() || raw.limits.t_max <= raw.limits.t_min {
            return Err(CdprError::invalid(
                &field("limits.t_max"),
                format!(
                    "must be above t_min = {:?}, got {:?}",
                    raw.limits.t_min, raw.limits.t_max
                ),
            ));
        }
        if let Some(p) = raw.limits.pretension {
            if !(p > 0.0 && p.is_finite() && p < raw.limits.t_max) {
                return Err(CdprError::invalid(
                    &field("limits.pretension"),
                    format!(
                        "must be a finite number > 0 and below t_max = {:?}, got {p:?}",
                        raw.limits.t_max
                    ),
                ));
            }
        }
        let mut randomize = Randomize::around(&nominal, &truth);
        if let Some(r) = &raw.randomize {
            for (slot, given) in [
                (&mut randomize.mass, r.mass),
                (&mut randomize.inertia_scale, r.inertia_scale),
                (&mut randomize.drum_inertia, r.drum_inertia),
                (&mut randomize.frame_scale, r.frame_scale),
                (&mut randomize.stiffness, r.stiffness),
            ] {
                if let Some([lo, hi]) = given {
                    *slot = (lo, hi);
                }
            }
        }
        randomize.check(&field("randomize"))?;
        let certificate = match &raw.certified {
            None => None,
            Some(c) => {
                let n = c.grid.len();
                let sorted = c.grid.windows(2).all(|w| w[0] < w[1]);
                if n < 2 || !sorted || c.grid.iter().any(|v| !v.is_finite()) {
                    return Err(CdprError::invalid(
                        &field("certified.grid"),
                        "expected at least 2 increasing finite action values",
                    ));
                }
                for (name, t) in [("lo", &c.lo), ("hi", &c.hi)] {
                    let ok = t.len() == n
                        && t.iter()
                            .all(|r| r.len() == n && r.iter().all(|v| v.is_finite() && *v >= 0.0));
                    if !ok {
                        return Err(CdprError::invalid(
                            &field(&format!("certified.{name}")),
                            format!("expected {n} rows of {n} finite values >= 0"),
                        ));
                    }
                }
                let pair = |a: [f64; 2]| (a[0], a[1]);
                let cert = crate::spatial_certify::SpatialCertificate {
                    grid: c.grid.clone(),
                    lo: c.lo.clone(),
                    hi: c.hi.clone(),
                    stiffness: pair(c.stiffness),
                    box_: [
                        pair(c.mass),
                        pair(c.inertia_scale),
                        pair(c.drum_inertia),
                        pair(c.frame_scale),
                    ],
                    digest: c.digest.clone(),
                };
                Randomize::from_array([
                    cert.box_[0],
                    cert.box_[1],
                    cert.box_[2],
                    cert.box_[3],
                    cert.stiffness,
                ])
                .check(&field("certified"))?;
                Some(cert)
            }
        };
        let has_table = certificate.is_some();
        let gains = match &raw.gains {
            Some(t) => flat_gains(t, source)?,
            None => Vec::new(),
        };
        let file = RobotFile {
            certificate,
            gains,
            randomize,
            source: source.into(),
            name: raw.name,
            kind,
            gravity: raw.gravity,
            home: raw.home.position,
            t_min: raw.limits.t_min,
            t_max: raw.limits.t_max,
            pretension: raw.limits.pretension,
            nominal,
            truth,
        };
        file.check_home()?;
        let core = file.kind == Kind::Planar && file.planar_core_fit().is_ok();
        if has_table && core {
            return Err(CdprError::invalid(
                &field("certified"),
                "this robot runs on the planar core, whose certified table ships in the core; a table in a planar robot file is for robots beyond it (more than 4 cables, a home off the origin, EA cables)",
            ));
        }
        if !file.gains.is_empty() && core {
            return Err(CdprError::invalid(
                &field("gains"),
                "this robot runs on the planar core, whose gains are paper mode's settings (`cdpr-sim params ctrl`); a [gains] section is for robots beyond it (more than 4 cables, a home off the origin, EA cables)",
            ));
        }
        // Check the values once, on each base they go over: the platform's
        // defaults and, planar, the env's (v1's bounds on rho).
        match file.kind {
            Kind::Planar => {
                file.law_gains(crate::law::LawGains::<3>::paper())?;
                file.law_gains(crate::law::LawGains::<3>::planar_v1())?;
            }
            Kind::Spatial => drop(file.law_gains(crate::law::LawGains::<6>::ipanema2())?),
        }
        Ok(file)
    }

    /// A digest (16 hex digits, FNV-1a over the encoded fields) of what a
    /// certified table depends on beyond the box it records: the platform,
    /// gravity, home, tension limits, both bodies and the `[gains]`. The
    /// certifier writes it into the table; an env refuses a table whose
    /// digest is not the file's (edited since). It changes with the encoding
    /// of these fields too: a table then needs writing again (`--check`).
    pub fn model_digest(&self) -> String {
        let fields = (
            self.kind,
            self.gravity,
            &self.home,
            self.t_min,
            self.t_max,
            self.pretension,
            &self.nominal,
            &self.truth,
            &self.gains,
        );
        let bytes = bincode::serialize(&fields).unwrap_or_default();
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        format!("{h:016x}")
    }

    /// `base` with the file's `[gains]` over it, all at once (so a pair of
    /// `rho` bounds below the base's lower one is taken whatever its order).
    /// An error names the file and the gain (`FILE: gains.ctrl.Kv`).
    pub fn law_gains<const N: usize>(
        &self,
        mut base: crate::law::LawGains<N>,
    ) -> Result<crate::law::LawGains<N>> {
        let field = |name: &str| format!("{}: gains.{name}", self.source);
        for (name, v) in &self.gains {
            base.set_value(name, v).map_err(|e| {
                let reason = match e {
                    CdprError::InvalidParameter { reason, .. } => reason,
                    CdprError::WrongLength { expected, got, .. } => {
                        format!("takes {expected} value(s), got {got}")
                    }
                    e => e.to_string(),
                };
                CdprError::invalid(&field(name), reason)
            })?;
        }
        let rho = self
            .gains
            .iter()
            .find(|(n, _)| n.starts_with("ctrl.rho_m"))
            .map_or("ctrl.rho_min", |(n, _)| n.as_str());
        base.check_rho_bounds(&field(rho))?;
        Ok(base)
    }

    /// The home pose must be held, on both models, by tensions in
    /// `[t_min, t_max]` (wrench closure with room for gravity).
    /// (The planar core's own conditions, a 4-cable robot with its home at
    /// the origin and a constant `K`, are checked where it runs one:
    /// [`Self::planar_core_fit`].)
    fn check_home(&self) -> Result<()> {
        for (sec, b) in [("true", &self.truth), ("nominal", &self.nominal)] {
            crate::with_robot!(self, check_home_robot(self, sec, b)).map_err(|e| {
                let detail = match e {
                    CdprError::InvalidParameter { .. } => return e,
                    CdprError::SingularGeometry { detail, .. } => detail,
                    e => e.to_string(),
                };
                CdprError::SingularGeometry {
                    name: format!("{}: {sec}", self.source),
                    detail: format!("home pose {:?}: {detail}", self.home),
                }
            })?;
        }
        Ok(())
    }

    /// Set one robot setting by name: `plant.*` (the true plant) or
    /// `model.*` (the controller's), with `m`, `inertia` (planar 1 value,
    /// spatial 3 or 9), `r`, `Im`, `K`, `EA`, `damping` (1
    /// or one per cable), `anchors` and `attach` (2 or 3 coordinates per
    /// cable); then `t_min`, `t_max` as `ctrl.t_min`, `ctrl.t_max`. The home
    /// pose is checked again afterwards.
    pub fn set_field(&mut self, name: &str, v: &[f64]) -> Result<()> {
        let m = self.cables();
        let planar = self.kind == Kind::Planar;
        let dim = if planar { 2 } else { 3 };
        let bad_len = |expected: String| CdprError::WrongLength {
            name: name.into(),
            expected,
            got: v.len(),
        };
        let finite_pos =
            |x: f64, zero_ok: bool| x.is_finite() && (x > 0.0 || (zero_ok && x == 0.0));
        let check = |zero_ok: bool| -> Result<()> {
            match v.iter().find(|&&x| !finite_pos(x, zero_ok)) {
                Some(x) => Err(CdprError::invalid(
                    name,
                    format!(
                        "must be a finite number {} 0, got {x:?}",
                        if zero_ok { ">=" } else { ">" }
                    ),
                )),
                None => Ok(()),
            }
        };
        let per_cable = |zero_ok: bool| -> Result<Vec<f64>> {
            check(zero_ok)?;
            match v.len() {
                1 => Ok(vec![v[0]; m]),
                n if n == m => Ok(v.to_vec()),
                _ => Err(bad_len(format!("1 or {m}"))),
            }
        };
        match name {
            "ctrl.t_min" => {
                let x = crate::params::scalar(name, v)?;
                if !(x >= 0.0 && x < self.t_max) {
                    return Err(CdprError::invalid(
                        name,
                        format!("must be in [0, t_max), got {x:?}"),
                    ));
                }
                self.t_min = x;
            }
            "ctrl.t_max" => {
                let x = crate::params::scalar(name, v)?;
                if x.is_nan() || x <= self.t_min {
                    return Err(CdprError::invalid(
                        name,
                        format!("must be above t_min, got {x:?}"),
                    ));
                }
                self.t_max = x;
            }
            _ => {
                let (section, field) = name.split_once('.').unwrap_or(("", name));
                let home = self.home.clone();
                let body = match section {
                    "plant" => &mut self.truth,
                    "model" => &mut self.nominal,
                    _ => return Err(unknown_spatial(name)),
                };
                match field {
                    "m" => {
                        check(false)?;
                        body.mass = crate::params::scalar(name, v)?;
                    }
                    "r" => {
                        check(false)?;
                        body.drum_radius = crate::params::scalar(name, v)?;
                    }
                    // `Iz`: paper mode's name for it.
                    "inertia" | "Iz" if planar => {
                        check(false)?;
                        body.inertia = vec![crate::params::scalar(name, v)?];
                    }
                    "inertia" => {
                        check(true)?;
                        body.inertia = match v.len() {
                            3 => vec![v[0], 0.0, 0.0, 0.0, v[1], 0.0, 0.0, 0.0, v[2]],
                            9 => v.to_vec(),
                            _ => return Err(bad_len("3 or 9".into())),
                        };
                        let i = Matrix3::from_row_slice(&body.inertia);
                        if (i - i.transpose()).amax() > 1e-12 * i.amax() || i.cholesky().is_none() {
                            return Err(CdprError::invalid(
                                name,
                                "must be symmetric positive definite",
                            ));
                        }
                    }
                    "Im" => body.drum_inertia = per_cable(false)?,
                    "K" => {
                        body.stiffness = per_cable(false)?;
                        body.axial = vec![0.0; m];
                    }
                    "EA" => body.axial = per_cable(false)?,
                    "damping" => body.damping = per_cable(true)?,
                    "anchors" | "attach" => {
                        if v.len() != dim * m {
                            return Err(bad_len(format!("{} ({dim} per cable)", dim * m)));
                        }
                        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                            return Err(CdprError::invalid(
                                name,
                                format!("must be finite, got {x:?}"),
                            ));
                        }
                        let pts = v.chunks_exact(dim).map(|c| c.to_vec()).collect();
                        if field == "anchors" {
                            body.anchors = pts;
                        } else {
                            body.attach = pts;
                        }
                    }
                    _ => return Err(unknown_spatial(name)),
                }
                // Kept up to date whatever was set.
                body.axial_k_at_home(&home);
            }
        }
        // A robot that no longer holds or runs is this setting's fault:
        // named by it.
        self.check_home().map_err(|e| match e {
            CdprError::SingularGeometry { detail, .. } => CdprError::SingularGeometry {
                name: name.into(),
                detail,
            },
            CdprError::InvalidParameter { reason, .. } => CdprError::InvalidParameter {
                name: name.into(),
                reason,
            },
            e => e,
        })
    }

    /// The value of every setting of [`ROBOT_SETTINGS`], in order, as
    /// [`Self::set_field`] and the law's gains take it: the robot's, the
    /// file's gains over its platform's defaults, and `sim.dt` 0 (the step
    /// from the stiffest mode). Empty for an `EA` none of whose cables has.
    pub fn setting_values(&self) -> Result<Vec<Vec<f64>>> {
        // The law's gains, in the order of GAIN_NAMES.
        fn gains<P: crate::law::Follow<N>, const N: usize>(f: &RobotFile) -> Result<Vec<Vec<f64>>> {
            let g = f.law_gains(P::default_gains())?;
            Ok(GAIN_NAMES
                .iter()
                .map(|n| g.get(n).unwrap_or_default())
                .collect())
        }
        let gains = match self.kind {
            Kind::Planar => gains::<crate::platform::Planar, 3>(self)?,
            Kind::Spatial => gains::<crate::platform::Spatial, 6>(self)?,
        };
        let mut out = Vec::with_capacity(SPATIAL_SETTING_NAMES.len());
        for name in SPATIAL_SETTING_NAMES {
            if let Some(i) = GAIN_NAMES.iter().position(|g| *g == name) {
                out.push(gains[i].clone());
                continue;
            }
            let (section, field) = name.split_once('.').unwrap_or(("", name));
            let body = if section == "model" {
                &self.nominal
            } else {
                &self.truth
            };
            let flat = |pts: &Vec<Vec<f64>>| pts.iter().flatten().copied().collect();
            out.push(match (section, field) {
                ("ctrl", "t_min") => vec![self.t_min],
                ("ctrl", "t_max") => vec![self.t_max],
                ("sim", "dt") => vec![0.0],
                (_, "m") => vec![body.mass],
                (_, "inertia") => body.inertia.clone(),
                (_, "r") => vec![body.drum_radius],
                (_, "Im") => body.drum_inertia.clone(),
                (_, "K") => body.stiffness.clone(),
                (_, "EA") if body.axial.iter().any(|&a| a > 0.0) => body.axial.clone(),
                (_, "EA") => Vec::new(),
                (_, "damping") => body.damping.clone(),
                (_, "anchors") => flat(&body.anchors),
                (_, "attach") => flat(&body.attach),
                _ => return Err(unknown_spatial(name)),
            });
        }
        Ok(out)
    }

    /// The true and nominal robots on platform `P` with `M` cables.
    pub fn robots<P: Platform<N>, const N: usize, const M: usize>(
        &self,
    ) -> Result<(Robot<P, N, M>, Robot<P, N, M>)> {
        if self.kind.dof() != N || self.cables() != M {
            return Err(CdprError::invalid(
                &self.source,
                format!(
                    "a {:?} robot with {} cables, not one of {N} DOF with {M}",
                    self.kind,
                    self.cables()
                ),
            ));
        }
        Ok((self.body(&self.truth), self.body(&self.nominal)))
    }

    /// The true and nominal spatial robots with `M` cables.
    pub fn spatial<const M: usize>(&self) -> Result<(SpatialRobot<M>, SpatialRobot<M>)> {
        self.robots::<Spatial, 6, M>()
    }

    fn body<P: Platform<N>, const N: usize, const M: usize>(&self, b: &Body) -> Robot<P, N, M> {
        Robot {
            anchors: std::array::from_fn(|i| P::point(&b.anchors[i])),
            attach: std::array::from_fn(|i| P::point(&b.attach[i])),
            m: b.mass,
            inertia: P::inertia(&b.inertia),
            r: b.drum_radius,
            im: SVector::from_fn(|i, _| b.drum_inertia[i]),
            stiffness: SVector::from_fn(|i, _| b.stiffness[i]),
            axial: SVector::from_fn(|i, _| b.axial[i]),
            damping: SVector::from_fn(|i, _| b.damping[i]),
            bilateral: false,
            g: self.gravity,
            home: P::point(&self.home),
        }
    }

    /// A planar robot file as the planar core's settings (`plant.*`,
    /// `model.*`, `ctrl.t_min`), applied over paper mode by
    /// [`Self::planar_config`]; the true plant's stiffness only when it
    /// differs between cables (otherwise the run's `stiffness` sets it).
    pub fn planar_settings(&self) -> Vec<(String, Vec<f64>)> {
        let flat = |pts: &Vec<Vec<f64>>| pts.iter().flatten().copied().collect::<Vec<f64>>();
        let mut out = Vec::new();
        for (prefix, b) in [("plant", &self.truth), ("model", &self.nominal)] {
            out.push((format!("{prefix}.m"), vec![b.mass]));
            out.push((format!("{prefix}.Iz"), b.inertia.clone()));
            out.push((format!("{prefix}.r"), vec![b.drum_radius]));
            out.push((format!("{prefix}.Im"), b.drum_inertia.clone()));
            out.push((format!("{prefix}.anchors"), flat(&b.anchors)));
            out.push((format!("{prefix}.attach"), flat(&b.attach)));
            out.push((format!("{prefix}.g"), vec![self.gravity]));
        }
        if self
            .truth
            .stiffness
            .iter()
            .any(|&k| k != self.truth.stiffness[0])
        {
            out.push(("plant.K".into(), self.truth.stiffness.clone()));
        }
        out.push(("plant.damping".into(), self.truth.damping.clone()));
        out.push(("ctrl.t_min".into(), vec![self.t_min]));
        out.push(("init.min_tension".into(), vec![self.pretension()]));
        out
    }

    /// The lowest tension (N) of the state at rest that open-loop runs and
    /// simulations start from: `limits.pretension`, or `t_min`.
    pub fn pretension(&self) -> f64 {
        self.pretension.unwrap_or(self.t_min)
    }

    /// Whether the planar core (paper mode, the planar env) runs this robot:
    /// planar, 4 cables, home at the origin, a constant stiffness `K`; the
    /// error says which condition fails and what runs the file instead.
    pub fn planar_core_fit(&self) -> Result<()> {
        // Where such a file does run.
        const ELSEWHERE: &str = "simulate() runs it through the law of any robot and \
                                 CableRobot-v1 through the env on robot files; open-loop runs, \
                                 workspaces and the MuJoCo export take it too";
        if self.kind != Kind::Planar || self.cables() != 4 {
            return Err(CdprError::invalid(
                &self.source,
                format!(
                    "the planar core (paper mode, the planar env) takes planar robots with 4 \
                     cables, got a {:?} one with {} ({ELSEWHERE})",
                    self.kind,
                    self.cables()
                ),
            ));
        }
        if self.home.iter().any(|&v| v != 0.0) {
            return Err(CdprError::invalid(
                &format!("{}: home.position", self.source),
                format!("the planar core's home is the origin of the anchor frame ({ELSEWHERE})"),
            ));
        }
        if self
            .truth
            .axial
            .iter()
            .chain(&self.nominal.axial)
            .any(|&a| a > 0.0)
        {
            return Err(CdprError::invalid(
                &format!("{}: axial_stiffness", self.source),
                format!("the planar core takes a constant stiffness K, not EA ({ELSEWHERE})"),
            ));
        }
        Ok(())
    }

    /// A planar robot as the planar core's run configuration (paper mode for
    /// everything the file does not describe: gains, friction, stepping),
    /// with cable stiffness `stiffness` (N/m).
    pub fn planar_config(&self, stiffness: f64) -> Result<SimConfig> {
        self.planar_core_fit()?;
        let mut c = SimConfig::paper(stiffness);
        let wrap = |e: CdprError| match e {
            CdprError::InvalidParameter { name, reason } => CdprError::InvalidParameter {
                name: format!("{}: {name}", self.source),
                reason,
            },
            CdprError::SingularGeometry { name, detail } => CdprError::SingularGeometry {
                name: format!("{}: {name}", self.source),
                detail,
            },
            other => other,
        };
        for (name, v) in self.planar_settings() {
            c.set(&name, &v).map_err(wrap)?;
        }
        c.validate().map_err(wrap)?;
        Ok(c)
    }
}

/// One setting of a robot file's run: what `cdpr-sim params --robot` prints.
pub struct SettingInfo {
    pub name: &'static str,
    pub unit: &'static str,
    /// The values [`RobotFile::set_field`] or [`crate::law::LawGains::set`]
    /// takes (`n` error axes, `m` cables, `n_dim` coordinates per point).
    pub range: &'static str,
    pub meaning: &'static str,
}

/// The settings of a robot file's run, the robot's (`plant.*`, `model.*`,
/// `ctrl.t_min`, `ctrl.t_max`: [`RobotFile::set_field`]), the law's gains
/// ([`crate::law::LawGains::set`]; [`GAIN_NAMES`]) and the RK4 step, in that
/// order; [`SPATIAL_SETTING_NAMES`] lists their names.
pub const ROBOT_SETTINGS: [SettingInfo; 37] = [
    SettingInfo {
        name: "plant.m",
        unit: "kg",
        range: "> 0",
        meaning: "the true (simulated) platform mass",
    },
    SettingInfo {
        name: "plant.inertia",
        unit: "kg m^2",
        range: "> 0; spatial: 3 (diagonal) or 9 values, symmetric positive definite",
        meaning: "the true platform inertia about its centre (planar: Iz)",
    },
    SettingInfo {
        name: "plant.r",
        unit: "m",
        range: "> 0",
        meaning: "the true drum radius",
    },
    SettingInfo {
        name: "plant.Im",
        unit: "kg m^2",
        range: "> 0, 1 or m values",
        meaning: "the true motor and drum inertia per cable",
    },
    SettingInfo {
        name: "plant.K",
        unit: "N/m",
        range: "> 0, 1 or m values (replaces EA)",
        meaning: "the true cable stiffness (constant; for EA cables: EA / L at home)",
    },
    SettingInfo {
        name: "plant.EA",
        unit: "N",
        range: "> 0, 1 or m values",
        meaning: "the true axial stiffness, K = EA / L2 (none: constant K)",
    },
    SettingInfo {
        name: "plant.damping",
        unit: "N s/m",
        range: ">= 0, 1 or m values",
        meaning: "the true cable damping",
    },
    SettingInfo {
        name: "plant.anchors",
        unit: "m",
        range: "n_dim values per cable, wrench closure at home",
        meaning: "the true anchor points (world frame)",
    },
    SettingInfo {
        name: "plant.attach",
        unit: "m",
        range: "n_dim values per cable, wrench closure at home",
        meaning: "the true attachment points (platform frame)",
    },
    SettingInfo {
        name: "model.m",
        unit: "kg",
        range: "> 0",
        meaning: "the controller's model: platform mass",
    },
    SettingInfo {
        name: "model.inertia",
        unit: "kg m^2",
        range: "as plant.inertia",
        meaning: "the controller's model: platform inertia",
    },
    SettingInfo {
        name: "model.r",
        unit: "m",
        range: "> 0",
        meaning: "the controller's model: drum radius",
    },
    SettingInfo {
        name: "model.Im",
        unit: "kg m^2",
        range: "> 0, 1 or m values",
        meaning: "the controller's model: drum inertia",
    },
    SettingInfo {
        name: "model.K",
        unit: "N/m",
        range: "> 0, 1 or m values (replaces EA)",
        meaning: "the controller's model: cable stiffness",
    },
    SettingInfo {
        name: "model.EA",
        unit: "N",
        range: "> 0, 1 or m values",
        meaning: "the controller's model: axial stiffness (none: constant K)",
    },
    SettingInfo {
        name: "model.damping",
        unit: "N s/m",
        range: ">= 0, 1 or m values",
        meaning: "the controller's model: cable damping",
    },
    SettingInfo {
        name: "model.anchors",
        unit: "m",
        range: "as plant.anchors",
        meaning: "the controller's model: anchor points",
    },
    SettingInfo {
        name: "model.attach",
        unit: "m",
        range: "as plant.attach",
        meaning: "the controller's model: attachment points",
    },
    SettingInfo {
        name: "ctrl.t_min",
        unit: "N",
        range: "[0, ctrl.t_max)",
        meaning: "floor of every commanded tension",
    },
    SettingInfo {
        name: "ctrl.t_max",
        unit: "N",
        range: "> ctrl.t_min (inf: none)",
        meaning: "ceiling of every commanded tension",
    },
    SettingInfo {
        name: "ctrl.Kv",
        unit: "N m s/m",
        range: ">= 0, one value",
        meaning: "fast-term gain of Kv (L1dot - L2dot)",
    },
    SettingInfo {
        name: "ctrl.Lambda",
        unit: "1/s",
        range: ">= 0, 1 or n values",
        meaning: "sliding-surface slope",
    },
    SettingInfo {
        name: "ctrl.k",
        unit: "N m",
        range: ">= 0, 1 or n values",
        meaning: "fixed part of the robust gain k + rho",
    },
    SettingInfo {
        name: "ctrl.Gamma",
        unit: "1",
        range: "> 0, 1 or n values",
        meaning: "adaptation constant of law (9)",
    },
    SettingInfo {
        name: "ctrl.eps",
        unit: "m/s, rad/s",
        range: "> 0, 1 or n values",
        meaning: "boundary-layer width of tanh(S / eps)",
    },
    SettingInfo {
        name: "ctrl.rho0",
        unit: "N m",
        range: ">= 0, 1 or n values",
        meaning: "initial adaptive gain",
    },
    SettingInfo {
        name: "ctrl.rho_min",
        unit: "N m",
        range: ">= 0, 1 or n values, <= ctrl.rho_max",
        meaning: "lower projection bound of rho",
    },
    SettingInfo {
        name: "ctrl.rho_max",
        unit: "N m",
        range: ">= ctrl.rho_min (inf: unbounded), 1 or n values",
        meaning: "upper projection bound of rho",
    },
    SettingInfo {
        name: "ctrl.floor_rate",
        unit: "1/s, m/s",
        range: "2 values >= 0",
        meaning: "speed-dependent raise of the floor: t_min + Kv (c_v s(|v|) + c_w s(|w|))",
    },
    SettingInfo {
        name: "ctrl.floor_release",
        unit: "N/s",
        range: "> 0 (inf: no limit)",
        meaning: "fastest fall of the tension floor",
    },
    SettingInfo {
        name: "ctrl.gain_cap",
        unit: "N m per m/s, N m per rad/s",
        range: "> 0 (inf: no cap), 1 or n values",
        meaning: "largest boundary-layer gain (k + rho) / eps; the layer widens beyond it",
    },
    SettingInfo {
        name: "ctc.Kp",
        unit: "1/s^2",
        range: ">= 0, 1 or n values",
        meaning: "composite_ctc outer-loop stiffness",
    },
    SettingInfo {
        name: "ctc.Kd",
        unit: "1/s",
        range: ">= 0, 1 or n values",
        meaning: "composite_ctc outer-loop damping",
    },
    SettingInfo {
        name: "pid.Kp",
        unit: "N m per m or rad",
        range: ">= 0, 1 or n values",
        meaning: "composite_pid proportional gain",
    },
    SettingInfo {
        name: "pid.Ki",
        unit: "N m per m s",
        range: ">= 0, 1 or n values",
        meaning: "composite_pid integral gain",
    },
    SettingInfo {
        name: "pid.Kd",
        unit: "N m per m/s",
        range: ">= 0, 1 or n values",
        meaning: "composite_pid derivative gain",
    },
    SettingInfo {
        name: "sim.dt",
        unit: "s",
        range: ">= 0 (0: from the stiffest mode)",
        meaning: "the RK4 step",
    },
];

/// The names of [`ROBOT_SETTINGS`], in order.
pub const SPATIAL_SETTING_NAMES: [&str; 37] = {
    let mut names = [""; 37];
    let mut i = 0;
    while i < names.len() {
        names[i] = ROBOT_SETTINGS[i].name;
        i += 1;
    }
    names
};

pub(crate) fn unknown_spatial(name: &str) -> CdprError {
    CdprError::UnknownParameter {
        name: name.into(),
        known: SPATIAL_SETTING_NAMES.join(", "),
    }
}

/// The law gains [`crate::law::LawGains::set`] takes (a robot file's
/// `[gains]` names).
pub const GAIN_NAMES: &[&str] = SPATIAL_SETTING_NAMES.split_at(20).1.split_at(16).0;

// The slice above is the gains' block of the table: a reordered table
// fails to compile here rather than hand the law a robot's name.
const _: () = {
    const fn same(a: &str, b: &str) -> bool {
        let (a, b) = (a.as_bytes(), b.as_bytes());
        if a.len() != b.len() {
            return false;
        }
        let mut i = 0;
        while i < a.len() {
            if a[i] != b[i] {
                return false;
            }
            i += 1;
        }
        true
    }
    assert!(same(SPATIAL_SETTING_NAMES[19], "ctrl.t_max"));
    assert!(same(GAIN_NAMES[0], "ctrl.Kv"));
    assert!(same(GAIN_NAMES[GAIN_NAMES.len() - 1], "pid.Kd"));
    assert!(same(SPATIAL_SETTING_NAMES[36], "sim.dt"));
};

/// A `[gains]` table flattened to `(setting name, values)`: `ctrl.Kv = 70`
/// under `[gains]` (a dotted key) is the setting `ctrl.Kv`; a value is a
/// number or an array of numbers.
fn flat_gains(t: &toml::Table, source: &str) -> Result<Vec<(String, Vec<f64>)>> {
    fn walk(
        t: &toml::Table,
        prefix: &str,
        source: &str,
        out: &mut Vec<(String, Vec<f64>)>,
    ) -> Result<()> {
        for (k, v) in t {
            let name = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            let field = format!("{source}: gains.{name}");
            let number = |v: &toml::Value| match v {
                toml::Value::Float(x) => Some(*x),
                toml::Value::Integer(i) => Some(*i as f64),
                _ => None,
            };
            let values = match v {
                toml::Value::Table(sub) => {
                    walk(sub, &name, source, out)?;
                    continue;
                }
                toml::Value::Array(a) => a.iter().map(number).collect::<Option<Vec<f64>>>(),
                v => number(v).map(|x| vec![x]),
            };
            if name == "ctrl.t_min" || name == "ctrl.t_max" {
                return Err(CdprError::invalid(
                    &field,
                    "not a gain of the laws: the tension limits go in [limits] (t_min, t_max)",
                ));
            }
            if !GAIN_NAMES.contains(&name.as_str()) {
                return Err(CdprError::invalid(
                    &field,
                    format!(
                        "not a gain of the laws{}",
                        crate::error::suggestion(&name, &GAIN_NAMES.join(", "))
                    ),
                ));
            }
            match values {
                Some(vals) if !vals.is_empty() => out.push((name, vals)),
                _ => {
                    return Err(CdprError::invalid(
                        &field,
                        "expected a number or an array of numbers",
                    ))
                }
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(t, "", source, &mut out)?;
    Ok(out)
}

/// Cable counts of the spatial instances compiled in (each count is one
/// monomorphised robot, env and controller: compile time and binary size
/// grow with the list; the tension distribution takes up to
/// `tension::MAX_CABLES`).
pub const SPATIAL_CABLES: &str = "7 to 12";
/// Cable counts of the planar instances compiled in.
pub const PLANAR_CABLES: &str = "4 to 8";

/// The error for a cable count with no compiled instance.
pub fn unsupported_cables(file: &RobotFile) -> CdprError {
    let (kind, counts) = match file.kind {
        Kind::Planar => ("planar", PLANAR_CABLES),
        Kind::Spatial => ("spatial", SPATIAL_CABLES),
    };
    CdprError::invalid(
        &format!("{}: true.anchors", file.source),
        format!(
            "{kind} robots with {} cables are not supported ({counts} are)",
            file.cables()
        ),
    )
}

/// Call `$f::<P, N, M>($args)` for the robot's platform `P` (planar or
/// spatial, `N` DOF) and its `M` cables, or an error naming the file for a
/// count that has no compiled instance: the one dispatch of the code written
/// over [`crate::platform::Platform`].
#[macro_export]
macro_rules! with_robot {
    ($file:expr, $f:ident ( $($arg:expr),* $(,)? )) => {{
        use $crate::platform::{Planar, Spatial};
        use $crate::robot_file::Kind;
        match ($file.kind, $file.cables()) {
            (Kind::Planar, 4) => $f::<Planar, 3, 4>($($arg),*),
            (Kind::Planar, 5) => $f::<Planar, 3, 5>($($arg),*),
            (Kind::Planar, 6) => $f::<Planar, 3, 6>($($arg),*),
            (Kind::Planar, 7) => $f::<Planar, 3, 7>($($arg),*),
            (Kind::Planar, 8) => $f::<Planar, 3, 8>($($arg),*),
            (Kind::Spatial, 7) => $f::<Spatial, 6, 7>($($arg),*),
            (Kind::Spatial, 8) => $f::<Spatial, 6, 8>($($arg),*),
            (Kind::Spatial, 9) => $f::<Spatial, 6, 9>($($arg),*),
            (Kind::Spatial, 10) => $f::<Spatial, 6, 10>($($arg),*),
            (Kind::Spatial, 11) => $f::<Spatial, 6, 11>($($arg),*),
            (Kind::Spatial, 12) => $f::<Spatial, 6, 12>($($arg),*),
            _ => Err($crate::robot_file::unsupported_cables(&$file)),
        }
    }};
}

fn check_home_robot<P: Platform<N>, const N: usize, const M: usize>(
    file: &RobotFile,
    sec: &str,
    b: &Body,
) -> Result<()> {
    let r: Robot<P, N, M> = file.body(b);
    // The plant names the field (`mass`, `inertia`, `drum_inertia`): here
    // with the file and section it is in.
    Plant::new(r).map_err(|e| match e {
        CdprError::InvalidParameter { name, reason } => CdprError::InvalidParameter {
            name: format!("{}: {sec}.{name}", file.source),
            reason,
        },
        e => e,
    })?;
    let home = P::pose_at(&r.home);
    r.static_tensions(&home, file.t_min, file.t_max)?;
    // Held at rest is not enough: a suspended robot is, with every cable
    // pulling one way. The robots here are fully constrained.
    let w = r.kinematics(&home).jac.transpose();
    if !crate::workspace::in_closure(&w, &mut crate::tension::ActiveSet::default()) {
        return Err(CdprError::SingularGeometry {
            name: "anchors".into(),
            detail: "not in wrench closure: no positive tensions balance \
                     each other, so the cables cannot resist every wrench (a suspended \
                     robot, or anchors in a plane on one side of the platform)"
                .into(),
        });
    }
    Ok(())
}

/// The shipped IPAnema 2: `(true plant, nominal model)`.
pub fn ipanema2() -> (SpatialRobot<8>, SpatialRobot<8>) {
    RobotFile::shipped("ipanema2")
        .and_then(|f| f.spatial::<8>())
        .expect("the shipped ipanema2 file is valid")
}

/// The table a TOML header line opens (`[name]` or `[[name]]`, a comment
/// after it allowed), where `line` is one; not a line of an array's values
/// (`[-4.0, 3.0, 5.0],`): a name starts with a letter or `_` and holds no
/// comma.
fn table_header(line: &str) -> Option<&str> {
    let l = line.trim();
    let inner = l.strip_prefix("[[").or_else(|| l.strip_prefix('['))?;
    let (name, rest) = inner.split_once(']')?;
    let rest = rest.strip_prefix(']').unwrap_or(rest).trim_start();
    let name = name.trim();
    let named = name.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-. ".contains(c));
    (named && (rest.is_empty() || rest.starts_with('#'))).then_some(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_parse_error_names_its_table_and_the_line_it_starts_on() {
        // The shipped file with a key removed, a key misspelt and values of
        // the wrong type, each in a table of its own; the line expected is
        // found in the text, not in the parser's answer.
        let good = include_str!("../cdpr_env/robots/ipanema2.toml");
        let line_of =
            |text: &str, pat: &str| text.lines().position(|l| l.starts_with(pat)).unwrap() + 1;
        assert_eq!(table_header("[[a.b]]  # c"), Some("a.b"));
        assert_eq!(
            table_header("  [-4.0,  3.0, 5.0], [ 4.0,  3.0, 5.0],"),
            None
        );
        assert_eq!(table_header("[1.0]"), None);
        for (from, to, table, header) in [
            // After the true plant's anchors and attachment points, whose
            // value lines start with `[`.
            (
                "\n\n# Ranges of a randomised",
                "\ncolour = 7\n\n# Ranges of a randomised",
                "true",
                "colour = 7",
            ),
            (
                "[nominal]\nmass = 10.0\n",
                "[nominal]\n",
                "nominal",
                "[nominal]",
            ),
            (
                "[true]\nmass = 12.0\n",
                "[true]\nmass = \"heavy\"\n",
                "true",
                "mass = \"heavy\"",
            ),
            ("[limits]\n", "[limits]\nt_mn = 1.0\n", "limits", "t_mn"),
        ] {
            assert!(good.contains(from), "{from}");
            let bad = good.replacen(from, to, 1);
            let msg = RobotFile::parse(&bad, "bad.toml").unwrap_err().to_string();
            let line = format!("(line {})", line_of(&bad, header));
            assert!(msg.contains(&format!("'bad.toml: {table}'")), "{msg}");
            assert!(
                msg.contains(&line) && !msg.contains('\n'),
                "{msg}, expected {line}"
            );
        }
        // A key before any table: the file alone.
        let msg = RobotFile::parse(
            &good.replacen("gravity = 9.81", "gravity = \"g\"", 1),
            "bad.toml",
        )
        .unwrap_err()
        .to_string();
        let line = format!("(line {})", line_of(good, "gravity"));
        assert!(msg.contains("'bad.toml'") && msg.contains(&line), "{msg}");
    }

    #[test]
    fn every_setting_reads_back_the_value_that_setting_it_again_leaves_unchanged() {
        let six = RobotFile::parse(include_str!("../tests/robots/planar_six.toml"), "six").unwrap();
        // EA cables, the true plant's and the model's.
        let mut ea = six.clone();
        ea.set_field("plant.EA", &[2e5]).unwrap();
        ea.set_field("model.EA", &[1.8e5]).unwrap();
        let files = [
            RobotFile::shipped("kntu_planar").unwrap(),
            RobotFile::shipped("ipanema2").unwrap(),
            six,
            RobotFile::parse(include_str!("../tests/robots/spatial_seven.toml"), "seven").unwrap(),
            ea,
        ];
        for f in &files {
            let axial = f.truth.axial.iter().any(|&a| a > 0.0);
            let values = f.setting_values().unwrap();
            assert_eq!(values.len(), ROBOT_SETTINGS.len());
            for (name, v) in SPATIAL_SETTING_NAMES.iter().zip(&values) {
                let what = format!("{}: {name}", f.source);
                if v.is_empty() {
                    assert!(name.ends_with(".EA"), "{what}");
                } else if *name == "sim.dt" {
                    assert_eq!(v, &[0.0]);
                } else if axial && name.ends_with(".K") {
                    // K read from EA cables (EA / L at home) replaces EA when set.
                    assert!(v.iter().all(|&k| k > 0.0), "{what}");
                } else if GAIN_NAMES.contains(name) {
                    // The file's gains are the law's: set again, unchanged.
                    fn unchanged<const N: usize>(
                        g: crate::law::LawGains<N>,
                        name: &str,
                        v: &[f64],
                    ) {
                        let mut h = g;
                        h.set(name, v).unwrap();
                        assert_eq!(h, g, "{name}");
                    }
                    match f.kind {
                        Kind::Planar => unchanged(
                            f.law_gains(crate::law::LawGains::<3>::paper()).unwrap(),
                            name,
                            v,
                        ),
                        Kind::Spatial => unchanged(
                            f.law_gains(crate::law::LawGains::<6>::ipanema2()).unwrap(),
                            name,
                            v,
                        ),
                    }
                } else {
                    let mut g = f.clone();
                    g.set_field(name, v)
                        .unwrap_or_else(|e| panic!("{what}: {e}"));
                    assert_eq!(&g, f, "{what}");
                }
            }
            // What it reads is the file's, not a copy of the defaults.
            let mut g = f.clone();
            g.set_field("plant.m", &[values[0][0] * 2.0]).unwrap();
            g.set_field("ctrl.t_min", &[values[18][0] + 1.0]).unwrap();
            let changed = g.setting_values().unwrap();
            assert_eq!(changed[0], [values[0][0] * 2.0]);
            assert_eq!(changed[18], [values[18][0] + 1.0]);
            assert_eq!(SPATIAL_SETTING_NAMES[18], "ctrl.t_min");
        }
    }

    #[test]
    fn shipped_planar_file_is_paper_mode() {
        let f = RobotFile::shipped("kntu_planar").unwrap();
        for k in [1e3, 1e4] {
            assert_eq!(f.planar_config(k).unwrap(), SimConfig::paper(k));
        }
    }

    #[test]
    fn shipped_spatial_file_has_the_reference_geometry() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        assert_eq!((f.kind, f.cables()), (Kind::Spatial, 8));
        let (truth, nominal) = f.spatial::<8>().unwrap();
        // The true frame is the nominal one with x and y scaled by 1.05.
        for i in 0..8 {
            let a = nominal.anchors[i];
            let b = truth.anchors[i];
            assert!((b - nalgebra::Vector3::new(1.05 * a.x, 1.05 * a.y, a.z)).norm() < 1e-12);
        }
        assert_eq!((truth.m, nominal.m), (12.0, 10.0));
    }

    fn broken(from: &str, to: &str) -> String {
        let text = SHIPPED[1].1;
        assert!(text.contains(from), "{from}");
        text.replacen(from, to, 1)
    }

    #[test]
    fn bad_files_name_the_file_and_the_field() {
        let cases = [
            (broken("mass = 12.0", "mass = -1.0"), "true.mass"),
            (broken("mass = 12.0", "mass = nan"), "true.mass"),
            (broken("mass = 12.0\n", ""), "mass"),
            (
                broken("drum_inertia = 0.024", "drum_inertia = [0.1, 0.2]"),
                "true.drum_inertia",
            ),
            (
                broken("inertia = [1.2, 1.1, 1.3]", "inertia = [1.2, 1.1]"),
                "true.inertia",
            ),
            (
                broken(
                    "[-4.2,  3.15, 5.0], [ 4.2,  3.15, 5.0],",
                    "[-4.2,  3.15], [ 4.2,  3.15, 5.0],",
                ),
                "true.anchors[0]",
            ),
            (
                broken("[-4.2,  3.15, 5.0], [ 4.2,  3.15, 5.0],", ""),
                "true.anchors",
            ),
            (
                broken("position = [0.0, 0.0, 3.5]", "position = [0.0, 0.0]"),
                "home.position",
            ),
            (broken("t_max = 2000.0", "t_max = 10.0"), "limits.t_max"),
            (
                broken("gravity = 9.81", "gravity = 9.81\ncolour = 1"),
                "colour",
            ),
        ];
        for (text, field) in cases {
            let e = RobotFile::parse(&text, "my.toml").unwrap_err().to_string();
            assert!(e.contains("my.toml") && e.contains(field), "{field}: {e}");
        }
    }

    #[test]
    fn a_suspended_robot_is_refused_though_it_holds_its_home() {
        // Every anchor raised to the top of the frame, in one model:
        // gravity is still held by tensions in bounds (the old check passed),
        // but every cable pulls upwards.
        let raise = |text: &str, section: &str| -> String {
            let mut inside = false;
            let lines: Vec<String> = text
                .lines()
                .map(|l| {
                    if l.starts_with('[') {
                        inside = l == format!("[{section}]");
                    }
                    let row =
                        l.trim_start().starts_with("[-4") || l.trim_start().starts_with("[ 4");
                    if inside && row {
                        l.replace(", 1.0]", ", 5.0]")
                    } else {
                        l.to_string()
                    }
                })
                .collect();
            lines.join("\n")
        };
        let text = SHIPPED[1].1;
        for section in ["true", "nominal"] {
            let t = raise(text, section);
            let named = format!("hang.toml: {section}");
            assert_ne!(t, text);
            let e = RobotFile::parse(&t, "hang.toml").unwrap_err();
            assert!(matches!(e, CdprError::SingularGeometry { .. }), "{e}");
            let e = e.to_string();
            assert!(
                e.contains(&named) && e.contains("not in wrench closure"),
                "{e}"
            );
            // The static check runs first and passed: gravity alone is held.
            assert!(!e.contains("no tensions in"), "{e}");
        }
        // Both shipped robots are in closure at home.
        for (name, text) in SHIPPED {
            assert!(RobotFile::parse(text, name).is_ok(), "{name}");
        }
    }

    #[test]
    fn axial_stiffness_instead_of_stiffness() {
        let text = broken("stiffness = 5.0e4", "axial_stiffness = 2.5e5");
        let f = RobotFile::parse(&text, "ea.toml").unwrap();
        let (_, nominal) = f.spatial::<8>().unwrap();
        assert!(nominal.axial.iter().all(|&v| v == 2.5e5));
        // K at home is EA / L0.
        let l0 = nominal.kinematics(&Spatial::pose_at(&nominal.home));
        for i in 0..8 {
            assert!((f.nominal.stiffness[i] - 2.5e5 / l0.lengths[i]).abs() < 1e-9);
        }
        for (text, why) in [
            (
                broken(
                    "stiffness = 5.0e4",
                    "axial_stiffness = 2.5e5\nstiffness = 5.0e4",
                ),
                "exactly one",
            ),
            (broken("stiffness = 5.0e4", ""), "exactly one"),
            (
                broken("stiffness = 5.0e4", "axial_stiffness = -1.0"),
                "axial_stiffness",
            ),
        ] {
            let e = RobotFile::parse(&text, "my.toml").unwrap_err().to_string();
            assert!(e.contains("my.toml") && e.contains(why), "{why}: {e}");
        }
        let planar = SHIPPED[0]
            .1
            .replacen("stiffness = 1.0e3", "axial_stiffness = 1.0e3", 1);
        // A planar file may give EA; the planar core, which takes a
        // constant K, refuses it by name.
        let p = RobotFile::parse(&planar, "p.toml").unwrap();
        assert_eq!(p.nominal.axial[0], 1.0e3);
        let e = p.planar_config(1e3).unwrap_err().to_string();
        assert!(e.contains("p.toml: axial_stiffness"), "{e}");
        // By name, as a setting: EA on, then K back.
        let mut g = RobotFile::shipped("ipanema2").unwrap();
        g.set_field("plant.EA", &[3e5]).unwrap();
        assert!(g.truth.axial.iter().all(|&v| v == 3e5));
        let (truth, _) = g.spatial::<8>().unwrap();
        let l = truth.kinematics(&Spatial::pose_at(&truth.home));
        assert!((g.truth.stiffness[0] - 3e5 / l.lengths[0]).abs() < 1e-9);
        // Moving the anchors moves K at home with them.
        let wider: Vec<f64> = g.truth.anchors.iter().flatten().map(|v| v * 1.1).collect();
        g.set_field("plant.anchors", &wider).unwrap();
        let (truth, _) = g.spatial::<8>().unwrap();
        let l = truth.kinematics(&Spatial::pose_at(&truth.home));
        assert!((g.truth.stiffness[0] - 3e5 / l.lengths[0]).abs() < 1e-9);
        g.set_field("plant.K", &[4e4]).unwrap();
        assert!(g.truth.axial.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn a_home_outside_the_frame_or_a_collapsed_frame_is_singular() {
        let outside = broken("position = [0.0, 0.0, 3.5]", "position = [0.0, 0.0, 7.0]");
        let e = RobotFile::parse(&outside, "x.toml").unwrap_err();
        assert!(matches!(e, CdprError::SingularGeometry { .. }), "{e}");
        // Every cable attached at the centre of mass: no moment about it at all.
        let mut flat = SHIPPED[1].1.to_string();
        for p in [
            "[-0.65,  0.125, -0.25]",
            "[ 0.65,  0.125, -0.25]",
            "[ 0.65, -0.125, -0.25]",
            "[-0.65, -0.125, -0.25]",
            "[-0.75,  0.10,   0.25]",
            "[ 0.75,  0.10,   0.25]",
            "[ 0.75, -0.10,   0.25]",
            "[-0.75, -0.10,   0.25]",
        ] {
            flat = flat.replace(p, "[0.0, 0.0, 0.0]");
        }
        let e = RobotFile::parse(&flat, "flat.toml").unwrap_err();
        assert!(matches!(e, CdprError::SingularGeometry { .. }), "{e}");
        assert!(e.to_string().contains("flat.toml"));
        let few = RobotFile::parse(
            &SHIPPED[0].1.replace(
                "[[-1.1, -1.1], [1.1, -1.1], [1.1, 1.1], [-1.1, 1.1]]",
                "[[-1.1, -1.1], [1.1, -1.1], [1.1, 1.1]]",
            ),
            "p.toml",
        )
        .unwrap_err();
        assert!(few.to_string().contains("3 cables for 3 DOF"), "{few}");
    }

    #[test]
    fn unknown_names_list_the_shipped_robots() {
        let e = RobotFile::shipped("ipanema3").unwrap_err().to_string();
        assert!(e.contains("kntu_planar") && e.contains("ipanema2"), "{e}");
    }

    fn with_gains(section: &str) -> Result<RobotFile> {
        RobotFile::parse(&format!("{}\n[gains]\n{section}\n", SHIPPED[1].1), "g.toml")
    }

    #[test]
    fn a_gains_section_sets_the_laws_gains_over_the_platforms() {
        use crate::law::LawGains;
        let f =
            with_gains("ctrl.Kv = 140\nctrl.Lambda = [1, 2, 3, 4, 5, 6]\n[gains.pid]\nKp = 50.0")
                .unwrap();
        assert_eq!(f.gains.len(), 3);
        let g = f.law_gains(LawGains::<6>::ipanema2()).unwrap();
        let mut want = LawGains::<6>::ipanema2();
        want.kv = 140.0;
        want.lambda = SVector::from_column_slice(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        want.pid_kp = SVector::repeat(50.0);
        assert_eq!(g, want);
        // Without the section the defaults are untouched.
        let plain = RobotFile::shipped("ipanema2").unwrap();
        assert!(plain.gains.is_empty());
        assert_eq!(
            plain.law_gains(LawGains::<6>::ipanema2()).unwrap(),
            LawGains::<6>::ipanema2()
        );
        // Both rho bounds below the defaults' lower one, in either order
        // (the table's keys come sorted: rho_max first).
        let frozen = with_gains("ctrl.rho_min = 0.0\nctrl.rho_max = 0.0").unwrap();
        let g = frozen.law_gains(LawGains::<6>::ipanema2()).unwrap();
        assert_eq!((g.rho_min, g.rho_max), (SVector::zeros(), SVector::zeros()));
        // A planar file's gains are checked on the env's base too (rho in
        // [1e-3, 5]), not only on the paper's (rho_min 0).
        let planar = format!(
            "{}\n[gains]\nctrl.rho_max = 5e-4\n",
            include_str!("../tests/robots/planar_six.toml")
        );
        let e = RobotFile::parse(&planar, "p.toml").unwrap_err().to_string();
        assert!(
            e.contains("p.toml: gains.ctrl.rho_max") && e.contains("rho_min must not exceed"),
            "{e}"
        );
    }

    #[test]
    fn bad_gains_name_the_file_and_the_gain() {
        let cases = [
            ("ctrl.Kvv = 1.0", "gains.ctrl.Kvv", "did you mean 'ctrl.Kv'"),
            ("ctrl.t_min = 1.0", "gains.ctrl.t_min", "go in [limits]"),
            ("ctrl.Kv = -1.0", "gains.ctrl.Kv", ">= 0"),
            (
                "ctrl.Kv = [1.0, 2.0]",
                "gains.ctrl.Kv",
                "takes 1 value(s), got 2",
            ),
            (
                "ctrl.Lambda = [1.0, 2.0]",
                "gains.ctrl.Lambda",
                "takes 1 or 6 value(s)",
            ),
            ("ctrl.eps = 0.0", "gains.ctrl.eps", "> 0"),
            ("ctrl.Kv = \"big\"", "gains.ctrl.Kv", "a number or an array"),
            ("ctrl.Kv = []", "gains.ctrl.Kv", "a number or an array"),
            (
                "ctrl.rho_min = 9.0",
                "gains.ctrl.rho_min",
                "rho_min must not exceed rho_max",
            ),
        ];
        for (section, field, why) in cases {
            let e = with_gains(section).unwrap_err();
            let msg = e.to_string();
            assert!(matches!(e, CdprError::InvalidParameter { .. }), "{msg}");
            assert!(
                msg.contains("g.toml") && msg.contains(field) && msg.contains(why),
                "{section}: {msg}"
            );
        }
    }

    #[test]
    fn the_planar_core_robot_takes_no_gains_section() {
        let text = format!("{}\n[gains]\nctrl.Kv = 100\n", SHIPPED[0].1);
        let e = RobotFile::parse(&text, "p.toml").unwrap_err().to_string();
        assert!(
            e.contains("p.toml: gains") && e.contains("planar core"),
            "{e}"
        );
    }

    #[test]
    fn gain_names_are_the_laws() {
        let mut g = crate::law::LawGains::<6>::ipanema2();
        for name in GAIN_NAMES {
            assert!(
                ["ctrl.", "ctc.", "pid."]
                    .iter()
                    .any(|p| name.starts_with(p)),
                "{name}"
            );
            let v: &[f64] = if *name == "ctrl.floor_rate" {
                &[1.0, 1.0]
            } else {
                &[1.0]
            };
            g.set(name, v).unwrap();
        }
        assert_eq!(GAIN_NAMES.first(), Some(&"ctrl.Kv"));
        assert_eq!(GAIN_NAMES.last(), Some(&"pid.Kd"));
    }

    #[test]
    fn the_digest_follows_the_sections_a_table_depends_on() {
        let a = RobotFile::shipped("ipanema2").unwrap();
        let b = RobotFile::parse(SHIPPED[1].1, "elsewhere.toml").unwrap();
        assert_eq!(a.model_digest(), b.model_digest());
        assert_eq!(a.model_digest().len(), 16);
        // The shipped table was written for the shipped file.
        assert_eq!(
            a.certificate.as_ref().unwrap().digest,
            Some(a.model_digest())
        );
        let g = with_gains("ctrl.Kv = 80.0").unwrap();
        let mut m = a.clone();
        m.set_field("model.m", &[10.5]).unwrap();
        let mut l = a.clone();
        l.set_field("ctrl.t_min", &[25.0]).unwrap();
        for other in [g, m, l] {
            assert_ne!(other.model_digest(), a.model_digest());
        }
        // The box a table records is not in it (the table checks that itself).
        let r = RobotFile::parse(
            &broken("mass = [10.0, 13.0]", "mass = [10.0, 12.0]"),
            "r.toml",
        )
        .unwrap();
        assert_eq!(r.model_digest(), a.model_digest());
    }
}
