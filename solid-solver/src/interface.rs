//! Interface particles (SPEC §3): the 3D sector criterion, the inward normal and frame, A_h and
//! the gap rule for fresh crack faces.
//!
//! Sectors are the cones around the 26 lattice directions (each family offset belongs to the
//! direction it is closest to in angle). A sector is *empty* when it holds no intact bond: either
//! no particle at all, or only broken bonds whose mean current distance
//! r_hk = Σ |X_l − X_h| (1 − λ) / Σ (1 − λ) exceeds r_thr. A particle is on the interface when
//! at least N_v empty sectors form a connected patch (sectors are adjacent when their directions
//! differ by at most one step in each component).
//!
//! A particle on the interface now but not at start lies on a crack surface: it gets a fluid
//! force only once the crack has opened by more than `gap_factor` Δf (the mean opening
//! r_hk − mean |ξ| over its broken sectors); until then it is flagged unforced.
//!
//! Areas (`interface.area = "faces"`, the default): a particle's exposed lattice faces are the
//! six faces of its cube whose neighbour site is empty. Each counts e_f · n(x_f), with n(x_f)
//! the outward normal at the face's centre (extrapolated from the particle's normal with a
//! least-squares fit of its gradient), which gives its share of the initial surface A0_h: on a
//! plane at any angle these add up to the plane's area, on a smooth body to its area. A face
//! whose bond broke adds |b_h| Δs², b_h the vector sum of the broken faces, as the crack opens:
//! A_h = A0_h + |b_h| Δs² (docs/ibm.md, "What the solid receives"). The pressure acts on the
//! vector area (a_h + b_h) Δs², which closes exactly over any body, at the pressure point
//! ([`Solid::interface_markers`]), while the smooth normal n_h, which the probes follow, is
//! tilted near edges. The forcing's spreading volume is a shell of the fluid's spacing,
//! dV_h = A_h Δf, and the material surface lies at the 1/2 level of the Roma-smoothed lattice
//! occupancy along the normal (Δs / 2 on a flat face and on crack faces;
//! `Marker::surface_offset`).

use crate::state::InterfaceProgress;
use crate::view::View;

/// The 26 directions, in (z, y, x) order.
pub fn directions() -> [[i32; 3]; 26] {
    let mut out = [[0; 3]; 26];
    let mut n = 0;
    for z in -1..=1 {
        for y in -1..=1 {
            for x in -1..=1 {
                if (x, y, z) != (0, 0, 0) {
                    out[n] = [x, y, z];
                    n += 1;
                }
            }
        }
    }
    out
}

/// The interface detection's tables and what it found at set-up (its progress since is in
/// [`InterfaceProgress`]).
#[derive(Debug, Clone, Default)]
pub struct InterfaceState {
    /// Sector of each stencil offset.
    pub sector_of: Vec<u8>,
    /// Adjacency bit masks of the 26 sectors.
    pub adjacent: [u32; 26],
    /// On the interface at start.
    pub initial: Vec<bool>,
    /// Number of interface particles at start.
    pub n_initial: usize,
    /// Stencil offsets of the six face neighbours (+x, −x, +y, −y, +z, −z).
    pub faces: [Option<usize>; 6],
    /// A0_h / Δs²: the particle's share of the initial surface (exposed faces projected on its
    /// initial outward normal; 0 inside).
    pub area0: Vec<f64>,
    /// Distance / Δs from the particle's centre to the body's smooth surface along its initial
    /// outward normal (the 1/2 level of the smoothed occupancy; 1/2 on a flat face), for the
    /// particles of the initial surface.
    pub offset0: Vec<f64>,
    /// The bond states at the last detection after breaks (empty: not known, the next one scans
    /// every particle): a detection re-examines only the chunks whose bytes changed since.
    pub seen: Vec<u8>,
    /// Whether each particle has a broken bond (the set `InterfaceProgress::cracked` lists).
    pub is_cracked: Vec<bool>,
    /// Scratch: the classification of each cracked particle.
    pub classified: Vec<(bool, f64)>,
    /// Scratch: the interface particles in index order (the markers' order).
    pub on_list: Vec<u32>,
    /// Σ ξ Γ dV and Σ Γ dV over each particle's reference family, in stencil order: the
    /// [`frame`] sums of a particle with every bond intact, taken once.
    pub family_sums: Vec<([f64; 3], f64)>,
    /// Scratch: the displacements as one (x, y, z, 0) vector per particle, filled before the
    /// markers are built (a neighbour's is then one load from one cache line, not three).
    pub u4: Vec<[f64; 4]>,
    /// The stencil offset of each entry of the model's neighbour list (`nbr`, in family
    /// order): [`family_u_sums`] walks the two lists side by side instead of the mask's bits.
    pub fam_off: Vec<u16>,
    /// Γ dV of each stencil offset, in one table of the first-level cache.
    pub gdv: Vec<f64>,
}

