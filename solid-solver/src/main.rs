//! The `solid-solver` binary: standalone runs, case checks, benchmarks and validations.

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use coupler_proto::cli::{CheckArgs, CoupledArgs};
use solid_solver::schema::Model;
use solid_solver::schema::SolidCase;
use solid_solver::{Solid, bench, standalone, validate};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "solid-solver",
    about = "Peridynamic solid solver (bond-based PMB and LPS, fracture, contact)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// One end of a coupled run, started by `launcher start` (not meant to be run by hand).
    Coupled(CoupledArgs),
    /// Runs a case. Only `--standalone` (solid-only, prescribed loads) exists in this binary yet.
    Run {
        /// Case folder (with case.toml) or the case file.
        case: PathBuf,
        /// Run the solid alone with the case's prescribed loads.
        #[arg(long)]
        standalone: bool,
    },
    /// Validates a case (schema, geometry, time step) without running it.
    Check(CheckArgs),
    /// Prints the case with every default filled in.
    PrintConfig {
        /// Case folder or file.
        case: PathBuf,
    },
    /// Times the PMB kernel on an n³ block.
    Bench {
        /// cube (an n³ block) or fibres (SPEC §4's fibre block, 124,000 particles).
        #[arg(long, default_value = "cube")]
        geometry: String,
        /// Particles per edge of the cube.
        #[arg(long, default_value_t = 47)]
        n: usize,
        /// Horizon m (δ = m Δs).
        #[arg(long, default_value_t = 3.0)]
        horizon: f64,
        /// Timed steps (advances) [default: 100 sub-steps' worth, at least 10].
        #[arg(long)]
        steps: Option<usize>,
        /// Verlet sub-steps a timed step (an advance of the solid, as a coupled run makes R of
        /// them a fluid step); the times are per sub-step [default: 1 for the cube; for the
        /// fibre block 29, the R of configs/thesis-ablator's coupled run].
        #[arg(long)]
        substeps: Option<usize>,
        /// Threads (0: all cores).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// PMB kernel: default (the solid's choice: compact for porous bodies, half
        /// otherwise), half (each pair once on the padded lattice), compact (each pair once over per-particle bond lists) or full
        /// (each pair from both ends).
        #[arg(long, default_value = "default")]
        kernel: String,
        /// Family convention: default (lammps for the cube, partial-volume for the fibre block,
        /// as configs/thesis-ablator has it), lammps or partial-volume.
        #[arg(long, default_value = "default")]
        family: String,
    },
    /// Runs a validation: bar-wave, block-tension, beam-bending or fracture-toughness.
    Validate {
        /// bar-wave | block-tension | beam-bending.
        name: String,
    },
}

fn load(case: &Path) -> anyhow::Result<SolidCase> {
    Ok(SolidCase::load(case)?)
}

// Large blocks advised for transparent huge pages (`FSI_HUGE_PAGES=0` turns it off).
#[global_allocator]
static ALLOC: coupler_proto::huge_pages::HugePages = coupler_proto::huge_pages::HugePages;

