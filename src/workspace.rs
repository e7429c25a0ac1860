//! Workspace analysis of any robot file: wrench closure and wrench
//! feasibility on a grid of positions at a fixed orientation, each point with
//! its margin (docs/workspace.md).
//!
//! - **Wrench closure**: the structure matrix `W = J^T` has full rank and some
//!   strictly positive tensions produce no wrench (`W t = 0`, `t > 0`). The
//!   margin is `max min_i t_i` over such tensions scaled to `max_i t_i = 1`
//!   (in `[CLOSURE_FLOOR, 1]` inside; 0 outside or at a singular pose).
//! - **Wrench feasibility**: tensions in `[t_min, t_max]` hold the platform at
//!   rest against gravity (`W t = w_g`), and against gravity plus every
//!   external wrench of a box when one is given: as the wrenches that bounded
//!   tensions supply form a convex set (a zonotope), the box is inside it
//!   exactly when its vertices are, so each vertex is tested. The margin (N)
//!   is the largest `s` with tensions in `[t_min + s, t_max - s]` (for every
//!   vertex) inside, and minus the smallest `s` with tensions in
//!   `[t_min - s, t_max + s]` outside.
//!
//! Both are decided by the exact minimum-norm tension distribution of
//! [`crate::tension`] (a feasibility oracle), the margins by bisection on the
//! bounds, to [`MARGIN_TOL`].

use nalgebra::{SMatrix, SVector};

use crate::error::{CdprError, Result};
use crate::platform::Platform;
use crate::robot_file::{Kind, RobotFile};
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

/// Most wrenches tested at one pose: the vertices of a six-dimensional box.
const MAX_WRENCHES: usize = 64;

/// The wrenches the cables must supply at one pose: gravity plus each vertex
/// of the external wrench box (gravity alone without a box).
struct Wrenches<const N: usize> {
    w: [SVector<f64, N>; MAX_WRENCHES],
    len: usize,
}

impl<const N: usize> Wrenches<N> {
    /// `bx`: `[lo_0, hi_0, lo_1, hi_1, ...]` (empty: none); `to_generalised`
    /// maps a world-frame wrench to the structure matrix's coordinates.
    fn new(
        gravity: &SVector<f64, N>,
        bx: &[f64],
        to_generalised: impl Fn(&SVector<f64, N>) -> SVector<f64, N>,
    ) -> Self {
        let mut out = Wrenches {
            w: [*gravity; MAX_WRENCHES],
            len: 1,
        };
        if bx.len() != 2 * N {
            return out;
        }
        // Only the axes whose range is not a single value double the count.
        let free: Vec<usize> = (0..N).filter(|&i| bx[2 * i] < bx[2 * i + 1]).collect();
        out.len = 1 << free.len();
        for v in 0..out.len {
            let mut e = SVector::<f64, N>::from_fn(|i, _| bx[2 * i]);
            for (bit, &i) in free.iter().enumerate() {
                if v >> bit & 1 == 1 {
                    e[i] = bx[2 * i + 1];
                }
            }
            out.w[v] = gravity + to_generalised(&e);
        }
        out
    }

    fn all(&self) -> &[SVector<f64, N>] {
        &self.w[..self.len]
    }
}

