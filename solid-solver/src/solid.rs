//! [`Solid`]: set-up (lattice, families, Γ, surface correction) and the step-by-step API that
//! the standalone runner and the coupled loop drive.

use crate::error::{SetupError, StepError};
use crate::forces;
use crate::material::{Constants, pmb, pmb_half};
use crate::model::{Model, PmbKernel};
use crate::schema::{Integrator, Model as Law, SolidSection};
use crate::state::{State, StepStart};
use crate::stress::Sym;
use crate::view::{Fields, View};
use crate::work::Work;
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

/// A peridynamic solid on a cubic lattice: its model (the fields set up once from the case:
/// lattice, bonds and their constants, stiffness and surface corrections, ghosts, loads, the
/// interface's tables, kernel plans), its [`State`] (what a checkpoint holds) and its [`Work`]
/// (scratch rebuilt from the two), with the fluid's load as the step's input.
pub struct Solid {
    /// What the case defines, derived once.
    pub(crate) model: Model,
    /// What changes as the solid runs: exactly what a checkpoint holds.
    pub(crate) state: State,
    /// Scratch the next force evaluation rebuilds from the model and the state.
    pub(crate) work: Work,
    /// F_h from the fluid, held over the substeps: the step's input.
    pub(crate) ext: [Vec<f64>; 3],
    /// The interface detection's tables and initial surface (its progress is in the state).
    pub(crate) iface: crate::interface::InterfaceState,
    pub(crate) pool: std::sync::Arc<rayon::ThreadPool>,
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
        let (model, intact) = Model::new(sec, base)?;
        let np = model.lat.len();
        let npad = pmb::padded_len(&model.lat);
        let m = &sec.material;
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
        let contact = sec.contact_on().then(|| {
            crate::contact::CellList::new(np, &model.stencil, model.layout.state_len())
                .with_slabs(&model.lat)
        });
        let iv = sec.loads.initial_velocity;
        let half = (m.model == Law::Pmb)
            .then(|| pmb_half::HalfPlan::new(&model.lat, &model.bonds, &model.layout, &model.occ));
        let n_slabs = half.as_ref().map_or(0, |h| h.slabs.len());
        let state_len = model.layout.state_len();
        let mut solid = Solid {
            model,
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
                half,
                compact: None,
                uf: Vec::new(),
                sums_in_uf: false,
                lines_fresh: false,
                opened: false,
                split_passes: false,
                portable: false,
                // The padded mirrors and sums: on first use (see `forces::sync_padded`).
                f_pad: [vec![], vec![], vec![]],
                keff: if m.model == Law::Pmb {
                    vec![0.0; state_len]
                } else {
                    vec![]
                },
                keff_stale: true,
                kb_stale: true,
                slab_broken: vec![0; n_slabs],
                u_pad: [vec![], vec![], vec![]],
                v_pad: if damping {
                    [zp(), zp(), zp()]
                } else {
                    [vec![], vec![], vec![]]
                },
                theta_pad: if m.model == Law::Lps { zp() } else { vec![] },
                theta: if m.model == Law::Lps { zeros() } else { vec![] },
                lps_q: if m.model == Law::Lps { zeros() } else { vec![] },
                lps_q_pad: if m.model == Law::Lps { zp() } else { vec![] },
                force: [zeros(), zeros(), zeros()],
                rk_prev: if rk {
                    std::array::from_fn(|_| zeros())
                } else {
                    std::array::from_fn(|_| vec![])
                },
                contact,
                forces_stale: true,
                damage_max: None,
                f_int: std::array::from_fn(|_| vec![]),
                int_fresh: false,
                no_int_reuse: false,
                int_reused: 0,
            },
            ext: [zeros(), zeros(), zeros()],
            iface: Default::default(),
            pool,
        };
        (solid.iface, solid.state.iface) = crate::interface::InterfaceState::new(solid.view());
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
        self.model.lat.len()
    }

    /// True when the solid has no particle (never, after a successful set-up).
    pub fn is_empty(&self) -> bool {
        self.model.lat.is_empty()
    }

    /// Number of directed bonds at set-up (each bond counted from both ends).
    pub fn bond_count(&self) -> u64 {
        let mut n = 0u64;
        for c in 0..self.len() {
            let p = self.model.lat.pad_of[c];
            n += self
                .model
                .bonds
                .iter()
                .filter(|b| self.model.occ[(p as isize + b.delta) as usize] != u32::MAX)
                .count() as u64;
        }
        n
    }

    /// The stable solid step dt_s = CFL_s Δs / sqrt(E/ρ_s) (below the PD bound, checked at set-up).
    pub fn stable_dt(&self) -> f64 {
        self.model.dt_s
    }

    /// The peridynamic stability bound sqrt(2 ρ / max_h Σ_l c Γ dV / |ξ|).
    pub fn dt_limit(&self) -> f64 {
        self.model.dt_limit
    }

    /// Material constants (c0, s0 and whether it came from G0, K, G).
    pub fn constants(&self) -> &Constants {
        &self.model.mat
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
        self.model.x0[c]
    }

    /// Displacement of particle `c`.
    pub fn displacement(&self, c: usize) -> [f64; 3] {
        self.view().displacement(c)
    }

    /// Current position X = X0 + u of particle `c`.
    pub fn position(&self, c: usize) -> [f64; 3] {
        self.view().position(c)
    }

    /// Velocity of particle `c`.
    pub fn velocity(&self, c: usize) -> [f64; 3] {
        self.view().velocity(c)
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
        self.view().marker_velocity(c)
    }

    /// The acceleration particle `c`'s marker reports (see [`Solid::marker_velocity`]).
    pub fn marker_acceleration(&self, c: usize) -> [f64; 3] {
        self.view().marker_acceleration(c)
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
        self.view().site(c)
    }

    /// Index of the particle at lattice site `s`, if any.
    pub fn particle_at(&self, s: [i64; 3]) -> Option<usize> {
        self.view().particle_at(s)
    }

    /// Sets the displacement and velocity of particle `c` (tests, initial conditions).
    pub fn set_state(&mut self, c: usize, u: [f64; 3], v: [f64; 3]) {
        for d in 0..3 {
            self.state.u[d][c] = u[d];
            self.state.v[d][c] = v[d];
        }
        self.work.state_changed();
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
        self.work.state_changed();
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
        let rho_f = self.model.fluid_inertia;
        let view = self.view();
        for (d, ext) in ext.iter_mut().enumerate() {
            if rho_f > 0.0 && !self.state.fixed {
                for (c, e) in ext.iter_mut().enumerate() {
                    *e = rho_f * view.marker_acceleration_component(c, d);
                }
            } else {
                ext.fill(0.0);
            }
        }
        self.ext = ext;
        if self.work.f_int[0].len() != self.len() {
            // Once: where the advances keep their internal forces for the next one's start.
            let n = self.len();
            self.work.f_int = std::array::from_fn(|_| vec![0.0; n]);
        }
        let inv_dv = 1.0 / self.model.dv;
        for t in tractions {
            let c = t.id as usize;
            if c < self.len() {
                for d in 0..3 {
                    self.ext[d][c] += t.force[d] * inv_dv;
                }
            }
        }
        self.work.external_changed();
    }

    /// Adds the inertia of the fluid inside the body, rho_f a per unit volume, to the fluid's
    /// load from the next [`Solid::set_external_forces`] on (`rho_f` = 0: off). A coupled run
    /// whose fluid returns its forcing (`[fluid.ibm] load = "forcing"`) turns it on: the
    /// forcing that holds the markers also accelerates the fluid the body's volume holds, so
    /// the body's load is the forcing's plus rho_f V a (Uhlmann 2005). Taken explicitly, from
    /// the acceleration over the last step; stable for rho_s > rho_f.
    pub fn set_fluid_inertia(&mut self, rho_f: f64) {
        self.model.fluid_inertia = rho_f;
    }

    /// The fluid's force on particle `c`, F_c dV (set by [`Solid::set_external_forces`]).
    pub fn fluid_force(&self, c: usize) -> [f64; 3] {
        std::array::from_fn(|d| self.ext[d][c] * self.model.dv)
    }

    /// The fluid's load the solid applies, Σ_h F_h dV (set by [`Solid::set_external_forces`]).
    pub fn external_load(&self) -> [f64; 3] {
        std::array::from_fn(|d| self.ext[d].iter().sum::<f64>() * self.model.dv)
    }

    /// R = ceil(dt_outer / dt_s), at least 1: the sub-steps [`Solid::advance`] takes for
    /// `dt_outer` (when not held fixed).
    pub fn substeps_for(&self, dt_outer: f64) -> u64 {
        (dt_outer / self.model.dt_s * (1.0 - 1e-12)).ceil().max(1.0) as u64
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
        let r = self.substeps_for(dt_outer);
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
            self.compute_forces(false);
        }
        // One entry into the pool per advance: the kernels' own `install` calls then run on its
        // worker directly (rayon's injector allocates a block per 63 entries from outside).
        let pool = self.pool.clone();
        pool.install(|| {
            for k in 0..r {
                let (m, st, w, ext) = (&self.model, &mut self.state, &mut self.work, &self.ext);
                let more = k + 1 < r && !w.split_passes;
                broken += match m.terms.integrator {
                    Integrator::Verlet => crate::verlet::step(m, st, w, ext, &pool, dt, more),
                    Integrator::Rk3 => crate::rk3::step(m, st, w, ext, &pool, dt),
                };
                self.state.time = t0 + (k + 1) as f64 * dt;
                self.state.substeps += 1;
            }
            self.state.broken_total += broken;
            if broken > 0 {
                self.state.iface.dirty = true;
            }
            // On the pool's worker, so that its parallel pass enters the pool without the
            // injector (which allocates from outside).
            self.cached_max_damage();
        });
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
                let m = self.max_damage_of_cracked();
                self.work.damage_max = Some((n, m));
                m
            }
        }
    }

    /// Recomputes every force density (and the acceleration) at the current state without
    /// breaking bonds; on return [`Solid::force_density`] and the energies are current.
    pub fn evaluate_forces(&mut self) {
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
            let a = self.model.x0[c][axis];
            for o in 0..self.model.bonds.len() {
                let b = a + self.model.bonds[o].xi[axis];
                let mid: [f64; 3] =
                    std::array::from_fn(|d| self.model.x0[c][d] + 0.5 * self.model.bonds[o].xi[d]);
                let inside = (0..3).all(|d| mid[d] >= min[d] && mid[d] <= max[d]);
                if inside && (a - value) * (b - value) < 0.0 && self.is_intact(c, o) {
                    let i = self.model.layout.state_index(c, o);
                    self.state.intact[i] = 0;
                    self.work.keff_stale = true;
                    n += 1;
                }
            }
        }
        self.state.broken_total += n;
        self.state.iface.dirty = true;
        self.work.state_changed();
        n
    }

    /// Dilatational energy density of particle `c` under an isotropic stretch ε (every bond
    /// s = ε) over the continuum's 9Kε²/2 = 3Eε² (PMB): (without, with) surface correction.
    pub fn dilatation_energy_ratio(&self, c: usize) -> (f64, f64) {
        let (mut raw, mut corrected) = (0.0, 0.0);
        for (o, b) in self.model.bonds.iter().enumerate() {
            if self.has_neighbour(c, o) {
                raw += self.model.mat.c0 * b.gamma_dv * b.len / 4.0;
                corrected += self.stiffness(c, o) * b.len / 4.0;
            }
        }
        (
            raw / (3.0 * self.model.mat.e),
            corrected / (3.0 * self.model.mat.e),
        )
    }

    /// Errors when any particle's state is NaN or infinite.
    pub fn check_finite(&self) -> Result<(), StepError> {
        let arrays = || self.state.u.iter().chain(&self.state.v);
        if self.pool.install(|| arrays().all(|x| all_finite(x))) {
            return Ok(());
        }
        // Some value is not: find the first particle that has one.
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

    /// Puts the ghost particles where their boundary region prescribes at time `t`.
    pub(crate) fn apply_ghosts(&mut self, t: f64) {
        forces::apply_ghosts(&self.model, &mut self.state, t);
    }

    /// Evaluates all force densities at the current (synced) state and sets a = F / ρ.
    /// Returns the bonds broken (only when `may_break` and fracture is on).
    pub(crate) fn compute_forces(&mut self, may_break: bool) -> u64 {
        let pool = self.pool.clone();
        // Where only the external forces changed since an advance ended (a coupled advance's
        // start, the fluid's new load in), its kept internal forces serve: the same bits.
        if !may_break
            && forces::forces_from_kept(
                &self.model,
                &mut self.state,
                &mut self.work,
                &self.ext,
                &pool,
            )
        {
            return 0;
        }
        forces::compute_forces(
            &self.model,
            &mut self.state,
            &mut self.work,
            &self.ext,
            &pool,
            may_break,
            None,
            None,
        )
    }

    /// Makes each Verlet sub-step's passes apart: its opening half kick and drift, then the
    /// kernel's copy of u, then the forces and the closing half kick, as they were before the
    /// closing pass took on the next sub-step's opening and the copy (for the test that both
    /// give the same bits).
    #[doc(hidden)]
    pub fn use_separate_verlet_passes(&mut self) {
        self.work.split_passes = true;
    }

    /// Makes every force evaluation a full one, never from the internal forces an advance
    /// kept (for the test that both give the same bits).
    #[doc(hidden)]
    pub fn never_reuse_kept_forces(&mut self) {
        self.work.no_int_reuse = true;
    }

    /// Force evaluations taken from the internal forces an advance kept (where only the
    /// external forces changed since) instead of a pass over the bonds.
    #[doc(hidden)]
    pub fn kept_force_reuses(&self) -> u64 {
        self.work.int_reused
    }

    /// Runs the compact PMB kernel's portable build even on a CPU with AVX2 (for the test that
    /// both builds give the same bits).
    #[doc(hidden)]
    pub fn use_portable_kernel(&mut self) {
        self.work.portable = true;
    }

    /// Chooses the PMB force kernel (the half stencil by default; the full one for
    /// comparisons). Both give the same forces to round-off and the same broken bonds.
    pub fn set_pmb_kernel(&mut self, kernel: PmbKernel) {
        self.model.kernel = kernel;
        // The half kernel zeroes keff where it breaks bonds; the compact one's copy follows.
        self.work.kb_stale = true;
        self.work.state_changed();
    }

    /// The PMB kernel in use.
    pub fn pmb_kernel(&self) -> PmbKernel {
        self.model.kernel
    }

    /// c0 g_hl Γ dV of bond (particle `c`, offset `o`) (PMB).
    pub(crate) fn stiffness(&self, c: usize, o: usize) -> f64 {
        self.view().stiffness(c, o)
    }

    /// Whether the bond (particle `c`, offset `o`) is intact.
    pub(crate) fn is_intact(&self, c: usize, o: usize) -> bool {
        self.view().is_intact(c, o)
    }

    /// Whether particle `c` has a neighbour at offset `o` (in the reference configuration).
    pub(crate) fn has_neighbour(&self, c: usize, o: usize) -> bool {
        self.view().has_neighbour(c, o)
    }

    /// φ_h = 1 − Σ_l λ Γ dV / Σ_l Γ dV over the reference family.
    pub fn damage(&self, c: usize) -> f64 {
        self.view().damage(c)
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

    /// [`Solid::max_damage`] over the particles with a broken bond only (the others' φ is 0),
    /// the list of them caught up first: the same value, without a pass over every family.
    fn max_damage_of_cracked(&mut self) -> f64 {
        if self.state.broken_total == 0 {
            return 0.0;
        }
        let pool = self.pool.clone();
        pool.install(|| {
            self.catch_up_cracked();
            self.state
                .iface
                .cracked
                .par_iter()
                .with_min_len(256)
                .map(|&c| self.damage(c))
                .reduce(|| 0.0, f64::max)
        })
    }

    /// The mean velocity (the momentum over the mass: the particles' masses are equal).
    pub fn mean_velocity(&self) -> [f64; 3] {
        self.view().mean_velocity()
    }

    /// The centroid of the current positions (equal particle masses).
    pub fn centroid(&self) -> [f64; 3] {
        self.view().centroid()
    }

    /// Kinetic energy Σ ρ |V|² dV / 2 (free particles).
    pub fn kinetic_energy(&self) -> f64 {
        self.view().kinetic_energy()
    }

    /// Elastic energy Σ_h W_h dV (see [`View::elastic_energy`]) at the state.
    pub fn elastic_energy(&self) -> f64 {
        self.view().elastic_energy()
    }

    /// The solid's model and state, as the observers read them.
    pub fn view(&self) -> View<'_> {
        View {
            model: &self.model,
            state: &self.state,
        }
    }

    /// Lattice spacing Δs.
    pub fn spacing(&self) -> f64 {
        self.model.lat.spacing
    }

    /// Horizon δ.
    pub fn horizon(&self) -> f64 {
        self.model.mat.delta
    }

    /// Particle volume dV = Δs³.
    pub fn volume(&self) -> f64 {
        self.model.dv
    }

    /// Number of threads of the solid's pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
}

