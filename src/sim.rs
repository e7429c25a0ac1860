//! Closed-loop simulation: zero-order-hold control every `control_dt`, RK4
//! substeps of `dt`, divergence detection, and a per-period recording.

use crate::control::{ControllerKind, PlanarController};
use crate::dynamics::{Plant, State};
use crate::error::{CdprError, Result};
use crate::geometry::{Cables, Pose};
use crate::integrate::rk4_step_and_tensions;
use crate::params::SimConfig;
use crate::trajectory::{Reference, Trajectory};

/// Why a run stopped early.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Divergence {
    /// A state entry became NaN or infinite.
    NonFinite,
    /// The platform centre left the anchors' bounding box.
    LeftWorkspace,
    /// `|phi| > pi/2`.
    Overturned,
}

impl Divergence {
    pub fn name(&self) -> &'static str {
        match self {
            Divergence::NonFinite => "non_finite_state",
            Divergence::LeftWorkspace => "left_workspace",
            Divergence::Overturned => "phi_beyond_pi_over_2",
        }
    }
}

/// Paper-mode initial state on plant `p`: platform at rest at `x = 0`, tensions
/// `t_p + alpha n` with the smallest `alpha` giving `min(t) = min_tension`, drums
/// at `q0 = -t / (K r)`. Returns the state and the holding torques `u = -r t`.
pub fn initial_state(p: &Plant, min_tension: f64) -> Result<(State, Cables)> {
    initial_state_at(p, &Pose::zeros(), min_tension)
}

/// As [`initial_state`], balanced at rest at `pose` instead of the origin: the
/// drums at `q = (L(pose) - L(0) - t / K) / r`.
pub fn initial_state_at(p: &Plant, pose: &Pose, min_tension: f64) -> Result<(State, Cables)> {
    let k = p.robot().kinematics(pose);
    let singular = || CdprError::SingularGeometry {
        name: "plant.anchors".into(),
        detail: format!(
            "cannot pretension the platform at x = {:?}",
            pose.as_slice()
        ),
    };
    // Static balance J^T t = m g (the weight) with every tension at least
    // `min_tension`; bilateral or unilateral, the cable is stretched by t / K.
    let (t, q) = p.paper_balance(&k, min_tension).ok_or_else(singular)?;
    let state = State {
        pose: *pose,
        twist: Pose::zeros(),
        q,
        qd: Cables::zeros(),
    };
    Ok((state, -t * p.robot().r))
}

/// Most RK4 steps per control period a simulation may take (the automatic step
/// reaches it near `K = 4e11` N/m at 1 kHz): a bound on the cost of a run.
pub const MAX_SUBSTEPS: usize = 2_000;

/// Largest `h * omega_max` the automatic step allows. RK4 is stable to 2.78;
/// 0.5 keeps the measured position error below 1e-6 m for K up to 1e6 N/m
/// (README, accuracy table).
pub const AUTO_H_OMEGA: f64 = 0.5;

/// Substeps per control period so that `h * omega_max <= AUTO_H_OMEGA`, with
/// `omega_max` the plant's stiffest mode at the initial state.
pub fn auto_substeps(plant: &Plant, s: &State, control_dt: f64) -> usize {
    let w = plant.stiffest_mode(s);
    ((control_dt * w / AUTO_H_OMEGA).ceil() as usize).clamp(1, 1_000_000)
}

/// One control period's sample, taken at its start.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub t: f64,
    pub state: State,
    pub reference: Pose,
    pub tension: Cables,
    /// Adaptive gains used for this sample (NaN for non-adaptive controllers).
    pub rho: Pose,
    pub u: Cables,
}

/// A whole run, one sample per control period from `t = 0` to the end.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    pub samples: Vec<Sample>,
    pub diverged: Option<Divergence>,
    /// Time reached (s): the duration, or when divergence was detected.
    pub t_end: f64,
}

