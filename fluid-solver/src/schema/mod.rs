//! The fluid's schema, `[fluid]` with its `[fluid.ibm]`: the fluid program owns it (the
//! launcher and the solid read the section as written, unread), checks it with
//! `fluid-solver check CASE_DIR --facts` and reports the [`Facts`] the launcher checks across
//! sections with.

pub mod fluid;
pub mod ibm;

use coupler_proto::case::CaseOf;
use coupler_proto::facts::Facts;
use fluid::FluidSection;
use std::collections::BTreeMap;

/// A case as the fluid reads it: `[fluid]` by its schema, `[solid]` as written.
pub type FluidCase = CaseOf<FluidSection, toml::Table>;

/// What the fluid returns to a coupled solid: `[fluid.ibm] load`, its default when the case
/// leaves it out.
pub fn load_rule(f: &FluidSection) -> ibm::LoadRule {
    f.ibm.as_ref().map(|i| i.load).unwrap_or_default()
}

/// About how many bytes the fluid solver needs for its grid: [`FLUID_BYTES_PER_CELL`] per
/// cell, ghost layers included.
pub fn fluid_bytes(f: &FluidSection) -> f64 {
    let cells: f64 = f.grid.n.iter().map(|&n| (n + 2) as f64).product();
    cells * FLUID_BYTES_PER_CELL
}

/// Bytes per fluid cell: 11 f64 fields (u, p, u*, the RK3 right-hand side, phi) and the
/// Poisson solver's transforms, about 3 more.
pub const FLUID_BYTES_PER_CELL: f64 = 14.0 * 8.0;

/// The fluid's cell size dx (the smallest over the axes) of a `[fluid]` section.
pub fn fluid_spacing(f: &FluidSection) -> f64 {
    (0..3)
        .map(|d| f.grid.l[d] / f.grid.n[d].max(1) as f64)
        .fold(f64::INFINITY, f64::min)
}

/// The facts of a (validated) `[fluid]` section: the box `[0, fluid.grid.l]`, dx, its largest
/// step (`fluid.time.dt` when fixed, else the CFL estimate `cfl * dx / fluid.checks.u_ref`
/// capped by `dt_max`), the grid's memory.
pub fn fluid_facts(f: &FluidSection) -> Facts {
    let dx = fluid_spacing(f);
    Facts {
        role: "fluid".into(),
        protocol: coupler_proto::messages::PROTOCOL_VERSION,
        spacing: dx,
        bounds: Some([[0.0; 3], f.grid.l]),
        dt_stable: Some(match f.time.dt {
            Some(dt) => dt,
            None => (f.time.cfl * dx / f.checks.u_ref).min(f.time.dt_max),
        }),
        memory_bytes: fluid_bytes(f),
        threads: f.threads,
        dt_fixed: f.time.dt,
        dt_every: Some(f.time.dt_every),
        load: Some(
            match load_rule(f) {
                ibm::LoadRule::Forcing => "forcing",
                ibm::LoadRule::Probes => "probes",
            }
            .into(),
        ),
        density: None,
        fluid_spacing: None,
        notes: Vec::new(),
        keys: BTreeMap::new(),
    }
    .with_key("memory_bytes", "fluid.grid.n", format!("{:?}", f.grid.n))
    .with_key("threads", "fluid.threads", f.threads.to_string())
    .with_key("dt_fixed", "fluid.time.dt", format!("{:?}", f.time.dt))
    .with_key(
        "dt_every",
        "fluid.time.dt_every",
        f.time.dt_every.to_string(),
    )
}
