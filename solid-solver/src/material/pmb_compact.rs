//! Compact PMB kernel: each bond pair once, as [`super::pmb_half`] does, but over per-particle
//! lists of the bonds that exist, on the compact (particle-ordered) arrays instead of the padded
//! lattice. For a porous body (SPEC §4's fibre block: 7 % of its box, runs of about 3 particles
//! along x) the padded kernel's neighbour rows lie hundreds of kilobytes apart in six arrays that
//! span the whole box, and most of its units are single particles; here the working set is the
//! particles' own (u and the forces: 64 B per particle) and the bond list streams.
//!
//! The particles' u and force sums are kept here side by side, one 64-byte line per particle
//! ([`UF`]: u as (x, y, z, 0) and the sum as (x, y, z, 0)), copied in from the state's arrays
//! before the pass; the sub-step's closing pass takes the sums from there (or they are copied
//! out into the force arrays first, where pair damping adds to them). A bond's ζ, its force and
//! the two ends' sums are then one vector operation each instead of three scalar ones (the
//! kernel ran out of instruction slots, not of memory: the same loop with every neighbour in
//! L1 was no faster), and a bond's neighbour is one line to fetch, not two. |ζ|² is (ζx² +
//! ζy²) + ζz², the order a horizontal add of two bonds' squares gives, in both builds.
//!
//! Each particle h keeps the bonds to the neighbours l after it in lattice order (the upper half
//! of its stencil), with the bond's stencil offset, its index in the state layout and a copy of
//! its effective stiffness (refreshed with the state layout's `keff`), two bonds a 24-byte
//! record ([`PairRec`], with h; the state indices, read where a bond breaks, beside them): a
//! list of odd length is closed by an idle bond (see [`IDLE`]), so that the vector build walks
//! a slab as one stream of records from one base register.
//! Determinism as in the padded kernel: z-slabs of particles of thickness ≥ the stencil's reach,
//! so a slab's pairs write into that slab and the next only; even slabs in parallel, then odd
//! ones, each slab's particles in a fixed walk (tiles of rows, see [`CompactPlan::new`]):
//! every particle receives its contributions in a fixed sequence whatever the thread count.

use crate::bond::{BondConst, Layout};
use crate::lattice::Lattice;
use std::ops::Range;

/// A particle's three components and a zero, one aligned 32-byte vector.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(32))]
pub struct P4(pub [f64; 4]);

/// A particle's u and the sum of its bond forces, one 64-byte line: a bond reads its
/// neighbour's u and adds into its neighbour's sum, one line fetched for the two.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C, align(64))]
pub struct UF {
    /// (u, 0).
    pub u: P4,
    /// The force density's bond sum, (x, y, z, 0).
    pub f: P4,
}

/// Moves the lines' force sums out into the three force arrays and zeroes them for the next
/// pass (the lines and arrays of one chunk of particles).
#[inline]
pub fn take_sums(lines: &mut [UF], [x, y, z]: [&mut [f64]; 3]) {
    for (i, l) in lines.iter_mut().enumerate() {
        let [a, b, c, _] = l.f.0;
        (x[i], y[i], z[i]) = (a, b, c);
        l.f = P4::default();
    }
}

/// Puts the particles' u into their lines (the lines and arrays of one chunk of particles:
/// `x[i]`, `y[i]`, `z[i]` into line i).
#[inline]
pub fn put_u(lines: &mut [UF], [x, y, z]: [&[f64]; 3]) {
    for (i, l) in lines.iter_mut().enumerate() {
        l.u = P4([x[i], y[i], z[i], 0.0]);
    }
}

/// A stencil offset's constants as the kernel reads them, in one cache line.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(64))]
pub struct OffsetConst {
    /// (ξ, 0).
    pub xi: P4,
    /// 1 / |ξ|.
    pub inv_len: f64,
    /// (|ξ| (1 + s0))², right after `inv_len`: the vector build loads the two as one pair.
    pub break_len2: f64,
}

// The vector build's aligned load of (inv_len, break_len2).
const _: () = assert!(
    std::mem::offset_of!(OffsetConst, inv_len) % 16 == 0
        && std::mem::offset_of!(OffsetConst, break_len2)
            == std::mem::offset_of!(OffsetConst, inv_len) + 8
);

