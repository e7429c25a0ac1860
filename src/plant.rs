//! A rigid platform of either kind ([`Platform`]) on `M` elastic cables wound
//! on motor drums: the robot's description, its kinematics at a pose, the
//! mechanical state, the simulated plant and its RK4 step, written once for
//! the planar and the spatial robot.
//!
//! Units: metres, seconds, newtons, radians; frames as in [`crate::platform`].
//! Cable `i` runs from the anchor `A_i` (world) to `B_i = p + R b_i`; it
//! obeys `t = K max(L1 - L2, 0) (+ c dL/dt while taut)` with `L2 = r q + L0`,
//! and its drum `Im qdd = u + r t` (the paper's eqs. 1-2).

use nalgebra::{SMatrix, SVector};

use crate::error::{CdprError, Result};
use crate::platform::{positive_recip, Platform};
use crate::tension;

/// A robot: geometry, rigid body, drums and cables (one plant, true or
/// nominal).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct Robot<P: Platform<N>, const N: usize, const M: usize> {
    /// Anchors `A_i`, world frame (m).
    #[serde(with = "serde_big_array::BigArray")]
    pub anchors: [P::Point; M],
    /// Attachment points `b_i`, platform frame about the centre of mass (m).
    #[serde(with = "serde_big_array::BigArray")]
    pub attach: [P::Point; M],
    /// Platform mass (kg).
    pub m: f64,
    /// Platform inertia about the centre of mass, platform frame (kg m^2).
    pub inertia: P::Inertia,
    /// Drum radius (m).
    pub r: f64,
    /// Drum-side inertia per cable (kg m^2).
    pub im: SVector<f64, M>,
    /// Cable stiffness `K_i` (N/m), where `axial` is zero.
    pub stiffness: SVector<f64, M>,
    /// Axial stiffness `EA_i` (N), or 0: where positive the cable's stiffness
    /// is `EA_i / L2_i`, its unstretched length `L2_i` changing as the drum
    /// turns, and `stiffness` is not used.
    pub axial: SVector<f64, M>,
    /// Viscous damping of the stretch rate (N s/m).
    pub damping: SVector<f64, M>,
    /// `false` (default): a slack cable carries nothing, `t = K max(L1 - L2,
    /// 0)`. `true`: the paper's linear spring `t = K (L1 - L2)`, which may
    /// push (the planar core's `plant.bilateral`).
    pub bilateral: bool,
    /// Gravity (m/s^2), along `-y` (planar) or `-z` (spatial).
    pub g: f64,
    /// Home position of the centre of mass (m); the home orientation is the
    /// identity. The drum angles are zero where the cables have their
    /// geometric length at home.
    pub home: P::Point,
}

/// Kinematic quantities at one pose.
#[derive(Debug, Clone, Copy)]
pub struct Kinematics<P: Platform<N>, const N: usize, const M: usize> {
    /// Geometric lengths `L1_i = |B_i - A_i|` (m).
    pub lengths: SVector<f64, M>,
    /// Unit vectors `s_i = (B_i - A_i) / L1_i`, world frame.
    pub units: [P::Point; M],
    /// Rotated attachment vectors `e_i = R b_i`, world frame (m).
    pub arms: [P::Point; M],
    /// `dL1/dt = J twist`.
    pub jac: SMatrix<f64, M, N>,
    /// The orientation at the pose.
    pub rot: P::Rotation,
}

impl<P: Platform<N>, const N: usize, const M: usize> Kinematics<P, N, M> {
    /// `Jdot v`, [`Self::jac_dot`]`(twist) * v` by the platform's shorter
    /// way where it has one ([`Platform::jac_dot_times`]).
    #[inline(always)]
    pub fn jac_dot_times(&self, twist: &SVector<f64, N>, v: &SVector<f64, N>) -> SVector<f64, M> {
        P::jac_dot_times(self, twist, v)
    }

    /// Time derivative of the Jacobian at `twist`.
    #[inline(always)]
    pub fn jac_dot(&self, twist: &SVector<f64, N>) -> SMatrix<f64, M, N> {
        let mut jd = SMatrix::<f64, M, N>::zeros();
        for i in 0..M {
            let row = P::jac_dot_row(
                &self.rot,
                twist,
                self.lengths[i],
                &self.units[i],
                &self.arms[i],
            );
            for c in 0..N {
                jd[(i, c)] = row[c];
            }
        }
        jd
    }
}

