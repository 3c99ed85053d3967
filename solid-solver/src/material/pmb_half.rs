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

/// One block (or single particle) of the kernel.
#[derive(Debug, Clone, Copy)]
pub struct HalfUnit {
    /// Padded index of the first particle.
    pub pad: usize,
    /// Index in the state array of (first particle, offset 0).
    pub state: usize,
    /// Lanes below this were done by the previous, overlapping block (blocks only).
    pub skip: u8,
    /// A single particle (a piece shorter than a block), not a block.
    pub single: bool,
    /// `offsets[offs as usize..(offs + n_offs) as usize]` are its offsets, in `bonds` order.
    pub offs: u32,
    /// How many.
    pub n_offs: u32,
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
    /// The kernel's work: blocks of `BLOCK` particles and single particles, slab after slab,
    /// each with the upper-half offsets at which at least one of its particles has a
    /// neighbour. On a porous body most stencil offsets of a particle are empty; a unit visits
    /// only the others (a dense block's units keep the whole half stencil).
    pub units: Vec<HalfUnit>,
    /// `units[unit_slabs[s].clone()]` are slab s's.
    pub unit_slabs: Vec<Range<usize>>,
    /// The units' offset lists (indices into `bonds`), concatenated.
    pub offsets: Vec<u16>,
    /// The particles' runs `(padded start, length)` each even slab zeroes before its pass: those
    /// in its own planes and the next slab's. Only the particles' entries are zeroed (the forces
    /// at empty sites are never read, and the kernel adds only exact zeros there:
    /// zero-stiffness lanes), which on a porous body is a small part of the planes.
    pub zero_runs: Vec<Vec<(usize, usize)>>,
    /// One past the largest padded index a pass reads or writes.
    pub end: usize,
}

