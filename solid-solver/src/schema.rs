//! `[solid]`: the peridynamic solid (SPEC §2) and its interface particles (SPEC §3).
//!
//! ```toml
//! [solid]
//! spacing = 0.01              # Δs, lattice spacing (also the voxel size of an image stack)
//! horizon = 3.0               # m: δ = m Δs
//! family = "partial-volume"   # |ξ| < δ + Δs/2 with Γ (SPEC), or "lammps": |ξ| ≤ δ, Γ = 1
//! [[solid.geometry]]
//! kind = "box"                # box | sphere | cylinder | fibres | image
//! min = [0.0, 0.0, 0.0]
//! max = [0.4, 0.1, 0.1]
//! [solid.material]
//! model = "pmb"               # pmb | lps
//! E = 1e5
//! nu = 0.25
//! rho = 800.0
//! G0 = 9e-4                   # or s0 = 0.003 (exactly one of them)
//! no_fail = "ghosts"          # bonds near [[solid.boundary]] that never break: ghosts | horizon | none
//! ```
//!
//! Every key is documented on its field below; `solid-solver print-config` shows the defaults.

use coupler_proto::case::{CaseOf, Problems, Validate, key};
use coupler_proto::facts::Facts;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The `[solid]` table of a case.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolidSection {
    /// Δs, the lattice spacing (> 0).
    pub spacing: f64,
    /// m, the horizon in lattice spacings: δ = m Δs (>= 1).
    #[serde(default = "default_horizon")]
    pub horizon: f64,
    /// The family convention (`partial-volume`, SPEC's default, or `lammps`).
    #[serde(default)]
    pub family: FamilyConvention,
    /// Origin of the lattice: site (i, j, k) sits at origin + (i + 1/2, j + 1/2, k + 1/2) Δs.
    #[serde(default)]
    pub origin: [f64; 3],
    /// The shapes whose union (minus the `subtract` ones) is the body, in order.
    pub geometry: Vec<Shape>,
    /// Zero-width pre-cracks (bonds crossing a plane inside a box broken at set-up).
    #[serde(default)]
    pub precrack: Vec<PreCrack>,
    /// Constitutive model and fracture.
    pub material: Material,
    /// Pairwise (bond) damping and an optional global (mass) damping.
    #[serde(default)]
    pub damping: Damping,
    /// Short-range contact between particles not joined by an intact bond.
    #[serde(default)]
    pub contact: Contact,
    /// Ghost layers with prescribed displacement or velocity.
    #[serde(default)]
    pub boundary: Vec<BoundaryRegion>,
    /// Prescribed loads for standalone runs (body force, surface tractions).
    #[serde(default)]
    pub loads: Loads,
    /// Time integration.
    #[serde(default)]
    pub time: Time,
    /// Interface-particle detection (SPEC §3).
    #[serde(default)]
    pub interface: Interface,
    /// Output choices.
    #[serde(default)]
    pub output: Output,
    /// Worker threads (0: rayon's default). Results do not depend on it.
    #[serde(default)]
    pub threads: usize,
}

impl SolidSection {
    /// Whether contact is on: `[solid.contact] enabled` where the case gives it, else
    /// `[solid.material] fracture`.
    pub fn contact_on(&self) -> bool {
        self.contact.enabled.unwrap_or(self.material.fracture)
    }

    /// Where [`SolidSection::contact_on`] comes from: "set" or "default with fracture" (or
    /// "default without fracture").
    pub fn contact_source(&self) -> &'static str {
        match (self.contact.enabled, self.material.fracture) {
            (Some(_), _) => "set",
            (None, true) => "default with fracture",
            (None, false) => "default without fracture",
        }
    }
}

/// The largest horizon m = δ / Δs accepted (the thesis uses 3; convergence studies rarely go
/// past 8).
pub const MAX_HORIZON: f64 = 12.0;

/// About how many bonds a particle inside the body has at horizon m: (4/3) π m³.
pub fn family_size(m: f64) -> f64 {
    4.0 / 3.0 * std::f64::consts::PI * m * m * m
}

