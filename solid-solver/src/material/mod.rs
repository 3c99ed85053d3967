//! Constitutive models: bond-based PMB and ordinary state-based LPS (SPEC §2).

pub mod lps;
pub mod pmb;
pub mod pmb_compact;
pub mod pmb_half;

use crate::schema::Model;
use std::f64::consts::PI;

/// Material constants derived once at set-up.
#[derive(Debug, Clone, Copy)]
pub struct Constants {
    /// The model.
    pub model: Model,
    /// E.
    pub e: f64,
    /// ν.
    pub nu: f64,
    /// ρ_s.
    pub rho: f64,
    /// Bulk modulus K = E / (3 (1 − 2ν)).
    pub bulk: f64,
    /// Shear modulus G = E / (2 (1 + ν)).
    pub shear: f64,
    /// δ.
    pub delta: f64,
    /// c0 = 12 E / (π δ⁴) (PMB micromodulus).
    pub c0: f64,
    /// Critical stretch s0.
    pub s0: f64,
    /// Whether s0 came from G0 (else given).
    pub s0_from_g0: bool,
}

impl Constants {
    /// Derives K, G, c0 and s0; s0 from G0 by SPEC §2's formulas when G0 is given.
    pub fn new(
        model: Model,
        e: f64,
        nu: f64,
        rho: f64,
        delta: f64,
        g0: Option<f64>,
        s0: Option<f64>,
    ) -> Constants {
        let bulk = e / (3.0 * (1.0 - 2.0 * nu));
        let shear = e / (2.0 * (1.0 + nu));
        let c0 = 12.0 * e / (PI * delta.powi(4));
        let (s0, from) = match (g0, s0) {
            (_, Some(s)) => (s, false),
            (Some(g), None) => (critical_stretch(model, e, bulk, shear, delta, g), true),
            (None, None) => (f64::INFINITY, false),
        };
        Constants {
            model,
            e,
            nu,
            rho,
            bulk,
            shear,
            delta,
            c0,
            s0,
            s0_from_g0: from,
        }
    }

    /// P-wave modulus K + 4G/3.
    pub fn p_modulus(&self) -> f64 {
        self.bulk + 4.0 * self.shear / 3.0
    }

    /// The bond stiffness used in the PD stability bound: c0 for PMB, the PMB-equivalent
    /// 10 (K + 4G/3) / (π δ⁴) for LPS (equal to c0 at ν = 1/4).
    pub fn stability_micromodulus(&self) -> f64 {
        match self.model {
            Model::Pmb => self.c0,
            Model::Lps => 10.0 * self.p_modulus() / (PI * self.delta.powi(4)),
        }
    }
}

/// s0 from G0: PMB s0 = sqrt(5 G0 / (6 E δ)); LPS s0 = sqrt(G0 / ((3G + (3/4)⁴ (K − 5G/3)) δ)).
pub fn critical_stretch(model: Model, e: f64, bulk: f64, shear: f64, delta: f64, g0: f64) -> f64 {
    match model {
        Model::Pmb => (5.0 * g0 / (6.0 * e * delta)).sqrt(),
        Model::Lps => {
            (g0 / ((3.0 * shear + 0.75f64.powi(4) * (bulk - 5.0 * shear / 3.0)) * delta)).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_s0_from_g0() {
        // E = 1e5, G0 = 9e-4, δ = 3 · 4.12e-3: s0 = sqrt(5 · 9e-4 / (6e5 · 0.01236)) ≈ 7.79e-4,
        // which is not the thesis's quoted 0.003 (SPEC §4).
        let c = Constants::new(
            Model::Pmb,
            1e5,
            0.25,
            800.0,
            3.0 * 4.12e-3,
            Some(9e-4),
            None,
        );
        assert!((c.s0 - (5.0 * 9e-4 / (6.0 * 1e5 * 0.01236f64)).sqrt()).abs() < 1e-15);
        assert!(c.s0_from_g0 && (c.s0 - 7.79e-4).abs() < 1e-5);
        // At ν = 1/4 the LPS formula reduces to the PMB one: 3G + (3/4)^4 (K − 5G/3) = 6E/5.
        let l = Constants::new(Model::Lps, 1e5, 0.25, 800.0, 0.01236, Some(9e-4), None);
        assert!((l.s0 - c.s0).abs() / c.s0 < 1e-12, "{} {}", l.s0, c.s0);
        assert!((l.stability_micromodulus() - c.c0).abs() / c.c0 < 1e-12);
    }
}
