//! Short-range contact (Macek & Silling 2007) between particles not joined by an intact bond,
//! found with a hashed cell list of cell size r_c:
//!
//! C_h = Σ_l max(k_c ((r_c/|ζ_hl|)^{n_c} − 1), 0) dV (X_h − X_l)/|X_h − X_l|,  k_c = 15 c0, r_c = Δs.
//!
//! Candidates come from a Verlet list: every pair closer than r_c (1 + skin) when the list was
//! built and not joined by an intact bond then, kept while no particle has moved more than
//! r_c skin / 2 since and no bond has broken, so that every unbonded pair now closer than r_c
//! is in it. The list is built with a hashed cell list of cell size r_c (1 +
//! skin) and holds each particle's candidates in increasing index order: a particle's sum runs
//! in that order whenever the list was built, so it depends neither on the threads nor on when
//! the list was rebuilt (a resumed run gives the same bits). A sub-step in which bonds broke
//! adds the pairs of the bonds broken since the last look that were closer than r_c (1 + skin)
//! at the build, found by comparing the bond states with a copy of them in the chunks that the
//! breaking slabs write (bonds only break, so an unbonded pair stays unbonded; the list then
//! holds what a rebuild at the build's positions would, and every unbonded pair closer than
//! r_c: the same sums). A rebuild there took 56-71 ms on SPEC §4's fibre block, five to seven
//! sub-steps; the look, 0.1-0.2 ms. In an intact body the
//! list is empty, so a sub-step costs a displacement check per particle (its u against its u
//! at the build: 48 bytes), not the 27-cell search (which was half of the solid's time on
//! SPEC §4's fibre block); with candidates, the forces are taken for the particles that have
//! some, at the positions x0 + u of the pair's two ends. A particle
//! with more than `CAND_MAX` candidates (a dense pile of fragments) makes the sub-step search
//! the cells directly instead.
//!
//! The scratch is built at set-up; a step allocates nothing.

use crate::bond::CHUNK;
use crate::model::Model;
use crate::state::State;
use rayon::ThreadPool;
use rayon::prelude::*;

/// Cell-list scratch.
#[derive(Debug, Clone)]
pub struct CellList {
    /// Bucket of each particle.
    bucket: Vec<u32>,
    /// Particles sorted by bucket (stable: by index inside a bucket).
    order: Vec<u32>,
    /// `order[start[b]..start[b + 1]]` are bucket b's.
    start: Vec<u32>,
    /// Fill cursor of the counting sort.
    cursor: Vec<u32>,
    /// The positions at the last build or cell search (the sub-steps between compute theirs
    /// where a pair needs them).
    x: Vec<[f64; 3]>,
    /// Contact force densities: 0 off the particles of `active`, unless `f_dense`.
    f: [Vec<f64>; 3],
    /// The particles with candidates, in increasing order: the only ones a force from the
    /// list acts on.
    active: Vec<u32>,
    /// `f` was written for every particle (by the cell search) and is not 0 off `active`.
    f_dense: bool,
    /// The stencil offset of each lattice difference d in [-reach, reach]³ (u16::MAX where
    /// none): the bond of a candidate pair is found in constant time, not by a scan of the
    /// whole stencil.
    offset_of: Vec<u16>,
    /// The largest |d_k| of the stencil.
    reach: i32,
    /// `cand[h * CAND_MAX..][..ncand[h]]`: the particles closer to h than r_c (1 + SKIN) at
    /// the last build, in increasing order.
    cand: Vec<u32>,
    ncand: Vec<u8>,
    /// The displacements at the last build (the positions there are x0 + these, the bits of
    /// the positions the build took); infinite to ask for a build.
    u_built: Vec<[f64; 3]>,
    /// Whether the list is valid for `u_built` (false before the first build, and after a
    /// build in which some particle had more than `CAND_MAX` candidates).
    listed: bool,
    /// Builds so far (for tests and logs).
    builds: u64,
    /// Candidates in the list in all (0: nothing to do until the next build).
    total: usize,
    /// The bond states (state layout) the list holds the pairs of: those of its build, with
    /// the pairs of the bonds broken since added.
    seen: Vec<u8>,
    /// Scratch: whether each chunk's bond states differ from `seen`.
    changed: Vec<bool>,
    /// Bond states per chunk in the state layout (`CHUNK` times the stencil's offsets).
    per_chunk: usize,
    /// The first particle of each z-slab of the half-stencil kernels (`slab_first[s]..
    /// slab_first[s + 1]`: slab s's particles, and one past the last particle at the end);
    /// empty unless set ([`CellList::with_slabs`]).
    slab_first: Vec<usize>,
}

/// Candidates kept per particle.
const CAND_MAX: usize = 48;
/// The list's margin over r_c, as a fraction of r_c.
const SKIN: f64 = 0.3;

