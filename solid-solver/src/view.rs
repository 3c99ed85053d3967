//! What the observers read: a solid's [`Model`] and [`State`], never its work. Positions,
//! velocities, damage, stretch, stress, energies, the interface detection and the markers are
//! functions of a [`View`], so they give the same answer whatever the last force evaluation
//! left in the scratch (a restored state, a state set by hand, one between sub-steps).
//!
//! The LPS stress and energy need each particle's dilatation θ and its deviatoric sum Q, which
//! are sums over its family: [`Fields::of`] takes them from the state in one pass (allocating;
//! an observer of every particle builds it once, see [`crate::Solid::stresses`]).

use crate::bond::CHUNK;
use crate::forces::pad_into;
use crate::material::{lps, pmb};
use crate::model::Model;
use crate::model::weights_of;
use crate::schema::Model as Law;
use crate::state::State;
use crate::stress::Sym;

/// A solid's model and state, read together (cheap to copy).
#[derive(Clone, Copy)]
pub struct View<'a> {
    pub(crate) model: &'a Model,
    pub(crate) state: &'a State,
}

/// What the LPS observers need beyond the state, taken from it ([`Fields::of`]): the padded
/// displacement, θ and Q. Empty for PMB.
#[derive(Debug, Default)]
pub struct Fields {
    u_pad: [Vec<f64>; 3],
    theta_pad: Vec<f64>,
    q_pad: Vec<f64>,
}

impl Fields {
    /// θ and Q of every particle at the view's state (LPS; nothing for PMB): the dilatation
    /// pass of the force evaluation, without breaking bonds.
    pub fn of(v: View) -> Fields {
        let m = v.model;
        if m.mat.model != Law::Lps {
            return Fields::default();
        }
        let npad = m.inv_m_pad.len();
        let mut u_pad: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; npad]);
        for (d, u) in u_pad.iter_mut().enumerate() {
            pad_into(m, &v.state.u[d], u);
        }
        let n = v.len();
        let (mut theta, mut q) = (vec![0.0; n], vec![0.0; n]);
        let inp = lps_input(m, &u_pad, &[], &[]);
        let state_chunk = CHUNK * m.layout.n_off;
        // The pass takes the bond states mutably (it may break bonds); this one may not, so it
        // reads a copy of each chunk's.
        let mut st = vec![0u8; state_chunk];
        for (ch, (th, qq)) in theta.chunks_mut(CHUNK).zip(q.chunks_mut(CHUNK)).enumerate() {
            let lo = ch * state_chunk;
            let hi = (lo + state_chunk).min(v.state.intact.len());
            st[..hi - lo].copy_from_slice(&v.state.intact[lo..hi]);
            let dev = m.dev_factor.get(lo..hi).unwrap_or(&[]);
            lps::dilatation_chunk(
                &inp,
                m.layout.chunk_pieces(ch),
                &mut st[..hi - lo],
                dev,
                th,
                qq,
            );
        }
        let (mut theta_pad, mut q_pad) = (vec![0.0; npad], vec![0.0; npad]);
        pad_into(m, &theta, &mut theta_pad);
        pad_into(m, &q, &mut q_pad);
        Fields {
            u_pad,
            theta_pad,
            q_pad,
        }
    }
}

/// The LPS inputs over padded u, θ and Q.
pub(crate) fn lps_input<'a>(
    m: &'a Model,
    u: &'a [Vec<f64>; 3],
    theta: &'a [f64],
    q: &'a [f64],
) -> lps::LpsInput<'a> {
    lps::LpsInput {
        u: [&u[0], &u[1], &u[2]],
        inv_m: &m.inv_m_pad,
        theta,
        q,
        theta_b: weights_of(&m.theta_b),
        bonds: &m.bonds,
        bulk: m.mat.bulk,
        shear: m.mat.shear,
        fracture: false,
    }
}

