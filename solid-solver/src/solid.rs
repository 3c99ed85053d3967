//! [`Solid`]: set-up (lattice, families, Γ, surface correction) and the step-by-step API that
//! the standalone runner and the coupled loop drive.

use crate::bond::{BondConst, CHUNK, Layout, inverse_factor};
use crate::error::{SetupError, StepError};
use crate::family::{self, Offset};
use crate::geometry;
use crate::lattice::Lattice;
use crate::material::{Constants, lps, pmb, pmb_half};
use crate::schema::{Integrator, Model, NoFail, SolidSection};
use coupler_proto::messages::Traction;
use rayon::prelude::*;
use std::path::Path;

/// What happened during one [`Solid::advance`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AdvanceReport {
    /// R = ceil(dt_outer / dt_s) substeps taken (0 while held fixed).
    pub substeps: u64,
    /// Substep size dt_outer / R.
    pub dt: f64,
    /// Bonds (directed: each bond counted from both ends) broken during this advance.
    pub broken_bonds: u64,
    /// Broken directed bonds since start.
    pub broken_total: u64,
    /// max_h φ_h after the advance.
    pub max_damage: f64,
}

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
    /// Half stencil with 1/|ζ| from an f32 reciprocal square root and two f64 refinement
    /// steps (a few ulp) instead of a square root and a division.
    HalfRsqrt,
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

/// A peridynamic solid on a cubic lattice: its model (the fields set up once from the case:
/// lattice, bonds and their constants, stiffness and surface corrections, ghosts, loads, the
/// interface's tables, kernel plans), its [`State`] (what a checkpoint holds) and its [`Work`]
/// (scratch rebuilt from the two), with the fluid's load as the step's input.
pub struct Solid {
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
    /// c0 g_hl Γ dV per bond (PMB), laid out like `intact`.
    pub(crate) stiff: Vec<f32>,
    /// Padded 1/m_h (LPS).
    pub(crate) inv_m_pad: Vec<f64>,
    /// The surface correction g_hl of each bond's deviatoric force state (LPS), laid out like
    /// `intact`: 1 in the bulk and without the correction; empty for PMB.
    pub(crate) dev_factor: Vec<f32>,
    /// The dilatation weights b_h (padded, per axis; LPS with the surface correction, empty
    /// otherwise): θ_h = Σ_l |ξ| e (Σ_k b_k,h n_k²) Γ dV, exact for uniaxial stress along each
    /// axis at every particle (3 / m_h, the uncorrected weight, in the bulk).
    pub(crate) theta_b: [Vec<f64>; 3],
    /// Padded particle index (u32::MAX where none).
    pub(crate) occ: Vec<u32>,
    pub(crate) motion: Vec<Motion>,
    /// The ghost particles (those whose motion is not free), in index order.
    pub(crate) ghosts: Vec<usize>,
    /// Reference positions, compact.
    pub(crate) x0: Vec<[f64; 3]>,
    /// What changes as the solid runs: exactly what a checkpoint holds.
    pub(crate) state: State,
    /// Scratch the next force evaluation rebuilds from the model and the state.
    pub(crate) work: Work,
    /// F_h from the fluid, held over the substeps.
    pub(crate) ext: [Vec<f64>; 3],
    /// Prescribed traction loads: (particle, force density, ramp time).
    pub(crate) loads: Vec<(usize, [f64; 3], f64)>,
    /// Interface state.
    pub(crate) iface: crate::interface::InterfaceState,
    pub(crate) pool: std::sync::Arc<rayon::ThreadPool>,
    /// PMB kernel choice and the half-stencil plan (its padded force sums are work).
    pub(crate) kernel: PmbKernel,
    pub(crate) half: Option<pmb_half::HalfPlan>,
    /// The compact kernel's bond lists (built when that kernel is chosen; its copy of `keff`
    /// in list order is work).
    pub(crate) compact: Option<crate::material::pmb_compact::CompactPlan>,
    pub(crate) dt_s: f64,
    pub(crate) dt_limit: f64,
    /// rho_f when the fluid's load is its forcing (0: off): each particle also receives the
    /// inertia rho_f a of the fluid its volume holds (see [`Solid::set_fluid_inertia`]).
    pub(crate) fluid_inertia: f64,
}

/// A solid's scratch: mirrors and sums that a force evaluation rebuilds from the model and the
/// [`State`], with the flags that say when they must be. Nothing here is saved in a checkpoint;
/// a restore marks it stale.
#[derive(Debug)]
pub(crate) struct Work {
    /// Padded mirrors of u (and v when damping is on).
    pub(crate) u_pad: [Vec<f64>; 3],
    pub(crate) v_pad: [Vec<f64>; 3],
    /// Padded θ (LPS).
    pub(crate) theta_pad: Vec<f64>,
    pub(crate) theta: Vec<f64>,
    /// Q_h of the corrected LPS force state, compact and padded (see `lps::force_state`).
    pub(crate) lps_q: Vec<f64>,
    pub(crate) lps_q_pad: Vec<f64>,
    /// Total force density (internal + damping + contact + external).
    pub(crate) force: [Vec<f64>; 3],
    /// RK3 scratch: previous right-hand sides of u and v.
    pub(crate) rk_prev: [Vec<f64>; 6],
    /// Contact's cell list and candidate pairs.
    pub(crate) contact: Option<crate::contact::CellList>,
    /// The half kernel's padded force sums.
    pub(crate) f_pad: [Vec<f64>; 3],
    /// The half kernel's effective stiffness c0 g Γ dV λ (state layout; 0 where broken or
    /// absent) and whether it must be rebuilt from `stiff` and `intact` (they changed outside
    /// the half kernel).
    pub(crate) keff: Vec<f32>,
    pub(crate) keff_stale: bool,
    /// The compact kernel's copy of `keff` in list order, and whether it must be refreshed
    /// from `keff`.
    pub(crate) kb: Vec<f32>,
    pub(crate) kb_stale: bool,
    /// Pairs broken per slab in the last half-stencil pass.
    pub(crate) slab_broken: Vec<u64>,
    /// max_h φ_h and the broken-bond count it was taken at: damage changes only when a bond
    /// breaks, so a step that broke none reports it without the pass over every family.
    pub(crate) damage_max: Option<(u64, f64)>,
    /// The forces are not those of the state (it changed since they were taken).
    pub(crate) forces_stale: bool,
}