fn default_horizon() -> f64 {
    3.0
}

/// Which particles form a family, and with what volume weight.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FamilyConvention {
    /// |ξ| < δ + Δs/2 with Γ_hl the fraction of l's cube inside the horizon sphere
    /// (Hu, Ha & Bobaru; SPEC's choice).
    #[default]
    PartialVolume,
    /// |ξ| ≤ δ (1e-4 relative tolerance) and Γ = 1, as LAMMPS peri/pmb.
    Lammps,
}

/// Whether a shape adds material or removes it (a notch, a hole).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeOp {
    /// Union with what came before.
    #[default]
    Add,
    /// Removed from what came before.
    Subtract,
}

/// One shape of the body. Sites whose centre lies inside are particles.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Shape {
    /// An axis-aligned box `min <= x <= max`.
    Box {
        /// Lower corner.
        min: [f64; 3],
        /// Upper corner.
        max: [f64; 3],
        /// add (default) or subtract.
        #[serde(default)]
        op: ShapeOp,
    },
    /// A ball `|x - centre| <= radius`.
    Sphere {
        /// Centre.
        centre: [f64; 3],
        /// Radius (> 0).
        radius: f64,
        /// add (default) or subtract.
        #[serde(default)]
        op: ShapeOp,
    },
    /// A finite cylinder from `start` to `end` (axis end points) of radius `radius`.
    Cylinder {
        /// One end of the axis.
        start: [f64; 3],
        /// The other end.
        end: [f64; 3],
        /// Radius (> 0).
        radius: f64,
        /// add (default) or subtract.
        #[serde(default)]
        op: ShapeOp,
    },
    /// A synthetic fibrous porous medium inside a box: random straight fibres, mostly in the
    /// x-y plane, added until the solid fraction of the box reaches `solid_fraction`.
    Fibres {
        /// Lower corner of the box.
        min: [f64; 3],
        /// Upper corner of the box.
        max: [f64; 3],
        /// Fibre diameter (> 0, at least one spacing to be resolved).
        diameter: f64,
        /// Fibre length (> 0).
        length: f64,
        /// Standard deviation of the out-of-plane angle, degrees (0: all in-plane).
        #[serde(default = "default_spread")]
        spread_deg: f64,
        /// Target solid fraction of the box, in (0, 1).
        solid_fraction: f64,
        /// Random seed (same seed, same medium).
        #[serde(default)]
        seed: u64,
    },
    /// A stack of 2D image slices (PNG or TIFF), one slice per z layer in file-name order,
    /// white = solid: one particle per voxel brighter than `threshold`. The voxel size is the
    /// lattice spacing; voxel (0,0,0) of the crop lands on lattice site `at`.
    Image {
        /// Folder of slices, relative to the case directory.
        folder: String,
        /// Voxel size; must equal `solid.spacing`.
        voxel_size: f64,
        /// Grey level in [0, 1] above which a voxel is solid.
        #[serde(default = "default_threshold")]
        threshold: f64,
        /// Crop box in voxels `[i0, j0, k0]` (inclusive) .. `[i1, j1, k1]` (exclusive); default all.
        #[serde(default)]
        crop_min: Option<[usize; 3]>,
        /// Upper end of the crop box (exclusive).
        #[serde(default)]
        crop_max: Option<[usize; 3]>,
        /// Lattice site index of the crop's first voxel.
        #[serde(default)]
        at: [i64; 3],
    },
}

impl Shape {
    /// The world-space bounding box of the shape, `None` for an image stack (its extent is
    /// known once it is read).
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        match self {
            Shape::Box { min, max, .. } | Shape::Fibres { min, max, .. } => Some((*min, *max)),
            Shape::Sphere { centre, radius, .. } => {
                Some((centre.map(|c| c - radius), centre.map(|c| c + radius)))
            }
            Shape::Cylinder {
                start, end, radius, ..
            } => Some((
                std::array::from_fn(|d| start[d].min(end[d]) - radius),
                std::array::from_fn(|d| start[d].max(end[d]) + radius),
            )),
            Shape::Image { .. } => None,
        }
    }

    /// True for a shape that removes material (`op = "subtract"`: a notch, a hole).
    pub fn subtracts(&self) -> bool {
        matches!(
            self,
            Shape::Box {
                op: ShapeOp::Subtract,
                ..
            } | Shape::Sphere {
                op: ShapeOp::Subtract,
                ..
            } | Shape::Cylinder {
                op: ShapeOp::Subtract,
                ..
            }
        )
    }
}