impl<'a> View<'a> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.model.x0.len()
    }

    /// True without particles (never after a successful set-up).
    pub fn is_empty(&self) -> bool {
        self.model.x0.is_empty()
    }

    /// Displacement of particle `c`.
    pub fn displacement(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.state.u[d][c])
    }

    /// Current position X0 + u of particle `c`.
    pub fn position(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.model.x0[c][d] + self.state.u[d][c])
    }

    /// Velocity of particle `c`.
    pub fn velocity(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.state.v[d][c])
    }

    /// The velocity particle `c`'s marker reports: its mean over the last step when step means
    /// are tracked and a step was taken since the solid was last held fixed, else its velocity.
    pub fn marker_velocity(&self, c: usize) -> [f64; 3] {
        match &self.state.step_start {
            Some(s) if s.dt > 0.0 => {
                std::array::from_fn(|d| (self.state.u[d][c] - s.u[d][c]) / s.dt)
            }
            _ => self.velocity(c),
        }
    }

    /// Component `d` of particle `c`'s acceleration over the last step (its last force
    /// evaluation's when no step is tracked).
    pub fn marker_acceleration_component(&self, c: usize, d: usize) -> f64 {
        match &self.state.step_start {
            Some(st) if st.dt > 0.0 => (self.state.v[d][c] - st.v[d][c]) / st.dt,
            _ => self.state.a[d][c],
        }
    }

    /// The acceleration particle `c`'s marker reports (see [`View::marker_velocity`]).
    pub fn marker_acceleration(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.marker_acceleration_component(c, d))
    }

    /// Lattice site of particle `c`.
    pub fn site(&self, c: usize) -> [i64; 3] {
        self.model.lat.sites[c]
    }

    /// Index of the particle at lattice site `s`, if any.
    pub fn particle_at(&self, s: [i64; 3]) -> Option<usize> {
        self.model
            .lat
            .padded_index(s)
            .map(|p| self.model.occ[p])
            .filter(|&c| c != u32::MAX)
            .map(|c| c as usize)
    }

    /// Whether the bond (particle `c`, offset `o`) is intact.
    pub(crate) fn is_intact(&self, c: usize, o: usize) -> bool {
        self.state.intact[self.model.layout.state_index(c, o)] != 0
    }

    /// Whether particle `c` has a neighbour at offset `o` (in the reference configuration),
    /// from the neighbour mask (not the padded occupancy's scattered load).
    pub(crate) fn has_neighbour(&self, c: usize, o: usize) -> bool {
        let nw = self.model.mask_words;
        self.model.nbr_mask[c * nw + o / 64] >> (o % 64) & 1 != 0
    }

    /// The stencil offsets at which `c` has a neighbour, in increasing order (from the
    /// model's neighbour mask: no test per empty offset).
    pub(crate) fn family(&self, c: usize) -> impl Iterator<Item = usize> + '_ {
        let nw = self.model.mask_words;
        self.model.nbr_mask[c * nw..(c + 1) * nw]
            .iter()
            .enumerate()
            .flat_map(|(k, &word)| {
                let mut m = word;
                std::iter::from_fn(move || {
                    (m != 0).then(|| {
                        let o = k * 64 + m.trailing_zeros() as usize;
                        m &= m - 1;
                        o
                    })
                })
            })
    }

    /// The neighbour of `c` at offset `o`, if any, from the padded occupancy: the tests' oracle
    /// for the neighbour mask and list the solver walks.
    #[cfg(test)]
    pub(crate) fn neighbour(&self, c: usize, o: usize) -> Option<usize> {
        let m = self.model;
        let q = m.occ[(m.lat.pad_of[c] as isize + m.bonds[o].delta) as usize];
        (q != u32::MAX).then_some(q as usize)
    }

    /// c0 g_hl Γ dV of bond (particle `c`, offset `o`) (PMB).
    pub(crate) fn stiffness(&self, c: usize, o: usize) -> f64 {
        self.model.stiff[self.model.layout.state_index(c, o)] as f64
    }

    /// The LPS surface correction g_hl of bond (particle `c`, offset `o`) (1 for PMB).
    pub(crate) fn dev_factor(&self, c: usize, o: usize) -> f64 {
        self.model
            .dev_factor
            .get(self.model.layout.state_index(c, o))
            .map_or(1.0, |&g| g as f64)
    }

    /// ζ = ξ + u_l − u_h and |ζ|² of the intact bonds of particle `c`, with the offset and
    /// the neighbour, in stencil order.
    pub(crate) fn for_each_intact_bond(
        &self,
        c: usize,
        mut f: impl FnMut(usize, usize, [f64; 3], f64),
    ) {
        let u = &self.state.u;
        for (o, l) in self.family_with_neighbours(c) {
            if !self.is_intact(c, o) {
                continue;
            }
            let b = &self.model.bonds[o];
            let z: [f64; 3] = std::array::from_fn(|d| b.xi[d] + (u[d][l] - u[d][c]));
            f(o, l, z, z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
        }
    }

    /// [`View::family`] with each offset's neighbour (compact index), from the model's
    /// neighbour list.
    pub(crate) fn family_with_neighbours(
        &self,
        c: usize,
    ) -> impl Iterator<Item = (usize, usize)> + '_ {
        let m = self.model;
        let nbr = &m.nbr[m.nbr_start[c] as usize..m.nbr_start[c + 1] as usize];
        self.family(c).zip(nbr.iter().map(|&l| l as usize))
    }

    /// φ_h = 1 − Σ_l λ Γ dV / Σ_l Γ dV over the reference family.
    pub fn damage(&self, c: usize) -> f64 {
        let (mut all, mut kept) = (0.0, 0.0);
        for o in self.family(c) {
            let g = self.model.bonds[o].gamma_dv;
            all += g;
            if self.is_intact(c, o) {
                kept += g;
            }
        }
        if all > 0.0 { 1.0 - kept / all } else { 0.0 }
    }

    /// Stretch of every intact bond of particle `c` (for histograms).
    pub fn for_each_stretch(&self, c: usize, mut f: impl FnMut(f64)) {
        let bonds = &self.model.bonds;
        self.for_each_intact_bond(c, |o, _, _, r2| {
            f(pmb::stretch(bonds[o].len, bonds[o].inv_len, r2))
        });
    }

    /// The largest stretch among the intact bonds of particle `c` (0 when none is intact).
    pub fn max_stretch(&self, c: usize) -> f64 {
        let mut m = f64::NEG_INFINITY;
        self.for_each_stretch(c, |s| m = m.max(s));
        if m.is_finite() { m } else { 0.0 }
    }

    /// σ_h = ½ Σ_l f_hl ⊗ ζ_hl Γ dV of particle `c` (`fields`: [`Fields::of`] this view, used
    /// by LPS only).
    pub fn stress(&self, c: usize, fields: &Fields) -> Sym {
        let m = self.model;
        let mut s = [0.0; 6];
        let lps_in = (m.mat.model == Law::Lps)
            .then(|| lps_input(m, &fields.u_pad, &fields.theta_pad, &fields.q_pad));
        self.for_each_intact_bond(c, |o, l, z, r2| {
            let b = &m.bonds[o];
            // f_hl = mag ζ.
            let mag = match &lps_in {
                None => pmb::pair_scale(self.stiffness(c, o), b.inv_len, r2) / b.gamma_dv,
                Some(inp) => {
                    let r = r2.sqrt();
                    let g = self.dev_factor(c, o);
                    let (p, q) = (m.lat.pad_of[c], m.lat.pad_of[l]);
                    let t = |x: usize| lps::bond_state(inp, b, x, r - b.len, g);
                    (t(p) + t(q)) / r
                }
            };
            let w = 0.5 * mag * b.gamma_dv;
            s[0] += w * z[0] * z[0];
            s[1] += w * z[1] * z[1];
            s[2] += w * z[2] * z[2];
            s[3] += w * z[0] * z[1];
            s[4] += w * z[1] * z[2];
            s[5] += w * z[0] * z[2];
        });
        s
    }

    /// The mean velocity (the momentum over the mass: the particles' masses are equal).
    pub fn mean_velocity(&self) -> [f64; 3] {
        let n = self.len().max(1) as f64;
        std::array::from_fn(|d| self.state.v[d].iter().sum::<f64>() / n)
    }

    /// The centroid of the current positions (equal particle masses).
    pub fn centroid(&self) -> [f64; 3] {
        let n = self.len().max(1) as f64;
        std::array::from_fn(|d| {
            (0..self.len())
                .map(|c| self.model.x0[c][d] + self.state.u[d][c])
                .sum::<f64>()
                / n
        })
    }

    /// Kinetic energy Σ ρ |V|² dV / 2.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for c in 0..self.len() {
            e += (0..3)
                .map(|d| self.state.v[d][c] * self.state.v[d][c])
                .sum::<f64>();
        }
        0.5 * self.model.mat.rho * self.model.dv * e
    }

    /// Elastic energy Σ_h W_h dV: PMB W_h = Σ_l c0 g_hl λ s² |ξ| Γ dV / 4 (the potential of
    /// [`pmb::pair_scale`]); LPS see [`lps::energy_density`].
    pub fn elastic_energy(&self) -> f64 {
        let m = self.model;
        let mut e = 0.0;
        match m.mat.model {
            Law::Pmb => {
                for c in 0..self.len() {
                    self.for_each_intact_bond(c, |o, _, _, r2| {
                        let b = &m.bonds[o];
                        let s = pmb::stretch(b.len, b.inv_len, r2);
                        e += self.stiffness(c, o) * s * s * b.len / 4.0;
                    });
                }
            }
            Law::Lps => {
                let f = Fields::of(*self);
                let inp = lps_input(m, &f.u_pad, &f.theta_pad, &f.q_pad);
                for c in 0..self.len() {
                    e += lps::energy_density(
                        &inp,
                        m.lat.pad_of[c],
                        c,
                        &self.state.intact,
                        &m.dev_factor,
                        |c, o| m.layout.state_index(c, o),
                    );
                }
            }
        }
        e * m.dv
    }
}
