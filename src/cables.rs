//! The planar core's cable settings: a massless linear axial spring between
//! the drum and the platform, with optional viscous damping of the stretch
//! rate. The law itself is the plant's ([`crate::plant::Plant::tensions_from`]).

use crate::geometry::Cables;

/// Axial cable law. Tensions are forces in newtons, positive when pulling.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CableModel {
    /// Axial stiffness `K_i` (N/m), one per cable.
    pub stiffness: Cables,
    /// Viscous damping of the stretch rate (N s/m); zero in paper mode.
    pub damping: Cables,
    /// `false` (default): a slack cable carries nothing, `t = K max(L1 - L2, 0)`.
    /// `true`: the paper's linear spring `t = K (L1 - L2)`, which may push; the
    /// signed value is then reported (negative means compression).
    pub bilateral: bool,
}