fn default_spread() -> f64 {
    10.0
}
fn default_threshold() -> f64 {
    0.5
}

/// A zero-width pre-crack: the bonds crossing the plane `x[axis] = at` whose midpoints lie in
/// the box `min..max` are broken at set-up (a sharp notch).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreCrack {
    /// Normal axis of the plane: 0 (x), 1 (y) or 2 (z).
    pub axis: usize,
    /// Position of the plane along the axis.
    pub at: f64,
    /// Lower corner of the box holding the crack.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
}

/// Constitutive model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// Bond-based prototype microelastic brittle material (ν = 1/4).
    #[default]
    Pmb,
    /// Ordinary state-based linear peridynamic solid (any ν).
    Lps,
}

/// `[solid.material]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    /// pmb or lps.
    #[serde(default)]
    pub model: Model,
    /// Young's modulus E (> 0).
    #[serde(rename = "E")]
    pub e: f64,
    /// Poisson ratio; PMB requires 0.25.
    #[serde(default = "default_nu")]
    pub nu: f64,
    /// Density ρ_s (> 0).
    pub rho: f64,
    /// Critical energy release rate; s0 follows from it (SPEC §2).
    #[serde(rename = "G0", default, skip_serializing_if = "Option::is_none")]
    pub g0: Option<f64>,
    /// Critical stretch, given directly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s0: Option<f64>,
    /// Bond breaking enabled from the start (the coupled run may switch it later).
    #[serde(default = "yes")]
    pub fracture: bool,
    /// Outer step from which fracture is enabled in standalone runs.
    #[serde(default)]
    pub fracture_from_step: u64,
    /// Surface correction: PMB stiffens near-surface bonds so the energy density under
    /// uniaxial stress matches the continuum's; LPS corrects its dilatation weights and its
    /// deviatoric energy per direction (docs/solid.md).
    #[serde(default = "yes")]
    pub surface_correction: bool,
    /// Which bonds near a `[[solid.boundary]]` region (a clamp or grip) never break.
    #[serde(default)]
    pub no_fail: NoFail,
}

/// `[solid.material] no_fail`: the bonds near the ghost particles of `[[solid.boundary]]`
/// regions that never break (docs/solid.md, "No-fail zone").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoFail {
    /// Every bond may break.
    None,
    /// The ghost particles' own bonds (ghost-ghost and ghost-free): the narrowest zone that
    /// keeps a clamp from tearing by itself, the default.
    #[default]
    Ghosts,
    /// Every bond of the ghost particles and of the particles bonded to one: a zone one horizon
    /// deep around each region (the behaviour before the setting existed, and its default
    /// until 2026-12-20).
    Horizon,
}

fn default_nu() -> f64 {
    0.25
}
fn yes() -> bool {
    true
}

/// `[solid.damping]`: D_h = Σ_l eta λ Γ dV ((V_l − V_h)·e) e − global ρ V_h.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Damping {
    /// Pairwise damping, dimensionless (>= 0): eta = pair · c0 · Δs / sqrt(E/ρ).
    pub pair: f64,
    /// Global mass damping rate (1/time, >= 0) for quasi-static relaxation; damps rigid motion too.
    pub global: f64,
}

/// `[solid.contact]` (Macek & Silling 2007).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Contact {
    /// Contact on or off (off: no search at all). Left out, it follows
    /// `[solid.material] fracture`: on where bonds may break, so that crack faces and fragments
    /// do not pass through each other (see [`SolidSection::contact_on`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub enabled: Option<bool>,
    /// k_c / c0 (15 by default).
    pub stiffness_factor: f64,
    /// r_c / Δs (1 by default).
    pub radius_factor: f64,
    /// Exponent n_c (1 by default).
    pub exponent: f64,
    /// Whether contact also acts between still-bonded pairs (off by default).
    pub bonded: bool,
}

