//! Workspace analysis of any robot file: wrench closure and wrench
//! feasibility on a grid of positions at a fixed orientation, each point with
//! its margin (docs/workspace.md).
//!
//! - **Wrench closure**: the structure matrix `W = J^T` has full rank and some
//!   strictly positive tensions produce no wrench (`W t = 0`, `t > 0`). The
//!   margin is `max min_i t_i` over such tensions scaled to `max_i t_i = 1`
//!   (in `[CLOSURE_FLOOR, 1]` inside; 0 outside or at a singular pose).
//! - **Wrench feasibility**: tensions in `[t_min, t_max]` hold the platform at
//!   rest against gravity (`W t = w_g`). The margin (N) is the largest `s` with
//!   tensions in `[t_min + s, t_max - s]` inside, and minus the smallest `s`
//!   with tensions in `[t_min - s, t_max + s]` outside.
//!
//! Both are decided by the exact minimum-norm tension distribution of
//! [`crate::tension`] (a feasibility oracle), the margins by bisection on the
//! bounds, to [`MARGIN_TOL`].

use nalgebra::{SMatrix, SVector, Vector3};

use crate::error::{CdprError, Result};
use crate::geometry::{Geometry, Pose};
use crate::robot_file::{Kind, RobotFile};
use crate::spatial::Quat;
use crate::tension::{self, ActiveSet};

/// Smallest closure margin counted as inside (the ratio of the least to the
/// largest tension of a wrench-free tension set).
pub const CLOSURE_FLOOR: f64 = 1e-6;

/// Bisection stops when the bracket is this narrow, relative to its scale.
pub const MARGIN_TOL: f64 = 1e-7;

/// What to test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorkspaceKind {
    Closure,
    Feasible,
}

impl WorkspaceKind {
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "closure" => Ok(WorkspaceKind::Closure),
            "feasible" => Ok(WorkspaceKind::Feasible),
            _ => Err(CdprError::UnknownChoice {
                what: "workspace kind".into(),
                name: name.into(),
                expected: "closure, feasible".into(),
            }),
        }
    }
}

/// Which model's geometry and mass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    True,
    Nominal,
}

/// One grid point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointResult {
    pub inside: bool,
    pub margin: f64,
}

fn feasible<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    lo: f64,
    hi: f64,
    hint: &mut ActiveSet,
) -> bool {
    tension::min_norm_warm(w, f, &SVector::repeat(lo), &SVector::repeat(hi), hint)
        .is_ok_and(|d| d.feasible)
}

/// Largest `x` in `[a, b]` with `ok(x)`, given `ok(a)` and not `ok(b)`.
fn bisect(mut a: f64, mut b: f64, mut ok: impl FnMut(f64) -> bool) -> f64 {
    let tol = MARGIN_TOL * (a.abs().max(b.abs())).max(1e-12);
    while b - a > tol {
        let m = 0.5 * (a + b);
        if ok(m) {
            a = m;
        } else {
            b = m;
        }
    }
    a
}