/// The index of the lattice difference `d` in an offset table of reach `r`, if inside it.
fn table_index(d: [i32; 3], r: i32) -> Option<usize> {
    if d.iter().any(|&x| x.abs() > r) {
        return None;
    }
    let w = (2 * r + 1) as usize;
    let [x, y, z] = d.map(|x| (x + r) as usize);
    Some((z * w + y) * w + x)
}

fn hash(cell: [i64; 3], mask: u64) -> u32 {
    let h = (cell[0] as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
        ^ (cell[1] as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (cell[2] as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    ((h ^ (h >> 29)) & mask) as u32
}

impl CellList {
    /// Scratch for `n` particles (a table of the next power of two above 2n buckets) of a
    /// solid with this stencil and `state_len` bond states.
    pub fn new(n: usize, stencil: &[crate::family::Offset], state_len: usize) -> CellList {
        let t = (2 * n).next_power_of_two().max(64);
        let reach = stencil
            .iter()
            .flat_map(|o| o.d.iter().map(|x| x.abs()))
            .max()
            .unwrap_or(0);
        let w = (2 * reach + 1) as usize;
        let mut offset_of = vec![u16::MAX; w * w * w];
        for (k, o) in stencil.iter().enumerate() {
            let i = table_index(o.d, reach).expect("inside its own reach");
            offset_of[i] = u16::try_from(k).expect("a stencil of fewer than 65535 offsets");
        }
        CellList {
            bucket: vec![0; n],
            order: vec![0; n],
            start: vec![0; t + 1],
            cursor: vec![0; t + 1],
            x: vec![[0.0; 3]; n],
            f: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
            active: Vec::with_capacity(n),
            f_dense: false,
            offset_of,
            reach,
            cand: vec![0; n * CAND_MAX],
            ncand: vec![0; n],
            u_built: vec![[f64::INFINITY; 3]; n],
            listed: false,
            builds: 0,
            total: 0,
            seen: vec![0; state_len],
            changed: vec![false; state_len.div_ceil(CHUNK * stencil.len().max(1))],
            per_chunk: CHUNK * stencil.len().max(1),
            slab_first: Vec::new(),
        }
    }

    /// Knows the z-slabs of the lattice's particles (of `reach` planes, as the half-stencil
    /// kernels cut them), so that the bonds broken in a pass are looked for only in the chunks
    /// of the slabs that broke them and the next ones (the chunks they write).
    pub fn with_slabs(mut self, lat: &crate::lattice::Lattice) -> CellList {
        self.slab_first = lat.z_slab_starts();
        self
    }

    /// How many times the candidate list was built.
    pub fn builds(&self) -> u64 {
        self.builds
    }

    /// Puts `l` into `h`'s candidates at its place in increasing order, unless it is there;
    /// false if the list is full.
    fn insert(&mut self, h: usize, l: usize) -> bool {
        let n = self.ncand[h] as usize;
        let list = &mut self.cand[h * CAND_MAX..(h + 1) * CAND_MAX];
        match list[..n].binary_search(&(l as u32)) {
            Ok(_) => true,
            Err(_) if n == CAND_MAX => false,
            Err(at) => {
                list.copy_within(at..n, at + 1);
                list[at] = l as u32;
                self.ncand[h] += 1;
                self.total += 1;
                true
            }
        }
    }
}

/// The stencil offset from site `a` to site `b` in an offset table of reach `reach`, if they
/// are within the stencil.
fn offset_in(table: &[u16], reach: i32, a: [i64; 3], b: [i64; 3]) -> Option<usize> {
    let d = [
        (b[0] - a[0]) as i32,
        (b[1] - a[1]) as i32,
        (b[2] - a[2]) as i32,
    ];
    let o = table[table_index(d, reach)?];
    (o != u16::MAX).then_some(o as usize)
}

/// The three force arrays, written at distinct particles by the tasks of one pass.
struct SendF([*mut f64; 3]);
// SAFETY: the tasks write disjoint entries (see `contact_from_list`).
unsafe impl Send for SendF {}
unsafe impl Sync for SendF {}

impl SendF {
    /// Writes particle h's three values.
    ///
    /// # Safety
    /// h indexes the arrays, and no other task writes h.
    unsafe fn put(&self, h: usize, v: [f64; 3]) {
        for (p, v) in self.0.iter().zip(v) {
            // SAFETY: as the function says.
            unsafe { *p.add(h) = v };
        }
    }
}

/// What the contact pass reads: the model, the state and the pool.
struct Ctx<'a> {
    model: &'a Model,
    state: &'a State,
    pool: &'a ThreadPool,
}

/// Adds the contact force densities C_h; `broke`: bonds broke in this sub-step's force
/// pass (the list must take their pairs).
#[cfg(test)]
pub(crate) fn add_contact(
    model: &Model,
    state: &State,
    cl: &mut CellList,
    force: &mut [Vec<f64>; 3],
    pool: &ThreadPool,
    broke: bool,
) {
    let broke = if broke { Broke::Somewhere } else { Broke::No };
    if contact_forces(model, state, cl, pool, broke) {
        for d in 0..3 {
            for c in 0..force[d].len() {
                force[d][c] += cl.f[d][c];
            }
        }
    }
}

/// Where a force pass broke bonds: nowhere, somewhere, or in the z-slabs whose counts are
/// not zero (the half-stencil kernels' slabs).
#[derive(Clone, Copy)]
pub(crate) enum Broke<'a> {
    No,
    Somewhere,
    InSlabs(&'a [u64]),
}

impl Broke<'_> {
    fn any(self) -> bool {
        match self {
            Broke::No => false,
            Broke::Somewhere => true,
            Broke::InSlabs(c) => c.iter().any(|&n| n > 0),
        }
    }
}

/// The contact force densities C_h into `cl.f`; returns whether there are any (false: none
/// to add, `cl.f` not written). `broke`: where this sub-step's force pass broke bonds (the
/// list must take their pairs).
pub(crate) fn contact_forces(
    model: &Model,
    state: &State,
    cl: &mut CellList,
    pool: &ThreadPool,
    broke: Broke<'_>,
) -> bool {
    let ctx = Ctx { model, state, pool };
    let rc = ctx.model.terms.contact_radius;
    // A build wherever some particle moved half a skin since the last one (the check, each
    // sub-step, is most of contact's cost while the body is intact).
    let build = !cl.listed || ctx.moved_since_build(cl);
    if build {
        ctx.store_positions(cl);
        ctx.build_candidates(cl, rc * (1.0 + SKIN));
    } else if broke.any() {
        ctx.take_broken_bonds(cl, rc * (1.0 + SKIN), broke);
    }
    if cl.listed && cl.total == 0 {
        // No unbonded pair within reach (an intact body): no contact force.
        return false;
    }
    if cl.listed {
        ctx.contact_from_list(cl);
    } else {
        if !build {
            // The list went off in the broken bonds' look: the cells need the positions.
            ctx.store_positions(cl);
        }
        ctx.contact_by_cells(cl);
    }
    true
}

impl CellList {
    /// The contact force densities of the last [`contact_forces`] that returned true.
    pub(crate) fn forces(&self) -> &[Vec<f64>; 3] {
        &self.f
    }
}

impl Ctx<'_> {
    fn position(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.model.x0[c][d] + self.state.u[d][c])
    }

    /// Whether some particle's displacement differs from its displacement at the last build
    /// by more than half the skin (in parallel over chunks of particles: 48 bytes a particle).
    fn moved_since_build(&self, cl: &CellList) -> bool {
        const K: usize = crate::forces::PARTICLE_CHUNK;
        let rc = self.model.terms.contact_radius;
        let half_skin2 = (0.5 * SKIN * rc) * (0.5 * SKIN * rc);
        let [ux, uy, uz] = &self.state.u;
        self.pool.install(|| {
            cl.u_built
                .par_chunks(K)
                .zip(ux.par_chunks(K))
                .zip(uy.par_chunks(K))
                .zip(uz.par_chunks(K))
                .any(|(((b, x), y), z)| {
                    let mut moved = false;
                    for i in 0..b.len() {
                        let d = [x[i] - b[i][0], y[i] - b[i][1], z[i] - b[i][2]];
                        moved |= d[0] * d[0] + d[1] * d[1] + d[2] * d[2] > half_skin2;
                    }
                    moved
                })
        })
    }

    /// `cl.x` = the positions now, in parallel (for a build or a cell search).
    fn store_positions(&self, cl: &mut CellList) {
        self.pool.install(|| {
            cl.x.par_chunks_mut(CHUNK).enumerate().for_each(|(j, x)| {
                for (i, x) in x.iter_mut().enumerate() {
                    *x = self.position(j * CHUNK + i);
                }
            })
        });
    }

    /// `cl.active` = the particles with candidates, after a build or an insertion; the old
    /// ones' forces zeroed first (unless the cell search wrote them all, which the next
    /// pass from the list zeroes).
    fn refresh_active(cl: &mut CellList) {
        if !cl.f_dense {
            for &h in &cl.active {
                for f in &mut cl.f {
                    f[h as usize] = 0.0;
                }
            }
        }
        cl.active.clear();
        let ncand = &cl.ncand;
        cl.active
            .extend((0..ncand.len() as u32).filter(|&h| ncand[h as usize] > 0));
    }

    fn is_intact(&self, c: usize, o: usize) -> bool {
        self.state.intact[self.model.layout.state_index(c, o)] != 0
    }

    /// Whether particles `h` and `l` are joined by an intact bond (the stencil offset found
    /// in constant time through an offset table).
    fn bonded(&self, table: &[u16], reach: i32, h: usize, l: usize) -> bool {
        offset_in(
            table,
            reach,
            self.model.lat.sites[h],
            self.model.lat.sites[l],
        )
        .is_some_and(|o| self.is_intact(h, o))
    }

    /// The contact force of the pair (h, l) on h, added to `acc`, if they are closer than
    /// r_c and not joined by an intact bond.
    #[inline]
    fn pair_contact(&self, cl: &CellList, h: usize, l: usize, acc: &mut [f64; 3]) {
        let rc = self.model.terms.contact_radius;
        let (xh, xl) = (self.position(h), self.position(l));
        let d: [f64; 3] = std::array::from_fn(|k| xh[k] - xl[k]);
        let r2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        if r2 >= rc * rc || r2 == 0.0 {
            return;
        }
        if !self.model.terms.contact_bonded && self.bonded(&cl.offset_of, cl.reach, h, l) {
            return;
        }
        let kc = self.model.terms.contact_stiffness;
        let nc = self.model.terms.contact_exponent;
        let r = r2.sqrt();
        let mag = (kc * ((rc / r).powf(nc) - 1.0)).max(0.0) * self.model.dv / r;
        for k in 0..3 {
            acc[k] += mag * d[k];
        }
    }

    /// Sorts the particles into the hashed cells of size `cell` (`cl.order`, `cl.start`).
    fn fill_cells(cl: &mut CellList, cell: f64) {
        let mask = (cl.start.len() - 2) as u64;
        let inv = 1.0 / cell;
        for c in 0..cl.x.len() {
            let cc = cl.x[c].map(|v| (v * inv).floor() as i64);
            cl.bucket[c] = hash(cc, mask);
        }
        cl.start.fill(0);
        for &b in &cl.bucket {
            cl.start[b as usize + 1] += 1;
        }
        for b in 1..cl.start.len() {
            cl.start[b] += cl.start[b - 1];
        }
        // Stable counting sort.
        cl.cursor.copy_from_slice(&cl.start);
        for c in 0..cl.x.len() {
            let b = cl.bucket[c] as usize;
            cl.order[cl.cursor[b] as usize] = c as u32;
            cl.cursor[b] += 1;
        }
    }

    /// Calls `f(l)` for every particle l != h in the 27 cells of size `cell` around h (each
    /// bucket once).
    #[inline]
    fn for_cell_neighbours(cl: &CellList, cell: f64, h: usize, mut f: impl FnMut(usize)) {
        let mask = (cl.start.len() - 2) as u64;
        let inv = 1.0 / cell;
        let cc = cl.x[h].map(|v| (v * inv).floor() as i64);
        let mut buckets = [0u32; 27];
        let mut nb = 0;
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dxx in -1..=1 {
                    buckets[nb] = hash([cc[0] + dxx, cc[1] + dy, cc[2] + dz], mask);
                    nb += 1;
                }
            }
        }
        buckets.sort_unstable();
        let mut last = u32::MAX;
        for &b in &buckets {
            if b == last {
                continue;
            }
            last = b;
            for &l in &cl.order[cl.start[b as usize] as usize..cl.start[b as usize + 1] as usize] {
                if l as usize != h {
                    f(l as usize);
                }
            }
        }
    }

    /// Rebuilds the candidate list for the current positions with the list radius `rl`.
    fn build_candidates(&self, cl: &mut CellList, rl: f64) {
        Self::fill_cells(cl, rl);
        let rl2 = rl * rl;
        let with_bonded = self.model.terms.contact_bonded;
        let (table, reach) = (&cl.offset_of[..], cl.reach);
        let mut cand = std::mem::take(&mut cl.cand);
        let mut ncand = std::mem::take(&mut cl.ncand);
        let cl_ref = &*cl;
        let overflow = self.pool.install(|| {
            cand.par_chunks_mut(CAND_MAX * CHUNK)
                .zip(ncand.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(ch, (cand, ncand))| {
                    let mut over = false;
                    for i in 0..ncand.len() {
                        let h = ch * CHUNK + i;
                        let xh = cl_ref.x[h];
                        let list = &mut cand[i * CAND_MAX..(i + 1) * CAND_MAX];
                        let mut k = 0;
                        Self::for_cell_neighbours(cl_ref, rl, h, |l| {
                            let xl = cl_ref.x[l];
                            let d: [f64; 3] = std::array::from_fn(|q| xh[q] - xl[q]);
                            if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < rl2
                                && (with_bonded || !self.bonded(table, reach, h, l))
                            {
                                if k < CAND_MAX {
                                    list[k] = l as u32;
                                }
                                k += 1;
                            }
                        });
                        if k > CAND_MAX {
                            over = true;
                            k = CAND_MAX;
                        }
                        list[..k].sort_unstable();
                        ncand[i] = k as u8;
                    }
                    over
                })
                .reduce(|| false, |a, b| a | b)
        });
        cl.total = ncand.iter().map(|&k| k as usize).sum();
        cl.cand = cand;
        cl.ncand = ncand;
        Self::refresh_active(cl);
        let [ux, uy, uz] = &self.state.u;
        for (c, b) in cl.u_built.iter_mut().enumerate() {
            *b = [ux[c], uy[c], uz[c]];
        }
        cl.seen.copy_from_slice(&self.state.intact);
        cl.listed = !overflow;
        cl.builds += 1;
    }

    /// Adds to the list the pairs of the bonds broken since it last looked (those whose
    /// states differ from `cl.seen`) that were closer than `rl` at the build, both ways, each
    /// at its place in increasing order; a list that would overflow turns the list off (the
    /// cells are searched until the next build). With the slabs that broke bonds (and the
    /// list's slabs known), only the chunks those slabs and the next ones write are compared.
    fn take_broken_bonds(&self, cl: &mut CellList, rl: f64, broke: Broke<'_>) {
        let (intact, per) = (&self.state.intact[..], cl.per_chunk);
        let mut changed = std::mem::take(&mut cl.changed);
        match broke {
            Broke::InSlabs(counts) if cl.slab_first.len() == counts.len() + 1 => {
                changed.fill(false);
                let first = &cl.slab_first;
                for s in (0..counts.len()).filter(|&s| counts[s] > 0) {
                    let (a, b) = (first[s], first[(s + 2).min(counts.len())]);
                    if a < b {
                        changed[a / CHUNK..=(b - 1) / CHUNK].fill(true);
                    }
                }
            }
            _ => changed.fill(true),
        }
        let seen = &cl.seen;
        let total = cl.total;
        self.pool.install(|| {
            changed
                .par_iter_mut()
                .enumerate()
                .filter(|(_, d)| **d)
                .for_each(|(ch, d)| *d = seen[ch * per..][..per] != intact[ch * per..][..per])
        });
        let (m, rl2) = (self.model, rl * rl);
        let with_bonded = m.terms.contact_bonded;
        for ch in (0..changed.len()).filter(|&ch| changed[ch]) {
            let now = &intact[ch * per..][..per];
            // Blocks of 64 states compared first: a changed chunk holds a few changed states.
            const B: usize = 64;
            for k in 0..per.div_ceil(B) {
                let r = k * B..((k + 1) * B).min(per);
                if cl.seen[ch * per..][r.clone()] == now[r.clone()] {
                    continue;
                }
                for i in r {
                    if cl.seen[ch * per + i] == now[i] {
                        continue;
                    }
                    cl.seen[ch * per + i] = now[i];
                    if with_bonded {
                        // Bonded pairs are in the list already.
                        continue;
                    }
                    let (o, c) = (i / CHUNK, ch * CHUNK + i % CHUNK);
                    let Some(&p) = m.lat.pad_of.get(c) else {
                        continue;
                    };
                    let l = m.occ[(p as isize + m.bonds[o].delta) as usize];
                    if l == u32::MAX {
                        continue;
                    }
                    let l = l as usize;
                    // The positions at the build, as the build took them.
                    let built = |c: usize| -> [f64; 3] {
                        std::array::from_fn(|q| m.x0[c][q] + cl.u_built[c][q])
                    };
                    let (a, b) = (built(c), built(l));
                    let d: [f64; 3] = std::array::from_fn(|q| a[q] - b[q]);
                    if d[0] * d[0] + d[1] * d[1] + d[2] * d[2] < rl2
                        && !(cl.insert(c, l) && cl.insert(l, c))
                    {
                        // Off until the next build (the next check finds u_built infinite).
                        cl.listed = false;
                        cl.u_built.fill([f64::INFINITY; 3]);
                    }
                }
            }
        }
        cl.changed = changed;
        if cl.total != total {
            Self::refresh_active(cl);
        }
    }

    /// `cl.f[.][h] = c(h)` for every particle, in parallel over chunks (each particle's own
    /// sum: no order between particles to keep).
    fn gather_contact(&self, cl: &mut CellList, c: impl Fn(&CellList, usize) -> [f64; 3] + Sync) {
        let mut f = std::mem::take(&mut cl.f);
        let cl_ref = &*cl;
        let [fx, fy, fz] = &mut f;
        self.pool.install(|| {
            fx.par_chunks_mut(CHUNK)
                .zip(fy.par_chunks_mut(CHUNK))
                .zip(fz.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(ch, ((fx, fy), fz))| {
                    for i in 0..fx.len() {
                        [fx[i], fy[i], fz[i]] = c(cl_ref, ch * CHUNK + i);
                    }
                })
        });
        cl.f = f;
    }

    /// C_h from the candidate list, for the particles that have candidates (the others' C_h
    /// stays 0), in parallel over them.
    fn contact_from_list(&self, cl: &mut CellList) {
        if std::mem::take(&mut cl.f_dense) {
            for f in &mut cl.f {
                f.fill(0.0);
            }
        }
        let mut f = std::mem::take(&mut cl.f);
        let out = SendF(f.each_mut().map(|f| f.as_mut_ptr()));
        let cl_ref = &*cl;
        self.pool.install(|| {
            cl_ref.active.par_chunks(256).for_each(|hs| {
                for &h in hs {
                    let h = h as usize;
                    let mut acc = [0.0; 3];
                    for &l in &cl_ref.cand[h * CAND_MAX..][..cl_ref.ncand[h] as usize] {
                        self.pair_contact(cl_ref, h, l as usize, &mut acc);
                    }
                    // SAFETY: h < n, and each particle is in `active` once: the tasks write
                    // disjoint entries.
                    unsafe { out.put(h, acc) };
                }
            })
        });
        cl.f = f;
    }

    /// C_h by a search of the cells of size r_c (when the list overflowed).
    fn contact_by_cells(&self, cl: &mut CellList) {
        let rc = self.model.terms.contact_radius;
        Self::fill_cells(cl, rc);
        self.gather_contact(cl, |cl, h| {
            let mut acc = [0.0; 3];
            Self::for_cell_neighbours(cl, rc, h, |l| self.pair_contact(cl, h, l, &mut acc));
            acc
        });
        // The list is rebuilt at the next sub-step's check (it is off until it fits).
        cl.u_built.fill([f64::INFINITY; 3]);
        cl.f_dense = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Solid;

    #[test]
    fn the_offset_table_finds_what_a_scan_of_the_stencil_finds() {
        use crate::schema::FamilyConvention;
        for (m, family) in [
            (3.0, FamilyConvention::PartialVolume),
            (4.5, FamilyConvention::Lammps),
        ] {
            let stencil = crate::family::stencil(m, 1.0, family);
            let cl = CellList::new(1, &stencil, 0);
            let r = cl.reach + 2;
            let mut found = 0;
            for x in -r..=r {
                for y in -r..=r {
                    for z in -r..=r {
                        let d = [x, y, z];
                        let scan = stencil.iter().position(|o| o.d == d);
                        let looked_up =
                            offset_in(&cl.offset_of, cl.reach, [0; 3], d.map(i64::from));
                        assert_eq!(scan, looked_up, "m = {m}, d = {d:?}");
                        found += scan.is_some() as usize;
                    }
                }
            }
            assert_eq!(found, stencil.len());
        }
    }

    /// The contact forces of a list built from scratch at the solid's state.
    fn fresh_list_forces(s: &Solid, pool: &ThreadPool) -> [Vec<f64>; 3] {
        let mut fresh = CellList::new(s.len(), &s.model.stencil, s.model.layout.state_len());
        assert!(contact_forces(
            &s.model,
            &s.state,
            &mut fresh,
            pool,
            Broke::No
        ));
        fresh.f
    }

    /// Two unbonded 4 x 4 x 4 blocks 4 apart along x (spacing 1, no fracture, contact on).
    fn two_blocks() -> Solid {
        let text = "version = 1\n[solid]\nspacing = 1.0\nthreads = 2\n\
            [[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = [4.0, 4.0, 4.0]\n\
            [[solid.geometry]]\nkind = \"box\"\nmin = [8.0, 0.0, 0.0]\nmax = [12.0, 4.0, 4.0]\n\
            [solid.material]\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 1.0\nfracture = false\n\
            [solid.contact]\nenabled = true\n";
        let case = crate::schema::SolidCase::from_toml_str(text, "c.toml".as_ref()).unwrap();
        Solid::new(case.solid.as_ref().unwrap()).unwrap()
    }

    /// Two unbonded blocks pressed together, then slid: the Verlet list gives the cell
    /// search's contact forces (to round-off: the sums run in another order), and it is
    /// rebuilt only once the particles have moved half the skin.
    #[test]
    fn the_candidate_list_gives_the_cell_search_forces_and_is_rebuilt_rarely() {
        let mut s = two_blocks();
        let mut worst = 0.0f64;
        let mut fmax = 0.0f64;
        for (k, shift) in [4.2, 4.25, 4.3, 4.31, 4.32, 4.45].into_iter().enumerate() {
            for c in 0..s.len() {
                let x = s.reference_position(c);
                let u = if x[0] > 6.0 {
                    [-shift, 0.02 * k as f64, 0.0]
                } else {
                    [0.0; 3]
                };
                s.set_state(c, u, [0.0; 3]);
            }
            let mut cl = s.work.contact.take().unwrap();
            let n = s.len();
            let rc = s.model.terms.contact_radius;
            let pool = s.pool.clone();
            let ctx = Ctx {
                model: &s.model,
                state: &s.state,
                pool: &pool,
            };
            if !cl.listed || ctx.moved_since_build(&cl) {
                ctx.store_positions(&mut cl);
                ctx.build_candidates(&mut cl, rc * (1.0 + SKIN));
            }
            assert!(cl.listed, "the list fits");
            ctx.contact_from_list(&mut cl);
            let listed = cl.f.clone();
            let (built, builds) = (cl.u_built.clone(), cl.builds);
            ctx.store_positions(&mut cl);
            ctx.contact_by_cells(&mut cl);
            for d in 0..3 {
                for c in 0..n {
                    fmax = fmax.max(cl.f[d][c].abs());
                    worst = worst.max((listed[d][c] - cl.f[d][c]).abs());
                }
            }
            // Put back the list state the cell search invalidated.
            cl.u_built = built;
            cl.builds = builds;
            s.work.contact = Some(cl);
        }
        assert!(fmax > 0.0, "the blocks should touch");
        assert!(
            worst <= 1e-12 * fmax,
            "list against cells: {worst:e} of {fmax:e}"
        );
        // Moves of 0.05 and 0.01 stay inside half the skin (0.15); 0.13 does not.
        let builds = s.work.contact.as_ref().unwrap().builds();
        assert!(
            (2..=4).contains(&builds),
            "{builds} builds for 6 evaluations"
        );
    }

    /// The list's forces act only on the particles with candidates, the others' staying 0:
    /// two unbonded blocks pressed together, then the upper half of one drawn back out of
    /// reach (a rebuild in which those particles leave the list): the forces have the bits of
    /// a fresh list's, every particle's. It fails when a particle that left keeps its last
    /// force (tried).
    #[test]
    fn a_particle_that_leaves_the_list_feels_no_force() {
        let mut s = two_blocks();
        let pool = s.pool.clone();
        let n = s.len();
        let mut cl = s.work.contact.take().unwrap();
        let b0 = cl.builds();
        let mut forces = Vec::new();
        for back in [0.0, 2.0] {
            for c in 0..n {
                let x = s.reference_position(c);
                let u = match (x[0] > 6.0, x[2] > 2.0) {
                    (false, _) => [0.0; 3],
                    (true, false) => [-4.3, 0.0, 0.0],
                    (true, true) => [-4.3 + back, 0.0, 0.0],
                };
                s.set_state(c, u, [0.0; 3]);
            }
            assert!(contact_forces(
                &s.model,
                &s.state,
                &mut cl,
                &pool,
                Broke::No
            ));
            let fresh = fresh_list_forces(&s, &pool);
            for d in 0..3 {
                for c in 0..n {
                    assert_eq!(cl.f[d][c].to_bits(), fresh[d][c].to_bits(), "c={c} d={d}");
                }
            }
            forces.push(cl.f.clone());
        }
        // The drawn-back particles felt a force before and none after.
        let left = (0..n).filter(|&c| {
            let x = s.reference_position(c);
            x[0] > 6.0 && x[2] > 2.0 && forces[0][0][c] != 0.0 && forces[1][0][c] == 0.0
        });
        assert!(left.count() > 0, "some particle should leave the list");
        assert_eq!(cl.builds(), b0 + 2, "a build for each arrangement");
    }

    /// A box from the origin to `max` (spacing 1, no fracture, contact on) on `threads`.
    fn contact_box(max: [f64; 3], threads: usize) -> Solid {
        let text = format!(
            "version = 1\n[solid]\nspacing = 1.0\nthreads = {threads}\n\
            [[solid.geometry]]\nkind = \"box\"\nmin = [0.0, 0.0, 0.0]\nmax = {max:?}\n\
            [solid.material]\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 1.0\nfracture = false\n\
            [solid.contact]\nenabled = true\n"
        );
        let case = crate::schema::SolidCase::from_toml_str(&text, "c.toml".as_ref()).unwrap();
        Solid::new(case.solid.as_ref().unwrap()).unwrap()
    }

    /// A bond that breaks after the list was built: its pair, unbonded now, is in contact
    /// at once (the sub-step that broke it puts its pair into the list, without a rebuild),
    /// as the cell search finds it.
    #[test]
    fn a_pair_whose_bond_breaks_enters_the_list() {
        let mut s = contact_box([2.0, 1.0, 1.0], 1);
        assert_eq!(s.len(), 2);
        // The two particles 0.8 apart: bonded, so no contact.
        s.set_state(0, [0.1, 0.0, 0.0], [0.0; 3]);
        s.set_state(1, [-0.1, 0.0, 0.0], [0.0; 3]);
        let contact_force = |s: &mut Solid, broke: bool| {
            let mut cl = s.work.contact.take().unwrap();
            cl.f.iter_mut().for_each(|f| f.fill(0.0));
            s.work.contact = Some(cl);
            let before = s.work.force[0][1];
            let pool = s.pool.clone();
            let mut cl = s.work.contact.take().unwrap();
            add_contact(&s.model, &s.state, &mut cl, &mut s.work.force, &pool, broke);
            s.work.contact = Some(cl);
            s.work.force[0][1] - before
        };
        assert_eq!(contact_force(&mut s, false), 0.0);
        // Break the bond both ways (as the kernel and its mirror pass do).
        for (c, l) in [(0usize, 1usize), (1, 0)] {
            let o = (0..s.model.bonds.len())
                .find(|&o| {
                    s.has_neighbour(c, o)
                        && s.model.occ
                            [(s.model.lat.pad_of[c] as isize + s.model.bonds[o].delta) as usize]
                            == l as u32
                })
                .unwrap();
            let i = s.model.layout.state_index(c, o);
            s.state.intact[i] = 0;
        }
        s.work.keff_stale = true;
        // Without the broken bond's pair the list would miss it; with it, particle 1 is
        // pushed to +x by 15 c0 (1/0.8 - 1) dV, and the list was not built again.
        let builds = s.work.contact.as_ref().unwrap().builds();
        let f = contact_force(&mut s, true);
        let want = 15.0 * s.model.mat.c0 * (1.0 / 0.8 - 1.0) * s.model.dv;
        assert!((f / want - 1.0).abs() < 1e-12, "{f} vs {want}");
        assert_eq!(s.work.contact.as_ref().unwrap().builds(), builds);
    }

    /// A compressed, jittered block (3,072 particles: three chunks, eight z-slabs) whose bonds
    /// across a plane and some others break after the list was built: the pairs taken from
    /// the changed bond states give the bits of a list built afresh at the new state, without
    /// a rebuild; then a second cut, told by the slabs' counts of what they broke (as the
    /// half-stencil kernels count it), again.
    #[test]
    fn the_broken_bonds_pairs_give_the_bits_of_a_fresh_list() {
        let mut s = contact_box([16.0, 8.0, 24.0], 2);
        let mut seed = 11u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        // Neighbours along z 0.85 apart (inside r_c = 1), jittered by up to 0.04.
        for c in 0..s.len() {
            let x = s.reference_position(c);
            let u = std::array::from_fn(|d| {
                let j = 0.08 * (rnd() - 0.5);
                if d == 2 { -0.15 * x[2] + j } else { j }
            });
            s.set_state(c, u, [0.0; 3]);
        }
        let pool = s.pool.clone();
        let n = s.len();
        let mut cl = s.work.contact.take().unwrap();
        contact_forces(&s.model, &s.state, &mut cl, &pool, Broke::No);
        assert_eq!(cl.total, 0, "every pair within reach is bonded");
        let builds = cl.builds();
        // Then a move inside half the skin (0.15): the list stays, built at other positions.
        for c in 0..s.len() {
            let u: [f64; 3] = std::array::from_fn(|d| s.state.u[d][c] + 0.1 * (rnd() - 0.5));
            s.set_state(c, u, [0.0; 3]);
        }
        // The z-slab of a particle, as the half-stencil kernels cut them.
        let reach = s.model.lat.pad.max(1) as i64;
        let z0 = s.model.lat.sites.iter().map(|x| x[2]).min().unwrap();
        let n_slabs = s.model.lat.n[2].div_ceil(reach as usize);
        let slab = |s: &Solid, c: usize| ((s.model.lat.sites[c][2] - z0) / reach) as usize;
        // Breaks each bond (both ways) whose ends `cut` separates; counts them by the slab of
        // the lower end (the kernels' owner of the pair).
        let breaks = |s: &mut Solid, cut: &dyn Fn([f64; 3], [f64; 3]) -> bool| {
            let mut counts = vec![0u64; n_slabs];
            for c in 0..s.len() {
                for o in 0..s.model.bonds.len() {
                    let p = s.model.lat.pad_of[c] as isize + s.model.bonds[o].delta;
                    let l = s.model.occ[p as usize];
                    let i = s.model.layout.state_index(c, o);
                    if l != u32::MAX
                        && s.state.intact[i] == 1
                        && cut(s.reference_position(c), s.reference_position(l as usize))
                    {
                        s.state.intact[i] = 0;
                        counts[slab(s, c.min(l as usize))] += 1;
                    }
                }
            }
            counts
        };
        let fresh = |s: &Solid| fresh_list_forces(s, &pool);
        type Cut = dyn Fn([f64; 3], [f64; 3]) -> bool;
        // Across the plane z = 8 (the first two chunks' seam) and the bonds along x of the
        // particles at z < 4; then across the plane x = 8 (every slab).
        let cuts: [(&Cut, bool); 2] = [
            (
                &|a, b| {
                    (a[2] - 8.0) * (b[2] - 8.0) < 0.0
                        || (a[2] < 4.0 && b[2] < 4.0 && a[1] == b[1] && a[2] == b[2])
                },
                false,
            ),
            (&|a, b| (a[0] - 8.0) * (b[0] - 8.0) < 0.0, true),
        ];
        for (cut, by_slabs) in cuts {
            let counts = breaks(&mut s, cut);
            assert!(counts.iter().sum::<u64>() > 0);
            let broke = if by_slabs {
                Broke::InSlabs(&counts)
            } else {
                Broke::Somewhere
            };
            assert!(contact_forces(&s.model, &s.state, &mut cl, &pool, broke));
            assert!(cl.listed);
            assert_eq!(cl.builds(), builds, "no rebuild");
            let want = fresh(&s);
            let mut fmax = 0.0f64;
            for d in 0..3 {
                for c in 0..n {
                    assert_eq!(
                        cl.f[d][c].to_bits(),
                        want[d][c].to_bits(),
                        "particle {c}, axis {d}"
                    );
                    fmax = fmax.max(want[d][c].abs());
                }
            }
            assert!(fmax > 0.0, "the cut faces should touch");
        }
        s.work.contact = Some(cl);
    }
}
