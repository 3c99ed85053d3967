//! The immersed boundary: multi-direct forcing on Lagrangian markers (SPEC §3, Breugem 2012).
//!
//! - [`kernel`]: the Roma three-point delta and per-marker stencils (interpolation, spreading).
//! - [`body`]: rigid bodies (sphere, cylinder, plane, marker file), fixed or in prescribed
//!   motion, which produce the same [`Marker`] records the solid solver sends.
//! - [`Ibm`]: the [`Forcing`] that imposes no-slip on the markers inside every RK substep, then
//!   evaluates the normal-probe tractions ([`crate::probe`]) and the loads on each body two ways.
//!
//! Multi-direct forcing, per substep, with u* the predicted velocity:
//!
//! ```text
//! u^0 = u*
//! for s = 1..N_s:
//!     U_h  = sum_ijk u^{s-1}_ijk delta_D(x_ijk - X_h) dx^3
//!     F_h += (V_h - U_h) / (gamma_r dt)
//!     u^s  = u* + gamma_r dt sum_h F_h delta_D(x_ijk - X_h) dV_h
//! ```
//!
//! implemented incrementally (u^s = u^{s-1} + spread(V_h - U_h) dV_h), which is the same sum.

pub mod body;
mod chains;
pub mod kernel;
/// The sphere-drag references, shared with the launcher's validations.
pub use coupler_proto::reference;
pub mod sphere_drag;

use crate::field::{Field, Velocity};
use crate::forcing::{Forcing, StepEnd, SubstepInfo};
use crate::grid::{Grid, Location};
use crate::probe;
use crate::schema::ibm::{IbmSection, LoadRule, ProbeGradient, ProbePressure};
use body::{BodyError, Motion, RigidBody, Shape};
use coupler_proto::coupling::MarkersIn;
use coupler_proto::messages::{MARKER_FORCED, Marker, Traction};
use kernel::{Compact, Stencil, Strides};
use rayon::prelude::*;
use std::ops::Range;
use std::path::Path;
use std::time::{Duration, Instant};

/// The hydrodynamic load on one body, evaluated at the end of a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct BodyLoads {
    /// Sum over the forced markers of the probe forces (t_h A_h, the pressure on the vector
    /// areas).
    pub force_probe: [f64; 3],
    /// Sum of (X_h - c) × t_h A_h about the body's reference point.
    pub torque_probe: [f64; 3],
    /// -∫ f_ibm dV (time-weighted over the step's substeps) + d/dt ∫_body u dV.
    pub force_forcing: [f64; 3],
    /// -∫ (x - c) × f_ibm dV + d/dt ∫_body (x - c) × u dV (the second term for rigid
    /// translation only: V_body a × 0 = 0 for a torque about the centre).
    pub torque_forcing: [f64; 3],
    /// The d/dt ∫_body u dV part of `force_forcing`.
    pub momentum_rate: [f64; 3],
}

/// Where the immersed boundary's time goes, summed since the forcing was built (wall time).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct IbmTiming {
    /// Steps whose loads were evaluated.
    pub steps: u64,
    /// Building the markers' stencils and the spreading's slab plan (or finding the markers
    /// those of the last build).
    pub stencils: Duration,
    /// How many times the stencils were built: a step whose markers are the last build's bit
    /// for bit (forcing points, V_h, dV_h) keeps it.
    pub builds: u64,
    /// Interpolating the velocity to the markers (every iteration of every substep).
    pub interpolation: Duration,
    /// Spreading the forces (every iteration of every substep) and summing the impulses.
    pub spreading: Duration,
    /// The loads at the end of each step (probes when they run, the load rule).
    pub loads: Duration,
}

impl IbmTiming {
    /// The parts per step, in milliseconds: stencils, interpolation, spreading, loads.
    pub fn per_step_ms(&self) -> [f64; 4] {
        let n = self.steps.max(1) as f64;
        [
            self.stencils,
            self.interpolation,
            self.spreading,
            self.loads,
        ]
        .map(|d| d.as_secs_f64() * 1e3 / n)
    }
}

/// How the inner momentum of a body is measured.
#[derive(Debug, Clone)]
enum Inside {
    /// Not defined (planes, marker files): the term is left out.
    None,
    /// A fixed body: the face points inside, per component (linear indices).
    Points([Vec<usize>; 3]),
    /// A moving rigid body: d/dt ∫ u dV = V_body a(t).
    Rigid(f64),
}