impl<P: Platform<N>, const N: usize, const M: usize> Robot<P, N, M> {
    /// Lengths, unit vectors and Jacobian at `pose`.
    #[inline(always)]
    pub fn kinematics(&self, pose: &P::Pose) -> Kinematics<P, N, M> {
        let rot = P::rotation(pose);
        let p = P::position(pose);
        let mut lengths = SVector::<f64, M>::zeros();
        let mut units = self.anchors;
        let mut arms = self.anchors;
        let mut jac = SMatrix::<f64, M, N>::zeros();
        for i in 0..M {
            let (l, s, e, row) = P::cable(&p, &rot, &self.anchors[i], &self.attach[i]);
            lengths[i] = l;
            units[i] = s;
            arms[i] = e;
            for c in 0..N {
                jac[(i, c)] = row[c];
            }
        }
        Kinematics {
            lengths,
            units,
            arms,
            jac,
            rot,
        }
    }

    /// The weight `m g` as a wrench: tensions `t` hold the platform at rest
    /// where `J^T t` equals it.
    pub fn gravity_wrench(&self) -> SVector<f64, N> {
        P::weight(self.m, self.g)
    }

    /// Minimum 2-norm tensions with every tension in `[t_min, t_max]` that hold
    /// the platform at rest at `pose`; an error when the pose is singular
    /// or no such tensions exist (not in wrench-feasible equilibrium).
    pub fn static_tensions(
        &self,
        pose: &P::Pose,
        t_min: f64,
        t_max: f64,
    ) -> Result<SVector<f64, M>> {
        let k = self.kinematics(pose);
        let p = P::position(pose);
        let at = || (0..P::POINT_DIM).map(|i| p[i]).collect::<Vec<f64>>();
        let d = tension::min_norm(
            &k.jac.transpose(),
            &self.gravity_wrench(),
            &SVector::repeat(t_min),
            &SVector::repeat(t_max),
        )
        .map_err(|e| match e {
            tension::TensionError::Singular => CdprError::SingularGeometry {
                name: "pose".into(),
                detail: format!(
                    "the cables do not span every wrench direction at p = {:?}",
                    at()
                ),
            },
            tension::TensionError::Unbounded => {
                CdprError::invalid("t_max", "the tension distribution needs finite limits")
            }
            tension::TensionError::Redundancy => CdprError::invalid(
                "cables",
                format!(
                    "{M} cables for {N} DOF: more cables than DOF, at most {}",
                    tension::MAX_CABLES
                ),
            ),
        })?;
        if !d.feasible {
            return Err(CdprError::SingularGeometry {
                name: "pose".into(),
                detail: format!(
                    "no tensions in [{t_min}, {t_max}] N hold the platform at p = {:?}",
                    at()
                ),
            });
        }
        Ok(d.tensions)
    }
}

/// Mechanical state: the pose, the twist, drum angles `q` (rad) and rates
/// `qd` (rad/s). In a state derivative `pose` holds the pose's rate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct State<P: Platform<N>, const N: usize, const M: usize> {
    pub pose: P::Pose,
    pub twist: SVector<f64, N>,
    pub q: SVector<f64, M>,
    pub qd: SVector<f64, M>,
}

impl<P: Platform<N>, const N: usize, const M: usize> State<P, N, M> {
    /// `self + h * d`, the RK4 stage update.
    #[inline]
    pub fn add_scaled(&self, d: &Self, h: f64) -> Self {
        State {
            pose: P::add_scaled(&self.pose, &d.pose, h),
            twist: self.twist + d.twist * h,
            q: self.q + d.q * h,
            qd: self.qd + d.qd * h,
        }
    }

    /// Every entry finite. One sum carries any NaN or infinity (and overflows
    /// only for states far beyond any divergence bound), so this is one test.
    #[inline]
    pub fn is_finite(&self) -> bool {
        (P::pose_sum(&self.pose) + self.twist.sum() + self.q.sum() + self.qd.sum()).is_finite()
    }
}

/// Effects a true plant may have beyond the cables and gravity, in the
/// platform's wrench coordinates; zero by default (the paper's eq. 1 terms
/// `Fd xd + Fs(xd) + Td` on its left-hand side).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Extras<const N: usize> {
    /// Viscous friction `Fd` per axis (N s/m, N m s).
    pub fd: SVector<f64, N>,
    /// Coulomb friction level `Fs` per axis, smoothed as `Fs tanh(xd / v_s)`.
    pub fs: SVector<f64, N>,
    /// Smoothing speed `v_s` of the Coulomb friction (m/s or rad/s).
    pub fs_vel: f64,
    /// Constant part of the disturbance wrench `Td`.
    pub td: SVector<f64, N>,
    /// Amplitude of its sinusoidal part.
    pub td_amp: SVector<f64, N>,
    /// Frequency of its sinusoidal part (Hz).
    pub td_freq: f64,
}