/// The unit vectors of the six faces, in the order of [`InterfaceState::faces`].
const FACE_DIRECTIONS: [[i32; 3]; 6] = [
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
];

impl InterfaceState {
    /// Sector tables and the initial detection, with the progress it starts from (the
    /// particles on the interface at start, no gaps, nothing cracked).
    pub fn new(s: View<'_>) -> (InterfaceState, InterfaceProgress) {
        let dirs = directions();
        let unit = |d: [i32; 3]| {
            let v = d.map(|x| x as f64);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        let sector_of = s
            .model
            .stencil
            .iter()
            .map(|o| {
                let e = unit(o.d);
                let mut best = (0, f64::MIN);
                for (k, d) in dirs.iter().enumerate() {
                    let u = unit(*d);
                    let dot = e[0] * u[0] + e[1] * u[1] + e[2] * u[2];
                    if dot > best.1 + 1e-12 {
                        best = (k, dot);
                    }
                }
                best.0 as u8
            })
            .collect();
        let mut adjacent = [0u32; 26];
        for a in 0..26 {
            for b in 0..26 {
                if a != b && (0..3).all(|k| (dirs[a][k] - dirs[b][k]).abs() <= 1) {
                    adjacent[a] |= 1 << b;
                }
            }
        }
        let faces = FACE_DIRECTIONS.map(|f| s.model.stencil.iter().position(|o| o.d == f));
        let n = s.len();
        let mut st = InterfaceState {
            sector_of,
            adjacent,
            initial: vec![false; n],
            n_initial: 0,
            faces,
            area0: vec![0.0; n],
            offset0: vec![0.5; n],
            seen: vec![],
            is_cracked: vec![],
            classified: vec![],
            on_list: vec![],
            u4: vec![],
            fam_off: {
                assert!(
                    s.model.bonds.len() <= usize::from(u16::MAX),
                    "a stencil of over 2^16 offsets"
                );
                let mut off = Vec::with_capacity(s.model.nbr.len());
                (0..n).for_each(|c| off.extend(s.family(c).map(|o| o as u16)));
                off
            },
            gdv: s.model.bonds.iter().map(|b| b.gamma_dv).collect(),
            family_sums: (0..n)
                .map(|c| {
                    let (mut xi, mut w) = ([0.0; 3], 0.0);
                    for o in s.family(c) {
                        let b = &s.model.bonds[o];
                        for d in 0..3 {
                            xi[d] += b.xi[d] * b.gamma_dv;
                        }
                        w += b.gamma_dv;
                    }
                    (xi, w)
                })
                .collect(),
        };
        let on: Vec<bool> = (0..n).map(|c| st.classify(s, c).0).collect();
        // Outward normals of the particles on the surface (exposed faces or found by the
        // sector rule), each computed once for the areas and the surface offsets.
        let empty: Vec<[f64; 3]> = (0..n).map(|c| st.face_vectors(s, c).0).collect();
        let normal: Vec<[f64; 3]> = (0..n)
            .map(|c| {
                if on[c] || empty[c] != [0.0; 3] {
                    frame_by_position(s, c)[0].map(|x| -x)
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        st.area0 = initial_face_areas(&st, s, &empty, &normal);
        for c in 0..n {
            if on[c] {
                st.offset0[c] = surface_distance(s, c, normal[c]);
            }
        }
        st.initial = on.clone();
        st.n_initial = on.iter().filter(|&&b| b).count();
        let progress = InterfaceProgress {
            gap: vec![0.0; n],
            on,
            cracked: vec![],
            dirty: false,
        };
        (st, progress)
    }

    /// The vector sums (in faces) of particle `c`'s faces whose neighbour site is empty, and of
    /// those whose bond is broken.
    pub fn face_vectors(&self, s: View<'_>, c: usize) -> ([f64; 3], [f64; 3]) {
        self.face_vectors_of(s, c, false)
    }

    /// [`InterfaceState::face_vectors`]; with `all_intact` (the particle has no broken bond)
    /// without reading the bond states.
    pub fn face_vectors_of(&self, s: View<'_>, c: usize, all_intact: bool) -> ([f64; 3], [f64; 3]) {
        let (mut empty, mut broken) = ([0.0; 3], [0.0; 3]);
        for (f, o) in self.faces.iter().enumerate() {
            let e = FACE_DIRECTIONS[f].map(|x| x as f64);
            let add = |v: &mut [f64; 3]| (0..3).for_each(|d| v[d] += e[d]);
            match o {
                Some(o) if s.has_neighbour(c, *o) => {
                    if !all_intact && !s.is_intact(c, *o) {
                        add(&mut broken);
                    }
                }
                // No neighbour site in the family (a horizon below Δs cannot happen) or none there.
                _ => add(&mut empty),
            }
        }
        (empty, broken)
    }

    /// (on the interface, crack opening) of particle `c` now.
    pub fn classify(&self, s: View<'_>, c: usize) -> (bool, f64) {
        let mut intact = [0u32; 26];
        let mut broken = [0u32; 26];
        let mut dist = [0.0f64; 26];
        let mut refd = [0.0f64; 26];
        let xh = s.position(c);
        for (o, l) in s.family_with_neighbours(c) {
            let k = self.sector_of[o] as usize;
            if s.is_intact(c, o) {
                intact[k] += 1;
            } else {
                broken[k] += 1;
                let xl = s.position(l);
                dist[k] += (0..3).map(|d| (xl[d] - xh[d]).powi(2)).sum::<f64>().sqrt();
                refd[k] += s.model.bonds[o].len;
            }
        }
        let r_thr = s.model.terms.r_thr;
        let mut empty = 0u32;
        let mut gap = 0.0f64;
        for k in 0..26 {
            if intact[k] > 0 {
                continue;
            }
            if broken[k] == 0 {
                empty |= 1 << k;
            } else if dist[k] / broken[k] as f64 > r_thr {
                empty |= 1 << k;
                gap = gap.max((dist[k] - refd[k]) / broken[k] as f64);
            }
        }
        // Largest connected patch of empty sectors.
        let mut left = empty;
        let mut best = 0;
        while left != 0 {
            let seed = left.trailing_zeros();
            let mut patch = 1u32 << seed;
            loop {
                let mut grow = patch;
                let mut m = patch;
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    grow |= self.adjacent[k] & empty;
                    m &= m - 1;
                }
                if grow == patch {
                    break;
                }
                patch = grow;
            }
            best = best.max(patch.count_ones());
            left &= !patch;
        }
        (best as usize >= s.model.terms.empty_sectors, gap)
    }
}

/// A0_h / Δs² of every particle: each face whose neighbour site is empty counts e_f · n(x_f),
/// with n(x_f) the outward normal at the face's centre, x_f = X_h + e_f Δs / 2.
///
/// Evaluating the normal at the particle centre instead would bias the sum low by the
/// surface's curvature over half a spacing (0.92 of pi D^2 on a voxel sphere of D / Δs = 8,
/// 0.96 at 16). So n(x_f) = n_h + S e_f Δs / 2, with S the gradient of the normal, fitted by
/// least squares to the normals of the surface particles among the 26 lattice neighbours.
///
/// `empty[c]`: the vector sum of `c`'s faces whose neighbour site is empty; `normal[c]`: its
/// outward normal (set wherever `empty[c]` is not zero).
fn initial_face_areas(
    st: &InterfaceState,
    s: View<'_>,
    empty: &[[f64; 3]],
    normal: &[[f64; 3]],
) -> Vec<f64> {
    let n = s.len();
    let unit = |v: [f64; 3]| {
        let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if l > 0.0 { v.map(|x| x / l) } else { v }
    };
    let mut area = vec![0.0; n];
    for c in 0..n {
        if empty[c] == [0.0; 3] {
            continue;
        }
        let nc = normal[c];
        // M = Σ dX dX^T + n n^T (the normal direction regularises a fit over a surface),
        // G = Σ dn dX^T; S = G M^-1, in units of 1 / Δs.
        let mut m = [[0.0; 3]; 3];
        let mut g = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] = nc[a] * nc[b];
            }
        }
        let site = s.site(c);
        for dz in -1..=1i64 {
            for dy in -1..=1i64 {
                for dx in -1..=1i64 {
                    if (dx, dy, dz) == (0, 0, 0) {
                        continue;
                    }
                    let Some(l) = s.particle_at([site[0] + dx, site[1] + dy, site[2] + dz]) else {
                        continue;
                    };
                    if empty[l] == [0.0; 3] {
                        continue;
                    }
                    let d = [dx as f64, dy as f64, dz as f64];
                    for a in 0..3 {
                        for b in 0..3 {
                            m[a][b] += d[a] * d[b];
                            g[a][b] += (normal[l][a] - nc[a]) * d[b];
                        }
                    }
                }
            }
        }
        let mi = inverse3(m);
        let mut sum = 0.0;
        for (f, dir) in FACE_DIRECTIONS.iter().enumerate() {
            if st.faces[f].is_some_and(|o| s.has_neighbour(c, o)) {
                continue;
            }
            let e = dir.map(|x| x as f64);
            // S e_f = G (M^-1 e_f).
            let w: [f64; 3] = std::array::from_fn(|a| (0..3).map(|b| mi[a][b] * e[b]).sum());
            let nf = unit(std::array::from_fn(|a| {
                nc[a] + 0.5 * (0..3).map(|b| g[a][b] * w[b]).sum::<f64>()
            }));
            sum += (e[0] * nf[0] + e[1] * nf[1] + e[2] * nf[2]).max(0.0);
        }
        area[c] = sum;
    }
    area
}