/// Closure or feasibility of structure matrix `w` (gravity wrench `f`).
fn classify<const N: usize, const M: usize>(
    kind: WorkspaceKind,
    w: &SMatrix<f64, N, M>,
    f: &SVector<f64, N>,
    t_min: f64,
    t_max: f64,
    margins: bool,
    hint: &mut ActiveSet,
) -> PointResult {
    if !w.iter().all(|v| v.is_finite()) {
        return PointResult {
            inside: false,
            margin: 0.0,
        };
    }
    match kind {
        WorkspaceKind::Closure => {
            let z = SVector::<f64, N>::zeros();
            // Closure iff some null-space tensions in [s, 1] exist for s > 0;
            // tested at s = CLOSURE_FLOOR, well above the distribution's
            // feasibility tolerance.
            let floor = CLOSURE_FLOOR;
            if !feasible(w, &z, floor, 1.0, hint) {
                return PointResult {
                    inside: false,
                    margin: 0.0,
                };
            }
            if !margins {
                return PointResult {
                    inside: true,
                    margin: f64::NAN,
                };
            }
            if feasible(w, &z, 1.0, 1.0, hint) {
                return PointResult {
                    inside: true,
                    margin: 1.0,
                };
            }
            let m = bisect(floor, 1.0, |s| feasible(w, &z, s, 1.0, hint));
            PointResult {
                inside: true,
                margin: m,
            }
        }
        WorkspaceKind::Feasible => {
            let span = 0.5 * (t_max - t_min);
            let inside = feasible(w, f, t_min, t_max, hint);
            if !margins {
                return PointResult {
                    inside,
                    margin: f64::NAN,
                };
            }
            if inside {
                if feasible(w, f, t_min + span, t_max - span, hint) {
                    return PointResult {
                        inside: true,
                        margin: span,
                    };
                }
                let m = bisect(0.0, span, |s| feasible(w, f, t_min + s, t_max - s, hint));
                PointResult {
                    inside: true,
                    margin: m,
                }
            } else {
                // Widen until feasible (the lower bound may go negative: the
                // margin then says how far the pose is from feasibility).
                let mut hi = span.max(1.0);
                let mut tries = 0;
                while !feasible(w, f, t_min - hi, t_max + hi, hint) {
                    hi *= 4.0;
                    tries += 1;
                    if tries > 40 {
                        return PointResult {
                            inside: false,
                            margin: f64::NEG_INFINITY,
                        };
                    }
                }
                // The smallest widening that works, as a negative margin.
                let m = bisect(-hi, 0.0, |s| feasible(w, f, t_min + s, t_max - s, hint));
                PointResult {
                    inside: false,
                    margin: m,
                }
            }
        }
    }
}

/// Evaluate `positions` (rows of 2 for a planar robot, 3 for a spatial one)
/// at orientation `orientation` (`phi` in rad, or a quaternion
/// `(qw, qx, qy, qz)`); without `margins` only the yes/no (margins NaN).
pub fn evaluate(
    file: &RobotFile,
    kind: WorkspaceKind,
    model: Model,
    positions: &[f64],
    orientation: &[f64],
    margins: bool,
) -> Result<Vec<PointResult>> {
    let body = match model {
        Model::True => &file.truth,
        Model::Nominal => &file.nominal,
    };
    match (file.kind, file.cables()) {
        (Kind::Spatial, _) => {
            if orientation.len() != 4 || orientation.iter().all(|&v| v == 0.0) {
                return Err(CdprError::invalid(
                    "orientation",
                    "a spatial robot takes a quaternion (qw, qx, qy, qz), not all zero",
                ));
            }
            check_positions(positions, 3)?;
            crate::with_spatial_cables!(
                file,
                evaluate_spatial(file, kind, model, positions, orientation, margins)
            )
        }
        (Kind::Planar, 4) => {
            if orientation.len() != 1 {
                return Err(CdprError::invalid(
                    "orientation",
                    "a planar robot takes one angle phi (rad)",
                ));
            }
            check_positions(positions, 2)?;
            let pt = |i: usize, v: &Vec<Vec<f64>>| nalgebra::Vector2::new(v[i][0], v[i][1]);
            let g = Geometry {
                anchors: std::array::from_fn(|i| pt(i, &body.anchors)),
                attach: std::array::from_fn(|i| pt(i, &body.attach)),
            };
            // At rest J^T t = -G with the planar core's G = [0, m g, 0].
            let f = Pose::new(0.0, -body.mass * file.gravity, 0.0);
            let mut hint = ActiveSet::default();
            Ok(positions
                .chunks_exact(2)
                .map(|p| {
                    let k = g.kinematics(&Pose::new(p[0], p[1], orientation[0]));
                    classify(
                        kind,
                        &k.jac.transpose(),
                        &f,
                        file.t_min,
                        file.t_max,
                        margins,
                        &mut hint,
                    )
                })
                .collect())
        }
        (k, m) => Err(CdprError::invalid(
            &file.source,
            format!("workspace analysis of {k:?} robots with {m} cables is not supported yet"),
        )),
    }
}

fn evaluate_spatial<const M: usize>(
    file: &RobotFile,
    kind: WorkspaceKind,
    model: Model,
    positions: &[f64],
    orientation: &[f64],
    margins: bool,
) -> Result<Vec<PointResult>> {
    let (truth, nominal) = file.spatial::<M>()?;
    let r = if model == Model::True { truth } else { nominal };
    let quat = Quat::from_column_slice(orientation);
    let f = r.gravity_wrench();
    let mut hint = ActiveSet::default();
    Ok(positions
        .chunks_exact(3)
        .map(|p| {
            let k = r.kinematics(&Vector3::new(p[0], p[1], p[2]), &quat);
            classify(
                kind,
                &k.jac.transpose(),
                &f,
                file.t_min,
                file.t_max,
                margins,
                &mut hint,
            )
        })
        .collect())
}