impl<const N: usize> Default for Extras<N> {
    fn default() -> Self {
        Extras {
            fd: SVector::zeros(),
            fs: SVector::zeros(),
            fs_vel: 1e-3,
            td: SVector::zeros(),
            td_amp: SVector::zeros(),
            td_freq: 0.0,
        }
    }
}

impl<const N: usize> Extras<N> {
    /// `Td(t) = td + td_amp sin(2 pi td_freq t)`.
    pub fn disturbance(&self, t: f64) -> SVector<f64, N> {
        self.td + self.td_amp * (2.0 * std::f64::consts::PI * self.td_freq * t).sin()
    }
}

/// The simulated plant: a robot plus the cable lengths at home (the zero of the
/// drum angles).
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
#[serde(bound = "")]
pub struct Plant<P: Platform<N>, const N: usize, const M: usize> {
    robot: Robot<P, N, M>,
    l0: SVector<f64, M>,
    /// `1/m`, the inverse inertia and `1/Im`: the derivative multiplies
    /// rather than divides.
    inv_m: f64,
    inv_inertia: P::Inertia,
    inv_im: SVector<f64, M>,
    extras: Extras<N>,
    // Which terms are nonzero, so that the derivative skips the rest.
    damped: bool,
    axial: bool,
    frictional: bool,
    coulomb: bool,
    disturbed: bool,
    /// The anchors' bounding box `(lo, hi)`: where the centre of mass must stay.
    anchor_box: (P::Point, P::Point),
    /// A constant external wrench on the platform: world force (N) and world
    /// moment (N m) about the centre of mass; `None` unless set.
    external: Option<SVector<f64, N>>,
}

/// [`Plant::divergence`]'s name for a state with a NaN or infinite entry.
pub const NON_FINITE: &str = "non_finite";

impl<P: Platform<N>, const N: usize, const M: usize> Plant<P, N, M> {
    pub fn new(robot: Robot<P, N, M>) -> Result<Self> {
        Self::with_extras(robot, Extras::default())
    }

    /// A plant with friction and a disturbance wrench.
    pub fn with_extras(robot: Robot<P, N, M>, extras: Extras<N>) -> Result<Self> {
        let inv_inertia = P::invert(&robot.inertia).ok_or_else(|| {
            CdprError::invalid("inertia", "the platform inertia must be invertible")
        })?;
        let refuse = |name: &str, got: String| {
            CdprError::invalid(
                name,
                format!("must be positive with a finite inverse, got {got}"),
            )
        };
        let inv_m =
            positive_recip(robot.m).ok_or_else(|| refuse("mass", format!("{:?}", robot.m)))?;
        let mut inv_im = SVector::<f64, M>::zeros();
        for i in 0..M {
            inv_im[i] = positive_recip(robot.im[i]).ok_or_else(|| {
                refuse(
                    "drum_inertia",
                    format!("{:?} for cable {}", robot.im[i], i + 1),
                )
            })?;
        }
        let l0 = robot.kinematics(&P::pose_at(&robot.home)).lengths;
        let nonzero = |v: &SVector<f64, N>| v.iter().any(|&x| x != 0.0);
        Ok(Plant {
            robot,
            l0,
            inv_m,
            inv_inertia,
            inv_im,
            extras,
            damped: robot.damping.iter().any(|&c| c != 0.0),
            axial: robot.axial.iter().any(|&a| a > 0.0),
            frictional: nonzero(&extras.fd),
            coulomb: nonzero(&extras.fs),
            disturbed: nonzero(&extras.td) || nonzero(&extras.td_amp),
            anchor_box: P::bounds(&robot.anchors),
            external: None,
        })
    }

    pub fn extras(&self) -> &Extras<N> {
        &self.extras
    }

    /// The anchors' bounding box `(lo, hi)`, where the centre of mass must stay.
    pub fn anchor_box(&self) -> &(P::Point, P::Point) {
        &self.anchor_box
    }

    /// Apply a constant external wrench `[f (N), m (N m)]`, both in the world
    /// frame (the moment about the centre of mass).
    pub fn set_external(&mut self, w: SVector<f64, N>) {
        self.external = (w != SVector::<f64, N>::zeros()).then_some(w);
    }