impl Default for Contact {
    fn default() -> Self {
        Contact {
            enabled: None,
            stiffness_factor: 15.0,
            radius_factor: 1.0,
            exponent: 1.0,
            bonded: false,
        }
    }
}

/// A ghost region: particles inside the box follow the prescribed motion.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoundaryRegion {
    /// Lower corner.
    pub min: [f64; 3],
    /// Upper corner.
    pub max: [f64; 3],
    /// Prescribed displacement, reached smoothly over `ramp_time` (u = d (1 − cos(π t/T))/2, so
    /// the region starts at rest), then held.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub displacement: Option<[f64; 3]>,
    /// Prescribed constant velocity (u = V t).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<[f64; 3]>,
    /// Ramp time of a prescribed displacement (0: applied at once).
    #[serde(default)]
    pub ramp_time: f64,
}

/// `[solid.loads]`: prescribed loads of a standalone run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Loads {
    /// B_h, body force per unit volume.
    pub body_force: [f64; 3],
    /// Surface tractions.
    pub traction: Vec<TractionLoad>,
    /// Initial velocity of every particle.
    pub initial_velocity: [f64; 3],
}

/// A traction (force per area) spread over the particles in a box one layer thick:
/// F_h = t / Δs on each of them (the layer's volume per unit area is Δs).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TractionLoad {
    /// Lower corner of the region.
    pub min: [f64; 3],
    /// Upper corner of the region.
    pub max: [f64; 3],
    /// Traction vector t.
    pub traction: [f64; 3],
    /// Linear ramp time (0: at once).
    #[serde(default)]
    pub ramp_time: f64,
}

/// Time integrator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// Velocity Verlet.
    #[default]
    Verlet,
    /// Wray's low-storage RK3 (the fluid's).
    Rk3,
}

/// `[solid.time]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Time {
    /// verlet or rk3.
    pub integrator: Integrator,
    /// CFL_s: dt_s = CFL_s Δs / sqrt(E/ρ) (0.1 by default).
    pub cfl: f64,
    /// Outer step of a standalone run (0: one solid step, dt_s).
    pub dt_outer: f64,
}

impl Default for Time {
    fn default() -> Self {
        Time {
            integrator: Integrator::Verlet,
            cfl: 0.1,
            dt_outer: 0.0,
        }
    }
}

/// `[solid.interface]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Interface {
    /// N_v: a particle is on the interface when at least this many connected sectors (cones
    /// around the 26 lattice directions) are empty.
    pub empty_sectors: usize,
    /// r_thr / Δs: a sector whose bonds are all broken counts as empty when the mean distance
    /// to its particles exceeds r_thr (0: at once).
    pub r_thr: f64,
    /// Fluid cell size Δf for the gap rule (0: Δs).
    pub fluid_spacing: f64,
    /// Gap (in Δf) a fresh crack face must open before it gets a fluid force (3).
    pub gap_factor: f64,
    /// A_h: `"faces"` (the default: the particle's exposed lattice faces, each weighted by the
    /// outward normal at its centre, crack faces added as they open), `"spacing2"` (Δs² for every interface particle)
    /// or a number: the solid's surface area, shared among the interface particles found at
    /// start.
    pub area: AreaRule,
}

/// How A_h is set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AreaRule {
    /// Total surface area shared equally among the initial interface particles.
    Total(f64),
    /// The keyword `"faces"` (exposed faces, the default) or `"spacing2"` (A_h = Δs²).
    Keyword(String),
}

impl Default for Interface {
    fn default() -> Self {
        Interface {
            empty_sectors: 3,
            r_thr: 0.0,
            fluid_spacing: 0.0,
            gap_factor: 3.0,
            area: AreaRule::Keyword("faces".into()),
        }
    }
}

