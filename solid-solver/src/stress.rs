//! Per-particle stress (bond virial) and von Mises stress (SPEC §2):
//!
//! σ_h = ½ Σ_l f_hl ⊗ ζ_hl Γ dV,  f_hl = c0 g λ s ζ/|ζ| (PMB) or (t_hl + t_lh) ζ/|ζ| (LPS),
//! σ_v = sqrt(½((σ11−σ22)² + (σ22−σ33)² + (σ33−σ11)²) + 3(σ12² + σ23² + σ31²)).

/// Symmetric tensor as (xx, yy, zz, xy, yz, xz).
pub type Sym = [f64; 6];

/// von Mises stress of σ.
pub fn von_mises(s: &Sym) -> f64 {
    (0.5 * ((s[0] - s[1]).powi(2) + (s[1] - s[2]).powi(2) + (s[2] - s[0]).powi(2))
        + 3.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]))
        .sqrt()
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
