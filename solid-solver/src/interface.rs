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
//! A particle on the interface now but not at start lies on a crack surface: it gets A_h = Δs²
//! and a fluid force only once the crack has opened by more than `gap_factor` Δf (the mean
//! opening r_hk − mean |ξ| over its broken sectors); until then it is flagged unforced.

use crate::solid::Solid;
use coupler_proto::messages::{MARKER_CRACK_SURFACE, MARKER_FORCED, Marker};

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

/// Interface detection state.
#[derive(Debug, Clone, Default)]
pub struct InterfaceState {
    /// Sector of each stencil offset.
    pub sector_of: Vec<u8>,
    /// Adjacency bit masks of the 26 sectors.
    pub adjacent: [u32; 26],
    /// On the interface now.
    pub on: Vec<bool>,
    /// On the interface at start.
    pub initial: Vec<bool>,
    /// Number of interface particles at start.
    pub n_initial: usize,
    /// Crack opening of particles exposed by broken bonds (0 otherwise).
    pub gap: Vec<f64>,
    /// Particles with at least one broken bond (re-checked at every call).
    pub cracked: Vec<usize>,
    /// Bonds broke since the last full detection.
    pub dirty: bool,
}

impl InterfaceState {
    /// Sector tables and the initial detection.
    pub fn new(s: &Solid) -> InterfaceState {
        let dirs = directions();
        let unit = |d: [i32; 3]| {
            let v = d.map(|x| x as f64);
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|x| x / n)
        };
        let sector_of = s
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
        let n = s.len();
        let mut st = InterfaceState {
            sector_of,
            adjacent,
            on: vec![false; n],
            initial: vec![false; n],
            n_initial: 0,
            gap: vec![0.0; n],
            cracked: vec![],
            dirty: false,
        };
        for c in 0..n {
            st.on[c] = st.classify(s, c).0;
        }
        st.initial = st.on.clone();
        st.n_initial = st.on.iter().filter(|&&b| b).count();
        st
    }

    /// (on the interface, crack opening) of particle `c` now.
    pub fn classify(&self, s: &Solid, c: usize) -> (bool, f64) {
        let mut intact = [0u32; 26];
        let mut broken = [0u32; 26];
        let mut dist = [0.0f64; 26];
        let mut refd = [0.0f64; 26];
        let xh = s.position(c);
        for o in 0..s.bonds.len() {
            let Some(l) = s.neighbour(c, o) else { continue };
            let k = self.sector_of[o] as usize;
            if s.is_intact(c, o) {
                intact[k] += 1;
            } else {
                broken[k] += 1;
                let xl = s.position(l);
                dist[k] += (0..3).map(|d| (xl[d] - xh[d]).powi(2)).sum::<f64>().sqrt();
                refd[k] += s.bonds[o].len;
            }
        }
        let r_thr = s.sec.interface.r_thr * s.lat.spacing;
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
        (best as usize >= s.sec.interface.empty_sectors, gap)
    }
}

/// Unit inward normal n_in = η/|η|, η = Σ_l (X_l − X_h) λ Γ dV / Σ_l λ Γ dV, and a frame
/// (t, b = n_in × t). A particle with no intact bond gets n_in = −e_z.
pub fn frame(s: &Solid, c: usize) -> [[f64; 3]; 3] {
    let xh = s.position(c);
    let mut eta = [0.0; 3];
    let mut w = 0.0;
    for o in 0..s.bonds.len() {
        if !s.is_intact(c, o) {
            continue;
        }
        let Some(l) = s.neighbour(c, o) else { continue };
        let xl = s.position(l);
        let g = s.bonds[o].gamma_dv;
        for d in 0..3 {
            eta[d] += (xl[d] - xh[d]) * g;
        }
        w += g;
    }
    let norm = (eta[0] * eta[0] + eta[1] * eta[1] + eta[2] * eta[2]).sqrt();
    let n = if w > 0.0 && norm > 1e-12 * s.lat.spacing * w {
        eta.map(|x| x / norm)
    } else {
        [0.0, 0.0, -1.0]
    };
    // Tangent: n × e_k for the axis e_k least aligned with n.
    let k = (0..3)
        .min_by(|&a, &b| n[a].abs().total_cmp(&n[b].abs()))
        .unwrap();
    let mut e = [0.0; 3];
    e[k] = 1.0;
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

impl Solid {
    /// Re-detects interface particles after bond breaking (all of them when bonds broke since
    /// the last call; else only those with broken bonds, whose gap moves with the motion).
    pub fn update_interface(&mut self) {
        let mut st = std::mem::take(&mut self.iface);
        if st.dirty {
            st.cracked.clear();
            for c in 0..self.len() {
                if (0..self.bonds.len()).any(|o| self.has_neighbour(c, o) && !self.is_intact(c, o))
                {
                    st.cracked.push(c);
                }
                let (on, gap) = st.classify(self, c);
                st.on[c] = on;
                st.gap[c] = gap;
            }
            st.dirty = false;
        } else {
            for i in 0..st.cracked.len() {
                let c = st.cracked[i];
                let (on, gap) = st.classify(self, c);
                st.on[c] = on;
                st.gap[c] = gap;
            }
        }
        self.iface = st;
    }

    /// Whether particle `c` is an interface particle (as of the last detection).
    pub fn is_interface(&self, c: usize) -> bool {
        self.iface.on[c]
    }

    /// Fills `out` with one marker per interface particle at the current state: X_h, V_h,
    /// dV_h/dt, the frame with the normal pointing into the solid, A_h, dV_h, id = particle
    /// index, and the flags: `MARKER_CRACK_SURFACE` for particles exposed by a crack, and
    /// `MARKER_FORCED` unless a crack face has opened by less than gap_factor · Δf.
    pub fn interface_markers(&mut self, out: &mut Vec<Marker>) {
        self.update_interface();
        out.clear();
        let dx = self.lat.spacing;
        let df = if self.sec.interface.fluid_spacing > 0.0 {
            self.sec.interface.fluid_spacing
        } else {
            dx
        };
        let gap_min = self.sec.interface.gap_factor * df;
        let a0 = self.initial_area(self.iface.n_initial);
        for c in 0..self.len() {
            if !self.iface.on[c] {
                continue;
            }
            let crack = !self.iface.initial[c];
            let [n, t, b] = frame(self, c);
            let mut flags = 0;
            if crack {
                flags |= MARKER_CRACK_SURFACE;
            }
            if !crack || self.iface.gap[c] > gap_min {
                flags |= MARKER_FORCED;
            }
            out.push(Marker {
                position: self.position(c),
                velocity: self.velocity(c),
                acceleration: self.acceleration(c),
                normal: n,
                tangent: t,
                binormal: b,
                area: if crack { dx * dx } else { a0 },
                volume: self.dv,
                id: c as u64,
                flags,
                _pad: 0,
            });
        }
    }
}