/// Roma, Peskin & Berger's three-point kernel (as the fluid's immersed boundary uses it).
fn roma(r: f64) -> f64 {
    let r = r.abs();
    if r <= 0.5 {
        (1.0 + (1.0 - 3.0 * r * r).sqrt()) / 3.0
    } else if r <= 1.5 {
        (5.0 - 3.0 * r - (1.0 - 3.0 * (1.0 - r) * (1.0 - r)).max(0.0).sqrt()) / 6.0
    } else {
        0.0
    }
}

/// The occupancy of the reference lattice smoothed with the Roma kernel, at the point `q` (in
/// spacings, relative to the site of particle `c`). It is 1/2 exactly on a flat face (the kernel
/// is a partition of unity with phi(1/2) = 1/2, phi(3/2) = 0) and follows a curved body's
/// smooth surface rather than its staircase.
fn smoothed_occupancy(s: View<'_>, c: usize, q: [f64; 3]) -> f64 {
    let site = s.site(c);
    let lo = q.map(|x| (x - 1.5).ceil() as i64);
    let mut sum = 0.0;
    for k in lo[2]..lo[2] + 4 {
        let wz = roma(q[2] - k as f64);
        if wz == 0.0 {
            continue;
        }
        for j in lo[1]..lo[1] + 4 {
            let wy = roma(q[1] - j as f64);
            if wy == 0.0 {
                continue;
            }
            for i in lo[0]..lo[0] + 4 {
                let wx = roma(q[0] - i as f64);
                if wx != 0.0
                    && s.particle_at([site[0] + i, site[1] + j, site[2] + k])
                        .is_some()
                {
                    sum += wx * wy * wz;
                }
            }
        }
    }
    sum
}