/// The state index of the idle bond that closes a list of odd length: a bond from the particle
/// to itself along the extra offset `consts[n_off]` (ξ = (1, 0, 0), 1 / |ξ| = 2, never
/// breaking), with stiffness 0. Its ζ is ξ exactly, its scale 0 × (2 − 1) = +0 and its force
/// +0: adding it changes no bit of any sum (a sum that starts at +0 is never −0).
pub const IDLE: u32 = u32::MAX;

/// One pair of list entries (two bonds of one particle h, in its list's order), as the kernel
/// streams them: one 24-byte record, read from one base register. Indices are kept
/// times 8, so that the kernel's addresses (64-byte lines, 64-byte constants) take them with a
/// scale of 8 and no shift.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[repr(C)]
pub struct PairRec {
    /// The two neighbours l (compact index, > h), as 8 l.
    pub nbr8: [u32; 2],
    /// The two bonds' effective stiffness (the state layout's `keff`, refreshed with it).
    pub kb: [f32; 2],
    /// The two bonds' stencil offsets o (indices into the solid's bonds), as 8 o.
    pub off8: [u16; 2],
    /// The particle h, as 8 h; `u32::MAX` in the record after the last.
    pub own8: u32,
}

const _: () = assert!(std::mem::size_of::<PairRec>() == 24);

/// The per-particle bond lists and the slab cut, built once at set-up.
#[derive(Debug, Clone)]
pub struct CompactPlan {
    /// Every particle's upper-half bonds that exist, two entries a record (a list of odd
    /// length closed by the idle bond), the lists in the walk's order, and one closing record.
    pub recs: Vec<PairRec>,
    /// Each record's two bonds' indices in the state layout (`intact`, `keff`); [`IDLE`] for
    /// the idle bond.
    pub sidx: Vec<[u32; 2]>,
    /// Each slab's records: a slab's particles (compact indices are in lattice order, z
    /// outermost) in the walk's order, each one's list whole.
    pub slab_pairs: Vec<Range<usize>>,
    /// The stencil's constants per offset (indexed by `off8 / 8`).
    pub consts: Vec<OffsetConst>,
}

/// The rows (lattice y) of a tile of the walk: a slab's particles are walked tile by tile,
/// each tile's z-planes in turn (see [`CompactPlan::new`]).
pub const TILE_ROWS: i64 = 16;

impl CompactPlan {
    /// Builds the lists from the lattice, the stencil, the state layout and the occupancy.
    /// A slab's particles are walked in tiles of [`TILE_ROWS`] rows (y), each tile's planes
    /// in turn and each plane's particles in lattice order: a particle's neighbours after it
    /// lie within the reach in z and y, so a tile keeps the lines the next planes' particles
    /// read again in the core's L2, where the whole slab's planes in turn (with the lists
    /// streaming through) pushed them out to L3.
    pub fn new(lat: &Lattice, bonds: &[BondConst], layout: &Layout, occ: &[u32]) -> CompactPlan {
        let np = lat.len();
        assert!(np < (u32::MAX / 8) as usize, "{np} particles");
        assert!(
            bonds.len() < (u16::MAX / 8) as usize,
            "stencil of {} offsets",
            bonds.len()
        );
        let slabs: Vec<Range<usize>> = lat.z_slab_starts().windows(2).map(|w| w[0]..w[1]).collect();
        let (mut recs, mut sidx) = (Vec::new(), Vec::new());
        let mut slab_pairs = Vec::with_capacity(slabs.len());
        let (mut walk, mut list) = (Vec::new(), Vec::new());
        for r in &slabs {
            walk.clear();
            walk.extend(r.clone());
            walk.sort_by_key(|&c| ((lat.sites[c][1] - lat.lo[1]).div_euclid(TILE_ROWS), c));
            let first = recs.len();
            for &c in &walk {
                let p = lat.pad_of[c];
                list.clear();
                for (o, b) in bonds.iter().enumerate() {
                    if b.delta <= 0 {
                        continue;
                    }
                    let l = occ[(p as isize + b.delta) as usize];
                    if l != u32::MAX {
                        list.push((l, o as u16, layout.state_index(c, o) as u32));
                    }
                }
                // An odd list gets the idle bond (see `IDLE`), so that every list is whole
                // pairs.
                if list.len() % 2 == 1 {
                    list.push((c as u32, bonds.len() as u16, IDLE));
                }
                sidx.extend(list.chunks(2).map(|e| [e[0].2, e[1].2]));
                recs.extend(list.chunks(2).map(|e| PairRec {
                    nbr8: [8 * e[0].0, 8 * e[1].0],
                    kb: [0.0; 2],
                    off8: [8 * e[0].1, 8 * e[1].1],
                    own8: 8 * c as u32,
                }));
            }
            slab_pairs.push(first..recs.len());
        }
        recs.push(PairRec {
            own8: u32::MAX,
            ..PairRec::default()
        });
        let consts = bonds
            .iter()
            .map(|b| OffsetConst {
                xi: P4([b.xi[0], b.xi[1], b.xi[2], 0.0]),
                inv_len: b.inv_len,
                break_len2: b.break_len2,
            })
            .chain(std::iter::once(OffsetConst {
                xi: P4([1.0, 0.0, 0.0, 0.0]),
                inv_len: 2.0,
                break_len2: f64::INFINITY,
            }))
            .collect();
        CompactPlan {
            recs,
            sidx,
            slab_pairs,
            consts,
        }
    }