    /// Why state `s` counts as diverged (docs/spatial_mode.md), if it does:
    /// `non_finite`, `left_workspace` (the centre of mass outside the
    /// anchors' bounding box) or `rotation_beyond_pi_over_2` (from home).
    pub fn divergence(&self, s: &State<P, N, M>) -> Option<&'static str> {
        let (lo, hi) = &self.anchor_box;
        let p = P::position(&s.pose);
        if !s.is_finite() {
            Some(NON_FINITE)
        } else if (0..P::POINT_DIM).any(|i| p[i] < lo[i] || p[i] > hi[i]) {
            Some("left_workspace")
        } else if P::overturned(&s.pose) {
            Some("rotation_beyond_pi_over_2")
        } else {
            None
        }
    }

    pub fn robot(&self) -> &Robot<P, N, M> {
        &self.robot
    }

    /// The inverse of the platform inertia.
    pub fn inv_inertia(&self) -> &P::Inertia {
        &self.inv_inertia
    }

    /// Cable lengths at the home pose (m).
    pub fn rest_lengths(&self) -> &SVector<f64, M> {
        &self.l0
    }

    /// Stretch `L1 - L2` (m) and its rate (m/s).
    #[inline]
    pub fn stretch(
        &self,
        k: &Kinematics<P, N, M>,
        s: &State<P, N, M>,
    ) -> (SVector<f64, M>, SVector<f64, M>) {
        let r = self.robot.r;
        (k.lengths - (s.q * r + self.l0), k.jac * s.twist - s.qd * r)
    }

    /// Each cable's stiffness (N/m) at drum angles `q`: `K_i`, or
    /// `EA_i / L2_i` for a cable given by its axial stiffness.
    #[inline]
    pub fn stiffness_at(&self, q: &SVector<f64, M>) -> SVector<f64, M> {
        let p = &self.robot;
        if !self.axial {
            return p.stiffness;
        }
        SVector::from_fn(|i, _| {
            if p.axial[i] > 0.0 {
                // A cable paid out to (almost) nothing: the divergence check
                // ends such runs; here only a finite number matters.
                p.axial[i] / (p.r * q[i] + self.l0[i]).max(1e-6)
            } else {
                p.stiffness[i]
            }
        })
    }

    /// Tensions (N): `K e + c ed` for a taut cable (never pushing), 0 when
    /// slack (signed, both ways, for a bilateral spring); `kq` from
    /// [`Self::stiffness_at`].
    #[inline]
    pub fn tensions_from(
        &self,
        e: &SVector<f64, M>,
        ed: &SVector<f64, M>,
        kq: &SVector<f64, M>,
    ) -> SVector<f64, M> {
        let c = &self.robot.damping;
        if self.robot.bilateral {
            return crate::small::vector_of(|i| kq[i] * e[i] + c[i] * ed[i]);
        }
        // Computed for every cable, then chosen: a select, which vectorises
        // where a branch per cable did not.
        crate::small::vector_of(|i| {
            let taut = (kq[i] * e[i] + c[i] * ed[i]).max(0.0);
            if e[i] > 0.0 {
                taut
            } else {
                0.0
            }
        })
    }

    // Always inlined: the env's AVX2 step calls it every period.
    #[inline(always)]
    pub fn tensions(&self, s: &State<P, N, M>) -> SVector<f64, M> {
        let k = self.robot.kinematics(&s.pose);
        let (e, ed) = self.stretch(&k, s);
        self.tensions_from(&e, &ed, &self.stiffness_at(&s.q))
    }

    /// Time derivative of the state at time `t` (s) under drum torques `u`
    /// (N m).
    #[inline]
    pub fn derivative(&self, t: f64, s: &State<P, N, M>, u: &SVector<f64, M>) -> State<P, N, M> {
        self.derivative_and_tensions(t, s, u).0
    }

    /// [`Self::derivative`] and the tensions at `s` it computes on the way,
    /// the same as [`Self::tensions`]`(s)` to the bit.
    #[inline]
    pub fn derivative_and_tensions(
        &self,
        t: f64,
        s: &State<P, N, M>,
        u: &SVector<f64, M>,
    ) -> (State<P, N, M>, SVector<f64, M>) {
        #[cfg(target_arch = "x86_64")]
        if crate::simd::wide::<N>() {
            // SAFETY: the CPU has AVX2 and FMA (detected at run time).
            return unsafe { self.derivative_and_tensions_avx2(t, s, u) };
        }
        self.derivative_and_tensions_of(t, s, u)
    }

    /// [`Self::derivative_and_tensions`] compiled for AVX2 ([`crate::simd`]).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn derivative_and_tensions_avx2(
        &self,
        t: f64,
        s: &State<P, N, M>,
        u: &SVector<f64, M>,
    ) -> (State<P, N, M>, SVector<f64, M>) {
        self.derivative_and_tensions_of(t, s, u)
    }

    #[inline(always)]
    fn derivative_and_tensions_of(
        &self,
        t: f64,
        s: &State<P, N, M>,
        u: &SVector<f64, M>,
    ) -> (State<P, N, M>, SVector<f64, M>) {
        let p = &self.robot;
        let k = p.kinematics(&s.pose);
        let r = p.r;
        let e = k.lengths - (s.q * r + self.l0);
        let kq = self.stiffness_at(&s.q);
        // The stretch rate only matters to damped cables; skipping it (and the
        // friction and disturbance terms when they are zero) is most of the cost.
        let tension = if self.damped {
            self.tensions_from(&e, &(k.jac * s.twist - s.qd * r), &kq)
        } else {
            self.tensions_from(&e, &SVector::zeros(), &kq)
        };
        // Cable forces pull B_i towards A_i: -J^T t.
        let mut wrench = -(k.jac.transpose() * tension) + P::weight(p.m, p.g);
        let ex = &self.extras;
        if self.frictional {
            wrench -= ex.fd.component_mul(&s.twist);
        }
        if self.coulomb {
            wrench -= SVector::<f64, N>::from_fn(|i, _| ex.fs[i] * (s.twist[i] / ex.fs_vel).tanh());
        }
        if self.disturbed {
            wrench -= ex.disturbance(t);
        }
        if let Some(w) = &self.external {
            wrench += P::external_wrench(&k.rot, w);
        }
        let rate = State {
            pose: P::pose_rate(&s.pose, &s.twist),
            twist: P::acceleration(self.inv_m, &p.inertia, &self.inv_inertia, &s.twist, &wrench),
            q: s.qd,
            qd: (u + tension * r).component_mul(&self.inv_im),
        };
        (rate, tension)
    }

    /// Largest natural frequency (rad/s) of the plant linearised at `s` with
    /// every cable taut (platform and drums on the cable springs, the
    /// tensions' geometric stiffness left out): the square root of the largest
    /// eigenvalue of `K^1/2 (J Mp^-1 J^T + r^2 Im^-1) K^1/2`, which has the
    /// nonzero eigenvalues of the full `(N + M)`-dimensional problem; by power
    /// iteration (60 steps, started from all ones).
    pub fn stiffest_mode(&self, s: &State<P, N, M>) -> f64 {
        let p = &self.robot;
        let k = p.kinematics(&s.pose);
        let minv = P::inverse_mass(p.m, &self.inv_inertia);
        let sk = self.stiffness_at(&s.q).map(f64::sqrt);
        let mut a = k.jac * minv * k.jac.transpose();
        for i in 0..M {
            a[(i, i)] += p.r * p.r / p.im[i];
        }
        let a = SMatrix::<f64, M, M>::from_fn(|i, j| sk[i] * a[(i, j)] * sk[j]);
        let mut v = SVector::<f64, M>::repeat(1.0);
        let mut lam = 0.0;
        for _ in 0..60 {
            let w = a * v;
            lam = w.norm();
            if lam == 0.0 {
                break;
            }
            v = w / lam;
        }
        lam.sqrt()
    }

    /// Mechanical energy minus the work potential of constant torques `u` (J);
    /// conserved for an undamped plant under constant `u` with constant
    /// cable stiffness. (With an axial stiffness, `EA / (2 L2) e^2` is the
    /// spring's energy but the drum feels the tension `t`, not `-dV/dL2 = t +
    /// t^2 / (2 EA)`, as in the usual cable-robot model: conserved to the
    /// order of the strain only.)
    pub fn energy(&self, s: &State<P, N, M>, u: &SVector<f64, M>) -> f64 {
        let p = &self.robot;
        let k = p.kinematics(&s.pose);
        let (e, _) = self.stretch(&k, s);
        let kq = self.stiffness_at(&s.q);
        let stretched = |e: f64| if p.bilateral { e } else { e.max(0.0) };
        let spring: f64 = (0..M).map(|i| 0.5 * kq[i] * stretched(e[i]).powi(2)).sum();
        P::kinetic_energy(p.m, &p.inertia, &s.twist)
            + p.m * p.g * P::height(&s.pose)
            + 0.5 * p.im.component_mul(&s.qd).dot(&s.qd)
            + spring
            - u.dot(&s.q)
    }

    /// At rest at `pose`, drums at the angles that hold it there with the
    /// minimum-norm tensions of at least `t_min`, and the torques that keep
    /// the drums still: an exact equilibrium of [`Self::derivative`].
    pub fn equilibrium(
        &self,
        pose: &P::Pose,
        t_min: f64,
    ) -> Result<(State<P, N, M>, SVector<f64, M>)> {
        let rb = &self.robot;
        let pose = P::normalized(pose);
        let t = rb.static_tensions(&pose, t_min, f64::INFINITY)?;
        let k = rb.kinematics(&pose);
        // One degree of redundancy and linear cables: paper mode's state in
        // its order of operations, so that a planar file's run starts where
        // paper mode's does to the bit.
        let (t, q) = self.paper_balance(&k, t_min).unwrap_or_else(|| {
            // t = K (L1 - L2), L2 = r q + L0  =>  L2 = L1 - t / K; with an
            // axial stiffness t = EA (L1 - L2) / L2  =>  L2 = L1 EA / (EA + t).
            let l2 = SVector::<f64, M>::from_fn(|i, _| {
                if rb.axial[i] > 0.0 {
                    k.lengths[i] * rb.axial[i] / (rb.axial[i] + t[i])
                } else {
                    k.lengths[i] - t[i] / rb.stiffness[i]
                }
            });
            (t, (l2 - self.l0) / rb.r)
        });
        let s = State {
            pose,
            twist: SVector::zeros(),
            q,
            qd: SVector::zeros(),
        };
        Ok((s, -t * rb.r))
    }

    /// The rest tensions and drum angles of paper mode's initial state for
    /// one degree of redundancy, where every cable is linear: `t = t_p +
    /// alpha n` with `t_p = J (J^T J)^-1 W`, `n` the unit null vector and
    /// `alpha` the smallest shift that takes every tension to `t_min`, and
    /// `q = (L1 - L0) / r - t / (K r)`. `None` elsewhere (more redundancy,
    /// an axial stiffness, a null vector of mixed signs).
    pub(crate) fn paper_balance(
        &self,
        k: &Kinematics<P, N, M>,
        t_min: f64,
    ) -> Option<(SVector<f64, M>, SVector<f64, M>)> {
        let rb = &self.robot;
        if rb.axial.iter().any(|&a| a > 0.0) {
            return None;
        }
        let n = crate::tension::null_vector(&k.jac).filter(|n| n.iter().all(|&v| v > 0.0))?;
        let inv = (k.jac.transpose() * k.jac).try_inverse()?;
        let tp = k.jac * (inv * rb.gravity_wrench());
        let alpha = (0..M)
            .map(|i| (t_min - tp[i]) / n[i])
            .fold(f64::NEG_INFINITY, f64::max);
        let t = tp + n * alpha;
        let q = (k.lengths - self.l0) / rb.r - t.component_div(&(rb.stiffness * rb.r));
        Some((t, q))
    }
}