/// Distance / Δs from particle `c` to the 1/2 level of the smoothed occupancy along `n_out`
/// (bisection between the centre and the first point outside; 1/2 when the centre itself is
/// below the level, as on a body thinner than the kernel).
fn surface_distance(s: View<'_>, c: usize, n_out: [f64; 3]) -> f64 {
    let level = |t: f64| smoothed_occupancy(s, c, n_out.map(|x| t * x)) - 0.5;
    if level(0.0) <= 0.0 {
        return 0.5;
    }
    let (mut a, mut b) = (0.0, 0.25);
    while level(b) > 0.0 {
        a = b;
        b += 0.25;
        if b > 2.0 {
            return 0.5;
        }
    }
    for _ in 0..30 {
        let m = 0.5 * (a + b);
        if level(m) > 0.0 {
            a = m;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

/// The inverse of a symmetric positive definite 3 x 3 matrix (cofactors).
fn inverse3(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let c = |i: usize, j: usize| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
        m[i1][j1] * m[i2][j2] - m[i1][j2] * m[i2][j1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    std::array::from_fn(|i| std::array::from_fn(|j| c(j, i) / det))
}

/// [`frame`] with the bonds summed from the particles' positions, x_l − x_h: what the set-up's
/// surface classification reads (the initial face areas). Summed from ξ, the normals of
/// symmetric corners have exactly equal components, and their ties break the other way on
/// some particles: the default case then broke 84,732 bonds by step 900 against 84,348 with
/// these (with [`frame`] only for the markers of each step: 84,348, the simulated time equal to
/// 1e-15).
pub fn frame_by_position(s: View<'_>, c: usize) -> [[f64; 3]; 3] {
    let xh = s.position(c);
    let mut eta = [0.0; 3];
    let mut w = 0.0;
    s.for_each_intact_bond(c, |o, l, _, _| {
        let xl = s.position(l);
        let g = s.model.bonds[o].gamma_dv;
        for d in 0..3 {
            eta[d] += (xl[d] - xh[d]) * g;
        }
        w += g;
    });
    finish_frame(s, eta, w)
}

/// Unit inward normal n_in = η/|η|, η = Σ_l (x_l − x_h) λ Γ dV / Σ_l λ Γ dV, and a frame
/// (t, b = n_in × t). A particle with no intact bond gets n_in = −e_z.
///
/// The deformed bond x_l − x_h is taken as ξ + u_l − u_h, so that the sum reads the
/// neighbours' displacements and the offsets' ξ, not their reference positions:
/// η = Σ ξ g + (Σ u_l g − u_h Σ g) with g = λ Γ dV (ξ exact where X_l − X_h rounds).
pub fn frame(s: View<'_>, c: usize) -> [[f64; 3]; 3] {
    let [ux, uy, uz] = &s.state.u;
    let bonds = &s.model.bonds[..];
    // The sums in locals, not behind a closure's references (which kept them in memory: a
    // store and a reload per bond and component).
    let (mut xi, mut ul, mut w) = ([0.0; 3], [0.0; 3], 0.0);
    for (o, l) in s.family_with_neighbours(c) {
        if !s.is_intact(c, o) {
            continue;
        }
        let b = &bonds[o];
        let g = b.gamma_dv;
        let ulv = [ux[l], uy[l], uz[l]];
        for d in 0..3 {
            xi[d] += b.xi[d] * g;
            ul[d] += ulv[d] * g;
        }
        w += g;
    }
    let uh = [ux[c], uy[c], uz[c]];
    let eta: [f64; 3] = std::array::from_fn(|d| xi[d] + (ul[d] - uh[d] * w));
    finish_frame(s, eta, w)
}

/// [`frame`] of a particle whose bonds are all intact (none broken: it is not in
/// [`InterfaceProgress::cracked`]), from `ul`, its Σ_l u_l Γ dV by [`family_u_sums`]: Σ ξ g
/// and Σ g from the set-up's [`InterfaceState::family_sums`], and no bond state read (one
/// particle's states lie `CHUNK` bytes apart, in a few sets of the first-level cache: a miss
/// per bond). The same sums in the same order, so the same bits.
pub fn frame_all_intact(
    s: View<'_>,
    tables: &InterfaceState,
    c: usize,
    ul: [f64; 4],
) -> [[f64; 3]; 3] {
    let (xi, w) = tables.family_sums[c];
    let uh = tables.u4[c];
    let eta: [f64; 3] = std::array::from_fn(|d| xi[d] + (ul[d] - uh[d] * w));
    finish_frame(s, eta, w)
}

/// Σ_l u_l Γ dV over the whole reference family of each particle of `cs`, into `out`, from
/// [`InterfaceState::u4`] (filled from the state): the sums [`frame`] takes of a particle
/// whose bonds are all intact, in its order (stencil order, one running sum a component,
/// starting from +0), so the same bits. Two particles at a time, so that their two chains
/// of additions overlap (a particle's 51 on the fibre block are one chain); an AVX2 build
/// where the CPU has it unless `portable` (the same operations lane by lane).
pub fn family_u_sums(
    s: View<'_>,
    tables: &InterfaceState,
    cs: &[u32],
    out: &mut [[f64; 4]],
    portable: bool,
) {
    assert_eq!(cs.len(), out.len());
    let (m, t) = (s.model, tables);
    assert_eq!(t.fam_off.len(), m.nbr.len());
    let lists = SumLists {
        start: &m.nbr_start,
        nbr: &m.nbr,
        off: &t.fam_off,
        gdv: &t.gdv,
        u4: &t.u4,
    };
    #[cfg(target_arch = "x86_64")]
    if !portable && std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports the features the function was compiled for.
        return unsafe { u_sums_avx2(lists, cs, out) };
    }
    let _ = portable;
    u_sums(lists, cs, out)
}

/// What [`family_u_sums`] reads: each particle's entries (`start`), their neighbours and
/// stencil offsets, Γ dV by offset, and the displacements.
#[derive(Clone, Copy)]
struct SumLists<'a> {
    start: &'a [u32],
    nbr: &'a [u32],
    off: &'a [u16],
    gdv: &'a [f64],
    u4: &'a [[f64; 4]],
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn u_sums_avx2(t: SumLists<'_>, cs: &[u32], out: &mut [[f64; 4]]) {
    u_sums(t, cs, out)
}

#[inline(always)]
fn u_sums(t: SumLists<'_>, cs: &[u32], out: &mut [[f64; 4]]) {
    // One bond into a running sum, all four lanes (the fourth is 0).
    let add = |acc: &mut [f64; 4], l: u32, o: u16| {
        let (u, g) = (t.u4[l as usize], t.gdv[o as usize]);
        for d in 0..4 {
            acc[d] += u[d] * g;
        }
    };
    let entries = |c: u32| {
        let c = c as usize;
        let r = t.start[c] as usize..t.start[c + 1] as usize;
        (&t.nbr[r.clone()], &t.off[r])
    };
    let walk = |acc: &mut [f64; 4], n: &[u32], o: &[u16]| {
        for (&l, &q) in n.iter().zip(o) {
            add(acc, l, q);
        }
    };
    let mut pairs = cs.chunks_exact(2);
    let mut outs = out.chunks_exact_mut(2);
    for (c, o) in (&mut pairs).zip(&mut outs) {
        let ((na, oa), (nb, ob)) = (entries(c[0]), entries(c[1]));
        let (mut a, mut b) = ([0.0; 4], [0.0; 4]);
        // Both lists' bonds in lockstep while both have one, then the longer one's tail.
        let k = na.len().min(nb.len());
        let both = (na[..k].iter().zip(&oa[..k])).zip(nb[..k].iter().zip(&ob[..k]));
        for ((&la, &qa), (&lb, &qb)) in both {
            add(&mut a, la, qa);
            add(&mut b, lb, qb);
        }
        walk(&mut a, &na[k..], &oa[k..]);
        walk(&mut b, &nb[k..], &ob[k..]);
        (o[0], o[1]) = (a, b);
    }
    for (&c, o) in pairs.remainder().iter().zip(outs.into_remainder()) {
        let (n, of) = entries(c);
        let mut a = [0.0; 4];
        walk(&mut a, n, of);
        *o = a;
    }
}

// Inlined: called, its η went through memory as three stores read back as one load of two,
// which the store buffer cannot forward (the frame's hottest instruction in a profile; the
// build's time with and without the inlining did not differ beyond the machine's noise).
#[inline(always)]
fn finish_frame(s: View<'_>, eta: [f64; 3], w: f64) -> [[f64; 3]; 3] {
    let norm = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt();
    let n = if w > 0.0 && norm > 1e-12 * s.model.lat.spacing * w {
        eta.map(|x| x / norm)
    } else {
        [0.0, 0.0, -1.0]
    };
    // Tangent: n × e_k for the axis e_k least aligned with n.
    let k = (0..3)
        .min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
        .unwrap();
    // e_k by selects, not stored at an index and read back (the same values).
    let e: [f64; 3] = std::array::from_fn(|d| if d == k { 1.0 } else { 0.0 });
    let t = cross(n, e);
    let tn = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
    let t = t.map(|x| x / tn);
    [n, t, cross(n, t)]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::schema::SolidCase;
    use crate::solid::Solid;

    /// A small fibre block (PMB, s0 = 0.004, 2 threads) displaced by a smooth field and moving
    /// along x, for the frame and marker tests.
    pub(crate) fn displaced_fibre_block() -> Solid {
        let text = "version = 1\n[solid]\nspacing = 1.0\nthreads = 2\n[[solid.geometry]]\nkind = \"fibres\"\nmin = [0.0, 0.0, 0.0]\nmax = [24.0, 20.0, 10.0]\ndiameter = 3.0\nlength = 14.0\nspread_deg = 10.0\nsolid_fraction = 0.12\nseed = 3\n[solid.material]\nmodel = \"pmb\"\nE = 1.0\nnu = 0.25\nrho = 1.0\ns0 = 0.004\n";
        let sec = SolidCase::from_toml_str(text, "t.toml".as_ref())
            .unwrap()
            .solid
            .unwrap();
        let mut s = Solid::new(&sec).unwrap();
        for c in 0..s.len() {
            let x = s.reference_position(c);
            let u = [
                1e-3 * (0.3 * x[1]).sin(),
                2e-3 * (0.2 * x[2]).cos(),
                1e-3 * (0.1 * x[0]).sin(),
            ];
            s.set_state(c, u, [1e-4 * (0.2 * x[0]).cos(), 0.0, 0.0]);
        }
        s
    }

    /// The family walk by the neighbour mask visits exactly the offsets that have a neighbour,
    /// in increasing order; so the frame summed over it gives the bits of the one that tests
    /// every offset.
    #[test]
    fn the_family_walk_gives_the_frame_of_the_full_stencil_scan() {
        let mut s = displaced_fibre_block();
        s.cut(0, 12.0);
        let v = s.view();
        let mut with_bonds = 0;
        for c in 0..s.len() {
            let all: Vec<usize> = (0..v.model.bonds.len())
                .filter(|&o| v.neighbour(c, o).is_some())
                .collect();
            assert_eq!(v.family(c).collect::<Vec<_>>(), all, "c={c}");
            // The frame's sums taken over every offset, in the same order: the same bits.
            let uh = v.displacement(c);
            let (mut xi, mut ul, mut w) = ([0.0f64; 3], [0.0f64; 3], 0.0);
            // And from the deformed positions, as the definition reads: the same to round-off.
            let xh = v.position(c);
            let mut by_position = [0.0f64; 3];
            for o in 0..v.model.bonds.len() {
                let Some(l) = v.neighbour(c, o) else { continue };
                if !v.is_intact(c, o) {
                    continue;
                }
                let (b, ulv, xl) = (&v.model.bonds[o], v.displacement(l), v.position(l));
                let g = b.gamma_dv;
                for d in 0..3 {
                    xi[d] += b.xi[d] * g;
                    ul[d] += ulv[d] * g;
                    by_position[d] += (xl[d] - xh[d]) * g;
                }
                w += g;
            }
            let eta: [f64; 3] = std::array::from_fn(|d| xi[d] + (ul[d] - uh[d] * w));
            let norm = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt();
            if w > 0.0 && norm > 1e-12 * w {
                with_bonds += 1;
                let n = frame(v, c)[0];
                let pn = by_position.iter().map(|x| x * x).sum::<f64>().sqrt();
                for d in 0..3 {
                    assert_eq!(n[d].to_bits(), (eta[d] / norm).to_bits(), "c={c} d={d}");
                    // Where the normal is well defined (not a nearly symmetric family).
                    if norm > 1e-3 * w {
                        assert!((n[d] - by_position[d] / pn).abs() < 1e-12, "c={c} d={d}");
                    }
                }
            }
        }
        assert!(with_bonds > s.len() * 9 / 10, "{with_bonds} of {}", s.len());
    }

    /// The neighbour sums taken two particles at a time (lists of unequal lengths in lockstep,
    /// then the longer one's tail; an odd particle alone) have the bits of one particle's walk
    /// in family order, in the AVX2 build and the portable one alike.
    #[test]
    fn the_sums_two_at_a_time_have_the_bits_of_one_walk() {
        let mut s = displaced_fibre_block();
        let mut m = Vec::new();
        s.interface_markers(&mut m); // fills the tables' u4
        let v = s.view();
        // Every particle, then every third one (other pairs, an odd count).
        let all: Vec<u32> = (0..s.len() as u32).collect();
        let thirds: Vec<u32> = all.iter().copied().step_by(3).collect();
        assert_eq!(
            thirds.len() % 2,
            1,
            "an odd count, to reach the lone particle"
        );
        let mut unequal = 0;
        for cs in [&all, &thirds] {
            for portable in [false, true] {
                let mut out = vec![[f64::NAN; 4]; cs.len()];
                family_u_sums(v, &s.iface, cs, &mut out, portable);
                for (i, (&c, got)) in cs.iter().zip(&out).enumerate() {
                    let c = c as usize;
                    let mut want = [0.0f64; 3];
                    for (o, l) in v.family_with_neighbours(c) {
                        let (g, ul) = (v.model.bonds[o].gamma_dv, v.displacement(l));
                        for d in 0..3 {
                            want[d] += ul[d] * g;
                        }
                    }
                    for d in 0..3 {
                        assert_eq!(got[d].to_bits(), want[d].to_bits(), "c={c} d={d}");
                    }
                    if i % 2 == 1 && v.family(c).count() != v.family(cs[i - 1] as usize).count() {
                        unequal += 1;
                    }
                }
            }
        }
        assert!(unequal > 100, "{unequal} pairs of unequal lists");
    }
}
