//! `solid-solver bench`: the force-and-step kernel, PMB, velocity Verlet, fracture checks on
//! (no bond reaches s0), no contact, no output; on an n³ cubic block (`--geometry cube`, the
//! best case, with LAMMPS's family: |ξ| ≤ 3.0001 Δs) or on the fibre block of SPEC §4
//! (`--geometry fibres`: 0.989 x 0.489 x 0.25 at Δs = 4.12e-3, fibres 3 spacings thick, solid
//! fraction 0.071, about 124,000 particles in runs of about 3, with `configs/thesis-ablator`'s
//! partial-volume family, |ξ| < δ + Δs/2: the application's case, 6.28 M directed bonds).
//! `--family` picks the other convention.

use crate::schema::*;
use crate::solid::Solid;
use std::time::Instant;

/// What the bench runs on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BenchGeometry {
    /// An n³ block of particles.
    Cube(usize),
    /// SPEC §4's fibre block (see the module).
    Fibres,
}

/// Timed builds of the interface markers.
const MARKER_BUILDS: usize = 7;

/// The spacing of SPEC §4's fibre block (240 voxels over 0.989).
pub const FIBRES_SPACING: f64 = 0.00412;

/// The bench's `[solid]` section on an n³ cube.
pub fn section(n: usize, horizon: f64, threads: usize) -> SolidSection {
    section_of(BenchGeometry::Cube(n), horizon, threads, None)
}

/// The family convention a geometry's bench takes unless told: LAMMPS's for the cube (the
/// comparison with LAMMPS), the thesis case's for the fibre block.
pub fn default_family(geometry: BenchGeometry) -> FamilyConvention {
    match geometry {
        BenchGeometry::Cube(_) => FamilyConvention::Lammps,
        BenchGeometry::Fibres => FamilyConvention::PartialVolume,
    }
}

/// The bench's `[solid]` section (`family`: None for the geometry's own).
pub fn section_of(
    geometry: BenchGeometry,
    horizon: f64,
    threads: usize,
    family: Option<FamilyConvention>,
) -> SolidSection {
    let (spacing, shape) = match geometry {
        BenchGeometry::Cube(n) => (
            1.0,
            Shape::Box {
                min: [0.0; 3],
                max: [n as f64; 3],
                op: ShapeOp::Add,
            },
        ),
        BenchGeometry::Fibres => (
            FIBRES_SPACING,
            Shape::Fibres {
                min: [0.0; 3],
                max: [0.989, 0.489, 0.25],
                diameter: 3.0 * FIBRES_SPACING,
                length: 0.35,
                spread_deg: 10.0,
                solid_fraction: 0.071,
                seed: 7,
            },
        ),
    };
    SolidSection {
        spacing,
        horizon,
        family: family.unwrap_or(default_family(geometry)),
        origin: [0.0; 3],
        geometry: vec![shape],
        precrack: vec![],
        material: Material {
            model: Model::Pmb,
            e: 1.0,
            nu: 0.25,
            rho: 1.0,
            g0: None,
            s0: Some(0.05),
            fracture: true,
            fracture_from_step: 0,
            surface_correction: true,
            no_fail: NoFail::default(),
        },
        damping: Damping::default(),
        // The kernel alone: contact off (it would be on by default, fracture being on).
        contact: Contact {
            enabled: Some(false),
            ..Contact::default()
        },
        boundary: vec![],
        loads: Loads::default(),
        time: Time::default(),
        interface: Interface::default(),
        output: Output {
            vtk: false,
            histograms: Histograms::default(),
        },
        threads,
    }
}

/// Result of a bench run.
#[derive(Debug, Clone)]
pub struct BenchResult {
    /// Directed bonds.
    pub bonds: u64,
    /// Particles.
    pub particles: usize,
    /// Threads used.
    pub threads: usize,
    /// Median ns per bond per sub-step.
    pub median_ns: f64,
    /// Fastest advance, ns per bond per sub-step.
    pub min_ns: f64,
    /// The PMB kernel that ran.
    pub kernel: crate::PmbKernel,
    /// Interface markers (the particles a coupled solid sends the fluid).
    pub markers: usize,
    /// Median time to build them ([`Solid::interface_markers`], after the timed steps), ms.
    pub marker_ms: f64,
    /// Process CPU time (user + system, all threads) per bond per step over the timed steps,
    /// from /proc/self/stat (None where unavailable). On a loaded machine this is the better
    /// measure of the kernel's cost; wall time includes waiting for a core.
    pub cpu_ns: Option<f64>,
}