/// The multi-direct-forcing immersed boundary with its scratch, built once at set-up.
#[derive(Debug)]
pub struct Ibm {
    /// N_s.
    pub iterations: usize,
    /// Inward retraction of the forcing points from the material surface along n_in (absolute:
    /// `retraction * dx`). The surface is at X_h + surface_offset n for each marker (rigid
    /// bodies: on the marker; lattice particles: the body's smooth surface, Δs / 2 outside
    /// on a flat face).
    pub retraction: f64,
    /// Distance from the forcing points to the wall the forcing makes, towards the fluid
    /// (absolute: [`effective_wall_offset`] `(N_s) * dx`); the probes' root sits there.
    pub wall_offset: f64,
    /// The mean pressure gradient G of the drive over the last step (-f_drive), added to the
    /// pressure the probes read.
    pub mean_pressure_gradient: [f64; 3],
    /// Gravity g; the fluid carries it as hydrostatic pressure rho_f g . x, which the probes add.
    pub gravity: [f64; 3],
    /// Probe length l (absolute: `probe_length * dx`).
    pub probe_length: f64,
    /// Dynamic viscosity mu = rho_f nu (rho_f = 1).
    pub mu: f64,
    /// How the probes take the wall-normal velocity derivative.
    pub wall_gradient: probe::WallGradient,
    /// How the probes take the wall-normal pressure gradient at the root.
    pub wall_pressure: probe::WallPressure,
    /// What [`Ibm::tractions`] holds for a coupled solid: each marker's share of the forcing
    /// (the default) or its probe traction.
    pub load_rule: LoadRule,
    /// Interpolate and probe in parallel over markers (results are the same either way).
    pub parallel: bool,
    /// The rigid bodies (empty when the markers come from outside, see [`Ibm::set_markers`]).
    pub bodies: Vec<RigidBody>,
    /// The marker range of each body (one range over all markers for external markers).
    pub ranges: Vec<Range<usize>>,
    /// The markers the forcing uses. Set them through [`Ibm::set_markers`] or
    /// [`Ibm::fill_markers`]: the forcing reads its own copy of V_h and dV_h, made there.
    pub markers: Vec<Marker>,
    /// The load of each marker over the last step, in marker order, by [`Ibm::load_rule`]:
    /// what a coupled solid receives.
    pub tractions: Vec<Traction>,
    /// Loads of the last step, per body.
    pub loads: Vec<BodyLoads>,
    /// Where the time went.
    pub timing: IbmTiming,
    /// Time of the marker positions.
    marker_time: f64,
    /// The marker count and retraction (its bits) the stencils were last built for; `None`
    /// before the first build. Only a build of the same count and retraction is compared
    /// with (its `point`, `target` and `position_of` describe the markers by index).
    built_for: Option<(usize, u64)>,
    /// The sweeps' order (interpolation and spreading): sweep position p holds marker
    /// `order[p]`; the markers by z-slab of `SLAB` cells, ascending within a slab (the
    /// solid's lattice order: x fastest). `compact`, `spread_weight`, `target`, `u_marker` and
    /// `force` are in sweep order.
    order: Vec<u32>,
    /// Each marker's sweep position (the inverse of `order`).
    position_of: Vec<u32>,
    /// The stencils on the three face locations, compact (regular markers) or a row of
    /// `irregular`.
    compact: Vec<Compact>,
    /// The stencils of the markers that are not regular (by walls, on periodic seams).
    irregular: Vec<[Stencil; 3]>,
    /// The grid's strides.
    strides: Strides,
    /// Per component: sum of the spread weights (1 away from walls).
    spread_weight: Vec<[f64; 3]>,
    /// V_h and dV_h: what the spreading reads of a marker.
    target: Vec<[f64; 4]>,
    /// Scratch: interpolated marker velocity U_h.
    u_marker: Vec<[f64; 3]>,
    /// F_h of the current substep.
    force: Vec<[f64; 3]>,
    /// Scratch, in marker order: each marker's forcing point and its slab.
    point: Vec<([f64; 3], u32)>,
    /// In marker order: each marker's position and dV_h, what the impulse's pass reads of it
    /// (32 bytes, not the marker's 232), copied as the stencils' build reads the markers.
    position_volume: Vec<[f64; 4]>,
    /// Per body: Σ_r gamma_r dt Σ_h F_h dV_h (the impulse given to the fluid) and its torque.
    impulse: Vec<([f64; 3], [f64; 3])>,
    /// Per marker: Σ_r gamma_r dt F_h dV_h (its share of the impulse) over the current step.
    marker_impulse: Vec<[f64; 3]>,
    /// Scratch, in marker order: F_h dV_h and its torque in the current substep.
    impulse_parts: Vec<([f64; 3], [f64; 3])>,
    inside: Vec<Inside>,
    momentum_prev: Vec<Option<[f64; 3]>>,
    /// The spreading's plan: slab s holds the sweep positions `slab_start[s]..slab_start[s +
    /// 1]`, rebuilt with the stencils.
    slab_start: Vec<usize>,
    /// The spreading's schedule over the slabs ([`chains`]), planned with the stencils.
    chains: chains::Chains,
}

/// Markers per task of the parallel interpolation, at least.
const SWEEP_CHUNK: usize = 512;

/// z cells per slab of the parallel spreading.
const SLAB: usize = 4;
/// Markers a slab's spreading takes at a time, component by component: 0.79-0.90 of the time
/// of marker after marker (all three components each) at 64-256 on the thesis case, 0.89 at
/// 32, 0.95 at 16 (docs/ibm.md).
const SPREAD_GROUP: usize = 128;
/// How many markers ahead the sweeps ask the caches for a marker's grid points
/// ([`Compact::prefetch`]): the thesis case's sweeps took 0.6-0.7 of their time without it at
/// 3 to 32 ahead alike (docs/ibm.md).
const PREFETCH_AHEAD: usize = 12;

/// Raw views for the parallel spreading: the three velocity components and F_h.
#[derive(Clone, Copy)]
struct SpreadPtrs {
    vel: [*mut f64; 3],
    force: *mut [f64; 3],
}
// SAFETY: the slabs spread at once write disjoint grid points and disjoint markers' F_h
// ([`chains`]).
unsafe impl Send for SpreadPtrs {}
unsafe impl Sync for SpreadPtrs {}

/// What the interpolation reads.
struct InterpPlan<'a> {
    vel: [&'a [f64]; 3],
    compact: &'a [Compact],
    irregular: &'a [[Stencil; 3]],
    strides: Strides,
}

impl InterpPlan<'_> {
    /// Interpolates the velocity to sweep positions `start..start + out.len()` into `out`,
    /// the regular markers' rows in AVX2 lanes where `rows` (the same bits,
    /// [`Compact::interpolate_rows`]).
    ///
    /// # Safety
    /// `rows` only where the CPU has AVX2.
    unsafe fn chunk(&self, start: usize, out: &mut [[f64; 3]], rows: bool) {
        #[cfg(target_arch = "x86_64")]
        if rows {
            // SAFETY: the caller's promise.
            return unsafe { self.chunk_avx2(start, out) };
        }
        let _ = rows;
        // SAFETY: without the rows.
        unsafe { self.chunk_with::<false>(start, out) }
    }

    /// [`InterpPlan::chunk`] compiled for AVX2, the whole loop (the sweep took 0.70-0.83 of
    /// the portable build's time on the thesis case, docs/ibm.md).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn chunk_avx2(&self, start: usize, out: &mut [[f64; 3]]) {
        // SAFETY: this function's AVX2.
        unsafe { self.chunk_with::<true>(start, out) }
    }

    /// # Safety
    /// `ROWS` only where the CPU has AVX2.
    #[inline(always)]
    unsafe fn chunk_with<const ROWS: bool>(&self, start: usize, out: &mut [[f64; 3]]) {
        let (vel, strides, compact) = (self.vel, self.strides, self.compact);
        for (p, u) in (start..).zip(out) {
            // The grid points of the marker a few ahead are on their way while this one is
            // summed (the sweep waits on its scattered loads, not on arithmetic).
            if let Some(ahead) = compact.get(p + PREFETCH_AHEAD) {
                ahead.prefetch(vel.map(|d| d.as_ptr()), strides);
            }
            let cp = &compact[p];
            *u = match cp.table_row() {
                // SAFETY: ROWS only where the CPU has AVX2.
                #[cfg(target_arch = "x86_64")]
                None if ROWS => unsafe { cp.interpolate_rows(vel, strides) },
                None => cp.interpolate(vel, strides),
                Some(r) => std::array::from_fn(|c| self.irregular[r][c].interpolate(vel[c])),
            };
        }
    }
}

/// Why the immersed boundary could not be built.
pub type IbmError = BodyError;

impl Ibm {
    /// Builds the forcing for a case's `[fluid.ibm]`; `None` when there are no bodies (a case
    /// without bodies does no IBM work). `nu = 1 / Re`.
    pub fn from_section(
        section: &IbmSection,
        grid: &Grid,
        nu: f64,
        case_dir: &Path,
    ) -> Result<Option<Ibm>, IbmError> {
        if section.bodies.is_empty() {
            return Ok(None);
        }
        let bodies = section
            .bodies
            .iter()
            .enumerate()
            .map(|(b, s)| RigidBody::from_section(s, b, grid, section.retraction, case_dir))
            .collect::<Result<Vec<_>, _>>()?;
        let mut ibm = Ibm::with_bodies(
            grid,
            bodies,
            section.iterations as usize,
            section.retraction,
            section.probe_length,
            nu,
        );
        ibm.set_probe_rules(section);
        Ok(Some(ibm))
    }