/// What changes as a solid runs, and so exactly what a checkpoint holds (`Snapshot`): time and
/// sub-steps, the phase, the motion, every bond's state and the interface detection's
/// progress. Everything else in a [`Solid`] is its model (set up once from the case: lattice,
/// bonds, stiffness, ghosts, loads) or work that the next force evaluation rebuilds (padded
/// mirrors, kernel plans and their stiffness copies, contact lists, forces).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct State {
    /// t.
    pub time: f64,
    /// Sub-steps taken.
    pub substeps: u64,
    /// Held fixed (the coupled run's first phase).
    pub fixed: bool,
    /// Bond breaking on.
    pub fracture: bool,
    /// Directed bonds broken so far (pre-cracks included).
    pub broken_total: u64,
    /// Displacement (compact, SoA).
    pub u: [Vec<f64>; 3],
    /// Velocity.
    pub v: [Vec<f64>; 3],
    /// Acceleration.
    pub a: [Vec<f64>; 3],
    /// Bond states (see [`crate::bond`]).
    pub intact: Vec<u8>,
    /// The interface detection's progress.
    pub iface: crate::interface::InterfaceProgress,
    /// The start of the last [`Solid::advance`] of a moving solid, when the markers report
    /// step means (see [`Solid::track_step_means`]).
    pub step_start: Option<StepStart>,
}

/// Displacement and velocity at the start of the last step, and that step's length: what the
/// step-mean velocity and acceleration of a particle are taken from.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StepStart {
    /// Displacement at the start of the step.
    pub u: [Vec<f64>; 3],
    /// Velocity at the start of the step.
    pub v: [Vec<f64>; 3],
    /// The step's length; 0 before the first step of a moving solid.
    pub dt: f64,
}

impl Solid {
    /// Builds the solid of a `[solid]` section; image folders are relative to the working
    /// directory (see [`Solid::with_base`]).
    pub fn new(sec: &SolidSection) -> Result<Solid, SetupError> {
        Solid::with_base(sec, Path::new("."))
    }

