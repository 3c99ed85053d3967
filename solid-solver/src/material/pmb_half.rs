//! Half-stencil PMB kernel: each bond pair is evaluated once (one square root, one division)
//! and its force added to both ends, +f to h and −f to l.
//!
//! Only the offsets with a positive padded-index distance (the "upper" half of the stencil)
//! are visited; the pair's state byte is that of its lower end h. Forces accumulate into padded
//! arrays. Work is cut into z-slabs of thickness T ≥ the stencil reach, so a slab's pairs write
//! only into that slab and the next one. Two colours: all even slabs run (in parallel), then all
//! odd slabs. Within a colour no two slabs write the same particle, and each particle receives
//! its contributions from a fixed sequence (slab s − 1's pass, then its own slab's, each in
//! row/offset order), so the sums do not depend on the thread count. The slab cut depends only
//! on the lattice.
//!
//! After a pass that broke bonds, [`mirror`] copies the state of each pair to the lower-half
//! entry of its upper end (so the full state array, which the rest of the solver reads, stays
//! symmetric).

use crate::bond::{BondConst, CHUNK, Layout};
use crate::lattice::Lattice;
use std::ops::Range;

/// Lanes per register block.
pub const BLOCK: usize = 4;

/// One offset of the upper half.
#[derive(Debug, Clone, Copy)]
pub struct HalfBond {
    /// Padded-index distance (> 0).
    pub delta: usize,
    /// ξ.
    pub xi: [f64; 3],
    /// 1 / |ξ|.
    pub inv_len: f64,
    /// (|ξ| (1 + s0))².
    pub break_len2: f64,
    /// `o · CHUNK`: this offset's place inside a chunk's state block.
    pub soff: usize,
}

/// A run of consecutive particles inside one chunk.
#[derive(Debug, Clone, Copy)]
pub struct HalfPiece {
    /// Padded index of the first particle.
    pub pad: usize,
    /// Index in the state array of (first particle, offset 0).
    pub state: usize,
    /// Number of particles.
    pub len: usize,
    /// Compact index of the first particle.
    pub first: usize,
}

/// The slab plan, built once at set-up.
#[derive(Debug, Clone)]
pub struct HalfPlan {
    /// The upper-half offsets.
    pub bonds: Vec<HalfBond>,
    /// (lower-half offset o', its opposite's index in `bonds` order as a full offset, δ of o')
    /// for the mirror pass: state(c, o') = state(c + δ_o', opp(o')).
    pub lower: Vec<(usize, usize, isize)>,
    /// Pieces, slab after slab.
    pub pieces: Vec<HalfPiece>,
    /// `pieces[slabs[s].clone()]` are slab s's.
    pub slabs: Vec<Range<usize>>,
    /// Padded range each even slab zeroes before its pass (its own planes and the next slab's).
    pub zero: Vec<Range<usize>>,
}

impl HalfPlan {
    /// Builds the plan for a lattice, its stencil constants and the state layout.
    pub fn new(lat: &Lattice, bonds: &[BondConst], layout: &Layout) -> HalfPlan {
        let plane = lat.padded[0] * lat.padded[1];
        let reach = lat.pad.max(1);
        let half: Vec<HalfBond> = bonds
            .iter()
            .enumerate()
            .filter(|(_, b)| b.delta > 0)
            .map(|(o, b)| HalfBond {
                delta: b.delta as usize,
                xi: b.xi,
                inv_len: b.inv_len,
                break_len2: b.break_len2,
                soff: o * CHUNK,
            })
            .collect();
        let lower: Vec<(usize, usize, isize)> = bonds
            .iter()
            .enumerate()
            .filter(|(_, b)| b.delta < 0)
            .map(|(o, b)| {
                let opp = bonds
                    .iter()
                    .position(|q| q.delta == -b.delta)
                    .expect("stencils are symmetric");
                (o, opp, b.delta)
            })
            .collect();
        let nz = lat.n[2];
        let n_slabs = nz.div_ceil(reach);
        let mut pieces = Vec::new();
        let mut slabs = vec![0..0; n_slabs];
        for ch in 0..layout.n_chunks {
            for pc in layout.chunk_pieces(ch) {
                let k = pc.pad / plane - lat.pad;
                let s = k / reach;
                if slabs[s].is_empty() {
                    slabs[s] = pieces.len()..pieces.len();
                }
                pieces.push(HalfPiece {
                    pad: pc.pad,
                    state: ch * CHUNK * layout.n_off + pc.local,
                    len: pc.len,
                    first: ch * CHUNK + pc.local,
                });
                slabs[s].end = pieces.len();
            }
        }
        let zero = (0..n_slabs)
            .map(|s| {
                let a = (lat.pad + s * reach) * plane;
                let b = (lat.pad + ((s + 2) * reach).min(nz)) * plane;
                a..b
            })
            .collect();
        HalfPlan {
            bonds: half,
            lower,
            pieces,
            slabs,
            zero,
        }
    }
}