    /// Takes the probes' wall-gradient and wall-pressure rules from `[fluid.ibm]`.
    pub fn set_probe_rules(&mut self, section: &IbmSection) {
        self.wall_gradient = match section.probe_gradient {
            ProbeGradient::Tip => probe::WallGradient::Tip,
            ProbeGradient::OneSided => probe::WallGradient::OneSided,
            ProbeGradient::Quadratic => probe::WallGradient::Quadratic,
        };
        self.wall_pressure = match section.probe_pressure {
            ProbePressure::Spec => probe::WallPressure::Spec,
            ProbePressure::Viscous => probe::WallPressure::Viscous,
            ProbePressure::Extrapolated => probe::WallPressure::Extrapolated,
        };
        self.load_rule = section.load;
    }

    /// A forcing for rigid bodies; `retraction` and `probe_length` in units of dx.
    pub fn with_bodies(
        grid: &Grid,
        bodies: Vec<RigidBody>,
        iterations: usize,
        retraction: f64,
        probe_length: f64,
        nu: f64,
    ) -> Ibm {
        let mut ranges = Vec::new();
        let mut n = 0;
        for b in &bodies {
            ranges.push(n..n + b.len());
            n += b.len();
        }
        assert!(
            n < u32::MAX as usize - 1,
            "{n} markers exceed the 32-bit sweep order"
        );
        let inside = bodies
            .iter()
            .map(|b| inside_of(grid, b))
            .collect::<Vec<_>>();
        let nb = bodies.len();
        let mut ibm = Ibm {
            iterations,
            retraction: retraction * grid.d[0],
            wall_offset: effective_wall_offset(iterations) * grid.d[0],
            mean_pressure_gradient: [0.0; 3],
            gravity: [0.0; 3],
            probe_length: probe_length * grid.d[0],
            mu: nu,
            wall_gradient: probe::WallGradient::default(),
            wall_pressure: probe::WallPressure::default(),
            load_rule: LoadRule::default(),
            parallel: true,
            bodies,
            ranges,
            markers: vec![Marker::default(); n],
            tractions: vec![Traction::default(); n],
            loads: vec![BodyLoads::default(); nb],
            timing: IbmTiming::default(),
            marker_time: f64::NAN,
            built_for: None,
            order: vec![0; n],
            position_of: vec![0; n],
            compact: vec![Compact::default(); n],
            irregular: Vec::with_capacity(n),
            strides: Strides::of(grid),
            spread_weight: vec![[0.0; 3]; n],
            target: vec![[0.0; 4]; n],
            u_marker: vec![[0.0; 3]; n],
            force: vec![[0.0; 3]; n],
            point: vec![([0.0; 3], 0); n],
            position_volume: vec![[0.0; 4]; n],
            impulse: vec![([0.0; 3], [0.0; 3]); nb],
            marker_impulse: vec![[0.0; 3]; n],
            impulse_parts: vec![([0.0; 3], [0.0; 3]); n],
            inside,
            momentum_prev: vec![None; nb],
            slab_start: vec![0; grid.n[2].div_ceil(SLAB) + 1],
            chains: chains::Chains::new(grid.n[2], grid.periodic[2]),
        };
        ibm.move_markers(grid, 0.0);
        ibm
    }

    /// A forcing whose markers come from outside (the solid solver): one group, no bodies.
    pub fn with_markers(
        grid: &Grid,
        markers: &[Marker],
        iterations: usize,
        retraction: f64,
        probe_length: f64,
        nu: f64,
    ) -> Ibm {
        let mut ibm = Ibm::with_bodies(grid, Vec::new(), iterations, retraction, probe_length, nu);
        ibm.loads = vec![BodyLoads::default()];
        ibm.impulse = vec![([0.0; 3], [0.0; 3])];
        ibm.inside = vec![Inside::None];
        ibm.momentum_prev = vec![None];
        ibm.set_markers(grid, markers);
        ibm
    }

    /// Replaces the markers (coupled runs: the solid's interface particles at t_n) and rebuilds
    /// the stencils. Allocates only when the marker count changes.
    pub fn set_markers(&mut self, grid: &Grid, markers: &[Marker]) {
        let filled: Result<(), std::convert::Infallible> = self.fill_markers(grid, |m| {
            m.clear();
            m.extend_from_slice(markers);
            Ok(MarkersIn::New)
        });
        let Ok(()) = filled;
    }

    /// [`Ibm::set_markers`] with the markers written in place by `fill` (a coupled run
    /// receives them straight into the forcing's list); on an error from `fill` the forcing is
    /// left with no markers and the error is returned. `fill` answering
    /// [`MarkersIn::Again`] says it left the markers as they were: nothing is rebuilt or
    /// compared (the stencils are those of these markers).
    pub fn fill_markers<E>(
        &mut self,
        grid: &Grid,
        fill: impl FnOnce(&mut Vec<Marker>) -> Result<MarkersIn, E>,
    ) -> Result<(), E> {
        let built = Some((self.markers.len(), self.retraction.to_bits()));
        let filled = match fill(&mut self.markers) {
            Ok(MarkersIn::Again) if self.built_for == built => return Ok(()),
            Ok(_) => Ok(()),
            Err(e) => {
                // Whatever `fill` left is not a marker list: none, consistently, and no
                // stencils of earlier markers to keep.
                self.markers.clear();
                self.built_for = None;
                Err(e)
            }
        };
        let n = self.markers.len();
        assert!(
            n < u32::MAX as usize - 1,
            "{n} markers exceed the 32-bit sweep order"
        );
        self.tractions.resize(n, Traction::default());
        self.order.resize(n, 0);
        self.position_of.resize(n, 0);
        self.compact.resize(n, Compact::default());
        self.spread_weight.resize(n, [0.0; 3]);
        self.target.resize(n, [0.0; 4]);
        self.u_marker.resize(n, [0.0; 3]);
        self.force.resize(n, [0.0; 3]);
        self.point.resize(n, ([0.0; 3], 0));
        self.position_volume.resize(n, [0.0; 4]);
        // Room for every marker to be irregular, so that a step never allocates (the pages are
        // touched only as far as the table fills).
        self.irregular
            .reserve_exact(n.saturating_sub(self.irregular.len()));
        self.marker_impulse.clear();
        self.marker_impulse.resize(n, [0.0; 3]);
        self.impulse_parts.resize(n, ([0.0; 3], [0.0; 3]));
        self.ranges.clear();
        self.ranges.push(0..n);
        self.build_stencils(grid);
        filled
    }

