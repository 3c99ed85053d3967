//! A solid's [`Model`]: everything derived once from the case's `[solid]` section (lattice,
//! bonds and their constants, stiffness and surface corrections, ghosts, loads, the step's
//! coefficients, the stable sub-step), never changed by a step. The state a step changes is
//! [`crate::state::State`], its scratch `Work`.

use crate::bond::{BondConst, Layout, inverse_factor};
use crate::error::SetupError;
use crate::family::{self, Offset};
use crate::geometry;
use crate::lattice::Lattice;
use crate::material::{Constants, lps, pmb};
use crate::schema::{Integrator, Model as Law, NoFail, SolidSection};
use std::path::Path;

/// Whether a particle moves by the equation of motion or follows a prescribed motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Motion {
    /// Free particle.
    Free,
    /// Ghost particle of boundary region `usize`.
    Ghost(usize),
}

/// Which PMB force kernel runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PmbKernel {
    /// Half stencil: each pair once, added to both ends (default).
    #[default]
    Half,
    /// Full stencil: each particle gathers over its whole family (each pair twice).
    Full,
    /// Each pair once, over per-particle lists of the bonds that exist, on the compact arrays
    /// (`pmb_compact`): the default for porous bodies (under half of the lattice's box
    /// occupied), where the padded kernel's rows are mostly empty and far apart.
    Compact,
}

/// The PMB kernel a body gets by default: [`PmbKernel::Compact`] when its particles fill less
/// than half of the lattice's box, [`PmbKernel::Half`] otherwise.
pub fn default_pmb_kernel(particles: usize, box_sites: usize) -> PmbKernel {
    if 2 * particles < box_sites {
        PmbKernel::Compact
    } else {
        PmbKernel::Half
    }
}

/// See the module documentation.
#[derive(Debug)]
pub(crate) struct Model {
    pub(crate) lat: Lattice,
    pub(crate) stencil: Vec<Offset>,
    pub(crate) bonds: Vec<BondConst>,
    pub(crate) layout: Layout,
    pub(crate) mat: Constants,
    /// What the step needs of `[solid]` besides the material, derived once at set-up (the
    /// solid keeps no section to read during a step).
    pub(crate) terms: Terms,
    /// dV = Δs³.
    pub(crate) dv: f64,
    /// c0 g_hl Γ dV per bond (PMB), laid out like the bond states.
    pub(crate) stiff: Vec<f32>,
    /// Padded 1/m_h (LPS).
    pub(crate) inv_m_pad: Vec<f64>,
    /// The surface correction g_hl of each bond's deviatoric force state (LPS), laid out like
    /// the bond states: 1 in the bulk and without the correction; empty for PMB.
    pub(crate) dev_factor: Vec<f32>,
    /// The dilatation weights b_h (padded, per axis; LPS with the surface correction, empty
    /// otherwise): θ_h = Σ_l |ξ| e (Σ_k b_k,h n_k²) Γ dV, exact for uniaxial stress along each
    /// axis at every particle (3 / m_h, the uncorrected weight, in the bulk).
    pub(crate) theta_b: [Vec<f64>; 3],
    /// Padded particle index (u32::MAX where none).
    pub(crate) occ: Vec<u32>,
    /// Per particle, `mask_words` words of bits: bit o set where the particle has a neighbour
    /// at stencil offset o (reference configuration). The observers walk a particle's family
    /// by it, in offset order, instead of testing every offset (on a porous body two thirds
    /// of them are empty, in no pattern a branch predictor follows).
    pub(crate) nbr_mask: Vec<u64>,
    pub(crate) mask_words: usize,
    /// The neighbours themselves, in the same order: particle c's family is
    /// `nbr[nbr_start[c]..nbr_start[c + 1]]`, one compact index per set bit of its mask (the
    /// observers' walks read them here instead of looking each up in the padded occupancy,
    /// a scattered load per bond).
    pub(crate) nbr_start: Vec<u32>,
    pub(crate) nbr: Vec<u32>,
    pub(crate) motion: Vec<Motion>,
    /// Whether each particle is free (`motion` is `Free`).
    pub(crate) free: Vec<bool>,
    /// The ghost particles (those whose motion is not free), in index order.
    pub(crate) ghosts: Vec<usize>,
    /// Reference positions, compact.
    pub(crate) x0: Vec<[f64; 3]>,
    /// Prescribed traction loads: (particle, force density, ramp time).
    pub(crate) loads: Vec<(usize, [f64; 3], f64)>,
    /// The PMB kernel that runs.
    pub(crate) kernel: PmbKernel,
    /// The sub-step dt_s and the peridynamic stability bound.
    pub(crate) dt_s: f64,
    pub(crate) dt_limit: f64,
    /// rho_f when the fluid's load is its forcing (0: off): each particle also receives the
    /// inertia rho_f a of the fluid its volume holds (see `Solid::set_fluid_inertia`).
    pub(crate) fluid_inertia: f64,
}

