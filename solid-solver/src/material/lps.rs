//! Ordinary state-based LPS (Silling et al. 2007) with ω = 1 (SPEC §2).
//!
//! m_h = Σ_l ω |ξ|² Γ dV (reference, set-up),
//! θ_h = Σ_l ω |ξ| e_hl w_hl λ Γ dV,  e = |ζ| − |ξ|, w_hl = 3/m_h (the surface correction's
//!       weight near free surfaces, `Solid::theta_b`)   (first pass: [`dilatation_chunk`]),
//! t_hl = K θ_h w_hl ω |ξ| + (15G/m_h) ω (g_hl (e − θ_h |ξ|/3) − |ξ| w_hl Q_h / 3)
//!        ([`force_state`]: the exact ∂W/∂e; g_hl the surface correction of the deviatoric
//!        part, 1 in the bulk; Q_h = Σ_l g e^d |ξ| Γ dV, identically 0 without the correction),
//! F_h = Σ_l λ (t_hl + t_lh) ζ/|ζ| Γ dV                    (second pass: [`force_chunk`]).

use crate::bond::{BondConst, CHUNK, Layout, Piece};
use crate::lattice::Lattice;

/// Inputs of both passes.
pub struct LpsInput<'a> {
    /// Padded displacements.
    pub u: [&'a [f64]; 3],
    /// Padded 1/m_h (0 where no particle).
    pub inv_m: &'a [f64],
    /// Padded θ (second pass only).
    pub theta: &'a [f64],
    /// Padded Q_h = Σ_l g_hl e^d_hl |ξ| Γ dV (second pass only; used with `theta_b`).
    pub q: &'a [f64],
    /// The surface correction's padded dilatation weights b (per axis), or `None`: then
    /// w_hl = 3 / m_h.
    pub theta_b: Option<[&'a [f64]; 3]>,
    /// Stencil constants.
    pub bonds: &'a [BondConst],
    /// K.
    pub bulk: f64,
    /// G.
    pub shear: f64,
    /// Whether bonds may break (first pass).
    pub fracture: bool,
}

/// The dilatation weight w of the bond `b` at padded particle `p`: ∂θ_p / ∂e = |ξ| w Γ dV.
#[inline(always)]
fn weight(inp: &LpsInput, b: &BondConst, p: usize) -> f64 {
    match inp.theta_b {
        None => 3.0 * inp.inv_m[p],
        Some(tb) => (0..3).map(|k| tb[k][p] * b.dir2[k]).sum(),
    }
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

/// First pass: θ and Q of the chunk's particles (breaking bonds beyond s0); returns bonds
/// broken. `dev` the chunk's deviatoric corrections (laid out like `intact`). Q_h =
/// Σ_l g e^d |ξ| Γ dV = A − θ B / 3 with A = Σ g e |ξ| Γ dV, B = Σ g |ξ|² Γ dV: 0 for the
/// uncorrected weights, where it is not used.
pub fn dilatation_chunk(
    inp: &LpsInput,
    pieces: &[Piece],
    intact: &mut [u8],
    dev: &[f32],
    theta: &mut [f64],
    q_out: &mut [f64],
) -> u64 {
    theta.fill(0.0);
    q_out.fill(0.0);
    let mut broken = 0;
    for pc in pieces {
        for i in 0..pc.len {
            let p = pc.pad + i;
            let (mut sum, mut a, mut bb) = (0.0, 0.0, 0.0);
            for (o, b) in inp.bonds.iter().enumerate() {
                let q = (p as isize + b.delta) as usize;
                let k = o * CHUNK + pc.local + i;
                let st = &mut intact[k];
                if *st == 0 {
                    continue;
                }
                let (_, r2) = zeta(inp, b, p, q);
                if inp.fracture && r2 > b.break_len2 && *st & 2 == 0 {
                    *st = 0;
                    broken += 1;
                    continue;
                }
                let e = r2.sqrt() - b.len;
                sum += weight(inp, b, p) * b.len * e * b.gamma_dv;
                if inp.theta_b.is_some() {
                    let g = dev[k] as f64 * b.len * b.gamma_dv;
                    a += g * e;
                    bb += g * b.len;
                }
            }
            theta[pc.local + i] = sum;
            q_out[pc.local + i] = a - sum * bb / 3.0;
        }
    }
    broken
}

/// The scalar force state t of a bond at a particle of dilatation `theta` and 1 / m_h
/// `inv_m`, for a bond of reference length `len`, extension `e` and surface correction `g`:
/// the one definition the force, the stress and (through its deviatoric part) the energy use.
#[inline(always)]
pub fn force_state(t: &LpsBond) -> f64 {
    t.bulk * t.theta * t.w * t.len
        + 15.0 * t.shear * t.inv_m * (t.g * (t.e - t.theta * t.len / 3.0) - t.len * t.w * t.q / 3.0)
}

/// What [`force_state`] takes: the moduli, the particle's θ and 1 / m_h, and the bond's
/// reference length, extension, deviatoric correction g and dilatation weight w (3 / m_h
/// uncorrected).
pub struct LpsBond {
    /// K.
    pub bulk: f64,
    /// G.
    pub shear: f64,
    /// θ of the particle.
    pub theta: f64,
    /// 1 / m_h of the particle.
    pub inv_m: f64,
    /// |ξ|.
    pub len: f64,
    /// e = |ζ| − |ξ|.
    pub e: f64,
    /// The deviatoric surface correction g_hl.
    pub g: f64,
    /// The dilatation weight w: ∂θ / ∂e = |ξ| w Γ dV.
    pub w: f64,
    /// Q of the particle, Σ_j g e^d |ξ| Γ dV (0 uncorrected): the deviatoric energy's
    /// dependence on θ, which makes the force the energy's exact gradient.
    pub q: f64,
}

/// The force state of bond `b` at padded particle `p` (θ and 1 / m from `inp`), extension
/// `e`, deviatoric correction `g`.
#[inline(always)]
pub fn bond_state(inp: &LpsInput, b: &BondConst, p: usize, e: f64, g: f64) -> f64 {
    force_state(&LpsBond {
        bulk: inp.bulk,
        shear: inp.shear,
        theta: inp.theta[p],
        inv_m: inp.inv_m[p],
        len: b.len,
        e,
        g,
        w: weight(inp, b, p),
        q: if inp.theta_b.is_some() { inp.q[p] } else { 0.0 },
    })
}

/// Second pass: force density of the chunk's particles (`f` overwritten); `dev` the chunk's
/// surface corrections, laid out like `intact`.
pub fn force_chunk(
    inp: &LpsInput,
    pieces: &[Piece],
    intact: &[u8],
    dev: &[f32],
    f: [&mut [f64]; 3],
) {
    let [fx, fy, fz] = f;
    for pc in pieces {
        for i in 0..pc.len {
            let p = pc.pad + i;
            let mut acc = [0.0; 3];
            for (o, b) in inp.bonds.iter().enumerate() {
                let k = o * CHUNK + pc.local + i;
                if intact[k] == 0 {
                    continue;
                }
                let q = (p as isize + b.delta) as usize;
                let (z, r2) = zeta(inp, b, p, q);
                let r = r2.sqrt();
                let e = r - b.len;
                let g = dev[k] as f64;
                let t_hl = bond_state(inp, b, p, e, g);
                let t_lh = bond_state(inp, b, q, e, g);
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

/// Strain energy density W_h = K θ²/2 + (15G/(2 m_h)) Σ_l ω g_hl (e − θ|ξ|/3)² λ Γ dV, with
/// `g` the surface corrections (laid out like `intact`).
pub fn energy_density(
    inp: &LpsInput,
    p: usize,
    c: usize,
    intact: &[u8],
    g: &[f32],
    state_index: impl Fn(usize, usize) -> usize,
) -> f64 {
    let th = inp.theta[p];
    let mut dev = 0.0;
    for (o, b) in inp.bonds.iter().enumerate() {
        let k = state_index(c, o);
        if intact[k] == 0 {
            continue;
        }
        let q = (p as isize + b.delta) as usize;
        let (_, r2) = zeta(inp, b, p, q);
        let ed = r2.sqrt() - b.len - th * b.len / 3.0;
        dev += g[k] as f64 * ed * ed * b.gamma_dv;
    }
    0.5 * inp.bulk * th * th + 7.5 * inp.shear * inp.inv_m[p] * dev
}

/// The LPS surface correction (energy method per direction, on the deviatoric part; the
/// dilatation is normalised by each particle's own m_h already). Under the uniaxial stress
/// deformation along d, a bond's deviatoric extension is e^d = eps (1 + nu) |xi| (n_d^2 - 1/3),
/// so the deviatoric energy density (15 G / (2 m_h)) sum_l (e^d)^2 Gamma dV is proportional to
/// D_d,h = sum_l |xi|^2 (n_d^2 - 1/3)^2 Gamma dV / m_h. S_d,h = D_d,bulk / D_d,h (D_d,bulk of
/// the full stencil: exactly 1 inside), and a bond's factor is g_hl = (sum_d n_d^2 / G_d^2)^(-1/2)
/// with G_d = (S_d,h + S_d,l) / 2, as the PMB correction combines them. All 1 when `on` is off.
pub(crate) fn surface_correction(
    lat: &Lattice,
    bonds: &[BondConst],
    layout: &Layout,
    intact: &[u8],
    on: bool,
    npad: usize,
) -> Vec<f32> {
    if !on {
        return vec![1.0; layout.state_len()];
    }
    let dev = |b: &BondConst, d: usize| b.len * b.len * (b.dir2[d] - 1.0 / 3.0).powi(2);
    let m_bulk: f64 = bonds.iter().map(|b| b.len * b.len * b.gamma_dv).sum();
    let bulk: [f64; 3] =
        std::array::from_fn(|d| bonds.iter().map(|b| dev(b, d) * b.gamma_dv).sum::<f64>() / m_bulk);
    let mut s_pad = [vec![1.0; npad], vec![1.0; npad], vec![1.0; npad]];
    for c in 0..lat.len() {
        let p = lat.pad_of[c];
        let (mut m, mut w) = (0.0, [0.0; 3]);
        for (o, b) in bonds.iter().enumerate() {
            if intact[layout.state_index(c, o)] == 1 {
                m += b.len * b.len * b.gamma_dv;
                for d in 0..3 {
                    w[d] += dev(b, d) * b.gamma_dv;
                }
            }
        }
        for d in 0..3 {
            if w[d] > 0.0 && m > 0.0 {
                s_pad[d][p] = bulk[d] / (w[d] / m);
            }
        }
    }
    let mut g = vec![0f32; layout.state_len()];
    for c in 0..lat.len() {
        let p = lat.pad_of[c];
        for (o, b) in bonds.iter().enumerate() {
            let i = layout.state_index(c, o);
            if intact[i] == 1 {
                let q = (p as isize + b.delta) as usize;
                g[i] = (1.0 / crate::bond::inverse_factor(b, &s_pad, p, q)) as f32;
            }
        }
    }
    g
}

/// The LPS dilatation weights of the surface correction. θ_h = Σ_l |ξ| e w_hl Γ dV with
/// w_hl = Σ_k b_k,h n_k². Under the uniaxial stress deformation along d (strain 1 along d, −ν
/// across) e = |ξ|² (n_d² (1 + ν) − ν), so θ_h = Σ_k C_dk b_k with
/// C_dk = Σ_l |ξ|² (n_d² (1 + ν) − ν) n_k² Γ dV; b_h solves C_h b_h = θ_bulk, the bulk
/// particle's θ for each d (its b is 3 / m, the uncorrected weight). Linear in the strain, so
/// the three loads give pure dilatation exactly too. A particle with its whole family keeps
/// b = 3 / m_h.
pub(crate) fn dilatation_weights(
    lat: &Lattice,
    bonds: &[BondConst],
    layout: &Layout,
    intact: &[u8],
    inv_m_pad: &[f64],
    nu: f64,
) -> [Vec<f64>; 3] {
    let c_of = |sel: &dyn Fn(usize) -> bool| {
        let mut c = [[0.0; 3]; 3];
        for (o, b) in bonds.iter().enumerate() {
            if sel(o) {
                for (d, row) in c.iter_mut().enumerate() {
                    let s = b.dir2[d] * (1.0 + nu) - nu;
                    for (k, x) in row.iter_mut().enumerate() {
                        *x += b.len * b.len * s * b.dir2[k] * b.gamma_dv;
                    }
                }
            }
        }
        c
    };
    let full = c_of(&|_| true);
    let m_full: f64 = bonds.iter().map(|b| b.len * b.len * b.gamma_dv).sum();
    let target: [f64; 3] = std::array::from_fn(|d| full[d].iter().sum::<f64>() * 3.0 / m_full);
    let npad = inv_m_pad.len();
    let mut b = [vec![0.0; npad], vec![0.0; npad], vec![0.0; npad]];
    for c in 0..lat.len() {
        let p = lat.pad_of[c];
        let whole = (0..bonds.len()).all(|o| intact[layout.state_index(c, o)] == 1);
        let uncorrected = [3.0 * inv_m_pad[p]; 3];
        let w = if whole {
            uncorrected
        } else {
            solve3(c_of(&|o| intact[layout.state_index(c, o)] == 1), target).unwrap_or(uncorrected)
        };
        for k in 0..3 {
            b[k][p] = w[k];
        }
    }
    b
}

/// x with a x = r (Cramer's rule), or `None` when a is (nearly) singular.
fn solve3(a: [[f64; 3]; 3], r: [f64; 3]) -> Option<[f64; 3]> {
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    let scale: f64 = a.iter().flatten().map(|x| x.abs()).fold(0.0, f64::max);
    if d.is_nan() || d.abs() <= 1e-12 * scale.powi(3) {
        return None;
    }
    Some(std::array::from_fn(|k| {
        let mut m = a;
        for (row, rv) in m.iter_mut().zip(r) {
            row[k] = rv;
        }
        det(&m) / d
    }))
}