/// Stress and stretch, read through the [`View`].
impl Solid {
    /// σ_h of particle `c` at the state (LPS: θ and Q taken from the state for this one call;
    /// [`Solid::stresses`] takes them once for all).
    pub fn stress(&self, c: usize) -> Sym {
        let v = self.view();
        v.stress(c, &Fields::of(v))
    }

    /// σ_h of every particle at the state.
    pub fn stresses(&self) -> Vec<Sym> {
        let v = self.view();
        let f = Fields::of(v);
        (0..self.len()).map(|c| v.stress(c, &f)).collect()
    }

    /// The largest stretch among the intact bonds of particle `c` at the state (0 when none
    /// is intact): what a bond must reach to break is s0 (`[solid.material]`).
    pub fn max_stretch(&self, c: usize) -> f64 {
        self.view().max_stretch(c)
    }

    /// Stretch of every intact bond of particle `c` (for histograms).
    pub fn for_each_stretch(&self, c: usize, f: impl FnMut(f64)) {
        self.view().for_each_stretch(c, f)
    }
}

/// Whether every value is finite: x · 0 is 0 for a finite x and NaN otherwise, summed in eight
/// lanes (vectorised) over chunks in parallel.
fn all_finite(xs: &[f64]) -> bool {
    xs.par_chunks(forces::PARTICLE_CHUNK).all(|c| {
        let mut lanes = [0.0f64; 8];
        let mut it = c.chunks_exact(8);
        for x in &mut it {
            for i in 0..8 {
                lanes[i] += x[i] * 0.0;
            }
        }
        for (i, x) in it.remainder().iter().enumerate() {
            lanes[i] += x * 0.0;
        }
        lanes.iter().all(|&l| l == 0.0)
    })
}

#[cfg(test)]
mod tests {
    use super::all_finite;

    #[test]
    fn the_finiteness_test_sees_every_non_finite_value() {
        for n in [1, 5, 8, 13, 2 * crate::forces::PARTICLE_CHUNK + 3] {
            let mut xs: Vec<f64> = (0..n).map(|i| (i as f64).sin() * 1e300).collect();
            assert!(all_finite(&xs), "n={n}");
            for p in [0, n / 2, n - 1] {
                for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                    let keep = xs[p];
                    xs[p] = bad;
                    assert!(!all_finite(&xs), "n={n} p={p} {bad}");
                    xs[p] = keep;
                }
            }
        }
    }
}
