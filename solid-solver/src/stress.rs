//! Per-particle stress (bond virial) and von Mises stress (SPEC §2):
//!
//! σ_h = ½ Σ_l f_hl ⊗ ζ_hl Γ dV,  f_hl = c0 g λ s ζ/|ζ| (PMB) or (t_hl + t_lh) ζ/|ζ| (LPS),
//! σ_v = sqrt(½((σ11−σ22)² + (σ22−σ33)² + (σ33−σ11)²) + 3(σ12² + σ23² + σ31²)).

use crate::solid::Solid;
use crate::view::Fields;

/// Symmetric tensor as (xx, yy, zz, xy, yz, xz).
pub type Sym = [f64; 6];

/// von Mises stress of σ.
pub fn von_mises(s: &Sym) -> f64 {
    (0.5 * ((s[0] - s[1]).powi(2) + (s[1] - s[2]).powi(2) + (s[2] - s[0]).powi(2))
        + 3.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]))
        .sqrt()
}

impl Solid {
    /// σ_h of particle `c` at the state (LPS: θ and Q taken from the state for this one call;
    /// [`Solid::stresses`] takes them once for all).
    pub fn stress(&self, c: usize) -> Sym {
        let v = self.view();
        v.stress(c, &Fields::of(v))
    }

    /// σ_h of every particle at the state.
    pub fn stresses(&self) -> Vec<Sym> {
        let v = self.view();
        let f = Fields::of(v);
        (0..self.len()).map(|c| v.stress(c, &f)).collect()
    }

    /// The largest stretch among the intact bonds of particle `c` at the state (0 when none
    /// is intact): what a bond must reach to break is s0 (`[solid.material]`).
    pub fn max_stretch(&self, c: usize) -> f64 {
        self.view().max_stretch(c)
    }

    /// Stretch of every intact bond of particle `c` (for histograms).
    pub fn for_each_stretch(&self, c: usize, f: impl FnMut(f64)) {
        self.view().for_each_stretch(c, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn von_mises_of_uniaxial_and_shear() {
        assert!((von_mises(&[5.0, 0.0, 0.0, 0.0, 0.0, 0.0]) - 5.0).abs() < 1e-14);
        assert!((von_mises(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0]) - 2.0 * 3f64.sqrt()).abs() < 1e-14);
        assert!(von_mises(&[7.0, 7.0, 7.0, 0.0, 0.0, 0.0]).abs() < 1e-14);
    }
}