/// Raw views shared by the slab tasks. Writes are disjoint by construction (see the module).
#[derive(Clone, Copy)]
pub struct Shared {
    /// Padded force arrays.
    pub f: [*mut f64; 3],
    /// Bond state.
    pub st: *mut u8,
}

impl Shared {
    /// The state pointer (a method, so that closures capture the whole `Shared`).
    pub fn state(&self) -> *mut u8 {
        self.st
    }
}

// SAFETY: the slab tasks of one colour write disjoint particles' forces and state bytes.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

/// Inputs of a pass.
pub struct HalfInput<'a> {
    /// Padded displacements.
    pub u: [&'a [f64]; 3],
    /// Per-bond stiffness (layout of the state).
    pub stiff: &'a [f32],
    /// The plan.
    pub plan: &'a HalfPlan,
    /// Whether bonds may break.
    pub fracture: bool,
}

#[inline(always)]
unsafe fn ld4(p: *const f64) -> [f64; BLOCK] {
    unsafe { (p as *const [f64; BLOCK]).read_unaligned() }
}

#[inline(always)]
unsafe fn st4(p: *mut f64, v: [f64; BLOCK]) {
    unsafe { (p as *mut [f64; BLOCK]).write_unaligned(v) }
}

/// The pairs of `BLOCK` consecutive particles at padded `p` (state index `s`); lanes below
/// `skip` were done by the previous, overlapping block and contribute nothing. Returns the
/// pairs broken among lanes `skip..`.
#[inline(always)]
unsafe fn block<const FRACTURE: bool>(
    inp: &HalfInput,
    sh: Shared,
    p: usize,
    s: usize,
    skip: usize,
) -> u32 {
    const B: usize = BLOCK;
    let [ux, uy, uz] = inp.u;
    let uxh: [f64; B] = ux[p..p + B].try_into().unwrap();
    let uyh: [f64; B] = uy[p..p + B].try_into().unwrap();
    let uzh: [f64; B] = uz[p..p + B].try_into().unwrap();
    let live: [u8; B] = std::array::from_fn(|i| (i >= skip) as u8);
    let mut ax = [0.0; B];
    let mut ay = [0.0; B];
    let mut az = [0.0; B];
    let mut nb = [0u32; B];
    for b in &inp.plan.bonds {
        let q = p + b.delta;
        let uxl: &[f64; B] = ux[q..q + B].try_into().unwrap();
        let uyl: &[f64; B] = uy[q..q + B].try_into().unwrap();
        let uzl: &[f64; B] = uz[q..q + B].try_into().unwrap();
        let base = s + b.soff;
        let kb: &[f32; B] = inp.stiff[base..base + B].try_into().unwrap();
        let stp = unsafe { sh.st.add(base) } as *mut [u8; B];
        let mut stv = unsafe { stp.read_unaligned() };
        let [xx, xy, xz] = b.xi;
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
            let mut lam = stv[i];
            if FRACTURE {
                let keep = lam & (((r2 <= b.break_len2) as u8) | (lam >> 1) | 2);
                nb[i] += ((lam - keep) & live[i]) as u32;
                stv[i] = keep;
                lam = keep;
            }
            w[i] = kb[i] as f64 * (lam & live[i]) as f64;
            zxa[i] = zx;
            zya[i] = zy;
            zza[i] = zz;
            r2a[i] = r2;
        }
        if FRACTURE {
            unsafe { stp.write_unaligned(stv) };
        }
        let ir: [f64; B] = std::array::from_fn(|i| 1.0 / r2a[i].sqrt());
        let mut fx = [0.0; B];
        let mut fy = [0.0; B];
        let mut fz = [0.0; B];
        for i in 0..B {
            let c = w[i] * (b.inv_len - ir[i]);
            fx[i] = c * zxa[i];
            fy[i] = c * zya[i];
            fz[i] = c * zza[i];
            ax[i] += fx[i];
            ay[i] += fy[i];
            az[i] += fz[i];
        }
        unsafe {
            for (d, fv) in [fx, fy, fz].into_iter().enumerate() {
                let ptr = sh.f[d].add(q);
                let mut v = ld4(ptr);
                for i in 0..B {
                    v[i] -= fv[i];
                }
                st4(ptr, v);
            }
        }
    }
    unsafe {
        for (d, av) in [ax, ay, az].into_iter().enumerate() {
            let ptr = sh.f[d].add(p);
            let mut v = ld4(ptr);
            for i in 0..B {
                v[i] += av[i];
            }
            st4(ptr, v);
        }
    }
    nb.iter().sum()
}