fn feasible_all<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    fs: &[SVector<f64, N>],
    lo: f64,
    hi: f64,
    hint: &mut ActiveSet,
) -> bool {
    fs.iter().all(|f| feasible(w, f, lo, hi, hint))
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

/// Whether structure matrix `w` is in wrench closure: full rank, and some
/// strictly positive tensions in `[CLOSURE_FLOOR, 1]` produce no wrench, so
/// the cables can balance every wrench (a suspended robot, whose cables all
/// pull one way, is not). Non-finite entries are outside.
pub fn in_closure<const N: usize, const M: usize>(
    w: &SMatrix<f64, N, M>,
    hint: &mut ActiveSet,
) -> bool {
    // Tested at s = CLOSURE_FLOOR, well above the distribution's feasibility
    // tolerance; a singular `w` has no solution at all.
    w.iter().all(|v| v.is_finite()) && feasible(w, &SVector::zeros(), CLOSURE_FLOOR, 1.0, hint)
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

/// Closure or feasibility of structure matrix `w` (the wrenches `fs` to supply).
fn classify<const N: usize, const M: usize>(
    kind: WorkspaceKind,
    w: &SMatrix<f64, N, M>,
    fs: &[SVector<f64, N>],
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
            let floor = CLOSURE_FLOOR;
            if !in_closure(w, hint) {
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
            let inside = feasible_all(w, fs, t_min, t_max, hint);
            if !margins {
                return PointResult {
                    inside,
                    margin: f64::NAN,
                };
            }
            if inside {
                if feasible_all(w, fs, t_min + span, t_max - span, hint) {
                    return PointResult {
                        inside: true,
                        margin: span,
                    };
                }
                let m = bisect(0.0, span, |s| {
                    feasible_all(w, fs, t_min + s, t_max - s, hint)
                });
                PointResult {
                    inside: true,
                    margin: m,
                }
            } else {
                // Widen until feasible (the lower bound may go negative: the
                // margin then says how far the pose is from feasibility).
                let mut hi = span.max(1.0);
                let mut tries = 0;
                while !feasible_all(w, fs, t_min - hi, t_max + hi, hint) {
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
                let m = bisect(-hi, 0.0, |s| {
                    feasible_all(w, fs, t_min + s, t_max - s, hint)
                });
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
/// `wrench` (feasibility only; empty for none) is a box of external wrenches
/// on the platform at its centre of mass, world frame, `[lo, hi]` per DOF in
/// order (`Fx, Fy, Mz` planar; `Fx, Fy, Fz, Mx, My, Mz` spatial; N and N m).
pub fn evaluate(
    file: &RobotFile,
    kind: WorkspaceKind,
    model: Model,
    positions: &[f64],
    orientation: &[f64],
    margins: bool,
    wrench: &[f64],
) -> Result<Vec<PointResult>> {
    let dof = file.kind.dof();
    if !wrench.is_empty() {
        if kind != WorkspaceKind::Feasible {
            return Err(CdprError::invalid(
                "wrench",
                "an external wrench box applies to the feasible workspace only",
            ));
        }
        if wrench.len() != 2 * dof {
            return Err(CdprError::WrongLength {
                name: "wrench".into(),
                expected: format!("{} (lo, hi per DOF)", 2 * dof),
                got: wrench.len(),
            });
        }
        if let Some(i) = (0..dof).find(|&i| {
            !(wrench[2 * i].is_finite() && wrench[2 * i + 1].is_finite())
                || wrench[2 * i] > wrench[2 * i + 1]
        }) {
            return Err(CdprError::invalid(
                "wrench",
                format!(
                    "axis {i}: expected finite lo <= hi, got {:?}, {:?}",
                    wrench[2 * i],
                    wrench[2 * i + 1]
                ),
            ));
        }
    }
    let (dim, ok, what) = match file.kind {
        Kind::Planar => (
            2,
            orientation.len() == 1,
            "a planar robot takes one angle phi (rad)",
        ),
        Kind::Spatial => (
            3,
            orientation.len() == 4 && orientation.iter().any(|&v| v != 0.0),
            "a spatial robot takes a quaternion (qw, qx, qy, qz), not all zero",
        ),
    };
    if !ok {
        return Err(CdprError::invalid("orientation", what));
    }
    check_positions(positions, dim)?;
    crate::with_robot!(
        file,
        evaluate_robot(file, kind, model, positions, orientation, margins, wrench)
    )
}

fn evaluate_robot<P: Platform<N>, const N: usize, const M: usize>(
    file: &RobotFile,
    kind: WorkspaceKind,
    model: Model,
    positions: &[f64],
    orientation: &[f64],
    margins: bool,
    wrench: &[f64],
) -> Result<Vec<PointResult>> {
    let (truth, nominal) = file.robots::<P, N, M>()?;
    let r = if model == Model::True { truth } else { nominal };
    // The orientation is the same at every position: the external wrench box
    // in the platform's wrench coordinates ([F (world), M (platform frame)]
    // for a spatial robot) is computed once.
    let rot = P::rotation(&P::pose(&positions[..P::POINT_DIM], orientation));
    let fs = Wrenches::new(&r.gravity_wrench(), wrench, |e| P::external_wrench(&rot, e));
    Ok(classify_all(
        file,
        kind,
        margins,
        positions,
        P::POINT_DIM,
        &fs,
        |p| r.kinematics(&P::pose(p, orientation)).jac.transpose(),
    ))
}

/// Every pose of `positions` (rows of `dim`), its structure matrix from
/// `structure`, one warm-started tension distribution across them.
fn classify_all<const N: usize, const M: usize>(
    file: &RobotFile,
    kind: WorkspaceKind,
    margins: bool,
    positions: &[f64],
    dim: usize,
    fs: &Wrenches<N>,
    structure: impl Fn(&[f64]) -> SMatrix<f64, N, M>,
) -> Vec<PointResult> {
    let mut hint = ActiveSet::default();
    positions
        .chunks_exact(dim)
        .map(|p| {
            let w = structure(p);
            classify(
                kind,
                &w,
                fs.all(),
                file.t_min,
                file.t_max,
                margins,
                &mut hint,
            )
        })
        .collect()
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
    use crate::platform::Spatial;

    fn at(kind: WorkspaceKind, robot: &str, p: &[f64]) -> PointResult {
        let f = RobotFile::shipped(robot).unwrap();
        let o: &[f64] = if f.kind == Kind::Planar {
            &[0.0]
        } else {
            &[1.0, 0.0, 0.0, 0.0]
        };
        let r = evaluate(&f, kind, Model::True, p, o, true, &[]).unwrap()[0];
        let quick = evaluate(&f, kind, Model::True, p, o, false, &[]).unwrap()[0];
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
        let ok = |s: f64| {
            truth
                .static_tensions(&Spatial::pose_at(&truth.home), 20.0 + s, 2000.0 - s)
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
            &[],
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
    fn a_wrench_box_is_as_feasible_as_its_worst_vertex() {
        let f = RobotFile::shipped("ipanema2").unwrap();
        let home = [0.0, 0.0, 3.5];
        let id = [1.0, 0.0, 0.0, 0.0];
        let kind = WorkspaceKind::Feasible;
        let at = |w: &[f64]| evaluate(&f, kind, Model::True, &home, &id, true, w).unwrap()[0];
        let bare = at(&[]);
        // A box of one point is a constant wrench; none at all is gravity alone.
        let zero = at(&[0.0; 12]);
        assert_eq!(bare, zero);
        // A box: its margin is the least over its vertices, each tested alone.
        let mut bx = [0.0; 12];
        bx[0] = -20.0;
        bx[1] = 20.0; // Fx
        bx[10] = -5.0;
        bx[11] = 5.0; // Mz
        let boxed = at(&bx);
        let mut worst = f64::INFINITY;
        for (fx, mz) in [(-20.0, -5.0), (-20.0, 5.0), (20.0, -5.0), (20.0, 5.0)] {
            let mut v = [0.0; 12];
            v[0] = fx;
            v[1] = fx;
            v[10] = mz;
            v[11] = mz;
            worst = worst.min(at(&v).margin);
        }
        assert!(
            boxed.inside && (boxed.margin - worst).abs() < 1e-4,
            "{boxed:?} {worst}"
        );
        assert!(boxed.margin < bare.margin);
        // Pulling down hard enough leaves the feasible set (t_max = 2000 N).
        let mut down = [0.0; 12];
        down[4] = -2e4;
        down[5] = -2e4;
        assert!(!at(&down).inside);
        for (bad, what) in [
            (vec![0.0; 5], "12"),
            (
                vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                "lo <= hi",
            ),
        ] {
            let e = evaluate(&f, kind, Model::True, &home, &id, true, &bad).unwrap_err();
            assert!(e.to_string().contains(what), "{e}");
        }
        let e = evaluate(
            &f,
            WorkspaceKind::Closure,
            Model::True,
            &home,
            &id,
            true,
            &bx,
        );
        assert!(e
            .unwrap_err()
            .to_string()
            .contains("feasible workspace only"));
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
            &[],
        );
        assert!(e.unwrap_err().to_string().contains("positions"));
        let e = evaluate(
            &f,
            WorkspaceKind::Closure,
            Model::True,
            &[0.0, 0.0, 3.5],
            &[0.0],
            true,
            &[],
        );
        assert!(e.unwrap_err().to_string().contains("orientation"));
    }
}