/// One RK4 step of length `h` from time `t` under torques `u` held constant,
/// the pose kept on its manifold (the quaternion renormalised after the
/// step).
#[inline]
pub fn rk4_step<P: Platform<N>, const N: usize, const M: usize>(
    plant: &Plant<P, N, M>,
    t: f64,
    s: &State<P, N, M>,
    u: &SVector<f64, M>,
    h: f64,
) -> State<P, N, M> {
    rk4_step_and_tensions(plant, t, s, u, h).0
}

/// [`rk4_step`] and the tensions at `s` (N), from its first stage: a
/// recorder's sample of the step's start without a second evaluation.
#[inline]
pub fn rk4_step_and_tensions<P: Platform<N>, const N: usize, const M: usize>(
    plant: &Plant<P, N, M>,
    t: f64,
    s: &State<P, N, M>,
    u: &SVector<f64, M>,
    h: f64,
) -> (State<P, N, M>, SVector<f64, M>) {
    #[cfg(target_arch = "x86_64")]
    if crate::simd::wide::<N>() {
        // SAFETY: the CPU has AVX2 and FMA (detected at run time).
        return unsafe { rk4_step_and_tensions_avx2(plant, t, s, u, h) };
    }
    rk4_of(plant, t, s, u, h)
}

/// [`rk4_step_and_tensions`] compiled for AVX2 ([`crate::simd`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rk4_step_and_tensions_avx2<P: Platform<N>, const N: usize, const M: usize>(
    plant: &Plant<P, N, M>,
    t: f64,
    s: &State<P, N, M>,
    u: &SVector<f64, M>,
    h: f64,
) -> (State<P, N, M>, SVector<f64, M>) {
    rk4_of(plant, t, s, u, h)
}