    /// Builds the solid; relative image folders are resolved against `base` (the case folder).
    ///
    /// On return: families, Γ, surface factors, bond states and the stable dt are set, the
    /// initial interface particles are known, and the forces of the initial state are computed.
    pub fn with_base(sec: &SolidSection, base: &Path) -> Result<Solid, SetupError> {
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
        // Slack after the end: a tail block of the PMB kernel reads up to BLOCK sites past it.
        let npad = lat.padded_len() + pmb::SLACK;
        // Bond state: 1 where the neighbour exists.
        let mut intact = vec![0u8; layout.state_len()];
        for c in 0..np {
            let p = lat.pad_of[c];
            for (o, b) in bonds.iter().enumerate() {
                if occ[(p as isize + b.delta) as usize] != u32::MAX {
                    intact[layout.state_index(c, o)] = 1;
                }
            }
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
        let dev_factor = if m.model == Model::Lps {
            lps::surface_correction(&lat, &bonds, &layout, &intact, m.surface_correction, npad)
        } else {
            Vec::new()
        };
        let theta_b = if m.model == Model::Lps && m.surface_correction {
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
        let threads = if sec.threads == 0 {
            rayon::current_num_threads()
        } else {
            sec.threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| SetupError::Invalid {
                key: "solid.threads".into(),
                value: sec.threads.to_string(),
                expected: format!("a thread count the OS grants ({e})"),
            })?;
        let pool = std::sync::Arc::new(pool);
        let zeros = || vec![0.0; np];
        let zp = || vec![0.0; npad];
        let damping = sec.damping.pair > 0.0;
        let rk = sec.time.integrator == Integrator::Rk3;
        let contact = sec
            .contact_on()
            .then(|| crate::contact::CellList::new(np, &stencil));
        let iv = sec.loads.initial_velocity;
        let half =
            (m.model == Model::Pmb).then(|| pmb_half::HalfPlan::new(&lat, &bonds, &layout, &occ));
        let n_slabs = half.as_ref().map_or(0, |h| h.slabs.len());
        let f_pad = if half.is_some() {
            [zp(), zp(), zp()]
        } else {
            [vec![], vec![], vec![]]
        };
        let state_len = layout.state_len();
        let mut solid = Solid {
            kernel: default_pmb_kernel(np, lat.n[0] * lat.n[1] * lat.n[2]),
            half,
            compact: None,
            stencil,
            bonds,
            layout,
            mat,
            dv,
            stiff,
            inv_m_pad,
            dev_factor,
            theta_b,
            occ,
            ghosts: (0..np).filter(|&c| motion[c] != Motion::Free).collect(),
            motion,
            x0,
            state: State {
                time: 0.0,
                substeps: 0,
                fixed: false,
                fracture: m.fracture && m.fracture_from_step == 0,
                broken_total: 0,
                u: [zeros(), zeros(), zeros()],
                v: [vec![iv[0]; np], vec![iv[1]; np], vec![iv[2]; np]],
                a: [zeros(), zeros(), zeros()],
                intact,
                iface: Default::default(),
                step_start: None,
            },
            work: Work {
                f_pad,
                keff: if m.model == Model::Pmb {
                    vec![0.0; state_len]
                } else {
                    vec![]
                },
                keff_stale: true,
                kb: Vec::new(),
                kb_stale: true,
                slab_broken: vec![0; n_slabs],
                u_pad: [zp(), zp(), zp()],
                v_pad: if damping {
                    [zp(), zp(), zp()]
                } else {
                    [vec![], vec![], vec![]]
                },
                theta_pad: if m.model == Model::Lps { zp() } else { vec![] },
                theta: if m.model == Model::Lps {
                    zeros()
                } else {
                    vec![]
                },
                lps_q: if m.model == Model::Lps {
                    zeros()
                } else {
                    vec![]
                },
                lps_q_pad: if m.model == Model::Lps { zp() } else { vec![] },
                force: [zeros(), zeros(), zeros()],
                rk_prev: if rk {
                    std::array::from_fn(|_| zeros())
                } else {
                    std::array::from_fn(|_| vec![])
                },
                contact,
                forces_stale: true,
                damage_max: None,
            },
            ext: [zeros(), zeros(), zeros()],
            loads,
            iface: Default::default(),
            pool,
            dt_s: 0.0,
            dt_limit: 0.0,
            fluid_inertia: 0.0,
            terms: Terms::of(sec, &mat, dx),
            lat,
        };
        // Stable step: CFL on sqrt(E/ρ), checked against sqrt(2ρ / max_h Σ_l c Γ dV / |ξ|).
        let cs = (mat.e / mat.rho).sqrt();
        solid.dt_s = sec.time.cfl * dx / cs;
        let cstab = mat.stability_micromodulus();
        let mut worst = 0.0f64;
        for c in 0..np {
            let p = solid.lat.pad_of[c];
            let mut sum = 0.0;
            for (o, b) in solid.bonds.iter().enumerate() {
                if solid.state.intact[solid.layout.state_index(c, o)] != 0 {
                    let q = (p as isize + b.delta) as usize;
                    let _ = q;
                    let g = if m.model == Model::Pmb {
                        solid.stiff[solid.layout.state_index(c, o)] as f64 / (mat.c0 * b.gamma_dv)
                    } else {
                        1.0
                    };
                    sum += cstab * g * b.gamma_dv / b.len;
                }
            }
            worst = worst.max(sum);
        }
        solid.dt_limit = if worst > 0.0 {
            (2.0 * mat.rho / worst).sqrt()
        } else {
            f64::INFINITY
        };
        if solid.dt_s >= solid.dt_limit {
            return Err(SetupError::UnstableDt {
                dt: solid.dt_s,
                limit: solid.dt_limit,
                cfl_max: solid.dt_limit * cs / dx,
            });
        }
        (solid.iface, solid.state.iface) = crate::interface::InterfaceState::new(&solid);
        // Pre-cracks after the interface detection: their faces are crack surfaces.
        for c in &sec.precrack {
            solid.pre_crack(c.axis, c.at, c.min, c.max);
        }
        solid.apply_ghosts(0.0);
        solid.compute_forces(false);
        Ok(solid)
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.lat.len()
    }

    /// True when the solid has no particle (never, after a successful set-up).
    pub fn is_empty(&self) -> bool {
        self.lat.is_empty()
    }

    /// Number of directed bonds at set-up (each bond counted from both ends).
    pub fn bond_count(&self) -> u64 {
        let mut n = 0u64;
        for c in 0..self.len() {
            let p = self.lat.pad_of[c];
            n += self
                .bonds
                .iter()
                .filter(|b| self.occ[(p as isize + b.delta) as usize] != u32::MAX)
                .count() as u64;
        }
        n
    }

    /// The stable solid step dt_s = CFL_s Δs / sqrt(E/ρ_s) (below the PD bound, checked at set-up).
    pub fn stable_dt(&self) -> f64 {
        self.dt_s
    }

    /// The peridynamic stability bound sqrt(2 ρ / max_h Σ_l c Γ dV / |ξ|).
    pub fn dt_limit(&self) -> f64 {
        self.dt_limit
    }

    /// Material constants (c0, s0 and whether it came from G0, K, G).
    pub fn constants(&self) -> &Constants {
        &self.mat
    }

    /// Simulated time.
    pub fn time(&self) -> f64 {
        self.state.time
    }

    /// Substeps taken since start.
    pub fn substeps(&self) -> u64 {
        self.state.substeps
    }

    /// Broken directed bonds since start.
    pub fn broken_total(&self) -> u64 {
        self.state.broken_total
    }

    /// Reference position X0 of particle `c`.
    pub fn reference_position(&self, c: usize) -> [f64; 3] {
        self.x0[c]
    }

    /// Displacement of particle `c`.
    pub fn displacement(&self, c: usize) -> [f64; 3] {
        [self.state.u[0][c], self.state.u[1][c], self.state.u[2][c]]
    }

    /// Current position X = X0 + u of particle `c`.
    pub fn position(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.x0[c][d] + self.state.u[d][c])
    }

    /// Velocity of particle `c`.
    pub fn velocity(&self, c: usize) -> [f64; 3] {
        [self.state.v[0][c], self.state.v[1][c], self.state.v[2][c]]
    }

    /// Acceleration of particle `c` (of the last force evaluation).
    pub fn acceleration(&self, c: usize) -> [f64; 3] {
        [self.state.a[0][c], self.state.a[1][c], self.state.a[2][c]]
    }

    /// Makes the markers report each particle's mean velocity and acceleration over the last
    /// step, (X^n - X^{n-1}) / dt and (V^n - V^{n-1}) / dt, instead of their values at its end
    /// (coupled runs): what the weak scheme's step actually did, with the solid's vibrations of
    /// a few sub-steps' period averaged out. It delays, but does not remove, the growth of a
    /// light free body's deformation under the forcing rule (docs/ibm.md, "Stability of a free
    /// body under the forcing rule"). Allocates once.
    pub fn track_step_means(&mut self) {
        if self.state.step_start.is_none() {
            let n = self.len();
            self.state.step_start = Some(StepStart {
                u: std::array::from_fn(|_| vec![0.0; n]),
                v: std::array::from_fn(|_| vec![0.0; n]),
                dt: 0.0,
            });
        }
    }

    /// The velocity particle `c`'s marker reports: its mean over the last step when
    /// [`Solid::track_step_means`] is on and a step was taken since the solid was last held
    /// fixed, else its velocity.
    pub fn marker_velocity(&self, c: usize) -> [f64; 3] {
        match &self.state.step_start {
            Some(s) if s.dt > 0.0 => {
                std::array::from_fn(|d| (self.state.u[d][c] - s.u[d][c]) / s.dt)
            }
            _ => self.velocity(c),
        }
    }

    /// The acceleration particle `c`'s marker reports (see [`Solid::marker_velocity`]).
    pub fn marker_acceleration(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| step_mean_acceleration(self, c, d))
    }

    /// Total force density on particle `c` (of the last force evaluation).
    pub fn force_density(&self, c: usize) -> [f64; 3] {
        [
            self.work.force[0][c],
            self.work.force[1][c],
            self.work.force[2][c],
        ]
    }