/// A closed-loop simulation that can be stepped one control period at a time.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Simulation {
    pub config: SimConfig,
    pub plant: Plant,
    pub controller: PlanarController,
    pub kind: ControllerKind,
    pub trajectory: Trajectory,
    pub state: State,
    /// Control periods completed.
    period: u64,
    /// The trajectory at [`Self::time`], evaluated once per period (the
    /// controller, the RL reward and the observation all read it).
    reference: Reference,
    substeps: usize,
    bounds: (f64, f64, f64, f64),
    diverged: Option<(Divergence, f64)>,
}

impl Simulation {
    pub fn new(config: SimConfig, kind: ControllerKind, trajectory: Trajectory) -> Result<Self> {
        config.validate()?;
        let plant = Plant::from_config(&config.plant, &config.cable, &config.extras)?;
        let (state, _) = initial_state(&plant, config.init_min_tension)?;
        if !state.is_finite() {
            return Err(CdprError::invalid(
                "plant",
                "the pretensioned initial state is not finite (a parameter too large or too small)",
            ));
        }
        let substeps = config
            .substeps()
            .unwrap_or_else(|| auto_substeps(&plant, &state, config.control_dt));
        if substeps > MAX_SUBSTEPS {
            let (name, what) = match config.substeps() {
                Some(_) => ("sim.dt", format!("{} s", config.dt)),
                None => ("plant.K", "this stiffness".to_string()),
            };
            return Err(CdprError::invalid(
                name,
                format!(
                    "{what} needs {substeps} RK4 steps per {} s control period (at most \
                     {MAX_SUBSTEPS}: beyond that a simulated second costs minutes)",
                    config.control_dt
                ),
            ));
        }
        Ok(Simulation {
            controller: PlanarController::new(kind, &config.model, config.gains),
            kind,
            reference: trajectory.eval(0.0),
            trajectory,
            state,
            period: 0,
            substeps,
            bounds: config.plant.geometry.anchor_box(),
            diverged: None,
            plant,
            config,
        })
    }

    /// Start again at rest, balanced at `pose` (before the first period only:
    /// the initial-state perturbation of the RL env's `reset_noise`).
    pub fn start_at(&mut self, pose: &Pose) -> Result<()> {
        debug_assert_eq!(self.period, 0);
        self.state = initial_state_at(&self.plant, pose, self.config.init_min_tension)?.0;
        Ok(())
    }

    /// Checks a deserialised simulation as construction checks a new one (the
    /// bytes may come from anywhere): the config and the controller's gains
    /// valid, the step count bounded, the state, rho and reference finite.
    pub fn check_restored(&mut self) -> Result<()> {
        let mut c = self.config;
        c.gains = *self.controller.gains();
        c.validate()?;
        let bad = |what: &str| CdprError::invalid("pickle", format!("restored {what} is invalid"));
        // What construction derives from the config is derived again, not read.
        let fresh = Simulation::new(self.config, self.kind, self.trajectory)?;
        if self.substeps != fresh.substeps {
            return Err(bad("RK4 step count"));
        }
        self.plant = fresh.plant;
        self.bounds = fresh.bounds;
        if self.diverged.is_none() && !self.state.is_finite() {
            return Err(bad("state"));
        }
        // The controller is built afresh from the checked gains and takes
        // only its state from the bytes. (rho may sit outside bounds that the
        // env's projection changed since its last update, so only its sign
        // and finiteness are checked.)
        self.controller =
            PlanarController::restored(self.kind, &self.config.model, c.gains, &self.controller)
                .ok_or_else(|| bad("controller state"))?;
        self.trajectory.validate()?;
        let r = self.trajectory.eval(self.time());
        // The cached reference is derived data too: recomputed, not read.
        self.reference = r;
        if !(r
            .pos
            .iter()
            .chain(r.vel.iter())
            .chain(r.acc.iter())
            .all(|v| v.is_finite())
            && self.time().is_finite())
        {
            return Err(bad("reference"));
        }
        Ok(())
    }

