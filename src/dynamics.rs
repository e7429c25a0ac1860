//! The planar core's plant: the paper's robot (eqs. 1-2),
//! `M xdd + G + Fd xd + Fs(xd) + Td = J^T z`, `Im qdd + r z = u`, with
//! `z = -t`, `t` the cable tensions and `L2 = r q + L0`, as the instance of
//! the generic [`crate::plant`] on the [`Planar`] platform with four cables.
//! The state's pose is `x = [x, y, phi]` and its twist `xd`.

use crate::cables::CableModel;
use crate::error::Result;
use crate::params::{PlantExtras, RobotParams};
use crate::plant::{self, Extras, Robot};
use crate::platform::Planar;

/// The simulated (true) planar robot.
pub type Plant = plant::Plant<Planar, 3, 4>;
/// Mechanical state: pose `x`, its rate, drum angles `q` (rad) and rates.
pub type State = plant::State<Planar, 3, 4>;

/// The planar core's robot parameters as the generic robot, its cables
/// without stiffness or damping (the controller's model reads neither; the
/// true plant sets them from its cable law).
pub fn planar_robot(p: &RobotParams) -> Robot<Planar, 3, 4> {
    let g = &p.geometry;
    Robot {
        anchors: g.anchors,
        attach: g.attach,
        m: p.m,
        inertia: p.iz,
        r: p.r,
        im: p.im,
        stiffness: nalgebra::SVector::zeros(),
        axial: nalgebra::SVector::zeros(),
        damping: nalgebra::SVector::zeros(),
        bilateral: false,
        g: p.g,
        home: nalgebra::Vector2::zeros(),
    }
}

impl plant::Plant<Planar, 3, 4> {
    /// The true plant of a run configuration: its robot, cable law and the
    /// friction and disturbance only the true plant has. The drum angles are
    /// zero at `x = 0`.
    pub fn from_config(
        robot: &RobotParams,
        cable: &CableModel,
        extras: &PlantExtras,
    ) -> Result<Self> {
        Plant::with_extras(
            Robot {
                stiffness: cable.stiffness,
                damping: cable.damping,
                bilateral: cable.bilateral,
                ..planar_robot(robot)
            },
            Extras {
                fd: robot.fd,
                fs: extras.fs,
                fs_vel: extras.fs_vel,
                td: extras.td,
                td_amp: extras.td_amp,
                td_freq: extras.td_freq,
            },
        )
    }
}

impl plant::State<Planar, 3, 4> {
    /// Flat `[x, y, phi, xd, yd, phid, q1..q4, qd1..qd4]`.
    pub fn to_array(&self) -> [f64; 14] {
        let mut a = [0.0; 14];
        a[0..3].copy_from_slice(self.pose.as_slice());
        a[3..6].copy_from_slice(self.twist.as_slice());
        a[6..10].copy_from_slice(self.q.as_slice());
        a[10..14].copy_from_slice(self.qd.as_slice());
        a
    }
}
