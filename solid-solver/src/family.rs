//! Families as a stencil of lattice offsets, with the volume fractions Γ_hl.
//!
//! On a cubic lattice the family of an interior particle is the same list of offsets `d` for
//! every particle, and Γ_hl depends on `d` only. A particle near a surface simply misses some
//! of them (its bond state is 0 there).

use crate::schema::FamilyConvention;

/// One bond direction of the stencil.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// Lattice offset.
    pub d: [i32; 3],
    /// ξ = d Δs.
    pub xi: [f64; 3],
    /// |ξ|.
    pub len: f64,
    /// Γ, the fraction of the neighbour's cube inside the horizon sphere (1 for `lammps`).
    pub volume_fraction: f64,
}

/// Γ for offset `d` (lattice units), horizon `m`: the fraction of the unit cube centred at `d`
/// that lies inside the ball of radius `m`, by midpoint quadrature on `q³` points.
///
/// Γ = (1/q³) Σ_{a,b,c} [ |d + ((a,b,c) + 1/2)/q − 1/2| ≤ m ]
pub fn volume_fraction(d: [i32; 3], m: f64, q: usize) -> f64 {
    let c = d.map(|v| v as f64);
    let far = (0..3)
        .map(|k| (c[k].abs() + 0.5).powi(2))
        .sum::<f64>()
        .sqrt();
    if far <= m {
        return 1.0;
    }
    let mut inside = 0usize;
    let h = 1.0 / q as f64;
    for a in 0..q {
        let x = c[0] - 0.5 + (a as f64 + 0.5) * h;
        for b in 0..q {
            let y = c[1] - 0.5 + (b as f64 + 0.5) * h;
            for e in 0..q {
                let z = c[2] - 0.5 + (e as f64 + 0.5) * h;
                inside += (x * x + y * y + z * z <= m * m) as usize;
            }
        }
    }
    inside as f64 / (q * q * q) as f64
}

/// The stencil for horizon `m` (δ = m Δs) and the chosen convention, in (z, y, x) order.
///
/// `partial-volume`: |d| < m + 1/2, Γ by quadrature (SPEC §2).
/// `lammps`: |d| ≤ m (1 + 1e-4 tolerance), Γ = 1.
pub fn stencil(m: f64, spacing: f64, conv: FamilyConvention) -> Vec<Offset> {
    let (cut2, strict) = match conv {
        FamilyConvention::PartialVolume => ((m + 0.5).powi(2), true),
        FamilyConvention::Lammps => ((m * 1.0001).powi(2), false),
    };
    let r = (m + 0.5).ceil() as i32;
    let mut out = Vec::new();
    for z in -r..=r {
        for y in -r..=r {
            for x in -r..=r {
                let d2 = (x * x + y * y + z * z) as f64;
                if d2 == 0.0 || (strict && d2 >= cut2) || (!strict && d2 > cut2) {
                    continue;
                }
                let d = [x, y, z];
                let gamma = match conv {
                    FamilyConvention::PartialVolume => volume_fraction(d, m, 24),
                    FamilyConvention::Lammps => 1.0,
                };
                if gamma <= 0.0 {
                    continue;
                }
                out.push(Offset {
                    d,
                    xi: d.map(|v| v as f64 * spacing),
                    len: d2.sqrt() * spacing,
                    volume_fraction: gamma,
                });
            }
        }
    }
    out
}

/// The largest component of any offset (the padding the lattice needs).
pub fn reach(stencil: &[Offset]) -> usize {
    stencil
        .iter()
        .flat_map(|o| o.d)
        .map(|v| v.unsigned_abs() as usize)
        .max()
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lammps_stencil_of_m3_has_122_bonds() {
        // Integer points with |d|^2 <= 9, minus the origin: 123 - 1.
        let s = stencil(3.0, 1.0, FamilyConvention::Lammps);
        assert_eq!(s.len(), 122);
        assert!(s.iter().all(|o| o.volume_fraction == 1.0));
    }

    #[test]
    fn partial_volumes_fill_the_horizon_sphere() {
        // Σ Γ dV over the family approximates the horizon volume 4/3 π m^3 (minus the own cube,
        // which is inside). The quadrature and the cut at m + 1/2 (cubes beyond it dropped)
        // leave a small deficit.
        for m in [2.0, 3.0, 4.0] {
            let s = stencil(m, 1.0, FamilyConvention::PartialVolume);
            let sum: f64 = s.iter().map(|o| o.volume_fraction).sum::<f64>() + 1.0;
            let exact = 4.0 / 3.0 * std::f64::consts::PI * m * m * m;
            assert!(
                (sum - exact).abs() / exact < 0.02,
                "m={m}: {sum} vs {exact}"
            );
            assert!(
                s.iter()
                    .all(|o| o.volume_fraction > 0.0 && o.volume_fraction <= 1.0)
            );
        }
        // A cube cut in half by the sphere: d = (3,0,0), m = 3 gives Γ close to 1/2.
        let g = volume_fraction([3, 0, 0], 3.0, 40);
        assert!((g - 0.5).abs() < 0.03, "{g}");
    }
}