impl Model {
    /// Derives the model of a `[solid]` section (relative image folders resolved against
    /// `base`), with the initial bond states (1 where the neighbour exists, 3 where the no-fail
    /// zone keeps it): the state's, returned beside it.
    pub(crate) fn new(sec: &SolidSection, base: &Path) -> Result<(Model, Vec<u8>), SetupError> {
        #[allow(clippy::neg_cmp_op_on_partial_ord)] // also refuses NaN
        if !(sec.horizon >= 1.0) {
            return Err(SetupError::HorizonTooSmall { m: sec.horizon });
        }
        let mask = geometry::build_mask(sec, base)?;
        let dx = sec.spacing;
        let delta = sec.horizon * dx;
        let stencil = family::stencil(sec.horizon, dx, sec.family);
        let pad = family::reach(&stencil);
        let lat = Lattice::from_mask(dx, sec.origin, mask.lo, mask.n, &mask.cells, pad);
        if lat.is_empty() {
            return Err(SetupError::NoParticles { spacing: dx });
        }
        let m = &sec.material;
        let mat = Constants::new(m.model, m.e, m.nu, m.rho, delta, m.g0, m.s0);
        let dv = dx * dx * dx;
        let bonds: Vec<BondConst> = stencil
            .iter()
            .map(|o| BondConst {
                delta: lat.delta(o.d),
                xi: o.xi,
                len: o.len,
                inv_len: 1.0 / o.len,
                gamma_dv: o.volume_fraction * dv,
                break_len2: (o.len * (1.0 + mat.s0)).powi(2),
                dir2: o.xi.map(|x| (x / o.len).powi(2)),
            })
            .collect();
        let layout = Layout::new(&lat, bonds.len());
        let occ = lat.occupancy();
        let np = lat.len();
        let npad = pmb::padded_len(&lat);
        // Bond state: 1 where the neighbour exists; the neighbour mask: the same bits.
        let mut intact = vec![0u8; layout.state_len()];
        let mask_words = bonds.len().div_ceil(64);
        let mut nbr_mask = vec![0u64; np * mask_words];
        let mut nbr_start = Vec::with_capacity(np + 1);
        let mut nbr = Vec::new();
        nbr_start.push(0u32);
        for c in 0..np {
            let p = lat.pad_of[c];
            for (o, b) in bonds.iter().enumerate() {
                let l = occ[(p as isize + b.delta) as usize];
                if l != u32::MAX {
                    intact[layout.state_index(c, o)] = 1;
                    nbr_mask[c * mask_words + o / 64] |= 1 << (o % 64);
                    nbr.push(l);
                }
            }
            // (2^32 bonds would take 16 GiB of stiffness alone before this.)
            nbr_start.push(u32::try_from(nbr.len()).expect("fewer than 2^32 bonds"));
        }
        // Surface correction (PMB, energy method per direction): under the uniaxial *stress*
        // deformation along d (strain ε along d, −ν ε across) a bond stretches by
        // s = ε (n_d² (1 + ν) − ν), so W_d,h = Σ_l c0 s² |ξ| Γ dV / 4, while the continuum gives
        // E ε²/2. S_d,h = (E/2) / W_d,h (ε = 1),
        // and a bond's factor is g_hl = (Σ_d n_d² / G_d²)^(−1/2) with G_d = (S_d,h + S_d,l)/2
        // (Madenci & Oterkus 2014, sec. 4.2). The bond stiffness c0 g_hl Γ dV is stored per bond.
        let mut g_pad = [vec![0.0; npad], vec![0.0; npad], vec![0.0; npad]];
        let mut inv_m_pad = vec![0.0; npad];
        for c in 0..np {
            let p = lat.pad_of[c];
            let (mut w, mut mh) = ([0.0; 3], 0.0);
            for (o, b) in bonds.iter().enumerate() {
                if intact[layout.state_index(c, o)] == 1 {
                    for d in 0..3 {
                        let stretch = b.dir2[d] * (1.0 + mat.nu) - mat.nu;
                        w[d] += mat.c0 * stretch * stretch * b.len * b.gamma_dv / 4.0;
                    }
                    mh += b.len * b.len * b.gamma_dv;
                }
            }
            for d in 0..3 {
                g_pad[d][p] = if !m.surface_correction || w[d] == 0.0 {
                    1.0
                } else {
                    0.5 * mat.e / w[d]
                };
            }
            inv_m_pad[p] = if mh > 0.0 { 1.0 / mh } else { 0.0 };
        }
        let mut stiff = vec![0f32; layout.state_len()];
        for c in 0..np {
            let p = lat.pad_of[c];
            for (o, b) in bonds.iter().enumerate() {
                let i = layout.state_index(c, o);
                if intact[i] == 1 {
                    let q = (p as isize + b.delta) as usize;
                    stiff[i] = (mat.c0 * b.gamma_dv / inverse_factor(b, &g_pad, p, q)) as f32;
                }
            }
        }
        drop(g_pad);
        let dev_factor = if m.model == Law::Lps {
            lps::surface_correction(&lat, &bonds, &layout, &intact, m.surface_correction, npad)
        } else {
            Vec::new()
        };
        let theta_b = if m.model == Law::Lps && m.surface_correction {
            lps::dilatation_weights(&lat, &bonds, &layout, &intact, &inv_m_pad, mat.nu)
        } else {
            [Vec::new(), Vec::new(), Vec::new()]
        };
        let x0: Vec<[f64; 3]> = lat.sites.iter().map(|&s| lat.position(s)).collect();
        // Ghost regions: the first region containing a particle owns it.
        let mut motion = vec![Motion::Free; np];
        for (c, x) in x0.iter().enumerate() {
            if let Some(r) = sec
                .boundary
                .iter()
                .position(|b| (0..3).all(|d| x[d] >= b.min[d] && x[d] <= b.max[d]))
            {
                motion[c] = Motion::Ghost(r);
            }
        }
        // The clamps' no-fail zone (`[solid.material] no_fail`): the bonds (both directions) of
        // ghost particles, and with `horizon` those of the particles bonded to one, never break,
        // so that the grips' corners do not crack (a common practice, e.g. Madenci & Oterkus
        // 2014, sec. 6).
        let opposite: Vec<usize> = stencil
            .iter()
            .map(|o| {
                stencil
                    .iter()
                    .position(|q| q.d == o.d.map(|v| -v))
                    .expect("stencils are symmetric")
            })
            .collect();
        let ghost = |c: usize| motion[c] != Motion::Free;
        let protected: Vec<bool> = match sec.material.no_fail {
            NoFail::None => vec![false; np],
            NoFail::Ghosts => (0..np).map(ghost).collect(),
            NoFail::Horizon => (0..np)
                .map(|c| {
                    ghost(c)
                        || bonds.iter().any(|b| {
                            let l = occ[(lat.pad_of[c] as isize + b.delta) as usize];
                            l != u32::MAX && ghost(l as usize)
                        })
                })
                .collect(),
        };
        for c in 0..np {
            if !protected[c] {
                continue;
            }
            let p = lat.pad_of[c];
            for (o, b) in bonds.iter().enumerate() {
                let l = occ[(p as isize + b.delta) as usize];
                if l != u32::MAX {
                    intact[layout.state_index(c, o)] = 3;
                    intact[layout.state_index(l as usize, opposite[o])] = 3;
                }
            }
        }
        let mut loads = Vec::new();
        for t in &sec.loads.traction {
            for (c, x) in x0.iter().enumerate() {
                if (0..3).all(|d| x[d] >= t.min[d] && x[d] <= t.max[d]) {
                    loads.push((c, t.traction.map(|v| v / dx), t.ramp_time));
                }
            }
        }
        // Stable step: CFL on sqrt(E/ρ), checked against sqrt(2ρ / max_h Σ_l c Γ dV / |ξ|).
        let cs = (mat.e / mat.rho).sqrt();
        let dt_s = sec.time.cfl * dx / cs;
        let cstab = mat.stability_micromodulus();
        let mut worst = 0.0f64;
        for c in 0..np {
            let mut sum = 0.0;
            for (o, b) in bonds.iter().enumerate() {
                if intact[layout.state_index(c, o)] != 0 {
                    let g = if m.model == Law::Pmb {
                        stiff[layout.state_index(c, o)] as f64 / (mat.c0 * b.gamma_dv)
                    } else {
                        1.0
                    };
                    sum += cstab * g * b.gamma_dv / b.len;
                }
            }
            worst = worst.max(sum);
        }
        let dt_limit = if worst > 0.0 {
            (2.0 * mat.rho / worst).sqrt()
        } else {
            f64::INFINITY
        };
        if dt_s >= dt_limit {
            return Err(SetupError::UnstableDt {
                dt: dt_s,
                limit: dt_limit,
                cfl_max: dt_limit * cs / dx,
            });
        }
        let model = Model {
            kernel: default_pmb_kernel(np, lat.n[0] * lat.n[1] * lat.n[2]),
            nbr_mask,
            mask_words,
            nbr_start,
            nbr,
            stencil,
            bonds,
            layout,
            terms: Terms::of(sec, &mat, dx),
            mat,
            dv,
            stiff,
            inv_m_pad,
            dev_factor,
            theta_b,
            occ,
            ghosts: (0..np).filter(|&c| motion[c] != Motion::Free).collect(),
            free: motion.iter().map(|&m| m == Motion::Free).collect(),
            motion,
            x0,
            loads,
            dt_s,
            dt_limit,
            fluid_inertia: 0.0,
            lat,
        };
        Ok((model, intact))
    }
}