    /// Lattice site of particle `c`.
    pub fn site(&self, c: usize) -> [i64; 3] {
        self.lat.sites[c]
    }

    /// Index of the particle at lattice site `s`, if any.
    pub fn particle_at(&self, s: [i64; 3]) -> Option<usize> {
        self.lat
            .padded_index(s)
            .map(|p| self.occ[p])
            .filter(|&c| c != u32::MAX)
            .map(|c| c as usize)
    }

    /// Sets the displacement and velocity of particle `c` (tests, initial conditions).
    pub fn set_state(&mut self, c: usize, u: [f64; 3], v: [f64; 3]) {
        for d in 0..3 {
            self.state.u[d][c] = u[d];
            self.state.v[d][c] = v[d];
        }
        self.work.forces_stale = true;
    }

    /// Holds the solid fixed and rigid (`true`) or lets it move (`false`).
    pub fn set_fixed(&mut self, fixed: bool) {
        self.state.fixed = fixed;
        if fixed {
            for d in 0..3 {
                self.state.v[d].fill(0.0);
                self.state.a[d].fill(0.0);
            }
        }
        if let Some(s) = &mut self.state.step_start {
            s.dt = 0.0;
        }
        self.work.forces_stale = true;
    }

    /// Whether contact is on (`[solid.contact]`, see `SolidSection::contact_on`).
    pub fn contact_enabled(&self) -> bool {
        self.work.contact.is_some()
    }

    /// Enables or disables bond breaking.
    pub fn set_fracture(&mut self, on: bool) {
        self.state.fracture = on;
    }

    /// Whether bond breaking is enabled.
    pub fn fracture(&self) -> bool {
        self.state.fracture
    }

    /// Sets F_h = t_h A_h / dV, the fluid's force per unit volume, from the fluid's forces
    /// t_h A_h by marker id (= particle index); particles not named get zero. Held fixed over
    /// the substeps of the next [`Solid::advance`].
    ///
    /// With [`Solid::set_fluid_inertia`] on, every particle that moves also gets rho_f a, its
    /// acceleration over the last step ([`Solid::marker_acceleration`]).
    pub fn set_external_forces(&mut self, tractions: &[Traction]) {
        let mut ext = std::mem::take(&mut self.ext);
        let rho_f = self.fluid_inertia;
        for (d, ext) in ext.iter_mut().enumerate() {
            if rho_f > 0.0 && !self.state.fixed {
                for (c, e) in ext.iter_mut().enumerate() {
                    *e = rho_f * step_mean_acceleration(self, c, d);
                }
            } else {
                ext.fill(0.0);
            }
        }
        self.ext = ext;
        let inv_dv = 1.0 / self.dv;
        for t in tractions {
            let c = t.id as usize;
            if c < self.len() {
                for d in 0..3 {
                    self.ext[d][c] += t.force[d] * inv_dv;
                }
            }
        }
        self.work.forces_stale = true;
    }

    /// Adds the inertia of the fluid inside the body, rho_f a per unit volume, to the fluid's
    /// load from the next [`Solid::set_external_forces`] on (`rho_f` = 0: off). A coupled run
    /// whose fluid returns its forcing (`[fluid.ibm] load = "forcing"`) turns it on: the
    /// forcing that holds the markers also accelerates the fluid the body's volume holds, so
    /// the body's load is the forcing's plus rho_f V a (Uhlmann 2005). Taken explicitly, from
    /// the acceleration over the last step; stable for rho_s > rho_f.
    pub fn set_fluid_inertia(&mut self, rho_f: f64) {
        self.fluid_inertia = rho_f;
    }