    /// The records' stiffnesses from the state layout's `keff` (0 for the idle bond).
    pub fn refresh_kb(&mut self, keff: &[f32]) {
        for (r, sidx) in self.recs.iter_mut().zip(&self.sidx) {
            r.kb = sidx.map(|s| match s {
                IDLE => 0.0,
                s => keff[s as usize],
            });
        }
    }
}

/// Raw views shared by the slab tasks; writes are disjoint by construction (see the module).
#[derive(Clone, Copy)]
pub struct Shared {
    /// Each particle's u and its force density's sum, side by side in one cache line.
    pub uf: *mut UF,
    /// Bond state (state layout).
    pub st: *mut u8,
    /// Effective stiffness, state layout.
    pub keff: *mut f32,
    /// The plan's records (their stiffnesses are written where bonds break).
    pub recs: *mut PairRec,
    /// The plan's constants.
    pub consts: *const OffsetConst,
    /// The plan's state indices.
    pub sidx: *const [u32; 2],
}

impl Shared {
    /// Where the line of the particle `x8 / 8` starts (its u: four f64; its force sum four
    /// more).
    #[inline(always)]
    fn line(self) -> impl Fn(u32) -> *mut f64 {
        // SAFETY (of the callers' accesses): x8 / 8 indexes the particles (see `slab`).
        move |x8| unsafe { (self.uf as *mut u8).add(x8 as usize * 8) as *mut f64 }
    }
    /// The constants of the offset `o8 / 8`.
    #[inline(always)]
    fn cst(self) -> impl Fn(u16) -> *const OffsetConst {
        // SAFETY (of the callers' reads): o8 / 8 indexes the constants (see `slab`).
        move |o8| unsafe { (self.consts as *const u8).add(o8 as usize * 8) as *const OffsetConst }
    }
}

// SAFETY: the slab tasks of one colour write disjoint particles' forces and bonds.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

/// The pairs of slab `slab`, added into the lines' force sums (which are zero between passes);
/// returns the pairs broken. Runs an AVX2 build where the CPU has it unless `portable` (the same
/// arithmetic, in the same order, as the portable one, fused multiply-adds where the portable
/// one has `mul_add`: the same bits).
///
/// # Safety
/// `sh` must point at the arrays of the plan's solid (a line per particle) and at the plan's
/// records and constants, and no other task may concurrently touch the particles of slabs
/// `slab` and `slab + 1` or their bonds.
pub unsafe fn slab(
    plan: &CompactPlan,
    sh: Shared,
    slab: usize,
    fracture: bool,
    portable: bool,
) -> u64 {
    let pairs = plan.slab_pairs[slab].clone();
    #[cfg(target_arch = "x86_64")]
    if !portable && std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe {
            if fracture {
                slab_avx2::<true>(sh, pairs)
            } else {
                slab_avx2::<false>(sh, pairs)
            }
        };
    }
    unsafe {
        if fracture {
            slab_portable::<true>(sh, pairs)
        } else {
            slab_portable::<false>(sh, pairs)
        }
    }
}

