//! The markers a solid sends the fluid (SPEC §3): one per interface particle, with its
//! position, velocity, frame, area, spreading volume and flags, after the interface detection
//! has caught up with the bonds broken since the last call.

use crate::bond::CHUNK;
use crate::interface::{InterfaceState, family_u_sums, frame, frame_all_intact};
use crate::schema::AreaRule;
use crate::solid::Solid;
use crate::view::View;
use coupler_proto::messages::{MARKER_CRACK_SURFACE, MARKER_FORCED, Marker};
use rayon::prelude::*;

/// Markers built a batch at a time (the neighbour sums of the batch, then its markers).
const MARKER_BATCH: usize = 32;

/// What a marker carries of its particle's surface (see [`Solid::interface_markers`]).
struct MarkerSurface {
    area: f64,
    area_vector: [f64; 3],
    pressure_point: [f64; 3],
    offset: f64,
}

impl Solid {
    /// Re-detects interface particles after bond breaking (all of them when bonds broke since
    /// the last call; else only those with broken bonds, whose gap moves with the motion).
    ///
    /// A particle whose bonds are all intact classifies as it did at set-up (its class depends
    /// on its neighbours' sites alone), so only particles with a broken bond are classified,
    /// in parallel (each writes its own entry: the same on any thread count). After bonds broke,
    /// the new ones are found by comparing the bond states with those of the last detection,
    /// chunk by chunk.
    pub fn update_interface(&mut self) {
        let pool = self.pool.clone();
        pool.install(|| self.update_interface_on_pool());
    }

    /// Catches the list of the particles with a broken bond (`InterfaceProgress::cracked`) up
    /// with the bonds broken since the last call (on the pool's workers).
    pub(crate) fn catch_up_cracked(&mut self) {
        let mut st = std::mem::take(&mut self.iface);
        let mut pr = std::mem::take(&mut self.state.iface);
        if pr.dirty {
            let n = self.len();
            let intact = &self.state.intact;
            if st.seen.len() != intact.len() {
                // Not known: every particle's bonds.
                let this = &*self;
                st.is_cracked.resize(n, false);
                st.is_cracked
                    .par_iter_mut()
                    .enumerate()
                    .with_min_len(1024)
                    .for_each(|(c, k)| *k = this.view().family(c).any(|o| !this.is_intact(c, o)));
                st.seen.clone_from(intact);
            } else {
                // Only the chunks whose bond states changed (bonds only break).
                let per_chunk = CHUNK * self.model.bonds.len();
                st.seen
                    .par_chunks_mut(per_chunk)
                    .zip(intact.par_chunks(per_chunk))
                    .zip(st.is_cracked.par_chunks_mut(CHUNK))
                    .for_each(|((seen, now), cracked)| {
                        if seen == now {
                            return;
                        }
                        for (i, (a, b)) in seen.iter().zip(now).enumerate() {
                            if a != b {
                                cracked[i % CHUNK] = true;
                            }
                        }
                        seen.copy_from_slice(now);
                    });
            }
            pr.cracked.clear();
            pr.cracked.extend((0..n).filter(|&c| st.is_cracked[c]));
            pr.dirty = false;
        }
        self.state.iface = pr;
        self.iface = st;
    }

    fn update_interface_on_pool(&mut self) {
        self.catch_up_cracked();
        let mut st = std::mem::take(&mut self.iface);
        let mut pr = std::mem::take(&mut self.state.iface);
        let this = &*self;
        let mut classified = std::mem::take(&mut st.classified);
        classified.resize(pr.cracked.len(), (false, 0.0));
        let str = &st;
        classified
            .par_iter_mut()
            .zip(pr.cracked.par_iter())
            .with_min_len(256)
            .for_each(|(r, &c)| *r = str.classify(this.view(), c));
        for (&c, &(on, gap)) in pr.cracked.iter().zip(&classified) {
            pr.on[c] = on;
            pr.gap[c] = gap;
        }
        st.classified = classified;
        self.state.iface = pr;
        self.iface = st;
    }

    /// Whether particle `c` is an interface particle (as of the last detection).
    pub fn is_interface(&self, c: usize) -> bool {
        self.state.iface.on[c]
    }

    /// Fills `out` with one marker per interface particle at the current state: X_h, V_h,
    /// dV_h/dt ([`Solid::marker_velocity`], [`Solid::marker_acceleration`]), the frame with the
    /// normal pointing into the solid, A_h, its vector area and pressure point, dV_h = A_h Δf,
    /// the surface offset, id = particle index, and the flags: `MARKER_CRACK_SURFACE` for
    /// particles exposed by a crack, and `MARKER_FORCED` unless a crack face has opened by less
    /// than gap_factor · Δf. Built in parallel, in particle order (the same on any thread count).
    pub fn interface_markers(&mut self, out: &mut Vec<Marker>) {
        let pool = self.pool.clone();
        pool.install(|| {
            self.update_interface_on_pool();
            let mut list = std::mem::take(&mut self.iface.on_list);
            list.clear();
            list.extend((0..self.len() as u32).filter(|&c| self.state.iface.on[c as usize]));
            // Every entry is written below: only a change of count writes defaults.
            out.resize(list.len(), Marker::default());
            let mut u4 = std::mem::take(&mut self.iface.u4);
            u4.resize(self.len(), [0.0; 4]);
            let [ux, uy, uz] = &self.state.u;
            u4.par_iter_mut()
                .enumerate()
                .with_min_len(4096)
                .for_each(|(c, p)| *p = [ux[c], uy[c], uz[c], 0.0]);
            self.iface.u4 = u4;
            let this = &*self;
            out.par_chunks_mut(MARKER_BATCH)
                .zip(list.par_chunks(MARKER_BATCH))
                .for_each(|(ms, cs)| {
                    // The batch's neighbour sums first, then its markers: a marker's frame
                    // (two square roots, six divisions in a chain) then overlaps the next
                    // one's instead of waiting behind a walk of its 51 bonds.
                    let mut ul = [[0.0; 4]; MARKER_BATCH];
                    let ul = &mut ul[..cs.len()];
                    family_u_sums(this.view(), &this.iface, cs, ul, false);
                    for ((m, &c), &ul) in ms.iter_mut().zip(cs).zip(&*ul) {
                        let c = c as usize;
                        // `cracked` lists, in order, every particle with a broken bond (the
                        // detection above caught up with the bonds broken since the last
                        // call).
                        let all_intact = this.state.iface.cracked.binary_search(&c).is_err();
                        *m = marker(this.view(), &this.iface, c, all_intact.then_some(ul));
                    }
                });
            self.iface.on_list = list;
        });
    }
}