/// `[solid.output]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write VTK particle files (`.vtp` + `.pvd`) every `run.output_every` steps.
    pub vtk: bool,
    /// Histograms of bond stretch and von Mises stress.
    pub histograms: Histograms,
}

impl Default for Output {
    fn default() -> Self {
        Output {
            vtk: true,
            histograms: Histograms::default(),
        }
    }
}

/// Histograms (probability densities) accumulated over windows of outer steps.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Histograms {
    /// On or off.
    pub enabled: bool,
    /// Window length in outer steps; one CSV + PNG per window.
    pub window: u64,
    /// Sample every this many outer steps inside a window.
    pub sample_every: u64,
    /// Number of stretch bins over [0, stretch_max].
    pub stretch_bins: usize,
    /// Upper end of the stretch range.
    pub stretch_max: f64,
    /// Number of von Mises bins over each range.
    pub von_mises_bins: usize,
    /// The upper ends R of the von Mises ranges [0, R], one histogram each (SPEC §4: 200 and
    /// 1000).
    pub von_mises_ranges: Vec<f64>,
}

impl Default for Histograms {
    fn default() -> Self {
        Histograms {
            enabled: false,
            window: 100,
            sample_every: 10,
            stretch_bins: 1000,
            stretch_max: 0.03,
            von_mises_bins: 100,
            von_mises_ranges: vec![200.0, 1000.0],
        }
    }
}

fn check_box(p: &mut Problems, k: &str, min: [f64; 3], max: [f64; 3]) {
    let ok = (0..3).all(|d| min[d].is_finite() && max[d].is_finite() && min[d] < max[d]);
    p.check(
        ok,
        k,
        format!("min={min:?} max={max:?}"),
        "finite corners with min < max in every direction",
    );
}

impl Validate for SolidSection {
    /// A contact switch left out is written as the value it takes ([`SolidSection::contact_on`]).
    fn fill_printed(&mut self) {
        self.contact.enabled = Some(self.contact_on());
    }

