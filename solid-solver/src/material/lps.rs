//! Ordinary state-based LPS (Silling et al. 2007) with ω = 1 (SPEC §2).
//!
//! m_h = Σ_l ω |ξ|² Γ dV (reference, set-up),
//! θ_h = (3/m_h) Σ_l ω |ξ| e_hl λ Γ dV,  e = |ζ| − |ξ|   (first pass: [`dilatation_chunk`]),
//! t_hl = (3K θ_h/m_h) ω |ξ| + (15G/m_h) ω (e − θ_h |ξ|/3),
//! F_h = Σ_l λ (t_hl + t_lh) ζ/|ζ| Γ dV                    (second pass: [`force_chunk`]).

use crate::bond::{BondConst, CHUNK, Piece};

/// Inputs of both passes.
pub struct LpsInput<'a> {
    /// Padded displacements.
    pub u: [&'a [f64]; 3],
    /// Padded 1/m_h (0 where no particle).
    pub inv_m: &'a [f64],
    /// Padded θ (second pass only).
    pub theta: &'a [f64],
    /// Stencil constants.
    pub bonds: &'a [BondConst],
    /// K.
    pub bulk: f64,
    /// G.
    pub shear: f64,
    /// Whether bonds may break (first pass).
    pub fracture: bool,
}

#[inline(always)]
fn zeta(inp: &LpsInput, b: &BondConst, p: usize, q: usize) -> ([f64; 3], f64) {
    let z = [
        b.xi[0] + (inp.u[0][q] - inp.u[0][p]),
        b.xi[1] + (inp.u[1][q] - inp.u[1][p]),
        b.xi[2] + (inp.u[2][q] - inp.u[2][p]),
    ];
    (z, z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
}

/// First pass: θ of the chunk's particles (breaking bonds beyond s0); returns bonds broken.
pub fn dilatation_chunk(
    inp: &LpsInput,
    pieces: &[Piece],
    intact: &mut [u8],
    theta: &mut [f64],
) -> u64 {
    theta.fill(0.0);
    let mut broken = 0;
    for pc in pieces {
        for i in 0..pc.len {
            let p = pc.pad + i;
            let mut sum = 0.0;
            for (o, b) in inp.bonds.iter().enumerate() {
                let q = (p as isize + b.delta) as usize;
                let st = &mut intact[o * CHUNK + pc.local + i];
                if *st == 0 {
                    continue;
                }
                let (_, r2) = zeta(inp, b, p, q);
                if inp.fracture && r2 > b.break_len2 && *st & 2 == 0 {
                    *st = 0;
                    broken += 1;
                    continue;
                }
                sum += b.len * (r2.sqrt() - b.len) * b.gamma_dv;
            }
            theta[pc.local + i] = 3.0 * inp.inv_m[p] * sum;
        }
    }
    broken
}

/// Second pass: force density of the chunk's particles (`f` overwritten).
pub fn force_chunk(inp: &LpsInput, pieces: &[Piece], intact: &[u8], f: [&mut [f64]; 3]) {
    let [fx, fy, fz] = f;
    for pc in pieces {
        for i in 0..pc.len {
            let p = pc.pad + i;
            let (th_h, im_h) = (inp.theta[p], inp.inv_m[p]);
            let mut acc = [0.0; 3];
            for (o, b) in inp.bonds.iter().enumerate() {
                if intact[o * CHUNK + pc.local + i] == 0 {
                    continue;
                }
                let q = (p as isize + b.delta) as usize;
                let (z, r2) = zeta(inp, b, p, q);
                let r = r2.sqrt();
                let e = r - b.len;
                let (th_l, im_l) = (inp.theta[q], inp.inv_m[q]);
                let t_hl = 3.0 * inp.bulk * th_h * im_h * b.len
                    + 15.0 * inp.shear * im_h * (e - th_h * b.len / 3.0);
                let t_lh = 3.0 * inp.bulk * th_l * im_l * b.len
                    + 15.0 * inp.shear * im_l * (e - th_l * b.len / 3.0);
                let s = (t_hl + t_lh) * b.gamma_dv / r;
                for d in 0..3 {
                    acc[d] += s * z[d];
                }
            }
            fx[pc.local + i] = acc[0];
            fy[pc.local + i] = acc[1];
            fz[pc.local + i] = acc[2];
        }
    }
}

/// Strain energy density W_h = K θ²/2 + (15G/(2 m_h)) Σ_l ω (e − θ|ξ|/3)² λ Γ dV.
pub fn energy_density(
    inp: &LpsInput,
    p: usize,
    c: usize,
    intact: &[u8],
    state_index: impl Fn(usize, usize) -> usize,
) -> f64 {
    let th = inp.theta[p];
    let mut dev = 0.0;
    for (o, b) in inp.bonds.iter().enumerate() {
        if intact[state_index(c, o)] == 0 {
            continue;
        }
        let q = (p as isize + b.delta) as usize;
        let (_, r2) = zeta(inp, b, p, q);
        let ed = r2.sqrt() - b.len - th * b.len / 3.0;
        dev += ed * ed * b.gamma_dv;
    }
    0.5 * inp.bulk * th * th + 7.5 * inp.shear * inp.inv_m[p] * dev
}