    /// Current time (s), counted in whole periods so that it never drifts.
    pub fn time(&self) -> f64 {
        self.period as f64 * self.config.control_dt
    }

    /// RK4 steps per control period in use.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// The reference at the current time.
    pub fn reference(&self) -> &Reference {
        &self.reference
    }

    pub fn diverged(&self) -> Option<(Divergence, f64)> {
        self.diverged
    }

    fn check(&self, s: &State) -> Option<Divergence> {
        let (x0, x1, y0, y1) = self.bounds;
        if !s.is_finite() {
            Some(Divergence::NonFinite)
        } else if s.pose[0] <= x0 || s.pose[0] >= x1 || s.pose[1] <= y0 || s.pose[1] >= y1 {
            Some(Divergence::LeftWorkspace)
        } else if s.pose[2].abs() > std::f64::consts::FRAC_PI_2 {
            Some(Divergence::Overturned)
        } else {
            None
        }
    }

    /// Sample, compute the control, and integrate one period. Returns the sample
    /// taken at the start of the period. After divergence the state is frozen at
    /// its last finite value and further calls do nothing but sample.
    pub fn step(&mut self) -> Sample {
        let t = self.time();
        let reference = self.reference;
        let rho = self.controller.rho().unwrap_or(Pose::repeat(f64::NAN));
        let state = self.state;
        let (u, first) = self.control_and_integrate(t);
        // The step's first stage had the tensions at `state`, unless frozen.
        let tension = first.unwrap_or_else(|| self.plant.tensions(&state));
        Sample {
            t,
            state,
            reference: reference.pos,
            tension,
            rho,
            u,
        }
    }

    /// [`Self::step`] without the sample: the RL environments' inner loop.
    #[inline]
    pub fn advance(&mut self) {
        self.control_and_integrate(self.time());
    }

    /// The torques applied, and the tensions at the period's start state
    /// when it was integrated (not once diverged).
    #[inline]
    fn control_and_integrate(&mut self, t: f64) -> (Cables, Option<Cables>) {
        let out = self
            .controller
            .update(&self.state, &self.reference, self.config.control_dt);
        if self.diverged.is_some() {
            return (out.u, None);
        }
        let h = self.config.control_dt / self.substeps as f64;
        let mut s = self.state;
        let mut first = None;
        for j in 0..self.substeps {
            // Every stage computes its tensions; the first step's are kept.
            let (next, tension) =
                rk4_step_and_tensions(&self.plant, t + j as f64 * h, &s, &out.u, h);
            first.get_or_insert(tension);
            if let Some(why) = self.check(&next) {
                self.diverged = Some((why, t + (j + 1) as f64 * h));
                self.state = s;
                return (out.u, first);
            }
            s = next;
        }
        self.state = s;
        self.period += 1;
        self.reference = self.trajectory.eval(self.time());
        (out.u, first)
    }

    /// Run for `duration` seconds (a whole number of control periods) and record
    /// every period, plus a final sample at the end time.
    pub fn run(&mut self, duration: f64) -> Result<Recording> {
        Ok(self
            .run_until(duration, usize::MAX, || false)?
            .expect("a run that is never asked to stop completes"))
    }