    fn validate(&self, prefix: &str, p: &mut Problems) {
        p.positive(key(prefix, "spacing"), self.spacing);
        p.check(
            self.horizon.is_finite() && (1.0..=MAX_HORIZON).contains(&self.horizon),
            key(prefix, "horizon"),
            self.horizon,
            format!(
                "m in [1, {MAX_HORIZON}] (δ = m Δs may not be smaller than the spacing; a family \
                 has about (4/3) π m³ members, {:.0} at m = {MAX_HORIZON})",
                family_size(MAX_HORIZON)
            ),
        );
        p.check(
            self.origin.iter().all(|x| x.is_finite()),
            key(prefix, "origin"),
            self.origin,
            "finite coordinates",
        );
        p.check(
            self.geometry.iter().any(|s| !s.subtracts()),
            key(prefix, "geometry"),
            self.geometry.len(),
            "at least one shape that adds material",
        );
        for (n, s) in self.geometry.iter().enumerate() {
            let k = |name: &str| key(prefix, &format!("geometry[{n}].{name}"));
            match s {
                Shape::Box { min, max, .. } => check_box(p, &k("min/max"), *min, *max),
                Shape::Sphere { radius, centre, .. } => {
                    p.positive(k("radius"), *radius);
                    p.check(
                        centre.iter().all(|x| x.is_finite()),
                        k("centre"),
                        centre,
                        "finite",
                    );
                }
                Shape::Cylinder {
                    start, end, radius, ..
                } => {
                    p.positive(k("radius"), *radius);
                    let l2: f64 = (0..3).map(|d| (end[d] - start[d]).powi(2)).sum();
                    p.check(
                        l2 > 0.0 && l2.is_finite(),
                        k("end"),
                        end,
                        "an end point different from start",
                    );
                }
                Shape::Fibres {
                    min,
                    max,
                    diameter,
                    length,
                    spread_deg,
                    solid_fraction,
                    ..
                } => {
                    check_box(p, &k("min/max"), *min, *max);
                    p.positive(k("diameter"), *diameter);
                    p.positive(k("length"), *length);
                    p.in_range(k("spread_deg"), *spread_deg, 0.0, 90.0);
                    p.check(
                        solid_fraction.is_finite()
                            && *solid_fraction > 0.0
                            && *solid_fraction < 1.0,
                        k("solid_fraction"),
                        solid_fraction,
                        "a fraction in (0, 1)",
                    );
                }
                Shape::Image {
                    folder,
                    voxel_size,
                    threshold,
                    crop_min,
                    crop_max,
                    ..
                } => {
                    p.check(
                        !folder.is_empty(),
                        k("folder"),
                        folder,
                        "a folder of PNG or TIFF slices",
                    );
                    if p.positive(k("voxel_size"), *voxel_size) && self.spacing > 0.0 {
                        p.check(
                            ((voxel_size - self.spacing) / self.spacing).abs() < 1e-9,
                            k("voxel_size"),
                            voxel_size,
                            format!("solid.spacing = {} (one particle per voxel)", self.spacing),
                        );
                    }
                    p.in_range(k("threshold"), *threshold, 0.0, 1.0);
                    if let (Some(a), Some(b)) = (crop_min, crop_max) {
                        p.check(
                            (0..3).all(|d| a[d] < b[d]),
                            k("crop_max"),
                            b,
                            format!("each index above crop_min = {a:?}"),
                        );
                    }
                }
            }
        }
        for (n, c) in self.precrack.iter().enumerate() {
            let k = |name: &str| key(prefix, &format!("precrack[{n}].{name}"));
            p.check(c.axis < 3, k("axis"), c.axis, "0, 1 or 2");
            p.check(c.at.is_finite(), k("at"), c.at, "a finite coordinate");
            check_box(p, &k("min/max"), c.min, c.max);
        }
        let m = &self.material;
        let mk = |name: &str| key(prefix, &format!("material.{name}"));
        p.positive(mk("E"), m.e);
        p.positive(mk("rho"), m.rho);
        match m.model {
            Model::Pmb => {
                p.check(
                    m.nu == 0.25,
                    mk("nu"),
                    m.nu,
                    "0.25 (bond-based PMB fixes ν = 1/4; use model = \"lps\" for other values)",
                );
            }
            Model::Lps => {
                p.check(
                    m.nu.is_finite() && m.nu > -1.0 && m.nu < 0.5,
                    mk("nu"),
                    m.nu,
                    "a Poisson ratio in (-1, 0.5)",
                );
            }
        }
        match (m.g0, m.s0) {
            (Some(g), None) => {
                p.positive(mk("G0"), g);
            }
            (None, Some(s)) => {
                p.positive(mk("s0"), s);
            }
            (Some(_), Some(_)) => p.push(mk("G0 / s0"), "both given", "exactly one of G0 and s0"),
            (None, None) => p.push(mk("G0 / s0"), "neither given", "exactly one of G0 and s0"),
        }
        let d = &self.damping;
        p.non_negative(key(prefix, "damping.pair"), d.pair);
        p.non_negative(key(prefix, "damping.global"), d.global);
        let c = &self.contact;
        if self.contact_on() {
            p.positive(key(prefix, "contact.stiffness_factor"), c.stiffness_factor);
            p.positive(key(prefix, "contact.radius_factor"), c.radius_factor);
            p.positive(key(prefix, "contact.exponent"), c.exponent);
        }
        for (n, b) in self.boundary.iter().enumerate() {
            let k = |name: &str| key(prefix, &format!("boundary[{n}].{name}"));
            check_box(p, &k("min/max"), b.min, b.max);
            p.check(
                b.displacement.is_some() != b.velocity.is_some(),
                k("displacement / velocity"),
                format!(
                    "displacement={:?} velocity={:?}",
                    b.displacement, b.velocity
                ),
                "exactly one of displacement and velocity",
            );
            p.non_negative(k("ramp_time"), b.ramp_time);
        }
        for (n, t) in self.loads.traction.iter().enumerate() {
            let k = |name: &str| key(prefix, &format!("loads.traction[{n}].{name}"));
            check_box(p, &k("min/max"), t.min, t.max);
            p.check(
                t.traction.iter().all(|x| x.is_finite()),
                k("traction"),
                t.traction,
                "finite",
            );
            p.non_negative(k("ramp_time"), t.ramp_time);
        }
        p.check(
            self.loads.body_force.iter().all(|x| x.is_finite()),
            key(prefix, "loads.body_force"),
            self.loads.body_force,
            "finite",
        );
        p.check(
            self.time.cfl.is_finite() && self.time.cfl > 0.0 && self.time.cfl <= 1.0,
            key(prefix, "time.cfl"),
            self.time.cfl,
            "CFL_s in (0, 1]",
        );
        p.non_negative(key(prefix, "time.dt_outer"), self.time.dt_outer);
        let i = &self.interface;
        p.check(
            (1..=26).contains(&i.empty_sectors),
            key(prefix, "interface.empty_sectors"),
            i.empty_sectors,
            "N_v in 1..=26",
        );
        p.non_negative(key(prefix, "interface.r_thr"), i.r_thr);
        p.non_negative(key(prefix, "interface.fluid_spacing"), i.fluid_spacing);
        p.non_negative(key(prefix, "interface.gap_factor"), i.gap_factor);
        match &i.area {
            AreaRule::Total(a) => {
                p.positive(key(prefix, "interface.area"), *a);
            }
            AreaRule::Keyword(w) => {
                p.check(
                    w == "faces" || w == "spacing2",
                    key(prefix, "interface.area"),
                    w,
                    "\"faces\", \"spacing2\" or the total surface area (a number)",
                );
            }
        }
        let h = &self.output.histograms;
        if h.enabled {
            p.check(
                h.window > 0,
                key(prefix, "output.histograms.window"),
                h.window,
                "at least 1",
            );
            p.check(
                h.sample_every > 0,
                key(prefix, "output.histograms.sample_every"),
                h.sample_every,
                "at least 1",
            );
            p.check(
                h.stretch_bins > 0,
                key(prefix, "output.histograms.stretch_bins"),
                h.stretch_bins,
                "at least 1",
            );
            p.check(
                h.von_mises_bins > 0,
                key(prefix, "output.histograms.von_mises_bins"),
                h.von_mises_bins,
                "at least 1",
            );
            p.positive(key(prefix, "output.histograms.stretch_max"), h.stretch_max);
            p.check(
                !h.von_mises_ranges.is_empty()
                    && h.von_mises_ranges.iter().all(|r| r.is_finite() && *r > 0.0),
                key(prefix, "output.histograms.von_mises_ranges"),
                &h.von_mises_ranges,
                "one or more finite upper ends > 0",
            );
        }
    }
}
/// A case as the solid reads it: `[solid]` by its schema, `[fluid]` as written.
pub type SolidCase = CaseOf<toml::Table, SolidSection>;

