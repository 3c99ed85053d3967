//! Bond-based PMB force kernel (SPEC §2), a stencil gather over contiguous particles.
//!
//! For particle h and offset o with neighbour l:
//!
//! ζ = ξ + u_l − u_h,  f_hl Γ dV = c0 g_hl λ_hl s ζ/|ζ| Γ dV,  s/|ζ| = 1/|ξ| − 1/|ζ|,
//!
//! with the bond stiffness c0 g_hl Γ dV precomputed per bond (f32, see `Solid`). The bond breaks (for good) when
//! |ζ|² > (|ξ|(1 + s0))². Both ends compute |ζ|² from the same numbers (the sign flips exactly),
//! so breakage is symmetric and each particle's sum is in a fixed order: the result does not
//! depend on the thread count.

use crate::bond::{BondConst, CHUNK, Piece};

/// The PMB pair force per unit length of ζ: f_hl Γ dV = `pair_scale(k λ, 1/|ξ|, |ζ|²)` ζ with
/// k = c0 g_hl Γ dV, since s / |ζ| = 1/|ξ| − 1/|ζ|. The one definition of the bond force: the
/// kernels (full, half, compact) and the stress take it, and the energy k s² |ξ| / 4 is the
/// potential whose gradient it is.
#[inline(always)]
pub fn pair_scale(k: f64, inv_len: f64, r2: f64) -> f64 {
    k * (inv_len - 1.0 / r2.sqrt())
}

/// The stretch s = (|ζ| − |ξ|) / |ξ| of a bond of reference length `len` from |ζ|².
#[inline(always)]
pub fn stretch(len: f64, inv_len: f64, r2: f64) -> f64 {
    (r2.sqrt() - len) * inv_len
}

/// Inputs shared by all chunks.
pub struct PmbInput<'a> {
    /// Padded displacements.
    pub u: [&'a [f64]; 3],
    /// Stencil constants.
    pub bonds: &'a [BondConst],
    /// Whether bonds may break.
    pub fracture: bool,
}

/// Lanes per register block: the block's force sums stay in registers over all offsets.
pub const BLOCK: usize = 4;

/// Slack (in sites) the padded arrays keep after their end (reads never pass it).
pub const SLACK: usize = BLOCK;

/// The length of a padded particle array of lattice `lat`: its padded box and the slack (a
/// tail block of the kernel reads up to `BLOCK` sites past the end).
pub fn padded_len(lat: &crate::lattice::Lattice) -> usize {
    lat.padded_len() + SLACK
}

/// Force sums of the `BLOCK` consecutive particles at padded index `p`, chunk-local index `l`,
/// and the bonds broken among lanes `skip..` (the first `skip` lanes were done by the previous,
/// overlapping block: recomputing them gives the same bits and the breaking is idempotent).
#[inline(always)]
fn block<const FRACTURE: bool>(
    inp: &PmbInput,
    stiff: &[f32],
    intact: &mut [u8],
    p: usize,
    l: usize,
    skip: usize,
) -> ([[f64; BLOCK]; 3], u32) {
    const B: usize = BLOCK;
    let [ux, uy, uz] = inp.u;
    let uxh: [f64; B] = ux[p..p + B].try_into().unwrap();
    let uyh: [f64; B] = uy[p..p + B].try_into().unwrap();
    let uzh: [f64; B] = uz[p..p + B].try_into().unwrap();

    let mut ax = [0.0; B];
    let mut ay = [0.0; B];
    let mut az = [0.0; B];
    let mut nb = [0u32; B];
    for (o, b) in inp.bonds.iter().enumerate() {
        let q = (p as isize + b.delta) as usize;
        let uxl: &[f64; B] = ux[q..q + B].try_into().unwrap();
        let uyl: &[f64; B] = uy[q..q + B].try_into().unwrap();
        let uzl: &[f64; B] = uz[q..q + B].try_into().unwrap();
        let base = o * CHUNK + l;
        let kb: &[f32; B] = stiff[base..base + B].try_into().unwrap();
        let st: &mut [u8; B] = (&mut intact[base..base + B]).try_into().unwrap();
        let [xx, xy, xz] = b.xi;
        let (inv_len, br2) = (b.inv_len, b.break_len2);
        let mut w = [0.0; B];
        let mut zxa = [0.0; B];
        let mut zya = [0.0; B];
        let mut zza = [0.0; B];
        let mut r2a = [0.0; B];
        for i in 0..B {
            let zx = xx + (uxl[i] - uxh[i]);
            let zy = xy + (uyl[i] - uyh[i]);
            let zz = xz + (uzl[i] - uzh[i]);
            let r2 = zx * zx + zy * zy + zz * zz;
            let mut lam = st[i];
            if FRACTURE {
                // Bit 0: intact; bit 1: no-fail (a bond of a ghost layer), kept whatever s is.
                let keep = lam & (((r2 <= br2) as u8) | (lam >> 1) | 2);
                nb[i] += (lam - keep) as u32;
                st[i] = keep;
                lam = keep;
            }
            w[i] = kb[i] as f64 * (lam & 1) as f64;
            zxa[i] = zx;
            zya[i] = zy;
            zza[i] = zz;
            r2a[i] = r2;
        }
        let c: [f64; B] = std::array::from_fn(|i| pair_scale(w[i], inv_len, r2a[i]));
        for i in 0..B {
            let s = c[i];
            ax[i] += s * zxa[i];
            ay[i] += s * zya[i];
            az[i] += s * zza[i];
        }
    }
    ([ax, ay, az], nb[skip..].iter().sum())
}