/// Breaks bond `e` of record `p` if it is intact and not a no-fail one; returns whether it
/// did.
#[inline(always)]
unsafe fn break_bond(sh: Shared, p: usize, e: usize) -> bool {
    // SAFETY: p indexes the records, their state indices the state layout (see `slab`).
    unsafe {
        let r = sh.recs.add(p);
        let s = (*sh.sidx.add(p))[e] as usize;
        if *sh.st.add(s) == 1 {
            *sh.st.add(s) = 0;
            *sh.keff.add(s) = 0.0;
            (*r).kb[e] = 0.0;
            true
        } else {
            false
        }
    }
}

/// Breaks the bonds e of record `p` whose bit e of `past` is set (past their breaking length)
/// where they are intact; returns the pair's stiffnesses `w` with those it broke at 0.
#[cfg(target_arch = "x86_64")]
#[cold]
#[inline(never)]
#[target_feature(enable = "avx2")]
unsafe fn break_past(
    sh: Shared,
    p: usize,
    past: i32,
    w: std::arch::x86_64::__m128d,
    broken: &mut u64,
) -> std::arch::x86_64::__m128d {
    use std::arch::x86_64::*;
    let mut lanes = [0.0; 2];
    // SAFETY: two f64 into a two-element array.
    unsafe { _mm_storeu_pd(lanes.as_mut_ptr(), w) };
    for (e, lane) in lanes.iter_mut().enumerate() {
        // SAFETY: p indexes the records (see `slab`).
        if past >> e & 1 == 1 && unsafe { break_bond(sh, p, e) } {
            *broken += 1;
            *lane = 0.0;
        }
    }
    // SAFETY: as above.
    unsafe { _mm_loadu_pd(lanes.as_ptr()) }
}

/// Pairs ahead of the walk whose neighbours' lines the vector build prefetches: 0.93 of the
/// fibre bench's step at 64 (one process, 1 thread; 48 to 128 alike, 4 to 8 no gain), about
/// 2 500 cycles ahead at the kernel's pace, an L3 access's latency many times over.
#[cfg(target_arch = "x86_64")]
const PREFETCH_AHEAD: usize = 64;

