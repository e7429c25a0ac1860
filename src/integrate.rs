//! Fixed-step classical RK4 with the control input held over each step, for
//! either platform ([`crate::plant::rk4_step`]).

pub use crate::plant::{rk4_step, rk4_step_and_tensions};