    /// Moves the rigid bodies' markers to time `t` and rebuilds the stencils.
    fn move_markers(&mut self, grid: &Grid, t: f64) {
        if self.bodies.is_empty() || self.marker_time == t {
            return;
        }
        let mut id = 0;
        for (b, r) in self.bodies.iter().zip(&self.ranges) {
            b.markers_at(t, id, &mut self.markers[r.clone()]);
            id += b.len() as u64;
        }
        self.marker_time = t;
        self.build_stencils(grid);
    }

    fn build_stencils(&mut self, grid: &Grid) {
        let t0 = Instant::now();
        let r = self.retraction;
        // Each marker's forcing point and its slab for the spreading (that of the forcing
        // point).
        let n_slabs = self.slab_start.len() - 1;
        let slab_len = SLAB as f64 * grid.d[2];
        let (lz, periodic) = (grid.l[2], grid.periodic[2]);
        // Whether the last build is of these markers' count and retraction: then the new points
        // and targets are compared with it as they are computed.
        let built = self.built_for == Some((self.markers.len(), r.to_bits()));
        let (target, position_of) = (&self.target, &self.position_of);
        type Key<'a> = (
            usize,
            ((&'a mut ([f64; 3], u32), &'a mut [f64; 4]), &'a Marker),
        );
        let key = |(h, ((p, pv), m)): Key| -> bool {
            *pv = [m.position[0], m.position[1], m.position[2], m.volume];
            let x: [f64; 3] =
                std::array::from_fn(|a| m.position[a] + (r - m.surface_offset) * m.normal[a]);
            let z = if periodic { x[2].rem_euclid(lz) } else { x[2] };
            let new = (
                x,
                ((z / slab_len).floor().max(0.0) as usize).min(n_slabs - 1) as u32,
            );
            let same = built && {
                let t = &target[position_of[h] as usize];
                let v = [m.velocity[0], m.velocity[1], m.velocity[2], m.volume];
                (0..3).all(|a| new.0[a].to_bits() == p.0[a].to_bits())
                    && (0..4).all(|c| v[c].to_bits() == t[c].to_bits())
            };
            *p = new;
            !same
        };
        let changed = if self.parallel {
            self.point
                .par_iter_mut()
                .zip(self.position_volume.par_iter_mut())
                .zip(self.markers.par_iter())
                .enumerate()
                .with_min_len(1024)
                .map(key)
                .reduce(|| false, |a, b| a | b)
        } else {
            self.point
                .iter_mut()
                .zip(self.position_volume.iter_mut())
                .zip(&self.markers)
                .enumerate()
                .map(key)
                .fold(false, |a, b| a | b)
        };
        if !changed {
            // The markers the forcing reads (forcing points, V_h, dV_h) are the last build's
            // bit for bit (a solid held fixed): so would be everything built from them.
            self.timing.stencils += t0.elapsed();
            return;
        }
        // The sweep order: a counting sort by slab, ascending within a slab.
        let starts = &mut self.slab_start;
        starts.fill(0);
        for &(_, s) in &self.point {
            starts[s as usize + 1] += 1;
        }
        for s in 1..starts.len() {
            starts[s] += starts[s - 1];
        }
        // starts[s] is now the start of slab s; it serves as slab s's fill cursor.
        for (h, &(_, s)) in self.point.iter().enumerate() {
            let at = &mut starts[s as usize];
            self.order[*at] = h as u32;
            self.position_of[h] = *at as u32;
            *at += 1;
        }
        // The cursors now sit at each slab's end, i.e. the next slab's start: shift back.
        for s in (1..starts.len()).rev() {
            starts[s] = starts[s - 1];
        }
        starts[0] = 0;
        self.chains.plan(&self.slab_start);
        // The stencils, spread weights and targets in sweep order: regular markers compact
        // (in parallel), the others marked and then given their stencils in sweep order.
        const PENDING: usize = u32::MAX as usize - 1;
        let (point, markers, order) = (&self.point, &self.markers, &self.order);
        type Slot<'a> = (
            (&'a mut Compact, &'a mut [f64; 3]),
            (&'a mut [f64; 4], &'a u32),
        );
        let one = |((cp, sw), (tg, &h)): Slot| {
            let (h, m) = (h as usize, &markers[h as usize]);
            (*cp, *sw) = Compact::regular(grid, point[h].0)
                .unwrap_or((Compact::irregular(PENDING), [0.0; 3]));
            *tg = [m.velocity[0], m.velocity[1], m.velocity[2], m.volume];
        };
        if self.parallel {
            self.compact
                .par_iter_mut()
                .zip(self.spread_weight.par_iter_mut())
                .zip(self.target.par_iter_mut().zip(order.par_iter()))
                .with_min_len(1024)
                .for_each(one);
        } else {
            self.compact
                .iter_mut()
                .zip(self.spread_weight.iter_mut())
                .zip(self.target.iter_mut().zip(order.iter()))
                .for_each(one);
        }
        self.irregular.clear();
        for (p, cp) in self.compact.iter_mut().enumerate() {
            if cp.table_row() == Some(PENDING) {
                let st = Stencil::faces(grid, point[order[p] as usize].0);
                self.spread_weight[p] = st.map(|s| s.spread_weight());
                *cp = Compact::irregular(self.irregular.len());
                self.irregular.push(st);
            }
        }
        self.built_for = Some((self.markers.len(), r.to_bits()));
        self.timing.builds += 1;
        self.timing.stencils += t0.elapsed();
    }

    /// Interpolates the velocity to every marker into the scratch `u_marker`.
    fn interpolate(&mut self, vel: &Velocity) {
        let t0 = Instant::now();
        let plan = InterpPlan {
            vel: [&vel.0[0].data[..], &vel.0[1].data, &vel.0[2].data],
            compact: &self.compact,
            irregular: &self.irregular,
            strides: self.strides,
        };
        let rows = kernel::rows_available();
        let f = |(c, u): (usize, &mut [[f64; 3]])| {
            // SAFETY: `rows` only where the CPU has AVX2.
            unsafe { plan.chunk(c * SWEEP_CHUNK, u, rows) }
        };
        if self.parallel {
            self.u_marker
                .par_chunks_mut(SWEEP_CHUNK)
                .enumerate()
                .for_each(f);
        } else {
            self.u_marker
                .chunks_mut(SWEEP_CHUNK)
                .enumerate()
                .for_each(f);
        }
        self.timing.interpolation += t0.elapsed();
    }

    /// The three face stencils of sweep position `p` (tests).
    #[cfg(test)]
    fn stencils_at(&self, grid: &Grid, p: usize) -> [Stencil; 3] {
        Stencil::faces(grid, self.point[self.order[p] as usize].0)
    }

    /// Largest |V_h - U_h| over the markers for the velocity `vel` (a diagnostic).
    pub fn slip(&mut self, vel: &Velocity) -> f64 {
        self.interpolate(vel);
        let mut e: f64 = 0.0;
        for (u, t) in self.u_marker.iter().zip(&self.target) {
            for c in 0..3 {
                e = e.max((t[c] - u[c]).abs());
            }
        }
        e
    }

    /// One substep of multi-direct forcing on `vel` (u* on entry, u^ on return).
    ///
    /// On return the interior of `vel` holds u* + gamma_dt f with f the spread of the
    /// accumulated F_h; `self.force` holds F_h (in sweep order). Spreading runs over z-slabs
    /// of markers, in chains of slabs in parallel ([`chains`]), in an order fixed by the
    /// markers, so the result does not depend on the thread count.
    pub fn force_substep(&mut self, grid: &Grid, vel: &mut Velocity, gamma_dt: f64) {
        let inv_cell = 1.0 / (grid.d[0] * grid.d[1] * grid.d[2]);
        for f in self.force.iter_mut() {
            *f = [0.0; 3];
        }
        for _ in 0..self.iterations {
            self.interpolate(vel);
            let t0 = Instant::now();
            let ptrs = SpreadPtrs {
                vel: [
                    vel.0[0].data.as_mut_ptr(),
                    vel.0[1].data.as_mut_ptr(),
                    vel.0[2].data.as_mut_ptr(),
                ],
                force: self.force.as_mut_ptr(),
            };
            let (target, u_marker) = (&self.target, &self.u_marker);
            let (compact, irregular, strides) = (&self.compact, &self.irregular, self.strides);
            let slab_start = &self.slab_start;
            let slab = |s: usize| {
                // Capture the whole Send wrapper, not its raw-pointer fields.
                #[allow(clippy::redundant_locals)]
                let ptrs = ptrs;
                let (start, end) = (slab_start[s], slab_start[s + 1]);
                let mut value = [[0.0; 3]; SPREAD_GROUP];
                let mut weights = [[[[0.0; 3]; 2]; 3]; SPREAD_GROUP];
                for p0 in (start..end).step_by(SPREAD_GROUP) {
                    let group = p0..(p0 + SPREAD_GROUP).min(end);
                    // The group's values to spread, F_h and weights first.
                    for p in group.clone() {
                        let volume = target[p][3] * inv_cell;
                        value[p - p0] = std::array::from_fn(|c| {
                            let slip = target[p][c] - u_marker[p][c];
                            // SAFETY: sweep position p belongs to this slab only.
                            unsafe { (*ptrs.force.add(p))[c] += slip / gamma_dt };
                            slip * volume
                        });
                        if compact[p].table_row().is_none() {
                            weights[p - p0] = compact[p].weights();
                        }
                    }
                    // Then component by component: each field still receives its values in
                    // sweep order (the same bits as marker after marker), with a third of
                    // the rows on the go at a time.
                    for c in 0..3 {
                        for p in group.clone() {
                            // As in `interpolate`: the points of a marker ahead in this slab.
                            if p + PREFETCH_AHEAD < end {
                                compact[p + PREFETCH_AHEAD].prefetch_component(
                                    c,
                                    ptrs.vel[c].cast_const(),
                                    strides,
                                );
                            }
                            let v = value[p - p0][c];
                            // SAFETY: the slabs spread at once write disjoint grid points (see
                            // `chains`), and the fields are of the grid the stencils were built
                            // on.
                            match compact[p].table_row() {
                                None => unsafe {
                                    compact[p].spread_component(
                                        &weights[p - p0],
                                        c,
                                        v,
                                        ptrs.vel[c],
                                        strides,
                                    )
                                },
                                Some(r) => unsafe { irregular[r][c].spread_raw(v, ptrs.vel[c]) },
                            }
                        }
                    }
                }
            };
            // Chain by chain, each slab's markers in sweep order: every grid point receives its
            // contributions in the same sequence on any thread count ([`chains`]).
            self.chains.run(self.parallel, &slab);
            self.timing.spreading += t0.elapsed();
        }
        let t0 = Instant::now();
        // The impulse given to the fluid, per body: Σ_h F_h dV_h (times the kernel weight that
        // was spread, so that it equals the grid integral of f exactly). Each marker's share and
        // its torque in parallel, then the body's sums over them in marker order: the sums of
        // one pass marker after marker, bit for bit. The pass waits on memory: it reads the
        // markers' positions and volumes from their copy, not from the markers.
        let reads = (
            &self.position_volume,
            &self.position_of,
            &self.force,
            &self.spread_weight,
        );
        for (b, r) in self.ranges.iter().enumerate() {
            let c0 = self.reference_point(b);
            let (position_volume, position_of, force, spread_weight) = reads;
            type Share<'a> = (usize, (&'a mut ([f64; 3], [f64; 3]), &'a mut [f64; 3]));
            let share = |(h, (part, imp)): Share| {
                let h = r.start + h;
                let (x, p) = (&position_volume[h], position_of[h] as usize);
                let f: [f64; 3] = std::array::from_fn(|c| force[p][c] * x[3] * spread_weight[p][c]);
                let arm: [f64; 3] = std::array::from_fn(|c| x[c] - c0[c]);
                *part = (f, cross(arm, f));
                for c in 0..3 {
                    imp[c] += gamma_dt * f[c];
                }
            };
            let parts = &mut self.impulse_parts[r.clone()];
            let imp = &mut self.marker_impulse[r.clone()];
            if self.parallel {
                parts
                    .par_iter_mut()
                    .zip(imp.par_iter_mut())
                    .enumerate()
                    .with_min_len(SWEEP_CHUNK)
                    .for_each(share);
            } else {
                parts
                    .iter_mut()
                    .zip(imp.iter_mut())
                    .enumerate()
                    .for_each(share);
            }
            let (mut fi, mut ti) = ([0.0; 3], [0.0; 3]);
            for (f, t) in parts.iter() {
                for c in 0..3 {
                    fi[c] += f[c];
                    ti[c] += t[c];
                }
            }
            for c in 0..3 {
                self.impulse[b].0[c] += gamma_dt * fi[c];
                self.impulse[b].1[c] += gamma_dt * ti[c];
            }
        }
        self.timing.spreading += t0.elapsed();
    }

    /// The probe the loads use: the case's rule, its root on the effective wall, the linear
    /// pressure of the drive and of gravity.
    pub fn probe(&self) -> probe::Probe {
        probe::Probe {
            length: self.probe_length,
            mu: self.mu,
            rule: probe::ProbeRule {
                gradient: self.wall_gradient,
                pressure: self.wall_pressure,
            },
            root_shift: self.wall_offset - self.retraction,
            mean_pressure_gradient: self.mean_pressure_gradient,
            gravity: self.gravity,
        }
    }

    /// The reference point (centre) of body `b` at the markers' time.
    fn reference_point(&self, b: usize) -> [f64; 3] {
        match self.bodies.get(b) {
            Some(body) => body.center_at(if self.marker_time.is_finite() {
                self.marker_time
            } else {
                0.0
            }),
            None => [0.0; 3],
        }
    }

    /// Fluid momentum inside body `b` (for [`Inside::Points`]).
    fn momentum_inside(&self, grid: &Grid, b: usize, vel: &Velocity) -> Option<[f64; 3]> {
        match &self.inside[b] {
            Inside::Points(pts) => {
                let cell = grid.d[0] * grid.d[1] * grid.d[2];
                Some(std::array::from_fn(|c| {
                    pts[c].iter().map(|&i| vel.0[c].data[i]).sum::<f64>() * cell
                }))
            }
            _ => None,
        }
    }

    /// Evaluates the loads of each body over the step just taken (of length `dt`, ending at
    /// `time`), the probes with u^{n+1}, p^{n+1}, and each marker's load by the load rule.
    pub fn evaluate_loads(&mut self, grid: &Grid, vel: &Velocity, p: &Field, time: f64, dt: f64) {
        self.move_markers(grid, time);
        let t0 = Instant::now();
        // The probes run for the probe rule, and for rigid bodies (their loads are reported
        // both ways); a coupled run on the forcing rule skips them.
        let probes = self.load_rule == LoadRule::Probes || !self.bodies.is_empty();
        if probes {
            let probe = self.probe();
            probe::probe_tractions(
                grid,
                vel,
                p,
                &self.markers,
                &probe,
                self.parallel,
                &mut self.tractions,
            );
        }
        for b in 0..self.ranges.len() {
            let c0 = self.reference_point(b);
            let mut l = BodyLoads::default();
            let probed = if probes { self.ranges[b].clone() } else { 0..0 };
            for h in probed {
                let m = &self.markers[h];
                if m.flags & MARKER_FORCED == 0 {
                    continue;
                }
                let f = self.tractions[h].force;
                let arm: [f64; 3] = std::array::from_fn(|c| m.position[c] - c0[c]);
                let t = cross(arm, f);
                for c in 0..3 {
                    l.force_probe[c] += f[c];
                    l.torque_probe[c] += t[c];
                }
            }
            let rate = match &self.inside[b] {
                Inside::Points(_) => {
                    let now = self.momentum_inside(grid, b, vel);
                    let r = match (now, self.momentum_prev[b]) {
                        (Some(n), Some(p)) => std::array::from_fn(|c| (n[c] - p[c]) / dt),
                        _ => [0.0; 3],
                    };
                    self.momentum_prev[b] = now;
                    r
                }
                Inside::Rigid(v) => {
                    let (_, _, a) = self.bodies[b].motion.kinematics(time);
                    a.map(|a| a * v)
                }
                Inside::None => [0.0; 3],
            };
            let (fi, ti) = self.impulse[b];
            for c in 0..3 {
                l.force_forcing[c] = -fi[c] / dt + rate[c];
                l.torque_forcing[c] = -ti[c] / dt;
                l.momentum_rate[c] = rate[c];
            }
            self.loads[b] = l;
            self.impulse[b] = ([0.0; 3], [0.0; 3]);
        }
        if self.load_rule == LoadRule::Forcing {
            self.forcing_tractions(dt);
        }
        self.marker_impulse.fill([0.0; 3]);
        self.timing.loads += t0.elapsed();
        self.timing.steps += 1;
    }

    /// The forcing rule's load on each marker over a step of length `dt`: its share of the
    /// impulse the forcing gave the fluid, -Σ_r gamma_r dt F_h dV_h / dt, plus the hydrostatic
    /// pressure rho_f g . x on its faces (at its pressure point, on its vector area), which the
    /// periodic pressure does not hold. Every marker gets its share, forced or not, so the
    /// solid receives exactly the momentum the fluid lost. With the inertia of the fluid the
    /// body's volume holds, rho_f V a, which the solid adds (the forcing also accelerated that
    /// fluid), the total is the body's load (docs/ibm.md, "Which load"). The mean pressure
    /// gradient G needs no term: the drive pushes the fluid inside the body with -G V, which
    /// the forcing holds, and that cancels the G V the linear pressure puts on the faces.
    fn forcing_tractions(&mut self, dt: f64) {
        let g = self.gravity;
        let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        for ((t, m), imp) in self
            .tractions
            .iter_mut()
            .zip(&self.markers)
            .zip(&self.marker_impulse)
        {
            let p_c = dot(g, m.pressure_point);
            let force: [f64; 3] = std::array::from_fn(|c| -imp[c] / dt - p_c * m.area_vector[c]);
            let per_area = if m.area > 0.0 { 1.0 / m.area } else { 0.0 };
            let traction = force.map(|f| f * per_area);
            *t = Traction {
                force,
                traction,
                // t = -p n with n = -normal: the normal part as a pressure.
                pressure: dot(traction, m.normal),
                id: m.id,
            };
        }
    }
}