impl HalfPlan {
    /// Builds the plan for a lattice, its stencil constants, the state layout and the
    /// occupancy of the padded lattice (`u32::MAX` where no particle sits).
    pub fn new(lat: &Lattice, bonds: &[BondConst], layout: &Layout, occ: &[u32]) -> HalfPlan {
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
        // x-offset-major order: consecutive offsets then write different rows, so a force load
        // never overlaps the store just before it (a failed store-to-load forward stalls).
        let mut half = half;
        half.sort_by(|a, b| a.xi[0].total_cmp(&b.xi[0]).then(a.delta.cmp(&b.delta)));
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
        let zero_runs = (0..n_slabs)
            .map(|s| {
                let a = (lat.pad + s * reach) * plane;
                let b = (lat.pad + ((s + 2) * reach).min(nz)) * plane;
                let r = a..b;
                lat.segments
                    .iter()
                    .filter(|sg| r.contains(&sg.pad_start))
                    .map(|sg| (sg.pad_start, sg.len))
                    .collect()
            })
            .collect();
        // The units, in the order the kernel has always swept them (pieces in order; within a
        // piece blocks at 0, B, 2B, .., the last one moved back to end at the piece's end), so
        // that every particle receives its contributions in the same sequence as before.
        let mut units = Vec::new();
        let mut unit_slabs = vec![0..0; n_slabs];
        let mut offsets: Vec<u16> = Vec::new();
        let occupied = |q: usize| occ.get(q).is_some_and(|&l| l != u32::MAX);
        for (s_idx, range) in slabs.iter().enumerate() {
            unit_slabs[s_idx].start = units.len();
            for pc in &pieces[range.clone()] {
                let mut push = |pad: usize, state: usize, skip: usize, lanes: usize, single| {
                    let offs = offsets.len() as u32;
                    for (o, b) in half.iter().enumerate() {
                        if (skip..lanes).any(|i| occupied(pad + i + b.delta)) {
                            offsets.push(o as u16);
                        }
                    }
                    units.push(HalfUnit {
                        pad,
                        state,
                        skip: skip as u8,
                        single,
                        offs,
                        n_offs: offsets.len() as u32 - offs,
                    });
                };
                if pc.len >= BLOCK {
                    let mut i = 0;
                    let mut done = 0;
                    while done < pc.len {
                        i = i.min(pc.len - BLOCK);
                        push(pc.pad + i, pc.state + i, done - i, BLOCK, false);
                        done = i + BLOCK;
                        i += BLOCK;
                    }
                } else {
                    for i in 0..pc.len {
                        push(pc.pad + i, pc.state + i, 0, 1, true);
                    }
                }
            }
            unit_slabs[s_idx].end = units.len();
        }
        let dmax = half.iter().map(|b| b.delta).max().unwrap_or(0);
        let end = pieces
            .iter()
            .map(|p| p.pad + p.len.max(BLOCK) + dmax)
            .max()
            .unwrap_or(0);
        assert!(
            half.len() <= u16::MAX as usize,
            "stencil of {} offsets",
            half.len()
        );
        HalfPlan {
            end,
            bonds: half,
            lower,
            pieces,
            slabs,
            units,
            unit_slabs,
            offsets,
            zero_runs,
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
    /// Effective stiffness c0 g Γ dV λ (0 once broken), the layout of the state.
    pub keff: *mut f32,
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
unsafe fn block<const FRACTURE: bool, const TAIL: bool>(
    inp: &HalfInput,
    sh: Shared,
    p: usize,
    s: usize,
    skip: usize,
    offs: &[u16],
) -> u32 {
    const B: usize = BLOCK;
    let [ux, uy, uz] = inp.u;
    let uxh: [f64; B] = ux[p..p + B].try_into().unwrap();
    let uyh: [f64; B] = uy[p..p + B].try_into().unwrap();
    let uzh: [f64; B] = uz[p..p + B].try_into().unwrap();
    let live: [f64; B] = std::array::from_fn(|i| (i >= skip) as u8 as f64);
    let mut ax = [0.0; B];
    let mut ay = [0.0; B];
    let mut az = [0.0; B];
    let mut nb = 0u32;
    let bonds = &inp.plan.bonds[..];
    for &o in offs {
        // SAFETY: the plan's offsets index its bonds.
        let b = unsafe { bonds.get_unchecked(o as usize) };
        let q = p + b.delta;
        // SAFETY: q + B <= plan.end (<= the padded length, checked once per pass).
        let (uxl, uyl, uzl) = unsafe {
            (
                ld4(ux.as_ptr().add(q)),
                ld4(uy.as_ptr().add(q)),
                ld4(uz.as_ptr().add(q)),
            )
        };
        let base = s + b.soff;
        let kb: [f32; B] = unsafe { (sh.keff.add(base) as *const [f32; B]).read_unaligned() };
        let [xx, xy, xz] = b.xi;
        let mut w = [0.0; B];
        let mut zxa = [0.0; B];
        let mut zya = [0.0; B];
        let mut zza = [0.0; B];
        let mut r2a = [0.0; B];
        let mut far = false;
        for i in 0..B {
            let zx = xx + (uxl[i] - uxh[i]);
            let zy = xy + (uyl[i] - uyh[i]);
            let zz = xz + (uzl[i] - uzh[i]);
            let r2 = zx.mul_add(zx, zy.mul_add(zy, zz * zz));
            far |= r2 > b.break_len2;
            w[i] = if TAIL {
                kb[i] as f64 * live[i]
            } else {
                kb[i] as f64
            };
            zxa[i] = zx;
            zya[i] = zy;
            zza[i] = zz;
            r2a[i] = r2;
        }
        if FRACTURE && far {
            // Rare: some lane is past the critical stretch. Break its bond unless it is a
            // no-fail one (bit 1); a lane of the overlap was broken already (state 0).
            for i in 0..B {
                if r2a[i] > b.break_len2 {
                    let stp = unsafe { sh.st.add(base + i) };
                    let lam = unsafe { *stp };
                    if lam == 1 {
                        unsafe {
                            *stp = 0;
                            *sh.keff.add(base + i) = 0.0;
                        }
                        nb += 1;
                        w[i] = 0.0;
                    }
                }
            }
        }
        let c: [f64; B] = std::array::from_fn(|i| super::pmb::pair_scale(w[i], b.inv_len, r2a[i]));
        for i in 0..B {
            ax[i] = c[i].mul_add(zxa[i], ax[i]);
            ay[i] = c[i].mul_add(zya[i], ay[i]);
            az[i] = c[i].mul_add(zza[i], az[i]);
        }
        unsafe {
            for (d, z) in [zxa, zya, zza].into_iter().enumerate() {
                let ptr = sh.f[d].add(q);
                let mut v = ld4(ptr);
                for i in 0..B {
                    v[i] = (-c[i]).mul_add(z[i], v[i]);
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
    nb
}

/// One particle (rows shorter than a block); the same arithmetic per pair.
#[inline(always)]
unsafe fn single<const FRACTURE: bool>(
    inp: &HalfInput,
    sh: Shared,
    p: usize,
    s: usize,
    offs: &[u16],
) -> u32 {
    let [ux, uy, uz] = inp.u;
    let mut acc = [0.0; 3];
    let mut nb = 0;
    let bonds = &inp.plan.bonds[..];
    for &o in offs {
        // SAFETY: the plan's offsets index its bonds.
        let b = unsafe { bonds.get_unchecked(o as usize) };
        let q = p + b.delta;
        let base = s + b.soff;
        let zx = b.xi[0] + (ux[q] - ux[p]);
        let zy = b.xi[1] + (uy[q] - uy[p]);
        let zz = b.xi[2] + (uz[q] - uz[p]);
        let r2 = zx * zx + zy * zy + zz * zz;
        let mut w = unsafe { *sh.keff.add(base) } as f64;
        if FRACTURE && r2 > b.break_len2 {
            let stp = unsafe { sh.st.add(base) };
            if unsafe { *stp } == 1 {
                unsafe {
                    *stp = 0;
                    *sh.keff.add(base) = 0.0;
                }
                nb += 1;
                w = 0.0;
            }
        }
        let c = super::pmb::pair_scale(w, b.inv_len, r2);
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
        for &(a, n) in &plan.zero_runs[slab] {
            for d in 0..3 {
                unsafe { std::ptr::write_bytes(sh.f[d].add(a), 0, n) };
            }
        }
    }
    let mut broken = 0u64;
    for u in &plan.units[plan.unit_slabs[slab].clone()] {
        let offs = &plan.offsets[u.offs as usize..(u.offs + u.n_offs) as usize];
        let nb = unsafe {
            if u.single {
                single::<FRACTURE>(inp, sh, u.pad, u.state, offs)
            } else if u.skip == 0 {
                block::<FRACTURE, false>(inp, sh, u.pad, u.state, 0, offs)
            } else {
                block::<FRACTURE, true>(inp, sh, u.pad, u.state, u.skip as usize, offs)
            }
        };
        broken += nb as u64;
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

/// The pairs of slab `slab`, added into the padded forces (zeroing its particles' entries
/// there and in the next slab first when `zero`); returns the pairs broken.
///
/// # Safety
/// `sh` must point at padded force arrays and the state array of the plan's solid, and no
/// other task may concurrently touch the particles of slabs `slab` and `slab + 1`.
pub unsafe fn slab(inp: &HalfInput, sh: Shared, slab: usize, zero: bool) -> u64 {
    assert!(inp.u.iter().all(|u| u.len() >= inp.plan.end));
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