/// Bytes per particle of the solid: about 48 f64 (reference position, u, v, a, forces, RK3
/// scratch, interface state with its family sums and displacement vectors) and the contact
/// scratch (positions, forces and a list of 48 candidates).
pub const SOLID_BYTES_PER_PARTICLE: f64 = 72.0 * 8.0;
/// Bytes per directed bond: its state (u8) and the interface detection's copy of it (u8),
/// stiffness and effective stiffness (f32 each), the neighbour list (u32), and half a
/// compact-kernel entry (neighbour, offset, state index, stiffness and half the pair stream's
/// particle: 16 bytes per pair), and the markers' offset list beside the neighbour list (u16).
pub const SOLID_BYTES_PER_BOND: f64 = 24.0;
/// Bytes per site of the lattice's box, occupied or not: the padded mirrors and force sums
/// (u, v, f: 9 f64), the occupancy (u32) and the set-up's padded temporaries (4 f64).
pub const SOLID_BYTES_PER_SITE: f64 = 13.0 * 8.0 + 4.0;

/// The solid fraction of a body whose added shapes are all generated fibres (the largest of
/// their targets), if it is one.
fn fibres_fraction(s: &SolidSection) -> Option<f64> {
    let mut frac = None::<f64>;
    for g in &s.geometry {
        match g {
            Shape::Fibres { solid_fraction, .. } => {
                frac = Some(frac.map_or(*solid_fraction, |f| f.max(*solid_fraction)));
            }
            other if other.subtracts() => {}
            _ => return None,
        }
    }
    frac
}

