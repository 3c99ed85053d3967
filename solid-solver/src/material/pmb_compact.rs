//! Compact PMB kernel: each bond pair once, as [`super::pmb_half`] does, but over per-particle
//! lists of the bonds that exist, on the compact (particle-ordered) arrays instead of the padded
//! lattice. For a porous body (SPEC §4's fibre block: 7 % of its box, runs of about 3 particles
//! along x) the padded kernel's neighbour rows lie hundreds of kilobytes apart in six arrays that
//! span the whole box, and most of its units are single particles; here the working set is the
//! particles' own (u and the forces: 48 B per particle) and the bond list streams.
//!
//! Each particle h keeps the bonds to the neighbours l after it in lattice order (the upper half
//! of its stencil), with the bond's stencil offset and its index in the state layout, and a copy
//! of the effective stiffness in list order (`kb`, refreshed with the state layout's `keff`).
//! Determinism as in the padded kernel: z-slabs of particles of thickness ≥ the stencil's reach,
//! so a slab's pairs write into that slab and the next only; even slabs in parallel, then odd
//! ones, each slab's particles in order: every particle receives its contributions in a fixed
//! sequence whatever the thread count.

use crate::bond::{BondConst, Layout};
use crate::lattice::Lattice;
use std::ops::Range;

/// The per-particle bond lists and the slab cut, built once at set-up.
#[derive(Debug, Clone)]
pub struct CompactPlan {
    /// `start[h]..start[h + 1]`: particle h's entries in the lists below.
    pub start: Vec<u32>,
    /// The neighbour l (compact index, > h).
    pub nbr: Vec<u32>,
    /// The stencil offset of the bond (index into the solid's bonds).
    pub off: Vec<u16>,
    /// The bond's index in the state layout (`intact`, `keff`).
    pub sidx: Vec<u32>,
    /// The particles of each slab (compact indices are in lattice order, z outermost).
    pub slabs: Vec<Range<usize>>,
}

impl CompactPlan {
    /// Builds the lists from the lattice, the stencil, the state layout and the occupancy.
    pub fn new(lat: &Lattice, bonds: &[BondConst], layout: &Layout, occ: &[u32]) -> CompactPlan {
        let np = lat.len();
        let plane = lat.padded[0] * lat.padded[1];
        let reach = lat.pad.max(1);
        let mut start = Vec::with_capacity(np + 1);
        let (mut nbr, mut off, mut sidx) = (Vec::new(), Vec::new(), Vec::new());
        start.push(0u32);
        for c in 0..np {
            let p = lat.pad_of[c];
            for (o, b) in bonds.iter().enumerate() {
                if b.delta <= 0 {
                    continue;
                }
                let l = occ[(p as isize + b.delta) as usize];
                if l != u32::MAX {
                    nbr.push(l);
                    off.push(o as u16);
                    sidx.push(layout.state_index(c, o) as u32);
                }
            }
            start.push(nbr.len() as u32);
        }
        let nz = lat.n[2];
        let n_slabs = nz.div_ceil(reach);
        let mut slabs = vec![0..0; n_slabs];
        let mut at = 0;
        for (s, r) in slabs.iter_mut().enumerate() {
            let k_end = ((s + 1) * reach).min(nz);
            let first = at;
            while at < np && lat.pad_of[at] / plane - lat.pad < k_end {
                at += 1;
            }
            *r = first..at;
        }
        assert!(
            bonds.len() <= u16::MAX as usize,
            "stencil of {} offsets",
            bonds.len()
        );
        CompactPlan {
            start,
            nbr,
            off,
            sidx,
            slabs,
        }
    }
}

/// Raw views shared by the slab tasks; writes are disjoint by construction (see the module).
#[derive(Clone, Copy)]
pub struct Shared {
    /// Compact force densities.
    pub f: [*mut f64; 3],
    /// Bond state (state layout).
    pub st: *mut u8,
    /// Effective stiffness, state layout.
    pub keff: *mut f32,
    /// Effective stiffness, list order.
    pub kb: *mut f32,
}

// SAFETY: the slab tasks of one colour write disjoint particles' forces and bonds.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

/// The pairs of slab `slab`, added into the compact forces (which the caller zeroed); returns
/// the pairs broken. Runs an AVX2 + FMA build where the CPU has them (the same arithmetic:
/// `mul_add` is a fused multiply-add in both builds, in hardware or in software).
///
/// # Safety
/// `sh` must point at the arrays of the plan's solid, and no other task may concurrently touch
/// the particles of slabs `slab` and `slab + 1` or their bonds.
pub unsafe fn slab(
    plan: &CompactPlan,
    bonds: &[BondConst],
    u: [&[f64]; 3],
    sh: Shared,
    slab: usize,
    fracture: bool,
) -> u64 {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe { slab_avx2(plan, bonds, u, sh, slab, fracture) };
    }
    unsafe { slab_impl(plan, bonds, u, sh, slab, fracture) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn slab_avx2(
    plan: &CompactPlan,
    bonds: &[BondConst],
    u: [&[f64]; 3],
    sh: Shared,
    slab: usize,
    fracture: bool,
) -> u64 {
    unsafe { slab_impl(plan, bonds, u, sh, slab, fracture) }
}

#[inline(always)]
unsafe fn slab_impl(
    plan: &CompactPlan,
    bonds: &[BondConst],
    u: [&[f64]; 3],
    sh: Shared,
    slab: usize,
    fracture: bool,
) -> u64 {
    let [ux, uy, uz] = u;
    let mut broken = 0;
    for h in plan.slabs[slab].clone() {
        let (uxh, uyh, uzh) = (ux[h], uy[h], uz[h]);
        let mut acc = [0.0; 3];
        let r = plan.start[h] as usize..plan.start[h + 1] as usize;
        for i in r {
            let l = plan.nbr[i] as usize;
            let b = &bonds[plan.off[i] as usize];
            let zx = b.xi[0] + (ux[l] - uxh);
            let zy = b.xi[1] + (uy[l] - uyh);
            let zz = b.xi[2] + (uz[l] - uzh);
            let r2 = zx.mul_add(zx, zy.mul_add(zy, zz * zz));
            // SAFETY: i indexes the list, its state index the state layout (see the caller).
            let mut w = unsafe { *sh.kb.add(i) } as f64;
            if fracture && r2 > b.break_len2 {
                let s = plan.sidx[i] as usize;
                unsafe {
                    if *sh.st.add(s) == 1 {
                        *sh.st.add(s) = 0;
                        *sh.keff.add(s) = 0.0;
                        *sh.kb.add(i) = 0.0;
                        broken += 1;
                        w = 0.0;
                    }
                }
            }
            let c = super::pmb::pair_scale(w, b.inv_len, r2);
            let f = [c * zx, c * zy, c * zz];
            for d in 0..3 {
                acc[d] += f[d];
                unsafe { *sh.f[d].add(l) -= f[d] };
            }
        }
        for d in 0..3 {
            unsafe { *sh.f[d].add(h) += acc[d] };
        }
    }
    broken
}