    /// The fluid's force on particle `c`, F_c dV (set by [`Solid::set_external_forces`]).
    pub fn fluid_force(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.ext[d][c] * self.dv)
    }

    /// The fluid's load the solid applies, Σ_h F_h dV (set by [`Solid::set_external_forces`]).
    pub fn external_load(&self) -> [f64; 3] {
        std::array::from_fn(|d| self.ext[d].iter().sum::<f64>() * self.dv)
    }

    /// Advances t → t + dt_outer in R = ceil(dt_outer / dt_s) equal substeps.
    ///
    /// On return the state is at t + dt_outer (unless held fixed, when only the clock moves),
    /// and the report gives the substeps, the bonds broken and the largest damage.
    pub fn advance(&mut self, dt_outer: f64) -> Result<AdvanceReport, StepError> {
        if !(dt_outer.is_finite() && dt_outer > 0.0) {
            return Err(StepError::BadDt { dt: dt_outer });
        }
        if self.state.fixed {
            self.state.time += dt_outer;
            return Ok(AdvanceReport {
                substeps: 0,
                dt: dt_outer,
                broken_bonds: 0,
                broken_total: self.state.broken_total,
                max_damage: self.cached_max_damage(),
            });
        }
        let r = (dt_outer / self.dt_s * (1.0 - 1e-12)).ceil().max(1.0) as u64;
        let dt = dt_outer / r as f64;
        let t0 = self.state.time;
        if let Some(s) = &mut self.state.step_start {
            for d in 0..3 {
                s.u[d].copy_from_slice(&self.state.u[d]);
                s.v[d].copy_from_slice(&self.state.v[d]);
            }
            s.dt = dt_outer;
        }
        let mut broken = 0;
        if self.work.forces_stale {
            self.sync_padded();
            self.compute_forces(false);
        }
        // One entry into the pool per advance: the kernels' own `install` calls then run on its
        // worker directly (rayon's injector allocates a block per 63 entries from outside).
        let pool = self.pool.clone();
        pool.install(|| {
            for k in 0..r {
                broken += match self.terms.integrator {
                    Integrator::Verlet => self.verlet_step(dt),
                    Integrator::Rk3 => self.rk3_step(dt),
                };
                self.state.time = t0 + (k + 1) as f64 * dt;
                self.state.substeps += 1;
            }
            self.state.broken_total += broken;
            // On the pool's worker, so that its parallel pass enters the pool without the
            // injector (which allocates from outside).
            self.cached_max_damage();
        });
        if !self.pads_each_substep() {
            // The sub-steps did without the padded mirrors; the readers after a step (stress,
            // stretch, interface, output) use them.
            self.sync_padded();
        }
        if broken > 0 {
            self.state.iface.dirty = true;
        }
        self.check_finite()?;
        Ok(AdvanceReport {
            substeps: r,
            dt,
            broken_bonds: broken,
            broken_total: self.state.broken_total,
            max_damage: self.cached_max_damage(),
        })
    }

    /// [`Solid::max_damage`], taken again only when bonds broke since it was last taken.
    fn cached_max_damage(&mut self) -> f64 {
        let n = self.state.broken_total;
        match self.work.damage_max {
            Some((at, m)) if at == n => m,
            _ => {
                let m = self.max_damage();
                self.work.damage_max = Some((n, m));
                m
            }
        }
    }

    /// Recomputes every force density (and the acceleration) at the current state without
    /// breaking bonds; on return [`Solid::force_density`] and the energies are current.
    pub fn evaluate_forces(&mut self) {
        self.sync_padded();
        self.compute_forces(false);
    }

    /// Breaks every bond that crosses the plane `x_axis = value` (reference configuration), as
    /// a cut would; returns the directed bonds broken.
    pub fn cut(&mut self, axis: usize, value: f64) -> u64 {
        self.pre_crack(axis, value, [f64::NEG_INFINITY; 3], [f64::INFINITY; 3])
    }

    /// Breaks the bonds that cross the plane `x_axis = value` and whose midpoint lies in the
    /// box `min..max` (reference configuration): a zero-width pre-crack. Returns the directed
    /// bonds broken.
    pub fn pre_crack(&mut self, axis: usize, value: f64, min: [f64; 3], max: [f64; 3]) -> u64 {
        let mut n = 0;
        for c in 0..self.len() {
            let a = self.x0[c][axis];
            for o in 0..self.bonds.len() {
                let b = a + self.bonds[o].xi[axis];
                let mid: [f64; 3] =
                    std::array::from_fn(|d| self.x0[c][d] + 0.5 * self.bonds[o].xi[d]);
                let inside = (0..3).all(|d| mid[d] >= min[d] && mid[d] <= max[d]);
                if inside && (a - value) * (b - value) < 0.0 && self.is_intact(c, o) {
                    let i = self.layout.state_index(c, o);
                    self.state.intact[i] = 0;
                    self.work.keff_stale = true;
                    n += 1;
                }
            }
        }
        self.state.broken_total += n;
        self.state.iface.dirty = true;
        self.work.forces_stale = true;
        n
    }

    /// Dilatational energy density of particle `c` under an isotropic stretch ε (every bond
    /// s = ε) over the continuum's 9Kε²/2 = 3Eε² (PMB): (without, with) surface correction.
    pub fn dilatation_energy_ratio(&self, c: usize) -> (f64, f64) {
        let (mut raw, mut corrected) = (0.0, 0.0);
        for (o, b) in self.bonds.iter().enumerate() {
            if self.has_neighbour(c, o) {
                raw += self.mat.c0 * b.gamma_dv * b.len / 4.0;
                corrected += self.stiffness(c, o) * b.len / 4.0;
            }
        }
        (raw / (3.0 * self.mat.e), corrected / (3.0 * self.mat.e))
    }

    /// Errors when any particle's state is NaN or infinite.
    pub fn check_finite(&self) -> Result<(), StepError> {
        for c in 0..self.len() {
            if !(0..3).all(|d| self.state.u[d][c].is_finite() && self.state.v[d][c].is_finite()) {
                return Err(StepError::NonFinite {
                    step: self.state.substeps,
                    particle: c,
                });
            }
        }
        Ok(())
    }

    /// Whether a sub-step's forces read the padded mirrors of u and v (every model and kernel
    /// but the compact PMB kernel without pair damping), so that they must be synced each
    /// sub-step rather than once a step.
    pub(crate) fn pads_each_substep(&self) -> bool {
        !(self.mat.model == Model::Pmb
            && self.kernel == PmbKernel::Compact
            && self.terms.pair_damping == 0.0)
    }

    /// Copies u (and v when damping is on) into their padded mirrors.
    pub(crate) fn sync_padded(&mut self) {
        for d in 0..3 {
            for sg in &self.lat.segments {
                let (a, n) = (sg.start, sg.len);
                copy_run(
                    &mut self.work.u_pad[d][sg.pad_start..][..n],
                    &self.state.u[d][a..][..n],
                );
                if !self.work.v_pad[d].is_empty() {
                    copy_run(
                        &mut self.work.v_pad[d][sg.pad_start..][..n],
                        &self.state.v[d][a..][..n],
                    );
                }
            }
        }
    }

    /// Ramp factor min(t / ramp, 1) (1 when ramp = 0).
    fn ramp(t: f64, ramp: f64) -> f64 {
        if ramp > 0.0 { (t / ramp).min(1.0) } else { 1.0 }
    }

    /// Puts the ghost particles where their boundary region prescribes at time `t`.
    pub(crate) fn apply_ghosts(&mut self, t: f64) {
        for i in 0..self.ghosts.len() {
            let c = self.ghosts[i];
            if let Motion::Ghost(r) = self.motion[c] {
                let b = &self.terms.boundary[r];
                let (u, v) = match (b.displacement, b.velocity) {
                    (Some(d), _) => {
                        // Smooth ramp u = d (1 − cos(π t/T))/2 for t < T: starts at rest.
                        let (f, rate) = if b.ramp_time > 0.0 && t < b.ramp_time {
                            let w = std::f64::consts::PI / b.ramp_time;
                            (0.5 * (1.0 - (w * t).cos()), 0.5 * w * (w * t).sin())
                        } else {
                            (1.0, 0.0)
                        };
                        (d.map(|x| x * f), d.map(|x| x * rate))
                    }
                    (None, Some(vel)) => (vel.map(|x| x * t), vel),
                    (None, None) => ([0.0; 3], [0.0; 3]),
                };
                for d in 0..3 {
                    self.state.u[d][c] = u[d];
                    self.state.v[d][c] = v[d];
                }
            }
        }
    }

    /// Evaluates all force densities at the current (synced) state and sets a = F / ρ.
    /// Returns the bonds broken (only when `may_break` and fracture is on).
    pub(crate) fn compute_forces(&mut self, may_break: bool) -> u64 {
        let fracture = may_break && self.state.fracture;
        let broken = self.internal_forces(fracture);
        if self.terms.pair_damping > 0.0 {
            self.add_damping();
        }
        if self.work.contact.is_some() {
            self.add_contact(broken > 0);
        }
        let t = self.state.time;
        let b = self.terms.body_force;
        let gd = self.terms.global_damping;
        for d in 0..3 {
            let (f, e, v) = (&mut self.work.force[d], &self.ext[d], &self.state.v[d]);
            for c in 0..f.len() {
                f[c] += e[c] + b[d] - gd * v[c];
            }
        }
        for &(c, tr, ramp) in &self.loads {
            let r = Self::ramp(t, ramp);
            for d in 0..3 {
                self.work.force[d][c] += tr[d] * r;
            }
        }
        let inv_rho = 1.0 / self.mat.rho;
        for d in 0..3 {
            let (a, f) = (&mut self.state.a[d], &self.work.force[d]);
            if self.ghosts.is_empty() {
                for c in 0..a.len() {
                    a[c] = f[c] * inv_rho;
                }
            } else {
                for c in 0..a.len() {
                    a[c] = if self.motion[c] == Motion::Free {
                        f[c] * inv_rho
                    } else {
                        0.0
                    };
                }
            }
        }
        self.work.forces_stale = false;
        broken
    }

    /// Bond forces of the model into `self.work.force`; returns bonds broken.
    pub(crate) fn internal_forces(&mut self, fracture: bool) -> u64 {
        let state_chunk = CHUNK * self.layout.n_off;
        let layout = &self.layout;
        let [fx, fy, fz] = &mut self.work.force;
        match self.mat.model {
            Model::Pmb if self.kernel == PmbKernel::Compact => self.compact_pass(fracture),
            Model::Pmb if self.kernel != PmbKernel::Full => self.half_pass(fracture),
            Model::Pmb => {
                self.work.keff_stale = true;
                let inp = pmb::PmbInput {
                    u: [
                        &self.work.u_pad[0],
                        &self.work.u_pad[1],
                        &self.work.u_pad[2],
                    ],
                    bonds: &self.bonds,
                    fracture,
                };
                let intact = &mut self.state.intact;
                let stiff = &self.stiff;
                self.pool.install(|| {
                    fx.par_chunks_mut(CHUNK)
                        .zip(fy.par_chunks_mut(CHUNK))
                        .zip(fz.par_chunks_mut(CHUNK))
                        .zip(intact.par_chunks_mut(state_chunk))
                        .zip(stiff.par_chunks(state_chunk))
                        .enumerate()
                        .map(|(ch, ((((fx, fy), fz), st), k))| {
                            pmb::chunk(&inp, layout.chunk_pieces(ch), k, st, [fx, fy, fz])
                        })
                        .sum::<u64>()
                })
            }
            Model::Lps => {
                let (bulk, shear) = (self.mat.bulk, self.mat.shear);
                let empty: [f64; 0] = [];
                let inp = lps::LpsInput {
                    u: [
                        &self.work.u_pad[0],
                        &self.work.u_pad[1],
                        &self.work.u_pad[2],
                    ],
                    inv_m: &self.inv_m_pad,
                    theta: &empty,
                    q: &empty,
                    theta_b: weights_of(&self.theta_b),
                    bonds: &self.bonds,
                    bulk,
                    shear,
                    fracture,
                };
                let (intact, dev) = (&mut self.state.intact, &self.dev_factor);
                let (theta, q) = (&mut self.work.theta, &mut self.work.lps_q);
                let broken = self.pool.install(|| {
                    theta
                        .par_chunks_mut(CHUNK)
                        .zip(q.par_chunks_mut(CHUNK))
                        .zip(intact.par_chunks_mut(state_chunk))
                        .zip(dev.par_chunks(state_chunk))
                        .enumerate()
                        .map(|(ch, (((th, q), st), g))| {
                            lps::dilatation_chunk(&inp, layout.chunk_pieces(ch), st, g, th, q)
                        })
                        .sum::<u64>()
                });
                for (c, &p) in self.lat.pad_of.iter().enumerate() {
                    self.work.theta_pad[p] = self.work.theta[c];
                    self.work.lps_q_pad[p] = self.work.lps_q[c];
                }
                let inp = lps::LpsInput {
                    theta: &self.work.theta_pad,
                    q: &self.work.lps_q_pad,
                    ..inp
                };
                let (intact, dev) = (&self.state.intact, &self.dev_factor);
                self.pool.install(|| {
                    fx.par_chunks_mut(CHUNK)
                        .zip(fy.par_chunks_mut(CHUNK))
                        .zip(fz.par_chunks_mut(CHUNK))
                        .zip(intact.par_chunks(state_chunk))
                        .zip(dev.par_chunks(state_chunk))
                        .enumerate()
                        .for_each(|(ch, ((((fx, fy), fz), st), g))| {
                            lps::force_chunk(&inp, layout.chunk_pieces(ch), st, g, [fx, fy, fz])
                        })
                });
                broken
            }
        }
    }

    /// The half-stencil PMB pass: even slabs, then odd slabs, then the padded sums into
    /// `self.work.force`; after breaks, the mirror pass. Returns directed bonds broken.
    /// Rebuilds `keff` from `stiff` and `intact` when they changed outside the PMB kernels.
    fn refresh_keff(&mut self) {
        if self.work.keff_stale {
            let (keff, stiff, intact) = (&mut self.work.keff, &self.stiff, &self.state.intact);
            self.pool.install(|| {
                keff.par_chunks_mut(CHUNK)
                    .zip(stiff.par_chunks(CHUNK))
                    .zip(intact.par_chunks(CHUNK))
                    .for_each(|((k, s), st)| {
                        for i in 0..k.len() {
                            k[i] = if st[i] & 1 == 1 { s[i] } else { 0.0 };
                        }
                    })
            });
            self.work.keff_stale = false;
            self.work.kb_stale = true;
        }
    }

    /// The compact kernel's pass (see `pmb_compact`); forces straight into `self.work.force`.
    fn compact_pass(&mut self, fracture: bool) -> u64 {
        use crate::material::pmb_compact;
        self.refresh_keff();
        if self.compact.is_none() {
            self.compact = Some(pmb_compact::CompactPlan::new(
                &self.lat,
                &self.bonds,
                &self.layout,
                &self.occ,
            ));
            self.work.kb_stale = true;
        }
        let plan = self.compact.as_ref().expect("built above");
        if self.work.kb_stale {
            self.work.kb.clear();
            self.work
                .kb
                .extend(plan.sidx.iter().map(|&s| self.work.keff[s as usize]));
            self.work.kb_stale = false;
        }
        for f in self.work.force.iter_mut() {
            f.fill(0.0);
        }
        let [a, b, c] = &mut self.work.force;
        let sh = pmb_compact::Shared {
            f: [a.as_mut_ptr(), b.as_mut_ptr(), c.as_mut_ptr()],
            st: self.state.intact.as_mut_ptr(),
            keff: self.work.keff.as_mut_ptr(),
            kb: self.work.kb.as_mut_ptr(),
        };
        let u = [
            &self.state.u[0][..],
            &self.state.u[1][..],
            &self.state.u[2][..],
        ];
        let bonds = &self.bonds[..];
        by_colour(&self.pool, &mut self.work.slab_broken, |s, _| {
            // SAFETY: slabs of one colour touch disjoint particles and bonds (slab s writes only
            // slabs s and s + 1); the arrays outlive the pass.
            unsafe { pmb_compact::slab(plan, bonds, u, sh, s, fracture) }
        });
        let broken: u64 = self.work.slab_broken.iter().sum();
        if broken > 0 {
            self.mirror_broken();
        }
        2 * broken
    }

    /// After a pass that broke bonds: copies each pair's state to the lower-half entry of its
    /// upper end, in the slabs that broke bonds and the ones after them (see
    /// `pmb_half::mirror`), so the full state stays symmetric.
    fn mirror_broken(&mut self) {
        let half = self.half.as_ref().expect("PMB solids have a plan");
        let (occ, layout, counts) = (&self.occ, &self.layout, &self.work.slab_broken);
        let st = SendState(self.state.intact.as_mut_ptr());
        self.pool.install(|| {
            (0..counts.len())
                .into_par_iter()
                .filter(|&s| counts[s] > 0 || (s > 0 && counts[s - 1] > 0))
                .for_each(|s| {
                    #[allow(clippy::redundant_locals)]
                    let st = st;
                    // SAFETY: the mirror writes only slab s's lower-half entries and reads
                    // upper-half entries, which no task writes now.
                    unsafe { pmb_half::mirror(half, occ, layout, st.0, s) }
                })
        });
    }

    fn half_pass(&mut self, fracture: bool) -> u64 {
        self.refresh_keff();
        let plan = self.half.as_ref().expect("PMB solids have a plan");
        let inp = pmb_half::HalfInput {
            u: [
                &self.work.u_pad[0],
                &self.work.u_pad[1],
                &self.work.u_pad[2],
            ],
            plan,
            fracture,
            rsqrt: self.kernel == PmbKernel::HalfRsqrt,
        };
        let [a, b, c] = &mut self.work.f_pad;
        let sh = pmb_half::Shared {
            f: [a.as_mut_ptr(), b.as_mut_ptr(), c.as_mut_ptr()],
            st: self.state.intact.as_mut_ptr(),
            keff: self.work.keff.as_mut_ptr(),
        };
        by_colour(&self.pool, &mut self.work.slab_broken, |s, first| {
            // SAFETY: slabs of one colour touch disjoint particles (slab s writes only slabs s
            // and s + 1); the arrays outlive the pass.
            unsafe { pmb_half::slab(&inp, sh, s, first) }
        });
        let broken: u64 = self.work.slab_broken.iter().sum();
        if broken > 0 {
            self.mirror_broken();
        }
        for d in 0..3 {
            let (f, fp) = (&mut self.work.force[d], &self.work.f_pad[d]);
            for sg in &self.lat.segments {
                copy_run(&mut f[sg.start..][..sg.len], &fp[sg.pad_start..][..sg.len]);
            }
        }
        2 * broken
    }

    /// Chooses the PMB force kernel (the half stencil by default; the full one for
    /// comparisons). Both give the same forces to round-off and the same broken bonds.
    pub fn set_pmb_kernel(&mut self, kernel: PmbKernel) {
        self.kernel = kernel;
        // The half kernel zeroes keff where it breaks bonds; the compact one's copy follows.
        self.work.kb_stale = true;
        self.work.forces_stale = true;
    }

    /// The PMB kernel in use.
    pub fn pmb_kernel(&self) -> PmbKernel {
        self.kernel
    }

    /// c0 g_hl Γ dV of bond (particle `c`, offset `o`) (PMB).
    pub(crate) fn stiffness(&self, c: usize, o: usize) -> f64 {
        self.stiff[self.layout.state_index(c, o)] as f64
    }

    /// The LPS inputs at the state of the last force evaluation (θ and Q included), for the
    /// observers (stress, energy).
    pub(crate) fn lps_input(&self) -> lps::LpsInput<'_> {
        lps::LpsInput {
            u: [
                &self.work.u_pad[0],
                &self.work.u_pad[1],
                &self.work.u_pad[2],
            ],
            inv_m: &self.inv_m_pad,
            theta: &self.work.theta_pad,
            q: &self.work.lps_q_pad,
            theta_b: self.theta_weights(),
            bonds: &self.bonds,
            bulk: self.mat.bulk,
            shear: self.mat.shear,
            fracture: false,
        }
    }

    /// The dilatation weights b (LPS with the surface correction), or `None`.
    pub(crate) fn theta_weights(&self) -> Option<[&[f64]; 3]> {
        weights_of(&self.theta_b)
    }

    /// The LPS surface correction g_hl of bond (particle `c`, offset `o`) (1 for PMB).
    pub(crate) fn dev_factor(&self, c: usize, o: usize) -> f64 {
        self.dev_factor
            .get(self.layout.state_index(c, o))
            .map_or(1.0, |&g| g as f64)
    }

    /// Whether the bond (particle `c`, offset `o`) is intact.
    pub(crate) fn is_intact(&self, c: usize, o: usize) -> bool {
        self.state.intact[self.layout.state_index(c, o)] != 0
    }

    /// Whether particle `c` has a neighbour at offset `o` (in the reference configuration).
    pub(crate) fn has_neighbour(&self, c: usize, o: usize) -> bool {
        self.occ[(self.lat.pad_of[c] as isize + self.bonds[o].delta) as usize] != u32::MAX
    }

    /// The neighbour of `c` at offset `o`, if any.
    pub(crate) fn neighbour(&self, c: usize, o: usize) -> Option<usize> {
        let q = self.occ[(self.lat.pad_of[c] as isize + self.bonds[o].delta) as usize];
        (q != u32::MAX).then_some(q as usize)
    }

    /// φ_h = 1 − Σ_l λ Γ dV / Σ_l Γ dV over the reference family.
    pub fn damage(&self, c: usize) -> f64 {
        let (mut all, mut kept) = (0.0, 0.0);
        for (o, b) in self.bonds.iter().enumerate() {
            if self.has_neighbour(c, o) {
                all += b.gamma_dv;
                if self.is_intact(c, o) {
                    kept += b.gamma_dv;
                }
            }
        }
        if all > 0.0 { 1.0 - kept / all } else { 0.0 }
    }

    /// max_h φ_h (0 without any broken bond), over the particles in parallel (a maximum, so
    /// the same on any number of threads).
    pub fn max_damage(&self) -> f64 {
        if self.state.broken_total == 0 {
            return 0.0;
        }
        self.pool.install(|| {
            (0..self.len())
                .into_par_iter()
                .with_min_len(1024)
                .map(|c| self.damage(c))
                .reduce(|| 0.0, f64::max)
        })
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
                .map(|c| self.x0[c][d] + self.state.u[d][c])
                .sum::<f64>()
                / n
        })
    }

    /// Kinetic energy Σ ρ |V|² dV / 2 (free particles).
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for c in 0..self.len() {
            e += (0..3)
                .map(|d| self.state.v[d][c] * self.state.v[d][c])
                .sum::<f64>();
        }
        0.5 * self.mat.rho * self.dv * e
    }

    /// Elastic energy Σ_h W_h dV: PMB W_h = Σ_l c0 g_hl λ s² |ξ| Γ dV / 4; LPS see
    /// [`lps::energy_density`]. Uses the padded state of the last force evaluation.
    pub fn elastic_energy(&self) -> f64 {
        let mut e = 0.0;
        for c in 0..self.len() {
            let p = self.lat.pad_of[c];
            match self.mat.model {
                Model::Pmb => {
                    for (o, b) in self.bonds.iter().enumerate() {
                        if !self.is_intact(c, o) {
                            continue;
                        }
                        let q = (p as isize + b.delta) as usize;
                        let z: [f64; 3] = std::array::from_fn(|d| {
                            b.xi[d] + (self.work.u_pad[d][q] - self.work.u_pad[d][p])
                        });
                        let s = (z.iter().map(|x| x * x).sum::<f64>().sqrt() - b.len) * b.inv_len;
                        e += self.stiffness(c, o) * s * s * b.len / 4.0;
                    }
                }
                Model::Lps => {
                    let inp = self.lps_input();
                    e += lps::energy_density(
                        &inp,
                        p,
                        c,
                        &self.state.intact,
                        &self.dev_factor,
                        |c, o| self.layout.state_index(c, o),
                    );
                }
            }
        }
        e * self.dv
    }

    /// Lattice spacing Δs.
    pub fn spacing(&self) -> f64 {
        self.lat.spacing
    }

    /// Horizon δ.
    pub fn horizon(&self) -> f64 {
        self.mat.delta
    }

    /// Particle volume dV = Δs³.
    pub fn volume(&self) -> f64 {
        self.dv
    }

    /// Number of threads of the solid's pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
}