/// CPU seconds (user + system) of this process, from /proc/self/stat.
pub fn process_cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The sub-steps a fluid step makes `configs/thesis-ablator`'s solid take (R = ceil(dt /
/// dt_s) at its fluid's time step): the fibre bench's default, so that it times the advance
/// the application runs (test `the_fibre_bench_takes_the_free_thesis_cases_sub_steps`, ignored,
/// checks it against the case's log).
pub const THESIS_SUBSTEPS: usize = 29;

/// The bench's sub-steps an advance unless asked: 1 for the cube, [`THESIS_SUBSTEPS`] for the
/// fibre block.
pub fn default_substeps(geometry: BenchGeometry) -> usize {
    match geometry {
        BenchGeometry::Cube(_) => 1,
        BenchGeometry::Fibres => THESIS_SUBSTEPS,
    }
}

/// Builds the block, gives it a smooth velocity field, and times `steps` advances of
/// `substeps` Verlet sub-steps each (a coupled solid advances by R sub-steps a fluid step:
/// between two of one advance the closing and opening passes are one); the times are per
/// sub-step.
pub fn run(
    geometry: BenchGeometry,
    horizon: f64,
    steps: usize,
    substeps: usize,
    threads: usize,
    kernel: Option<crate::PmbKernel>,
    family: Option<FamilyConvention>,
) -> Result<BenchResult, crate::SetupError> {
    let sec = section_of(geometry, horizon, threads, family);
    let mut solid = Solid::new(&sec)?;
    if let Some(k) = kernel {
        solid.set_pmb_kernel(k);
    }
    // A wave length of the body's size along each axis (positions in spacings).
    let l = match geometry {
        BenchGeometry::Cube(n) => n as f64,
        BenchGeometry::Fibres => 0.989,
    };
    for c in 0..solid.len() {
        let x = solid.reference_position(c);
        let v = [
            1e-3 * (std::f64::consts::PI * x[1] / l).sin(),
            1e-3 * (std::f64::consts::PI * x[2] / l).cos(),
            1e-3 * (std::f64::consts::PI * x[0] / l).sin(),
        ];
        solid.set_state(c, [0.0; 3], v);
    }
    let r = substeps.max(1);
    let dt = solid.stable_dt() * r as f64;
    let warm = solid.advance(dt).expect("warm-up step");
    assert_eq!(warm.substeps, r as u64, "sub-steps of an advance");
    let bonds = solid.bond_count();
    let per_sub_step = (bonds * r as u64) as f64;
    let mut t = Vec::with_capacity(steps);
    let cpu0 = process_cpu_seconds();
    for _ in 0..steps {
        let s = Instant::now();
        solid.advance(dt).expect("bench step");
        t.push(s.elapsed().as_secs_f64() * 1e9 / per_sub_step);
    }
    let cpu_ns = match (cpu0, process_cpu_seconds()) {
        (Some(a), Some(b)) => {
            Some((b - a) * 1e9 / (steps as f64 * per_sub_step * solid.threads() as f64))
        }
        _ => None,
    };
    t.sort_by(f64::total_cmp);
    // The markers a coupled step builds once (their frames walk every particle's bonds).
    let mut markers = Vec::new();
    solid.interface_markers(&mut markers);
    let mut tm: Vec<f64> = (0..MARKER_BUILDS)
        .map(|_| {
            let s = Instant::now();
            solid.interface_markers(&mut markers);
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    tm.sort_by(f64::total_cmp);
    Ok(BenchResult {
        bonds,
        particles: solid.len(),
        threads: solid.threads(),
        kernel: solid.pmb_kernel(),
        markers: markers.len(),
        marker_ms: tm[tm.len() / 2],
        median_ns: t[t.len() / 2],
        min_ns: t[0],
        cpu_ns,
    })
}