    /// As [`Self::run`], asking `stop()` every `every` periods whether to give
    /// up (an interrupt from the user): `None` when it did.
    pub fn run_until(
        &mut self,
        duration: f64,
        every: usize,
        mut stop: impl FnMut() -> bool,
    ) -> Result<Option<Recording>> {
        let periods = periods_in(duration, self.config.control_dt)?;
        if periods > MAX_RECORDED_PERIODS {
            return Err(CdprError::invalid(
                "duration",
                format!(
                    "{duration} s is {periods} control periods; a recorded run keeps every period \
                     in memory ({} bytes each) and takes at most {MAX_RECORDED_PERIODS} ({} s at {} s)",
                    std::mem::size_of::<Sample>(),
                    MAX_RECORDED_PERIODS as f64 * self.config.control_dt,
                    self.config.control_dt
                ),
            ));
        }
        let mut samples = Vec::new();
        samples.try_reserve_exact(periods + 1).map_err(|_| {
            crate::record::no_room("duration", format!("{periods} control periods"))
        })?;
        let mut rec = Recording {
            samples,
            ..Default::default()
        };
        for i in 0..periods {
            if i > 0 && i % every == 0 && stop() {
                return Ok(None);
            }
            rec.samples.push(self.step());
            if let Some((why, when)) = self.diverged {
                rec.diverged = Some(why);
                rec.t_end = when;
                return Ok(Some(rec));
            }
        }
        // The last sample only reports; its control is never applied.
        let mut probe = self.clone();
        rec.samples.push(probe.step());
        rec.t_end = self.time();
        Ok(Some(rec))
    }
}

/// Longest recorded run, in control periods: 4e6 samples (about 0.9 GB; 4000 s
/// of simulated time at 1 kHz).
pub const MAX_RECORDED_PERIODS: usize = 4_000_000;