/// The pipelined AVX2 build: the slab's records as one stream (every list is whole pairs, each
/// record names its particle), in three stages a pair apart: the loads, ζ and
/// |ζ|² of pair p + 2, the square roots and division of pair p + 1, the forces of pair p. Each
/// stage's inputs were computed an iteration earlier, so the long chain of a pair (the
/// neighbour's load, |ζ|², the square root, the division, the scatter) does not hold the
/// core's window full of waiting work. The same operations on each bond, in the same order for
/// each sum, as the portable build: the same bits. On the fibre block (AMD EPYC, 1 and 2
/// threads) the bench's step took 0.92-0.94 of the time of the same loop without the stages,
/// and 0.93-0.95 again once a pair's two bonds were checked for breaking in one compare and
/// one branch instead of a scalar compare and branch each; 0.87-0.92 again once the lists'
/// four streams (neighbour, offset, stiffness, particle) became one of records with indices
/// kept times 8 (62 instructions a pair instead of 69: no pointers reloaded from the stack, no
/// shifts to scale the indices), and 0.98 again (medians of six runs) once the records left
/// their state indices beside them (24 bytes a record instead of 32). Two changes then took
/// 0.885-0.892 of the step together at 1 thread, 0.92-0.99 at 2 (three runs a thread count,
/// the old and new loops at alternate advances of one process): a
/// prefetch of the neighbours' lines [`PREFETCH_AHEAD`] pairs ahead (the hot spots had been
/// the instructions waiting on those loads: a slab's walk meets a line first where it left
/// the L2 since another slab's walk), and the two bonds' |ζ|² in one horizontal add (five
/// instructions for the two instead of seven; the sum's order is (ζx² + ζy²) + ζz² since).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn slab_avx2<const FRACTURE: bool>(sh: Shared, pairs: Range<usize>) -> u64 {
    use std::arch::x86_64::*;
    let (p0, p1) = (pairs.start, pairs.end);
    if p0 == p1 {
        return 0;
    }
    let (recs, line, cst) = (sh.recs, sh.line(), sh.cst());
    let mut broken = 0;
    // ζ of the bond to l (as 8 l) along offset o (as 8 o), and its offset's (1 / |ξ|,
    // breaking length²).
    let bond = |l8: u32, o8: u16, uh: __m256d| {
        // SAFETY: the records index the particles and the constants (see `slab`).
        unsafe {
            let b = cst(o8);
            let ul = _mm256_load_pd(line(l8));
            let z = _mm256_add_pd(_mm256_load_pd((*b).xi.0.as_ptr()), _mm256_sub_pd(ul, uh));
            // (1 / |ξ|, breaking length²): side by side in the offset's constants.
            (z, _mm_load_pd(&(*b).inv_len))
        }
    };
    // Stage 1: pair p's two bonds up to |ζ|²; with fracture, the two compared with their
    // breaking lengths at once (one branch a pair, taken only where a bond is past s0; the
    // bonds that break there get stiffness 0).
    let load = |p: usize, broken: &mut u64| {
        // SAFETY: p < p1 indexes the records, their particles the lines (see `slab`).
        unsafe {
            let r = recs.add(p);
            let uh = _mm256_load_pd(line((*r).own8));
            let (la, lb) = ((*r).nbr8[0], (*r).nbr8[1]);
            let (za, ca) = bond(la, (*r).off8[0], uh);
            let (zb, cb) = bond(lb, (*r).off8[1], uh);
            // The two |ζ|² at once: (ζx² + ζy²) + (ζz² + 0) of each, one horizontal add of
            // the two bonds' squares and one add of its halves.
            let h = _mm256_hadd_pd(_mm256_mul_pd(za, za), _mm256_mul_pd(zb, zb));
            let r2 = _mm_add_pd(_mm256_castpd256_pd128(h), _mm256_extractf128_pd::<1>(h));
            // The pair's two stiffnesses, side by side in the record: one 8-byte load.
            let mut w = _mm_cvtps_pd(_mm_castsi128_ps(_mm_loadl_epi64(
                std::ptr::addr_of!((*r).kb) as *const __m128i,
            )));
            if FRACTURE {
                let past = _mm_movemask_pd(_mm_cmpgt_pd(r2, _mm_unpackhi_pd(ca, cb)));
                if past != 0 {
                    w = break_past(sh, p, past, w, broken);
                }
            }
            ((la, lb, za, zb), r2, w, _mm_unpacklo_pd(ca, cb))
        }
    };
    let one = _mm_set1_pd(1.0);
    // Stage 2: the two bonds' scales k (1 / |ξ| − 1 / |ζ|), in one square root and division.
    let scale = |r2: __m128d, w: __m128d, il: __m128d| {
        _mm_mul_pd(w, _mm_sub_pd(il, _mm_div_pd(one, _mm_sqrt_pd(r2))))
    };
    let (mut acc, mut acc2) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    // SAFETY: as above; slab s's pairs write particles of slabs s and s + 1 only.
    let mut h8 = unsafe { (*recs.add(p0)).own8 };
    // Stage 3: pair p's forces, into the particle's sums and its neighbours'; the particle's
    // sums out when its list ends.
    let mut forces = |p: usize, (la, lb, za, zb): (u32, u32, __m256d, __m256d), c: __m128d| {
        // SAFETY: as above.
        unsafe {
            // Each bond's force into the particle's sum and out of its neighbour's, one
            // fused multiply-add each (the portable build's `mul_add`: the same bits).
            let ca = _mm256_broadcastsd_pd(c);
            let cb = _mm256_permute4x64_pd::<0b01_01_01_01>(_mm256_castpd128_pd256(c));
            acc = _mm256_fmadd_pd(ca, za, acc);
            acc2 = _mm256_fmadd_pd(cb, zb, acc2);
            let pa = line(la).add(4);
            _mm256_store_pd(pa, _mm256_fnmadd_pd(ca, za, _mm256_load_pd(pa)));
            let pb = line(lb).add(4);
            _mm256_store_pd(pb, _mm256_fnmadd_pd(cb, zb, _mm256_load_pd(pb)));
            let next = (*recs.add(p + 1)).own8;
            if next != h8 {
                let fh = line(h8).add(4);
                _mm256_store_pd(
                    fh,
                    _mm256_add_pd(_mm256_load_pd(fh), _mm256_add_pd(acc, acc2)),
                );
                (acc, acc2) = (_mm256_setzero_pd(), _mm256_setzero_pd());
                h8 = next;
            }
        }
    };
    let (mut ends, r2, w, il) = load(p0, &mut broken);
    let mut c = scale(r2, w, il);
    let mut next = if p0 + 1 < p1 {
        load(p0 + 1, &mut broken)
    } else {
        (ends, r2, w, il)
    };
    let mut p = p0;
    while p + 2 < p1 {
        // The neighbours' lines of the pair PREFETCH_AHEAD on, into L1.
        if p + PREFETCH_AHEAD < p1 {
            // SAFETY: p + PREFETCH_AHEAD < p1 indexes the records, their neighbours the lines.
            unsafe {
                let r = recs.add(p + PREFETCH_AHEAD);
                _mm_prefetch::<_MM_HINT_T0>(line((*r).nbr8[0]) as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(line((*r).nbr8[1]) as *const i8);
            }
        }
        forces(p, ends, c);
        ends = next.0;
        c = scale(next.1, next.2, next.3);
        next = load(p + 2, &mut broken);
        p += 1;
    }
    forces(p, ends, c);
    if p + 1 < p1 {
        forces(p + 1, next.0, scale(next.1, next.2, next.3));
    }
    broken
}

