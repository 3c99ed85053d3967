//! Bond-based PMB force kernel (SPEC §2), a stencil gather over contiguous particles.
//!
//! For particle h and offset o with neighbour l:
//!
//! ζ = ξ + u_l − u_h,  f_hl Γ dV = c0 g_hl λ_hl s ζ/|ζ| Γ dV,  s/|ζ| = 1/|ξ| − 1/|ζ|,
//!
//! with g_hl = (g_h + g_l)/2 the surface-correction factor. The bond breaks (for good) when
//! |ζ|² > (|ξ|(1 + s0))². Both ends compute |ζ|² from the same numbers (the sign flips exactly),
//! so breakage is symmetric and each particle's sum is in a fixed order: the result does not
//! depend on the thread count.

use crate::bond::{BondConst, CHUNK, Piece};

/// Inputs shared by all chunks.
pub struct PmbInput<'a> {
    /// Padded displacements.
    pub u: [&'a [f64]; 3],
    /// Padded surface-correction factors g (0 where no particle).
    pub g: &'a [f64],
    /// Stencil constants.
    pub bonds: &'a [BondConst],
    /// Whether bonds may break.
    pub fracture: bool,
}

#[inline(always)]
fn chunk_impl<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    let [fx, fy, fz] = f;
    fx.fill(0.0);
    fy.fill(0.0);
    fz.fill(0.0);
    let [ux, uy, uz] = inp.u;
    let mut broken = 0u64;
    for pc in pieces {
        let (n, p0, l0) = (pc.len, pc.pad, pc.local);
        let uxh = &ux[p0..p0 + n];
        let uyh = &uy[p0..p0 + n];
        let uzh = &uz[p0..p0 + n];
        let gh = &inp.g[p0..p0 + n];
        let fxo = &mut fx[l0..l0 + n];
        let fyo = &mut fy[l0..l0 + n];
        let fzo = &mut fz[l0..l0 + n];
        for (o, b) in inp.bonds.iter().enumerate() {
            let q0 = (p0 as isize + b.delta) as usize;
            let uxl = &ux[q0..q0 + n];
            let uyl = &uy[q0..q0 + n];
            let uzl = &uz[q0..q0 + n];
            let gl = &inp.g[q0..q0 + n];
            let st = &mut intact[o * CHUNK + l0..o * CHUNK + l0 + n];
            let [xx, xy, xz] = b.xi;
            let (coef, inv_len, br2) = (b.coef, b.inv_len, b.break_len2);
            let mut nb = 0u32;
            for i in 0..n {
                let zx = xx + (uxl[i] - uxh[i]);
                let zy = xy + (uyl[i] - uyh[i]);
                let zz = xz + (uzl[i] - uzh[i]);
                let r2 = zx * zx + zy * zy + zz * zz;
                let mut lam = st[i];
                if FRACTURE {
                    let keep = lam & ((r2 <= br2) as u8);
                    nb += (lam - keep) as u32;
                    st[i] = keep;
                    lam = keep;
                }
                let w = coef * (gh[i] + gl[i]) * lam as f64;
                let s = w * (inv_len - 1.0 / r2.sqrt());
                fxo[i] += s * zx;
                fyo[i] += s * zy;
                fzo[i] += s * zz;
            }
            broken += nb as u64;
        }
    }
    broken
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_avx2<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    chunk_impl::<FRACTURE>(inp, pieces, intact, f)
}

/// Internal force density of the particles of one chunk (`f` zeroed first); returns the number
/// of bonds of these particles that broke. The same arithmetic runs on every path (no FMA
/// contraction), so the AVX2 build of the loop gives the scalar one's bits.
pub fn chunk(inp: &PmbInput, pieces: &[Piece], intact: &mut [u8], f: [&mut [f64]; 3]) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe {
            if inp.fracture {
                chunk_avx2::<true>(inp, pieces, intact, f)
            } else {
                chunk_avx2::<false>(inp, pieces, intact, f)
            }
        };
    }
    if inp.fracture {
        chunk_impl::<true>(inp, pieces, intact, f)
    } else {
        chunk_impl::<false>(inp, pieces, intact, f)
    }
}
