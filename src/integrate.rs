//! Fixed-step classical RK4 with the control input held over each step.

use crate::dynamics::{Plant, State};
use crate::geometry::Cables;

/// One RK4 step of length `h` from time `t` with torques `u` held constant.
#[inline]
pub fn rk4_step(plant: &Plant, t: f64, s: &State, u: &Cables, h: f64) -> State {
    let k1 = plant.derivative(t, s, u);
    let k2 = plant.derivative(t + 0.5 * h, &s.add_scaled(&k1, 0.5 * h), u);
    let k3 = plant.derivative(t + 0.5 * h, &s.add_scaled(&k2, 0.5 * h), u);
    let k4 = plant.derivative(t + h, &s.add_scaled(&k3, h), u);
    State {
        x: s.x + (k1.x + (k2.x + k3.x) * 2.0 + k4.x) * (h / 6.0),
        xd: s.xd + (k1.xd + (k2.xd + k3.xd) * 2.0 + k4.xd) * (h / 6.0),
        q: s.q + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * (h / 6.0),
        qd: s.qd + (k1.qd + (k2.qd + k3.qd) * 2.0 + k4.qd) * (h / 6.0),
    }
}