/// The RK4 step, which also returns the tensions: its four stages inlined
/// into the one function that calls it, so that no stage's state passes
/// through memory on a call (with four calls of a closure a Case S run took
/// 21.6 to 22.1 against 20.5 to 20.9 ms, `cargo bench --bench micro`).
#[inline(always)]
fn rk4_of<P: Platform<N>, const N: usize, const M: usize>(
    plant: &Plant<P, N, M>,
    t: f64,
    s: &State<P, N, M>,
    u: &SVector<f64, M>,
    h: f64,
) -> (State<P, N, M>, SVector<f64, M>) {
    // The derivative's body called directly, not through a closure: a
    // closure written here would be compiled for the baseline CPU unless it
    // were inlined into the AVX2 copy (crate::simd).
    let (k1, tension) = plant.derivative_and_tensions_of(t, s, u);
    let k2 = plant
        .derivative_and_tensions_of(t + 0.5 * h, &s.add_scaled(&k1, 0.5 * h), u)
        .0;
    let k3 = plant
        .derivative_and_tensions_of(t + 0.5 * h, &s.add_scaled(&k2, 0.5 * h), u)
        .0;
    let k4 = plant
        .derivative_and_tensions_of(t + h, &s.add_scaled(&k3, h), u)
        .0;
    let c = h / 6.0;
    let next = State {
        pose: P::rk4_combine(&s.pose, [&k1.pose, &k2.pose, &k3.pose, &k4.pose], c),
        twist: s.twist + (k1.twist + (k2.twist + k3.twist) * 2.0 + k4.twist) * c,
        q: s.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * c,
        qd: s.qd + (k1.qd + (k2.qd + k3.qd) * 2.0 + k4.qd) * c,
    };
    (next, tension)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::platform::Planar;
    use nalgebra::{Vector2, Vector3};

    /// A planar robot on six cables: anchors on a 2.4 m by 2 m frame (four
    /// corners and the middle of the top and bottom edges), attachment
    /// points on a 0.3 m by 0.1 m platform.
    fn six() -> Robot<Planar, 3, 6> {
        let a = |x, y| Vector2::new(x, y);
        Robot {
            anchors: [
                a(-1.2, -1.0),
                a(0.0, -1.0),
                a(1.2, -1.0),
                a(1.2, 1.0),
                a(0.0, 1.0),
                a(-1.2, 1.0),
            ],
            attach: [
                a(-0.15, -0.05),
                a(0.0, -0.05),
                a(0.15, -0.05),
                a(0.15, 0.05),
                a(0.0, 0.05),
                a(-0.15, 0.05),
            ],
            m: 3.0,
            inertia: 0.04,
            r: 0.035,
            im: SVector::from_fn(|i, _| 0.6 + 0.02 * i as f64),
            stiffness: SVector::repeat(1e4),
            axial: SVector::zeros(),
            damping: SVector::zeros(),
            bilateral: false,
            g: 9.81,
            home: Vector2::zeros(),
        }
    }

    #[test]
    fn a_mass_or_inertia_whose_inverse_overflows_is_refused() {
        // Positive and finite, but 1 / x is infinite: the first step would
        // be NaN. Each is named; the robots as given are accepted.
        let tiny = f64::from_bits(1); // 5e-324
        assert!(Plant::new(six()).is_ok());
        type Set = fn(&mut Robot<Planar, 3, 6>, f64);
        let cases: [(&str, Set); 3] = [
            ("'mass'", |r, v| r.m = v),
            ("'inertia'", |r, v| r.inertia = v),
            ("'drum_inertia'", |r, v| r.im[4] = v),
        ];
        for (name, set) in cases {
            let mut r = six();
            set(&mut r, tiny);
            let e = Plant::new(r).unwrap_err().to_string();
            assert!(e.contains(name), "{e}");
        }
        let (mut truth, _) = crate::robot_file::ipanema2();
        assert!(Plant::new(truth).is_ok());
        truth.inertia[(0, 0)] = tiny;
        let e = Plant::new(truth).unwrap_err().to_string();
        assert!(e.contains("'inertia'"), "{e}");
    }

    #[test]
    fn planar_jacobian_and_its_derivative_match_finite_differences() {
        let r = six();
        let x = Vector3::new(0.2, -0.15, 0.3);
        let xd = Vector3::new(0.4, -0.3, 0.7);
        let k = r.kinematics(&x);
        let h = 1e-6;
        let at = |s: f64| r.kinematics(&(x + xd * (s * h)));
        let rate = (at(1.0).lengths - at(-1.0).lengths) / (2.0 * h);
        assert!((rate - k.jac * xd).amax() < 1e-8);
        let jd = (at(1.0).jac - at(-1.0).jac) / (2.0 * h);
        assert!((jd - k.jac_dot(&xd)).amax() < 1e-7);
    }

    #[test]
    fn the_paper_plants_friction_and_disturbance_enter_as_eq_1_says() {
        // M xdd + G + Fd xd + Fs tanh(xd / v_s) + Td(t) = J^T z on the
        // paper's robot: the derivative with the terms, less the one
        // without, is minus their sum over the mass.
        use crate::params::SimConfig;
        let mut c = SimConfig::paper(1e4);
        let bare = Plant::from_config(&c.plant, &c.cable, &c.extras).unwrap();
        c.plant.fd = Vector3::new(2.0, 3.0, 0.1);
        c.extras.fs = Vector3::new(1.5, 0.5, 0.05);
        c.extras.td = Vector3::new(0.3, -0.2, 0.01);
        c.extras.td_amp = Vector3::new(0.5, 0.0, 0.02);
        c.extras.td_freq = 2.0;
        let full = Plant::from_config(&c.plant, &c.cable, &c.extras).unwrap();
        let (mut s, u) = crate::sim::initial_state(&bare, 20.0).unwrap();
        s.twist = Vector3::new(0.1, -0.2, 0.3);
        let t = 0.1;
        let d = full.derivative(t, &s, &u).twist - bare.derivative(t, &s, &u).twist;
        let e = &c.extras;
        let terms = c.plant.fd.component_mul(&s.twist)
            + Vector3::from_fn(|i, _| e.fs[i] * (s.twist[i] / e.fs_vel).tanh())
            + e.td
            + e.td_amp * (2.0 * std::f64::consts::PI * 2.0 * t).sin();
        let want = -terms.component_div(&Vector3::new(c.plant.m, c.plant.m, c.plant.iz));
        assert!((d - want).amax() < 1e-12, "{d} {want}");
        // The drums feel none of it.
        assert_eq!(full.derivative(t, &s, &u).qd, bare.derivative(t, &s, &u).qd);
    }

    #[test]
    fn slack_cables_carry_nothing_and_a_bilateral_spring_pushes() {
        let mut r = six();
        r.damping = SVector::repeat(5.0);
        let plant = Plant::new(r).unwrap();
        let (mut s, _) = plant.equilibrium(&Vector3::zeros(), 50.0).unwrap();
        s.q[0] += 0.02 / r.r; // 2 cm paid out: slack
        s.qd[1] = -100.0; // reeling in fast: damping may not make it push
        let t = plant.tensions(&s);
        assert_eq!(t[0], 0.0);
        assert!(t[2] > 0.0);
        r.bilateral = true;
        let spring = Plant::new(r).unwrap();
        let (e, ed) = spring.stretch(&r.kinematics(&s.pose), &s);
        let t = spring.tensions(&s);
        assert!(t[0] < 0.0, "{t}");
        assert!((t[0] - (1e4 * e[0] + 5.0 * ed[0])).abs() < 1e-9);
        // Its energy counts the compression too.
        let u = SVector::zeros();
        assert!(spring.energy(&s, &u) > plant.energy(&s, &u));
    }

    #[test]
    fn six_cable_planar_rest_is_an_equilibrium_and_energy_is_conserved() {
        let r = six();
        let plant = Plant::new(r).unwrap();
        let (s0, u) = plant.equilibrium(&Vector3::zeros(), 50.0).unwrap();
        assert!(plant.tensions(&s0).min() >= 50.0 - 1e-9);
        let d = plant.derivative(0.0, &s0, &u);
        assert!(d.twist.amax() < 1e-9 && d.qd.amax() < 1e-9, "{d:?}");
        let mut s = s0;
        s.pose += Vector3::new(0.002, -0.001, 0.004);
        s.twist = Vector3::new(0.01, 0.02, -0.03);
        let e0 = plant.energy(&s, &u);
        let moving = (e0 - plant.energy(&s0, &u)).abs();
        let mut worst = 0.0f64;
        for _ in 0..20_000 {
            s = rk4_step(&plant, 0.0, &s, &u, 5e-5);
            worst = worst.max((plant.energy(&s, &u) - e0).abs());
            assert!(plant.tensions(&s).min() > 0.0, "a cable went slack");
        }
        assert!(worst < 1e-6 * moving, "{worst} of {moving}");
        assert!(plant.divergence(&s).is_none());
        // Far outside the frame and turned over: both reasons, by name.
        s.pose = Vector3::new(2.0, 0.0, 0.0);
        assert_eq!(plant.divergence(&s), Some("left_workspace"));
        s.pose = Vector3::new(0.0, 0.0, 1.7);
        assert_eq!(plant.divergence(&s), Some("rotation_beyond_pi_over_2"));
    }
}