fn main() -> anyhow::Result<()> {
    coupler_proto::huge_pages::configure_from_env();
    coupler_proto::logging::init();
    let cmd = Cli::parse().cmd;
    if !matches!(cmd, Cmd::Coupled(_)) {
        coupler_proto::cli::quiet_on_closed_pipe();
    }
    match cmd {
        Cmd::Coupled(CoupledArgs {
            case,
            run_id,
            restore,
        }) => solid_solver::coupled::run_coupled(&case, &run_id, restore.as_deref())?,
        Cmd::Run {
            case,
            standalone: sa,
        } => {
            if !sa {
                bail!(
                    "coupled runs are started by the launcher; use `solid-solver run {} --standalone` for a solid-only run",
                    case.display()
                );
            }
            let c = load(&case)?;
            tracing::info!(case = %case.display(), description = %c.description, "case loaded");
            let s = standalone::run(&case, &c)
                .with_context(|| format!("standalone run of {}", case.display()))?;
            println!(
                "done: steps={} substeps={} t={:e} broken_bonds={} max_damage={:.4} wall={:.2}s output={}",
                s.steps,
                s.substeps,
                s.time,
                s.broken_total,
                s.max_damage,
                s.wall_s,
                s.output_dir.display()
            );
        }
        Cmd::Check(CheckArgs { case, facts: true }) => {
            print!("{}", solid_solver::coupled::check_facts(&case)?.to_toml());
        }
        Cmd::Check(CheckArgs { case, facts: false }) => {
            let c = load(&case)?;
            let Some(sec) = &c.solid else {
                bail!("{}: no [solid] table", case.display())
            };
            let base = if case.is_dir() {
                case.clone()
            } else {
                case.parent().map(Path::to_path_buf).unwrap_or_default()
            };
            let s = Solid::with_base(sec, &base)?;
            let k = s.constants();
            println!(
                "ok: particles={} bonds={} dt_s={:e} dt_limit={:e} s0={:e} (from {}) interface={}",
                s.len(),
                s.bond_count(),
                s.stable_dt(),
                s.dt_limit(),
                k.s0,
                if k.s0_from_g0 { "G0" } else { "s0" },
                (0..s.len()).filter(|&c| s.is_interface(c)).count()
            );
        }
        Cmd::PrintConfig { case } => print!("{}", load(&case)?.to_toml_string()),
        Cmd::Bench {
            geometry,
            n,
            horizon,
            steps,
            substeps,
            threads,
            kernel,
            family,
        } => {
            let family = match family.as_str() {
                "default" => None,
                "lammps" => Some(solid_solver::schema::FamilyConvention::Lammps),
                "partial-volume" => Some(solid_solver::schema::FamilyConvention::PartialVolume),
                other => anyhow::bail!(
                    "bench --family: got {other:?}, expected default, lammps or partial-volume"
                ),
            };
            let kernel = match kernel.as_str() {
                "default" => None,
                "half" => Some(solid_solver::PmbKernel::Half),
                "compact" => Some(solid_solver::PmbKernel::Compact),
                "full" => Some(solid_solver::PmbKernel::Full),
                other => {
                    anyhow::bail!(
                        "bench --kernel: got {other:?}, expected default, half, compact or full"
                    )
                }
            };
            let geometry = match geometry.as_str() {
                "cube" => bench::BenchGeometry::Cube(n),
                "fibres" => bench::BenchGeometry::Fibres,
                other => anyhow::bail!("bench --geometry: got {other:?}, expected cube or fibres"),
            };
            let substeps = substeps.unwrap_or(bench::default_substeps(geometry));
            if substeps == 0 {
                anyhow::bail!("bench --substeps: got 0, expected 1 or more");
            }
            let steps = steps.unwrap_or((100 / substeps).max(10));
            if steps == 0 {
                anyhow::bail!("bench --steps: got 0, expected 1 or more");
            }
            let r = bench::run(geometry, horizon, steps, substeps, threads, kernel, family)?;
            let cpu = r
                .cpu_ns
                .map(|c| format!("{c:.3}"))
                .unwrap_or_else(|| "n/a".into());
            println!(
                "particles={} bonds={} steps={steps} substeps={substeps} kernel={:?} min_ns_per_bond_step={:.3} cpu_ns_per_bond_step_per_thread={cpu} markers={} marker_build_ms={:.2}",
                r.particles, r.bonds, r.kernel, r.min_ns, r.markers, r.marker_ms
            );
            println!(
                "ns_per_bond_step={:.3} bonds={} threads={}",
                r.median_ns, r.bonds, r.threads
            );
        }
        Cmd::Validate { name } => match name.as_str() {
            "bar-wave" => {
                let goal = 0.02;
                let mut err = 0.0;
                println!("bar wave speed, free-free bar L x L/4 x L/4 (PMB), c/sqrt(E/rho):");
                for (nx, m) in [(32, 3.0), (48, 3.0), (64, 3.0), (48, 2.0), (48, 4.0)] {
                    let t = Instant::now();
                    let c = validate::bar_wave(nx, nx / 4, m, Model::Pmb);
                    let e = (c - 1.0).abs();
                    println!(
                        "  dx=L/{nx} m={m} c={c:.5} error={e:.4} wall={:.2}s",
                        t.elapsed().as_secs_f64()
                    );
                    if nx == 64 {
                        err = e;
                    }
                }
                println!(
                    "bar-wave: error={err:.4} goal={goal} {}",
                    if err <= goal { "pass" } else { "fail" }
                );
            }
            "block-tension" => {
                let goal = 0.03;
                let (mut err, mut lat_err): (f64, f64) = (0.0, 0.0);
                println!(
                    "uniaxial tension, block 2L x L x L, strain over sigma/E and -eps_lat/eps_x:"
                );
                for (n, m, model, nu, corrected) in [
                    (12, 3.0, Model::Pmb, 0.25, true),
                    (16, 3.0, Model::Pmb, 0.25, true),
                    (20, 3.0, Model::Pmb, 0.25, true),
                    (16, 2.0, Model::Pmb, 0.25, true),
                    (12, 3.0, Model::Lps, 0.3, true),
                    (16, 3.0, Model::Lps, 0.3, true),
                    (20, 3.0, Model::Lps, 0.3, true),
                    (16, 2.0, Model::Lps, 0.3, true),
                    (16, 3.0, Model::Lps, 0.3, false),
                ] {
                    let t = Instant::now();
                    let r = validate::block_tension([2 * n, n, n], m, model, nu, corrected);
                    let e = (r.axial_ratio - 1.0).abs();
                    let pe = (r.poisson - nu).abs() / nu;
                    println!(
                        "  {model:?} n={}x{n}x{n} m={m} nu={nu} surface_correction={corrected} axial={:.4} error={e:.4} poisson={:.4} (error {pe:.4}) wall={:.2}s",
                        2 * n,
                        r.axial_ratio,
                        r.poisson,
                        t.elapsed().as_secs_f64()
                    );
                    // The verdict: both models, corrected, at the finest block (L = 20, m = 3).
                    if n == 20 && corrected {
                        err = err.max(e);
                        lat_err = lat_err.max(pe);
                    }
                }
                let pass = err <= goal && lat_err <= 0.05;
                println!(
                    "block-tension: error={err:.4} goal={goal} (lateral {lat_err:.4}, goal 0.05) {}",
                    if pass { "pass" } else { "fail" }
                );
            }
            "beam-bending" => {
                let goal = 0.05;
                let mut err = 0.0;
                println!(
                    "beam bending, square fibre D x D x 10 D clamped at one end, uniform load: \
                     tip over beam theory (Euler-Bernoulli + Timoshenko shear; over \
                     Euler-Bernoulli alone):"
                );
                for (n, m, model) in [
                    (4, 3.0, Model::Pmb),
                    (6, 3.0, Model::Pmb),
                    (8, 3.0, Model::Pmb),
                    (10, 3.0, Model::Pmb),
                    (4, 2.0, Model::Pmb),
                    (6, 2.0, Model::Pmb),
                    (8, 2.0, Model::Pmb),
                    (4, 3.0, Model::Lps),
                    (6, 3.0, Model::Lps),
                    (8, 3.0, Model::Lps),
                ] {
                    let t = Instant::now();
                    let r = validate::beam_bending(n, m, model);
                    let e = (r.ratio - 1.0).abs();
                    println!(
                        "  {model:?} D/ds={n} m={m} tip/beam={:.4} (bending only {:.4}) \
                         error={e:.4} settled to {:.1e} wall={:.2}s",
                        r.ratio,
                        r.ratio_bending,
                        r.settle,
                        t.elapsed().as_secs_f64()
                    );
                    if n == 10 && m == 3.0 {
                        err = e;
                    }
                }
                println!(
                    "beam-bending: error={err:.4} goal={goal} {}",
                    if err <= goal { "pass" } else { "fail" }
                );
            }
            "fracture-toughness" => {
                let goal = 0.1;
                let mut err: f64 = 0.0;
                println!(
                    "crack growth, plate 2W x W/10 x 3W with a central crack 2a, pulled across it in \
                     a quasi-static staircase: the load it grows at against LEFM's \
                     sigma_c = sqrt(E G0) / (Y sqrt(pi a)):"
                );
                let series = std::env::var("TOUGHNESS_RES").unwrap_or_else(|_| "20,40".into());
                let widths: Vec<usize> = series
                    .split(',')
                    .map(|v| v.trim().parse())
                    .collect::<Result<_, _>>()
                    .context("TOUGHNESS_RES: expected half-widths in spacings, e.g. 40,80")?;
                let finest = widths.iter().copied().max().unwrap_or(0);
                let models: Vec<Model> = match std::env::var("TOUGHNESS_MODELS").as_deref() {
                    Ok("pmb") => vec![Model::Pmb],
                    Ok("lps") => vec![Model::Lps],
                    Ok("pmb,lps") | Err(_) => vec![Model::Pmb, Model::Lps],
                    Ok(other) => bail!("TOUGHNESS_MODELS={other:?}: expected pmb, lps or pmb,lps"),
                };
                for model in models {
                    for &w in &widths {
                        for a_over_w in [0.2, 0.4] {
                            let t = Instant::now();
                            let r = validate::fracture_toughness(w, a_over_w, model);
                            let ratio = r.sigma_growth / r.sigma_lefm;
                            let e = (ratio - 1.0).abs();
                            println!(
                                "  {model:?} W/ds={w} a/W={a_over_w} a/delta={:.1} Y={:.4} \
                                 sigma_growth/sigma_c={ratio:.4} (held at {:.4}; first bond \
                                 at {:.4}) error={e:.4} advance={:.1} ds largest stretch at a \
                                 tip: {} particles={} wall={:.2}s",
                                r.a_over_delta,
                                r.y,
                                r.sigma_held / r.sigma_lefm,
                                r.sigma_first / r.sigma_lefm,
                                r.advance,
                                if r.at_tip { "yes" } else { "no" },
                                r.particles,
                                t.elapsed().as_secs_f64()
                            );
                            if w == finest {
                                err = err.max(e);
                            }
                        }
                    }
                }
                println!(
                    "fracture-toughness: error={err:.4} goal={goal} {}",
                    if err <= goal { "pass" } else { "fail" }
                );
            }
            other => bail!(
                "unknown validation {other:?}: expected bar-wave, block-tension, beam-bending or \
                 fracture-toughness"
            ),
        },
    }
    Ok(())
}