/// Component `d` of particle `c`'s acceleration over the last step (its last force
/// evaluation's when no step is tracked).
fn step_mean_acceleration(s: &Solid, c: usize, d: usize) -> f64 {
    match &s.state.step_start {
        Some(st) if st.dt > 0.0 => (s.state.v[d][c] - st.v[d][c]) / st.dt,
        _ => s.state.a[d][c],
    }
}

/// `theta_b` as slices, or `None` when empty (no correction).
fn weights_of(tb: &[Vec<f64>; 3]) -> Option<[&[f64]; 3]> {
    (!tb[0].is_empty()).then(|| [tb[0].as_slice(), tb[1].as_slice(), tb[2].as_slice()])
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
    fn of(sec: &SolidSection, mat: &Constants, dx: f64) -> Terms {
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

/// Copies a run of a particle array: a plain loop for the short runs of a porous body (a
/// `memcpy` call per run of three costs more than the copy), `copy_from_slice` for long ones.
#[inline]
fn copy_run(dst: &mut [f64], src: &[f64]) {
    if dst.len() < 16 {
        for (d, s) in dst.iter_mut().zip(src) {
            *d = *s;
        }
    } else {
        dst.copy_from_slice(src);
    }
}

/// Runs `slab(s, first_colour)` for every z-slab of the PMB kernels into `counts[s]`: the even
/// slabs in parallel, then the odd ones, so that every particle receives its contributions in
/// a fixed sequence whatever the thread count.
fn by_colour(
    pool: &rayon::ThreadPool,
    counts: &mut [u64],
    slab: impl Fn(usize, bool) -> u64 + Sync,
) {
    pool.install(|| {
        for colour in 0..2 {
            counts
                .par_iter_mut()
                .enumerate()
                .filter(|(s, _)| s % 2 == colour)
                .for_each(|(s, nb)| *nb = slab(s, colour == 0));
        }
    });
}

/// The bond state pointer, for the mirror pass of the compact kernel.
#[derive(Clone, Copy)]
struct SendState(*mut u8);
// SAFETY: the mirror tasks write disjoint entries (see `pmb_half::mirror`).
unsafe impl Send for SendState {}
unsafe impl Sync for SendState {}
