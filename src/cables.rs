//! Elastic cable model: a massless linear axial spring between the drum and the
//! platform, with optional viscous damping of the stretch rate.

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

impl CableModel {
    /// Tensions (N) from the stretch `e = L1 - L2` (m) and its rate (m/s).
    #[inline]
    pub fn tensions(&self, stretch: &Cables, stretch_rate: &Cables) -> Cables {
        Cables::from_fn(|i, _| {
            let t = self.stiffness[i] * stretch[i] + self.damping[i] * stretch_rate[i];
            if self.bilateral {
                t
            } else if stretch[i] > 0.0 {
                // A taut cable cannot push even while it shortens fast.
                t.max(0.0)
            } else {
                0.0
            }
        })
    }

    /// Elastic energy stored in the cables (J). Damping stores nothing.
    pub fn energy(&self, stretch: &Cables) -> f64 {
        (0..4)
            .map(|i| {
                let e = if self.bilateral {
                    stretch[i]
                } else {
                    stretch[i].max(0.0)
                };
                0.5 * self.stiffness[i] * e * e
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slack_cables_carry_no_force() {
        let c = CableModel {
            stiffness: Cables::repeat(1000.0),
            damping: Cables::repeat(5.0),
            bilateral: false,
        };
        let t = c.tensions(
            &Cables::new(-0.01, 0.0, 0.02, 1e-4),
            &Cables::new(-1.0, 3.0, 0.0, -1.0),
        );
        assert_eq!(t[0], 0.0);
        assert_eq!(t[1], 0.0);
        assert!((t[2] - 20.0).abs() < 1e-12);
        assert_eq!(t[3], 0.0, "damping may not make a taut cable push");
    }

    #[test]
    fn bilateral_spring_is_linear() {
        let c = CableModel {
            stiffness: Cables::repeat(1000.0),
            damping: Cables::zeros(),
            bilateral: true,
        };
        let t = c.tensions(&Cables::new(-0.01, 0.0, 0.02, 0.0), &Cables::zeros());
        assert!((t[0] + 10.0).abs() < 1e-12);
        assert!((c.energy(&Cables::new(-0.01, 0.0, 0.0, 0.0)) - 0.05).abs() < 1e-12);
    }
}