/// The surface share of interface particle `c` (inward normal `n_in`): its area A_h, the
/// vector area and the point the pressure acts at, and the distance from its centre to the
/// material surface, by the case's rule (`interface.area`).
///
/// `"faces"`: A_h = A0_h + |b_h| Δs², the vector area (a_h + b_h) Δs² (exposed and broken
/// faces), the pressure point X_h + (a_h + b_h) Δs / 2, i.e. half the sum of the open
/// faces' unit vectors: the face's centre for one face, the cube's edge or corner where two
/// or three meet. That makes a linear pressure's load along its gradient exact, face by
/// face, for any particle without two opposite open faces. The other rules: A_h n on the
/// material surface.
fn marker_surface(
    v: View<'_>,
    tables: &InterfaceState,
    c: usize,
    n_in: [f64; 3],
    crack: bool,
    all_intact: bool,
) -> MarkerSurface {
    let dx = v.model.lat.spacing;
    let x = v.position(c);
    let offset = if crack { 0.5 } else { tables.offset0[c] } * dx;
    let on_surface = |area: f64| MarkerSurface {
        area,
        area_vector: n_in.map(|v| -area * v),
        pressure_point: std::array::from_fn(|d| x[d] - offset * n_in[d]),
        offset,
    };
    match &v.model.terms.area {
        AreaRule::Total(a) if !crack && tables.n_initial > 0 => {
            on_surface(a / tables.n_initial as f64)
        }
        AreaRule::Keyword(w) if w == "faces" => {
            let (e, b) = tables.face_vectors_of(v, c, all_intact);
            let open: [f64; 3] = std::array::from_fn(|d| e[d] + b[d]);
            MarkerSurface {
                area: (tables.area0[c] + (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt())
                    * dx
                    * dx,
                area_vector: open.map(|v| v * dx * dx),
                pressure_point: std::array::from_fn(|d| x[d] + 0.5 * open[d] * dx),
                offset,
            }
        }
        _ => on_surface(dx * dx),
    }
}

/// The marker of interface particle `c`; `intact_sum`: it has no broken bond, and this is its
/// neighbours' Σ u_l Γ dV ([`family_u_sums`]): its frame and faces are then taken without
/// reading the bond states (the same bits).
fn marker(v: View<'_>, tables: &InterfaceState, c: usize, intact_sum: Option<[f64; 4]>) -> Marker {
    let all_intact = intact_sum.is_some();
    let df = if v.model.terms.fluid_spacing > 0.0 {
        v.model.terms.fluid_spacing
    } else {
        v.model.lat.spacing
    };
    let gap_min = v.model.terms.gap_factor * df;
    let crack = !tables.initial[c];
    let [n, t, b] = match intact_sum {
        Some(ul) => frame_all_intact(v, tables, c, ul),
        None => frame(v, c),
    };
    let mut flags = 0;
    if crack {
        flags |= MARKER_CRACK_SURFACE;
    }
    if !crack || v.state.iface.gap[c] > gap_min {
        flags |= MARKER_FORCED;
    }
    let sh = marker_surface(v, tables, c, n, crack, all_intact);
    Marker {
        position: v.position(c),
        velocity: v.marker_velocity(c),
        acceleration: v.marker_acceleration(c),
        normal: n,
        tangent: t,
        binormal: b,
        area_vector: sh.area_vector,
        pressure_point: sh.pressure_point,
        area: sh.area,
        volume: sh.area * df,
        surface_offset: sh.offset,
        id: c as u64,
        flags,
        _pad: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The markers of the particles without a broken bond, built without reading bond states
    /// (the set-up's family sums, the displacements' vector copy, the neighbour mask), have
    /// the bits of the general build, which reads every state; and a particle whose bonds
    /// broke since the last build takes the general one (built after a cut, the cracked list
    /// must be caught up first, or its frame would still count the cut bonds).
    #[test]
    fn the_markers_of_intact_particles_have_the_bits_of_the_general_build() {
        let mut s = crate::interface::tests::displaced_fibre_block();
        let mut m = Vec::new();
        s.interface_markers(&mut m);
        assert!(s.cut(0, 12.0) > 0);
        s.interface_markers(&mut m);
        let v = s.view();
        let cracked = &s.state.iface.cracked;
        let mut fast = 0;
        for mk in &m {
            let c = mk.id as usize;
            let general = marker(v, &s.iface, c, None);
            assert_eq!(format!("{mk:?}"), format!("{general:?}"), "particle {c}");
            fast += usize::from(cracked.binary_search(&c).is_err());
        }
        // Both builds ran.
        assert!(
            fast > m.len() / 2 && fast < m.len(),
            "{fast} of {}",
            m.len()
        );
    }
}