/// One particle (rows shorter than a block); the same arithmetic per pair.
#[inline(always)]
unsafe fn single<const FRACTURE: bool>(inp: &HalfInput, sh: Shared, p: usize, s: usize) -> u32 {
    let [ux, uy, uz] = inp.u;
    let mut acc = [0.0; 3];
    let mut nb = 0;
    for b in &inp.plan.bonds {
        let q = p + b.delta;
        let base = s + b.soff;
        let stp = unsafe { sh.st.add(base) };
        let zx = b.xi[0] + (ux[q] - ux[p]);
        let zy = b.xi[1] + (uy[q] - uy[p]);
        let zz = b.xi[2] + (uz[q] - uz[p]);
        let r2 = zx * zx + zy * zy + zz * zz;
        let mut lam = unsafe { *stp };
        if FRACTURE {
            let keep = lam & (((r2 <= b.break_len2) as u8) | (lam >> 1) | 2);
            nb += (lam - keep) as u32;
            unsafe { *stp = keep };
            lam = keep;
        }
        let w = inp.stiff[base] as f64 * (lam & 1) as f64;
        let c = w * (b.inv_len - 1.0 / r2.sqrt());
        let f = [c * zx, c * zy, c * zz];
        for d in 0..3 {
            acc[d] += f[d];
            unsafe { *sh.f[d].add(q) -= f[d] };
        }
    }
    for d in 0..3 {
        unsafe { *sh.f[d].add(p) += acc[d] };
    }
    nb
}

#[inline(always)]
unsafe fn slab_impl<const FRACTURE: bool>(
    inp: &HalfInput,
    sh: Shared,
    slab: usize,
    zero: bool,
) -> u64 {
    let plan = inp.plan;
    if zero {
        let r = plan.zero[slab].clone();
        for d in 0..3 {
            unsafe { std::ptr::write_bytes(sh.f[d].add(r.start), 0, r.len()) };
        }
    }
    let mut broken = 0u64;
    for pc in &plan.pieces[plan.slabs[slab].clone()] {
        if pc.len >= BLOCK {
            let mut i = 0;
            let mut done = 0;
            while done < pc.len {
                i = i.min(pc.len - BLOCK);
                let nb = unsafe { block::<FRACTURE>(inp, sh, pc.pad + i, pc.state + i, done - i) };
                broken += nb as u64;
                done = i + BLOCK;
                i += BLOCK;
            }
        } else {
            for i in 0..pc.len {
                broken += unsafe { single::<FRACTURE>(inp, sh, pc.pad + i, pc.state + i) } as u64;
            }
        }
    }
    broken
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn slab_avx2<const FRACTURE: bool>(
    inp: &HalfInput,
    sh: Shared,
    slab: usize,
    zero: bool,
) -> u64 {
    unsafe { slab_impl::<FRACTURE>(inp, sh, slab, zero) }
}

/// The pairs of slab `slab`, added into the padded forces (zeroing its zero range first when
/// `zero`); returns the pairs broken.
///
/// # Safety
/// `sh` must point at padded force arrays and the state array of the plan's solid, and no
/// other task may concurrently touch the particles of slabs `slab` and `slab + 1`.
pub unsafe fn slab(inp: &HalfInput, sh: Shared, slab: usize, zero: bool) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe {
            if inp.fracture {
                slab_avx2::<true>(inp, sh, slab, zero)
            } else {
                slab_avx2::<false>(inp, sh, slab, zero)
            }
        };
    }
    unsafe {
        if inp.fracture {
            slab_impl::<true>(inp, sh, slab, zero)
        } else {
            slab_impl::<false>(inp, sh, slab, zero)
        }
    }
}

/// Copies each pair's state to the lower-half entry of its upper end, for the particles of
/// slab `slab` (whose lower-half neighbours lie in slabs `slab − 1` and `slab`).
///
/// # Safety
/// `st` must be the plan's state array; no task may concurrently write the upper-half entries
/// or this slab's lower-half entries.
pub unsafe fn mirror(plan: &HalfPlan, occ: &[u32], layout: &Layout, st: *mut u8, slab: usize) {
    for pc in &plan.pieces[plan.slabs[slab].clone()] {
        for i in 0..pc.len {
            let p = pc.pad + i;
            let s = pc.state + i;
            for &(o, opp, delta) in &plan.lower {
                let l = occ[(p as isize + delta) as usize];
                if l != u32::MAX {
                    let from = layout.state_index(l as usize, opp);
                    unsafe { *st.add(s + o * CHUNK) = *st.add(from) };
                }
            }
        }
    }
}