fn check_positions(p: &[f64], dim: usize) -> Result<()> {
    if p.is_empty() || !p.len().is_multiple_of(dim) {
        return Err(CdprError::invalid(
            "positions",
            format!("expected rows of {dim} coordinates, got {} values", p.len()),
        ));
    }
    if let Some(v) = p.iter().find(|v| !v.is_finite()) {
        return Err(CdprError::invalid(
            "positions",
            format!("must be finite, got {v:?}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(kind: WorkspaceKind, robot: &str, p: &[f64]) -> PointResult {
        let f = RobotFile::shipped(robot).unwrap();
        let o: &[f64] = if f.kind == Kind::Planar {
            &[0.0]
        } else {
            &[1.0, 0.0, 0.0, 0.0]
        };
        let r = evaluate(&f, kind, Model::True, p, o, true).unwrap()[0];
        let quick = evaluate(&f, kind, Model::True, p, o, false).unwrap()[0];
        assert_eq!(r.inside, quick.inside);
        r
    }

    #[test]
    fn home_is_inside_and_beyond_the_anchors_is_outside() {
        for kind in [WorkspaceKind::Closure, WorkspaceKind::Feasible] {
            let home = at(kind, "ipanema2", &[0.0, 0.0, 3.5]);
            assert!(home.inside && home.margin > 0.0, "{kind:?} {home:?}");
            let out = at(kind, "ipanema2", &[5.0, 0.0, 3.5]);
            assert!(!out.inside, "{kind:?} {out:?}");
            assert!(at(kind, "kntu_planar", &[0.0, 0.0]).inside);
            assert!(!at(kind, "kntu_planar", &[1.5, 0.0]).inside);
        }
    }

    #[test]
    fn feasible_margin_is_the_tension_slack_at_home() {
        // At home the minimum-norm tensions are 112.97 N (upper) and the
        // floor (lower): tensions stay feasible when the floor rises by the
        // margin, and not beyond.
        let f = RobotFile::shipped("ipanema2").unwrap();
        let p = at(WorkspaceKind::Feasible, "ipanema2", &[0.0, 0.0, 3.5]);
        let (truth, _) = f.spatial::<8>().unwrap();
        let id = Quat::new(1.0, 0.0, 0.0, 0.0);
        let ok = |s: f64| {
            truth
                .static_tensions(&truth.home, &id, 20.0 + s, 2000.0 - s)
                .is_ok()
        };
        assert!(
            ok(p.margin * (1.0 - 1e-6)) && !ok(p.margin * (1.0 + 1e-5)),
            "{p:?}"
        );
    }

    #[test]
    fn margins_shrink_towards_the_boundary() {
        let xs: Vec<f64> = (0..18).flat_map(|i| [0.3 * i as f64, 0.0, 3.5]).collect();
        let f = RobotFile::shipped("ipanema2").unwrap();
        let r = evaluate(
            &f,
            WorkspaceKind::Closure,
            Model::True,
            &xs,
            &[1.0, 0.0, 0.0, 0.0],
            true,
        )
        .unwrap();
        let first_out = r
            .iter()
            .position(|p| !p.inside)
            .expect("leaves the workspace");
        assert!(first_out > 3);
        assert!(r[first_out - 1].margin < r[0].margin);
    }

    #[test]
    fn bad_grids_are_refused_by_name() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let e = evaluate(
            &f,
            WorkspaceKind::Closure,
            Model::True,
            &[0.0, 1.0],
            &[1.0, 0.0, 0.0, 0.0],
            true,
        );
        assert!(e.unwrap_err().to_string().contains("positions"));
        let e = evaluate(
            &f,
            WorkspaceKind::Closure,
            Model::True,
            &[0.0, 0.0, 3.5],
            &[0.0],
            true,
        );
        assert!(e.unwrap_err().to_string().contains("orientation"));
    }
}