/// Number of control periods in `duration`, which must be positive and finite.
pub fn periods_in(duration: f64, control_dt: f64) -> Result<usize> {
    if !(duration > 0.0 && duration.is_finite()) {
        return Err(CdprError::invalid(
            "duration",
            format!("must be > 0 and finite, got {duration:?}"),
        ));
    }
    let n = (duration / control_dt).round();
    if !(1.0..=1e9).contains(&n) {
        return Err(CdprError::invalid(
            "duration",
            format!("{duration:?} s is not between 1 and 1e9 control periods of {control_dt:?} s"),
        ));
    }
    Ok(n as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::rk4_step;

    fn frictionless_plant(k: f64) -> Plant {
        let c = SimConfig::paper(k);
        Plant::from_config(&c.plant, &c.cable, &c.extras).unwrap()
    }

    #[test]
    fn overlong_recorded_run_is_refused_before_allocating() {
        let c = SimConfig::paper(1000.0);
        let mut sim = Simulation::new(c, ControllerKind::Composite, Trajectory::CaseA).unwrap();
        let err = sim.run(1e6).unwrap_err().to_string();
        assert!(err.contains("duration") && err.contains("at most"), "{err}");
        assert!(sim.run(0.01).is_ok());
    }

    #[test]
    fn platform_balanced_off_the_origin_stays_at_rest() {
        let p = frictionless_plant(1000.0);
        let pose = Pose::new(0.12, -0.08, 0.05);
        let (s, u) = initial_state_at(&p, &pose, 20.0).unwrap();
        assert_eq!(s.pose, pose);
        assert!((p.tensions(&s).min() - 20.0).abs() < 1e-9);
        let d = p.derivative(0.0, &s, &u);
        assert!(d.twist.norm() < 1e-10 && d.qd.norm() < 1e-10, "{d:?}");
        let (s0, _) = initial_state(&p, 20.0).unwrap();
        let (s1, _) = initial_state_at(&p, &Pose::zeros(), 20.0).unwrap();
        assert_eq!(s0.q, s1.q);
    }

    #[test]
    fn platform_stays_at_rest_under_holding_torques() {
        let p = frictionless_plant(1000.0);
        let (mut s, u) = initial_state(&p, 20.0).unwrap();
        assert!((p.tensions(&s).min() - 20.0).abs() < 1e-9);
        let d = p.derivative(0.0, &s, &u);
        assert!(d.twist.norm() < 1e-10 && d.qd.norm() < 1e-10, "{d:?}");
        for i in 0..10_000 {
            s = rk4_step(&p, i as f64 * 1e-4, &s, &u, 1e-4);
        }
        assert!(
            s.pose.norm() < 1e-10 && s.twist.norm() < 1e-9,
            "{:?}",
            s.pose
        );
    }

    #[test]
    fn energy_is_conserved_under_constant_torques() {
        for k in [1000.0, 10000.0] {
            let p = frictionless_plant(k);
            let (mut s, u) = initial_state(&p, 20.0).unwrap();
            // Perturb away from equilibrium, keeping every cable taut.
            // (Constant torques hold constant tensions only at equilibrium; the
            // platform then drifts slowly, so the kick is kept small.)
            // The static stretch is 20 N / K: scale the kick with it.
            let a = 1000.0 / k;
            s.pose += Pose::new(0.002, -0.001, 0.005) * a;
            s.twist += Pose::new(0.01, 0.005, -0.02) * a;
            s.qd += Cables::new(0.002, -0.004, 0.0, 0.003) * a;
            let e0 = p.energy(&s, &u);
            let scale = e0.abs().max(1.0);
            let mut worst: f64 = 0.0;
            for i in 0..10_000 {
                s = rk4_step(&p, i as f64 * 1e-4, &s, &u, 1e-4);
                let tmin = p.tensions(&s).min();
                assert!(tmin > 0.0, "K = {k}: a cable went slack at step {i}");
                worst = worst.max((p.energy(&s, &u) - e0).abs() / scale);
            }
            assert!(worst < 1e-6, "K = {k}: relative energy drift {worst}");
        }
    }

    #[test]
    fn damping_dissipates_energy() {
        let mut c = SimConfig::paper(1000.0);
        c.cable.damping = Cables::repeat(20.0);
        let p = Plant::from_config(&c.plant, &c.cable, &c.extras).unwrap();
        let (mut s, u) = initial_state(&p, 20.0).unwrap();
        s.twist += Pose::new(0.05, 0.0, 0.0);
        let e0 = p.energy(&s, &u);
        for i in 0..5000 {
            s = rk4_step(&p, i as f64 * 1e-4, &s, &u, 1e-4);
        }
        assert!(p.energy(&s, &u) < e0 - 1e-6);
    }

    #[test]
    fn same_inputs_give_bit_identical_runs() {
        let c = SimConfig::paper(1000.0);
        let run = || {
            let mut sim = Simulation::new(c, ControllerKind::Composite, Trajectory::CaseA).unwrap();
            sim.run(1.0).unwrap()
        };
        let (a, b) = (run(), run());
        assert_eq!(a.samples.len(), b.samples.len());
        for (x, y) in a.samples.iter().zip(&b.samples) {
            assert_eq!(x.state.to_array(), y.state.to_array());
            assert_eq!(x.u, y.u);
        }
    }

    #[test]
    fn zero_duration_is_rejected_by_name() {
        let c = SimConfig::paper(1000.0);
        let mut sim = Simulation::new(c, ControllerKind::Composite, Trajectory::CaseA).unwrap();
        let e = sim.run(0.0).unwrap_err();
        assert!(e.to_string().contains("duration"));
    }

    #[test]
    fn restored_reference_and_trajectory_are_checked_not_trusted() {
        // What the pickle fuzzer found: a cached reference read from the bytes
        // (y at 2.7e154) gave an infinite reward on the next step.
        let c = SimConfig::paper(1e4);
        let circle = Trajectory::Circle {
            centre: Pose::zeros(),
            radius: 0.1,
            period: 5.0,
            phase: 0.0,
        };
        let mut sim = Simulation::new(c, ControllerKind::Composite, circle).unwrap();
        for _ in 0..30 {
            sim.step();
        }
        let good = sim.reference;
        let mut r = sim.clone();
        r.reference.pos[1] = 2.7e154;
        r.check_restored().unwrap();
        assert_eq!(r.reference.pos, good.pos);
        let mut far = sim.clone();
        far.trajectory = Trajectory::Circle {
            centre: Pose::new(0.0, 1e154, 0.0),
            radius: 0.1,
            period: 5.0,
            phase: 0.0,
        };
        let e = far.check_restored().unwrap_err().to_string();
        assert!(e.contains("trajectory.centre"), "{e}");
    }
}