/// One particle at a time (rows shorter than a block); same arithmetic per bond.
#[inline(always)]
fn single<const FRACTURE: bool>(
    inp: &PmbInput,
    stiff: &[f32],
    intact: &mut [u8],
    p: usize,
    l: usize,
) -> ([f64; 3], u32) {
    let [ux, uy, uz] = inp.u;
    let mut acc = [0.0; 3];
    let mut nb = 0;
    for (o, b) in inp.bonds.iter().enumerate() {
        let q = (p as isize + b.delta) as usize;
        let st = &mut intact[o * CHUNK + l];
        let zx = b.xi[0] + (ux[q] - ux[p]);
        let zy = b.xi[1] + (uy[q] - uy[p]);
        let zz = b.xi[2] + (uz[q] - uz[p]);
        let r2 = zx * zx + zy * zy + zz * zz;
        let mut lam = *st;
        if FRACTURE {
            let keep = lam & (((r2 <= b.break_len2) as u8) | (lam >> 1) | 2);
            nb += (lam - keep) as u32;
            *st = keep;
            lam = keep;
        }
        let w = stiff[o * CHUNK + l] as f64 * (lam & 1) as f64;
        let s = pair_scale(w, b.inv_len, r2);
        acc[0] += s * zx;
        acc[1] += s * zy;
        acc[2] += s * zz;
    }
    (acc, nb)
}

#[inline(always)]
fn rows_impl<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    let [fx, fy, fz] = f;
    let mut broken = 0u64;
    for pc in pieces {
        if pc.len < BLOCK {
            continue;
        }
        let mut i = 0;
        let mut done = 0;
        while done < pc.len {
            i = i.min(pc.len - BLOCK);
            let l = pc.local + i;
            let (acc, nb) = block::<FRACTURE>(inp, stiff, intact, pc.pad + i, l, done - i);
            fx[l..l + BLOCK].copy_from_slice(&acc[0]);
            fy[l..l + BLOCK].copy_from_slice(&acc[1]);
            fz[l..l + BLOCK].copy_from_slice(&acc[2]);
            broken += nb as u64;
            done = i + BLOCK;
            i += BLOCK;
        }
    }
    broken
}

#[inline(always)]
fn short_impl<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    let [fx, fy, fz] = f;
    let mut broken = 0u64;
    for pc in pieces {
        if pc.len >= BLOCK {
            continue;
        }
        for i in 0..pc.len {
            let (acc, nb) = single::<FRACTURE>(inp, stiff, intact, pc.pad + i, pc.local + i);
            fx[pc.local + i] = acc[0];
            fy[pc.local + i] = acc[1];
            fz[pc.local + i] = acc[2];
            broken += nb as u64;
        }
    }
    broken
}

#[inline(always)]
fn chunk_impl<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    let [fx, fy, fz] = f;
    let a = rows_impl::<FRACTURE>(inp, pieces, stiff, intact, [&mut *fx, &mut *fy, &mut *fz]);
    a + short_impl::<FRACTURE>(inp, pieces, stiff, intact, [fx, fy, fz])
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline(never)]
unsafe fn rows_avx2<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    rows_impl::<FRACTURE>(inp, pieces, stiff, intact, f)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_avx2<const FRACTURE: bool>(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    let [fx, fy, fz] = f;
    let a = unsafe {
        rows_avx2::<FRACTURE>(inp, pieces, stiff, intact, [&mut *fx, &mut *fy, &mut *fz])
    };
    a + short_impl::<FRACTURE>(inp, pieces, stiff, intact, [fx, fy, fz])
}

/// Internal force density of the particles of one chunk (`f` overwritten); returns the number
/// of bonds of these particles that broke. The same arithmetic runs on every path (no FMA
/// contraction), so the AVX2 build of the loop gives the scalar one's bits.
pub fn chunk(
    inp: &PmbInput,
    pieces: &[Piece],
    stiff: &[f32],
    intact: &mut [u8],
    f: [&mut [f64]; 3],
) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe {
            if inp.fracture {
                chunk_avx2::<true>(inp, pieces, stiff, intact, f)
            } else {
                chunk_avx2::<false>(inp, pieces, stiff, intact, f)
            }
        };
    }
    if inp.fracture {
        chunk_impl::<true>(inp, pieces, stiff, intact, f)
    } else {
        chunk_impl::<false>(inp, pieces, stiff, intact, f)
    }
}