/// The bounding box of a solid section's added shapes (unknown with an image stack).
fn solid_bounds(s: &SolidSection) -> Option<[[f64; 3]; 2]> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    if s.geometry.is_empty() {
        return None;
    }
    for shape in &s.geometry {
        if shape.subtracts() {
            continue;
        }
        let (a, b) = shape.bounds()?;
        for d in 0..3 {
            lo[d] = lo[d].min(a[d]);
            hi[d] = hi[d].max(b[d]);
        }
    }
    lo.iter()
        .chain(&hi)
        .all(|x| x.is_finite())
        .then_some([lo, hi])
}

/// The facts of a (validated) `[solid]` section, before any particle is placed: the bounding
/// box of its shapes, dt_s = `solid.time.cfl * solid.spacing / sqrt(E / rho)`, an estimate of
/// its memory (the box's sites, and its particles each with a full family: every site of the
/// box, an upper bound, or the solid fraction of a body of generated fibres), its density, and the
/// fracture rule and contact setting as notes (`fracture_from` is `[coupling]`'s).
pub fn solid_facts(s: &SolidSection, fracture_from: u64) -> Facts {
    let m = &s.material;
    let bounds = solid_bounds(s);
    // The box's sites, and the particles: all of them (an upper bound), or the solid fraction
    // of a body made of generated fibres only.
    let fill = fibres_fraction(s).unwrap_or(1.0);
    let memory = bounds.map_or(0.0, |[lo, hi]| {
        let sites: f64 = (0..3)
            .map(|d| ((hi[d] - lo[d]) / s.spacing).ceil().max(1.0))
            .product();
        sites * SOLID_BYTES_PER_SITE
            + sites
                * fill
                * (SOLID_BYTES_PER_PARTICLE + SOLID_BYTES_PER_BOND * family_size(s.horizon))
    });
    let rule = match (m.s0, m.g0) {
        (Some(s0), _) => format!("the critical stretch s0 = {s0} (given)"),
        (None, Some(g0)) => {
            format!("G0 = {g0} (the solid derives s0 from it, SPEC §2, and logs it)")
        }
        (None, None) => "no fracture criterion".into(),
    };
    let when = if m.fracture {
        format!("from step {fracture_from}")
    } else {
        "never (solid.material.fracture = false)".to_string()
    };
    let contact = format!(
        "contact {} ({})",
        if s.contact_on() { "on" } else { "off" },
        if s.contact.enabled.is_some() {
            "[solid.contact] enabled"
        } else if m.fracture {
            "the default where bonds may break"
        } else {
            "the default where no bond breaks"
        }
    );
    let dt_s = (m.e > 0.0 && m.rho > 0.0 && s.spacing > 0.0)
        .then(|| s.time.cfl * s.spacing / (m.e / m.rho).sqrt());
    Facts {
        role: "solid".into(),
        protocol: coupler_proto::messages::PROTOCOL_VERSION,
        spacing: s.spacing,
        bounds,
        dt_stable: dt_s,
        memory_bytes: memory,
        threads: s.threads,
        dt_fixed: None,
        dt_every: None,
        load: None,
        density: Some(m.rho),
        fluid_spacing: (s.interface.fluid_spacing != 0.0).then_some(s.interface.fluid_spacing),
        notes: vec![format!("bonds break by {rule}, {when}"), contact],
        keys: BTreeMap::new(),
    }
    .with_key("spacing", "solid.spacing", s.spacing.to_string())
    .with_key("memory_bytes", "solid", format!("horizon {}", s.horizon))
    .with_key("threads", "solid.threads", s.threads.to_string())
    .with_key(
        "fluid_spacing",
        "solid.interface.fluid_spacing",
        s.interface.fluid_spacing.to_string(),
    )
}