/// What the step needs of the case's `[solid]` besides the material constants, derived once:
/// the integrator, the boundary regions, the body force, the damping coefficients, the contact
/// law and the interface rule.
#[derive(Debug, Clone)]
pub(crate) struct Terms {
    pub integrator: Integrator,
    /// `[[solid.boundary]]`, in order (a ghost particle's region is an index into it).
    pub boundary: Vec<crate::schema::BoundaryRegion>,
    /// B_h, force per unit volume.
    pub body_force: [f64; 3],
    /// rho_s times `[solid.damping] global`.
    pub global_damping: f64,
    /// η of the pair damping, `pair` c0 Δs / sqrt(E / rho) (0: off).
    pub pair_damping: f64,
    /// The contact law: r_c, k_c, n_c, and whether it acts between bonded pairs.
    pub contact_radius: f64,
    pub contact_stiffness: f64,
    pub contact_exponent: f64,
    pub contact_bonded: bool,
    /// `[solid.interface]`: r_thr (absolute), the empty sectors, the area rule, Δf (0: Δs) and
    /// the gap factor.
    pub r_thr: f64,
    pub empty_sectors: usize,
    pub area: crate::schema::AreaRule,
    pub fluid_spacing: f64,
    pub gap_factor: f64,
}

impl Terms {
    pub(crate) fn of(sec: &SolidSection, mat: &Constants, dx: f64) -> Terms {
        Terms {
            integrator: sec.time.integrator,
            boundary: sec.boundary.clone(),
            body_force: sec.loads.body_force,
            global_damping: sec.damping.global * mat.rho,
            pair_damping: sec.damping.pair * mat.c0 * dx / (mat.e / mat.rho).sqrt(),
            contact_radius: sec.contact.radius_factor * dx,
            contact_stiffness: sec.contact.stiffness_factor * mat.c0,
            contact_exponent: sec.contact.exponent,
            contact_bonded: sec.contact.bonded,
            r_thr: sec.interface.r_thr * dx,
            empty_sectors: sec.interface.empty_sectors,
            area: sec.interface.area.clone(),
            fluid_spacing: sec.interface.fluid_spacing,
            gap_factor: sec.interface.gap_factor,
        }
    }
}

/// `theta_b` as slices, or `None` when empty (no correction).
pub(crate) fn weights_of(tb: &[Vec<f64>; 3]) -> Option<[&[f64]; 3]> {
    (!tb[0].is_empty()).then(|| [tb[0].as_slice(), tb[1].as_slice(), tb[2].as_slice()])
}
