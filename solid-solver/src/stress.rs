//! Per-particle stress (bond virial) and von Mises stress (SPEC §2):
//!
//! σ_h = ½ Σ_l f_hl ⊗ ζ_hl Γ dV,  f_hl = c0 g λ s ζ/|ζ| (PMB) or (t_hl + t_lh) ζ/|ζ| (LPS),
//! σ_v = sqrt(½((σ11−σ22)² + (σ22−σ33)² + (σ33−σ11)²) + 3(σ12² + σ23² + σ31²)).

use crate::schema::Model;
use crate::solid::Solid;

/// Symmetric tensor as (xx, yy, zz, xy, yz, xz).
pub type Sym = [f64; 6];

/// von Mises stress of σ.
pub fn von_mises(s: &Sym) -> f64 {
    (0.5 * ((s[0] - s[1]).powi(2) + (s[1] - s[2]).powi(2) + (s[2] - s[0]).powi(2))
        + 3.0 * (s[3] * s[3] + s[4] * s[4] + s[5] * s[5]))
        .sqrt()
}

impl Solid {
    /// σ_h of particle `c` at the last synced state.
    pub fn stress(&self, c: usize) -> Sym {
        let p = self.lat.pad_of[c];
        let mut s = [0.0; 6];
        for (o, b) in self.bonds.iter().enumerate() {
            if !self.is_intact(c, o) {
                continue;
            }
            let q = (p as isize + b.delta) as usize;
            let z: [f64; 3] =
                std::array::from_fn(|d| b.xi[d] + (self.work.u_pad[d][q] - self.work.u_pad[d][p]));
            let r = (z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt();
            let e = r - b.len;
            // Magnitude of f_hl divided by |ζ| (f = m ζ).
            let m = match self.mat.model {
                Model::Pmb => self.stiffness(c, o) / b.gamma_dv * (e * b.inv_len) / r,
                Model::Lps => {
                    let inp = self.lps_input();
                    let g = self.dev_factor(c, o);
                    let t = |x: usize| crate::material::lps::bond_state(&inp, b, x, e, g);
                    (t(p) + t(q)) / r
                }
            };
            let w = 0.5 * m * b.gamma_dv;
            s[0] += w * z[0] * z[0];
            s[1] += w * z[1] * z[1];
            s[2] += w * z[2] * z[2];
            s[3] += w * z[0] * z[1];
            s[4] += w * z[1] * z[2];
            s[5] += w * z[0] * z[2];
        }
        s
    }

    /// The largest stretch among the intact bonds of particle `c` at the last synced state (0
    /// when none is intact): what a bond must reach to break is s0 (`[solid.material]`).
    pub fn max_stretch(&self, c: usize) -> f64 {
        let mut m = f64::NEG_INFINITY;
        self.for_each_stretch(c, |s| m = m.max(s));
        if m.is_finite() { m } else { 0.0 }
    }

    /// Stretch of every intact bond of particle `c` (for histograms).
    pub fn for_each_stretch(&self, c: usize, mut f: impl FnMut(f64)) {
        let p = self.lat.pad_of[c];
        for (o, b) in self.bonds.iter().enumerate() {
            if !self.is_intact(c, o) {
                continue;
            }
            let q = (p as isize + b.delta) as usize;
            let z: [f64; 3] =
                std::array::from_fn(|d| b.xi[d] + (self.work.u_pad[d][q] - self.work.u_pad[d][p]));
            f(((z[0] * z[0] + z[1] * z[1] + z[2] * z[2]).sqrt() - b.len) * b.inv_len);
        }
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