/// The portable build of [`slab`]: the vector build's operations lane by lane, in its order
/// (the slab's pairs of entries in turn, the even entries' sum and the odd ones' kept apart
/// until the particle's list ends).
#[inline(always)]
unsafe fn slab_portable<const FRACTURE: bool>(sh: Shared, pairs: Range<usize>) -> u64 {
    let mut broken = 0;
    let (line, cst) = (sh.line(), sh.cst());
    let mut acc = [[0.0; 4]; 2];
    for p in pairs {
        // SAFETY: p indexes the records, their particles the lines (see `slab`).
        let r = unsafe { *sh.recs.add(p) };
        let uh = unsafe { *(line(r.own8) as *const [f64; 4]) };
        for (e, acc) in acc.iter_mut().enumerate() {
            // SAFETY: as above.
            let (ul, b) = unsafe { (*(line(r.nbr8[e]) as *const [f64; 4]), &*cst(r.off8[e])) };
            let z: [f64; 4] = std::array::from_fn(|d| b.xi.0[d] + (ul[d] - uh[d]));
            let q = z.map(|x| x * x);
            let r2 = (q[0] + q[1]) + (q[2] + q[3]);
            let mut w = r.kb[e] as f64;
            // SAFETY: as above.
            if FRACTURE && r2 > b.break_len2 && unsafe { break_bond(sh, p, e) } {
                broken += 1;
                w = 0.0;
            }
            let c = super::pmb::pair_scale(w, b.inv_len, r2);
            // SAFETY: slab s's pairs write particles of slabs s and s + 1 only (see `slab`).
            let fl = unsafe { &mut *(line(r.nbr8[e]).add(4) as *mut [f64; 4]) };
            for d in 0..4 {
                acc[d] = c.mul_add(z[d], acc[d]);
                fl[d] = (-c).mul_add(z[d], fl[d]);
            }
        }
        // SAFETY: as above.
        if unsafe { (*sh.recs.add(p + 1)).own8 } != r.own8 {
            // SAFETY: as above.
            let fh = unsafe { &mut *(line(r.own8).add(4) as *mut [f64; 4]) };
            for d in 0..4 {
                fh[d] += acc[0][d] + acc[1][d];
            }
            acc = [[0.0; 4]; 2];
        }
    }
    broken
}