/// Where a flat wall forced with N_s iterations sits: its distance from the forcing points
/// towards the fluid, in units of dx (docs/ibm.md, "Where the wall is"). Measured on Couette
/// flow between IBM planes (`explore_effective_wall`), the mean over six sub-cell positions,
/// both planes, H/dx 16 and 32 and retractions 0 and 0.3.
pub fn effective_wall_offset(iterations: usize) -> f64 {
    // N_s = 1, 2, 3, 4 (range over the sub-cell positions: +-0.017 dx).
    const MEASURED: [f64; 4] = [0.262, 0.277, 0.281, 0.282];
    MEASURED[iterations.clamp(1, MEASURED.len()) - 1]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// How the momentum inside a body is measured (see [`Inside`]).
fn inside_of(grid: &Grid, b: &RigidBody) -> Inside {
    let vol = match b.shape {
        Shape::Sphere { .. } | Shape::Cylinder { .. } => b.volume(grid),
        _ => None,
    };
    match (vol, b.motion) {
        (None, _) => Inside::None,
        (Some(_), Motion::Fixed) => Inside::Points(std::array::from_fn(|c| {
            let loc = Location::face(c);
            let mut pts = Vec::new();
            for k in 0..grid.n[2] as isize {
                for j in 0..grid.n[1] as isize {
                    for i in 0..grid.n[0] as isize {
                        if b.contains(grid, grid.position(loc, i, j, k), 0.0) {
                            pts.push(grid.idx(i, j, k));
                        }
                    }
                }
            }
            pts
        })),
        (Some(v), _) => Inside::Rigid(v),
    }
}

impl Forcing for Ibm {
    fn apply(&mut self, grid: &Grid, vel: &mut Velocity, info: &SubstepInfo) {
        if info.substep == 1 {
            self.move_markers(grid, info.time);
        }
        self.force_substep(grid, vel, info.gamma_dt);
    }

    fn end_of_step(&mut self, grid: &Grid, vel: &Velocity, p: &Field, end: &StepEnd) {
        self.mean_pressure_gradient = end.drive_force.map(|f| -f);
        self.evaluate_loads(grid, vel, p, end.time, end.dt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    fn sphere(grid: &Grid, c: [f64; 3], d: f64, v: [f64; 3]) -> RigidBody {
        RigidBody::new(
            "s".into(),
            Shape::Sphere { diameter: d },
            c,
            Motion::Fixed,
            v,
            grid,
            0.3,
        )
    }

    fn random_velocity(grid: &Grid, seed: u64) -> Velocity {
        let mut vel = Velocity::zeros(grid);
        let mut s = seed;
        for c in 0..3 {
            for v in vel.0[c].data.iter_mut() {
                *v = lcg(&mut s) - 0.5;
            }
        }
        vel
    }

    #[test]
    fn spreading_conserves_the_total_force_exactly() {
        let g = Grid::new([24, 24, 24], [1.0; 3], [true; 3]);
        // A sphere across the periodic corner.
        let b = sphere(&g, [0.02, 0.97, 0.5], 0.4, [0.3, -0.2, 0.1]);
        let mut ibm = Ibm::with_bodies(&g, vec![b], 2, 0.3, 2.0, 0.01);
        let mut vel = random_velocity(&g, 1);
        let before = vel.clone();
        let gdt = 0.01;
        ibm.force_substep(&g, &mut vel, gdt);
        let cell = g.d[0] * g.d[1] * g.d[2];
        for c in 0..3 {
            let grid_integral: f64 = vel.0[c]
                .data
                .iter()
                .zip(&before.0[c].data)
                .map(|(a, b)| (a - b) / gdt * cell)
                .sum();
            let marker_sum: f64 = ibm.impulse[0].0[c] / gdt;
            assert!(
                (grid_integral - marker_sum).abs() < 1e-12 * marker_sum.abs().max(1.0),
                "{c}: {grid_integral} vs {marker_sum}"
            );
        }
    }

    #[test]
    fn marker_velocity_error_decreases_with_iterations() {
        let g = Grid::new([32, 32, 32], [1.0; 3], [true; 3]);
        let mut errs = Vec::new();
        for ns in [1, 2, 4, 8] {
            let b = sphere(&g, [0.5, 0.5, 0.5], 0.3, [0.0; 3]);
            let mut ibm = Ibm::with_bodies(&g, vec![b], ns, 0.3, 2.0, 0.01);
            let mut vel = Velocity::zeros(&g);
            for v in vel.0[0].data.iter_mut() {
                *v = 1.0;
            }
            ibm.force_substep(&g, &mut vel, 0.01);
            errs.push(ibm.slip(&vel));
        }
        for w in errs.windows(2) {
            assert!(w[1] < 0.7 * w[0], "slip does not fall with N_s: {errs:?}");
        }
        assert!(errs[0] < 1.0 && errs[3] < 0.05, "{errs:?}");
    }

    #[test]
    fn forcing_does_not_depend_on_parallelism() {
        let g = Grid::new([40, 40, 40], [1.0; 3], [true; 3]);
        let run = |par: bool| {
            let b = sphere(&g, [0.4, 0.55, 0.5], 0.5, [0.1, 0.0, 0.0]);
            let mut ibm = Ibm::with_bodies(&g, vec![b], 3, 0.3, 2.0, 0.01);
            // More markers than one task of the impulse's parallel pass takes.
            assert!(ibm.markers.len() > 2 * SWEEP_CHUNK, "{}", ibm.markers.len());
            ibm.parallel = par;
            let mut vel = random_velocity(&g, 9);
            ibm.force_substep(&g, &mut vel, 0.02);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let (i, t) = ibm.impulse[0];
            (vel, bits(&i), bits(&t), ibm.marker_impulse.clone())
        };
        assert!(run(true) == run(false));
    }

    /// A step whose markers are the last build's bit for bit (a solid held fixed) keeps the
    /// stencils; any change the forcing reads (V_h, dV_h, a position, the retraction, the
    /// count) builds them again, and either way the forcing is that of a forcing built afresh.
    #[test]
    fn markers_equal_to_the_last_builds_keep_its_stencils() {
        let g = Grid::new([24, 24, 24], [1.0; 3], [true, true, false]);
        let body = sphere(&g, [0.5, 0.5, 0.3], 0.4, [0.1, -0.2, 0.3]);
        let mut markers = Ibm::with_bodies(&g, vec![body], 2, 0.3, 2.0, 0.01).markers;
        let run = |ibm: &mut Ibm| {
            let mut v = random_velocity(&g, 3);
            ibm.force_substep(&g, &mut v, 0.02);
            v
        };
        let fresh = |m: &[Marker], r: f64| run(&mut Ibm::with_markers(&g, m, 2, r, 2.0, 0.01));
        let mut ibm = Ibm::with_markers(&g, &markers, 2, 0.3, 2.0, 0.01);
        assert_eq!(ibm.timing.builds, 1);
        ibm.set_markers(&g, &markers);
        assert_eq!(ibm.timing.builds, 1, "the same markers again");
        assert!(run(&mut ibm) == fresh(&markers, 0.3));
        let mut builds = 1;
        let mut r = 0.3;
        for change in 0..6 {
            match change {
                0 => markers[7].velocity[1] = f64::from_bits(markers[7].velocity[1].to_bits() + 1),
                1 => markers[3].volume *= 1.5,
                2 => markers[11].position[2] += 1e-3,
                3 => markers[5].normal[0] = -markers[5].normal[0],
                4 => {
                    r = 0.2;
                    ibm.retraction = Ibm::with_markers(&g, &markers, 2, r, 2.0, 0.01).retraction;
                }
                _ => {
                    markers.pop();
                }
            }
            ibm.set_markers(&g, &markers);
            builds += 1;
            assert_eq!(ibm.timing.builds, builds, "change {change}");
            assert!(run(&mut ibm) == fresh(&markers, r), "change {change}");
            ibm.set_markers(&g, &markers);
            assert_eq!(ibm.timing.builds, builds, "change {change}, the same again");
            assert!(
                run(&mut ibm) == fresh(&markers, r),
                "change {change}, the same again"
            );
        }
        // The solid's word that the markers are the last ones (`MarkersIn::Again`): nothing is
        // built, and the forcing is still that of a fresh build ...
        let again = |ibm: &mut Ibm| {
            let filled: Result<(), std::convert::Infallible> =
                ibm.fill_markers(&g, |_| Ok(MarkersIn::Again));
            let Ok(()) = filled;
        };
        let compared = ibm.timing.stencils;
        again(&mut ibm);
        assert_eq!(ibm.timing.builds, builds, "markers again");
        assert_eq!(ibm.timing.stencils, compared, "markers again, compared");
        assert!(run(&mut ibm) == fresh(&markers, r), "markers again");
        // ... unless the stencils are not those of the markers (another retraction): then they
        // are built.
        r = 0.3;
        ibm.retraction = Ibm::with_markers(&g, &markers, 2, r, 2.0, 0.01).retraction;
        again(&mut ibm);
        assert_eq!(
            ibm.timing.builds,
            builds + 1,
            "markers again, retraction changed"
        );
        assert!(
            run(&mut ibm) == fresh(&markers, r),
            "markers again, retraction changed"
        );
    }

    /// The spreading takes a slab's markers in groups, component by component; each field
    /// must still receive its values in sweep order, slab by slab in the chains' order (as on
    /// one thread): the bits of the markers
    /// spread one after another (all three components each), regular and irregular alike.
    #[test]
    fn spreading_in_groups_gives_the_bits_of_marker_after_marker() {
        // Walls in z and a sphere near the bottom one: irregular markers beside regular ones,
        // and slabs of more than a group.
        let g = Grid::new([48, 48, 40], [1.0; 3], [true, true, false]);
        let body = sphere(&g, [0.5, 0.5, 0.32], 0.6, [0.1, -0.2, 0.3]);
        let mut ibm = Ibm::with_bodies(&g, vec![body], 1, 0.3, 2.0, 0.01);
        let before = random_velocity(&g, 9);
        let mut got = before.clone();
        ibm.force_substep(&g, &mut got, 0.02);
        // The reference, from the state the forcing left (u_marker of `before`).
        let mut want = before.clone();
        let inv_cell = 1.0 / (g.d[0] * g.d[1] * g.d[2]);
        let vel = [
            want.0[0].data.as_mut_ptr(),
            want.0[1].data.as_mut_ptr(),
            want.0[2].data.as_mut_ptr(),
        ];
        let (mut irregular, mut largest) = (0, 0);
        assert_eq!(
            ibm.chains.groups().count(),
            chains::CHAINS,
            "cuts between chains"
        );
        for sl in ibm.chains.order() {
            let range = ibm.slab_start[sl]..ibm.slab_start[sl + 1];
            largest = largest.max(range.len());
            for p in range {
                let t = ibm.target[p];
                let value: [f64; 3] =
                    std::array::from_fn(|c| (t[c] - ibm.u_marker[p][c]) * (t[3] * inv_cell));
                match ibm.compact[p].table_row() {
                    None => unsafe { ibm.compact[p].spread(value, vel, ibm.strides) },
                    Some(r) => {
                        irregular += 1;
                        for c in 0..3 {
                            unsafe { ibm.irregular[r][c].spread_raw(value[c], vel[c]) };
                        }
                    }
                }
            }
        }
        assert!(
            irregular > 0 && largest > SPREAD_GROUP,
            "{irregular} irregular, {largest} in the largest slab"
        );
        for c in 0..3 {
            assert!(
                got.0[c]
                    .data
                    .iter()
                    .zip(&want.0[c].data)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "component {c} differs from marker after marker"
            );
        }
    }

    /// The chained parallel spreading gives the plain marker-order spreading to round-off,
    /// and the same bits on one thread or many, also where the stencils wrap across a periodic
    /// z whose last slab is short (13 cells: slabs of 4, 4, 4, 1, one chain and the seam's
    /// cut of two slabs; 42 cells: 11 slabs, four chains); and no two slabs that may be
    /// spread at once write the same point.
    #[test]
    fn parallel_spreading_matches_marker_order_across_a_periodic_seam() {
        for (nz, slabs, chains) in [(13, 4, 1), (42, 11, chains::CHAINS)] {
            let g = Grid::new([16, 16, nz], [1.0; 3], [true; 3]);
            let body = || sphere(&g, [0.5, 0.45, 0.03], 0.45, [0.1, -0.2, 0.3]);
            let run = |par: bool| {
                let mut ibm = Ibm::with_bodies(&g, vec![body()], 1, 0.3, 2.0, 0.01);
                ibm.parallel = par;
                let mut vel = random_velocity(&g, 5);
                ibm.force_substep(&g, &mut vel, 0.02);
                vel
            };
            let (par, seq) = (run(true), run(false));
            assert!(
                par == seq,
                "nz {nz}: parallel and sequential spreading differ"
            );
            // The reference: one iteration spread marker after marker.
            let mut ibm = Ibm::with_bodies(&g, vec![body()], 1, 0.3, 2.0, 0.01);
            let mut vel = random_velocity(&g, 5);
            let before = vel.clone();
            let inv_cell = 1.0 / (g.d[0] * g.d[1] * g.d[2]);
            ibm.interpolate(&before);
            let mut wraps = false;
            for h in 0..ibm.markers.len() {
                let (m, p) = (&ibm.markers[h], ibm.position_of[h] as usize);
                assert_eq!(ibm.order[p] as usize, h);
                wraps |= m.position[2] < 2.0 * g.d[2];
                for c in 0..3 {
                    let slip = m.velocity[c] - ibm.u_marker[p][c];
                    ibm.stencils_at(&g, p)[c]
                        .spread(slip * m.volume * inv_cell, &mut vel.0[c].data);
                }
            }
            assert!(wraps, "the sphere should cross the z seam");
            let mut worst = 0.0f64;
            for c in 0..3 {
                for (a, b) in par.0[c].data.iter().zip(&vel.0[c].data) {
                    worst = worst.max((a - b).abs());
                }
            }
            assert!(worst < 1e-13, "nz {nz}: against marker order: {worst:e}");
            let n = ibm.slab_start.len() - 1;
            assert_eq!(n, slabs);
            assert_eq!(ibm.slab_start[n], ibm.markers.len());
            assert_eq!(ibm.chains.groups().count(), chains, "nz {nz}");
            // The invariant itself: two slabs that write one point are spread one after the
            // other in every run (`Chains::ordered`).
            let mut writers = std::collections::HashMap::<_, Vec<usize>>::new();
            for sl in 0..n {
                for p in ibm.slab_start[sl]..ibm.slab_start[sl + 1] {
                    for c in 0..3 {
                        let st = &ibm.stencils_at(&g, p)[c];
                        for q in 0..kernel::POINTS {
                            if st.unknown & (1 << q) != 0 {
                                let w = writers.entry((c, st.index(q))).or_default();
                                if !w.contains(&sl) {
                                    w.push(sl);
                                }
                            }
                        }
                    }
                }
            }
            let mut shared = 0;
            for w in writers.values() {
                for (i, &a) in w.iter().enumerate() {
                    for &b in &w[i + 1..] {
                        shared += 1;
                        assert!(
                            ibm.chains.ordered(a, b),
                            "nz {nz}: slabs {a} and {b} may run at once and share a point"
                        );
                    }
                }
            }
            assert!(
                shared > 0,
                "nz {nz}: no point shared by two slabs: nothing tested"
            );
        }
    }
}
