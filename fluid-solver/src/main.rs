//! The `fluid-solver` binary: runs, checks and prints fluid-only cases, validates and benches.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use coupler_proto::cli::{CheckArgs, CoupledArgs};
use fluid_solver::forcing::NoForcing;
use fluid_solver::output::VtkSeries;
use fluid_solver::schema::FluidCase;
use fluid_solver::schema::fluid::Diffusion;
use fluid_solver::{bench, case, validate};
use std::path::PathBuf;
use tracing::info;

#[derive(Parser)]
#[command(
    name = "fluid-solver",
    about = "Incompressible flow, CaNS's method",
    version
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// One end of a coupled run, started by `launcher start` (not meant to be run by hand).
    Coupled(CoupledArgs),
    /// Runs a fluid-only case: CASE_DIR/case.toml, output into CASE_DIR/<run.output_dir>.
    Run {
        /// The case directory (or case file).
        case: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Validates a case file and exits (non-zero on a bad file).
    Check(CheckArgs),
    /// Prints the case with every default filled in.
    PrintConfig {
        /// The case directory (or case file).
        case: PathBuf,
    },
    /// Runs a resolution series against an analytic solution.
    Validate {
        /// taylor-green, poiseuille, sphere-drag or diffusion.
        which: String,
    },
    /// Times the channel configuration.
    Bench {
        /// Grid NXxNYxNZ, e.g. 128x128x128.
        #[arg(long, default_value = "64x64x64")]
        grid: String,
        /// Timed steps.
        #[arg(long, default_value_t = 20)]
        steps: u64,
        /// Threads (0: one per core).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// explicit or implicit (Crank-Nicolson) viscous term.
        #[arg(long, default_value = "explicit")]
        diffusion: String,
    },
}

fn load(dir: &PathBuf) -> Result<FluidCase> {
    let case = FluidCase::load(dir)?;
    if case.fluid.is_none() {
        bail!("{}: the case has no [fluid] table", dir.display());
    }
    Ok(case)
}

fn run(dir: PathBuf, quiet: bool) -> Result<()> {
    let case = load(&dir)?;
    let f = case.fluid.as_ref().unwrap();
    info!(case = %dir.display(), description = %case.description, "resolved case:\n{}", case.to_toml_string());
    let mut solver = case::solver_from_case(&case)?;
    let case_dir = if dir.is_dir() {
        dir.clone()
    } else {
        dir.parent().map(|p| p.to_path_buf()).unwrap_or_default()
    };
    let out_dir = case_dir.join(&case.run.output_dir);
    // Immersed bodies only when the case has some: a case without them runs no IBM code.
    let mut ibm = match &f.ibm {
        Some(section) => {
            fluid_solver::ibm::Ibm::from_section(section, solver.grid(), f.viscosity(), &case_dir)
                .context("setting up the immersed bodies of [fluid.ibm]")?
        }
        None => None,
    };
    let mut series = VtkSeries::new(&out_dir, "fluid")
        .with_context(|| format!("cannot create {}", out_dir.display()))?;
    let run = &case.run;
    let write = |s: &fluid_solver::Solver, series: &mut VtkSeries| -> Result<()> {
        series
            .write(s.grid(), s.velocity(), s.pressure(), s.time(), s.steps())
            .with_context(|| format!("writing VTK output in {}", out_dir.display()))?;
        Ok(())
    };
    if run.output_every > 0 {
        write(&solver, &mut series)?;
    }
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(run.steps)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} steps, eta {eta} {msg}")
            .unwrap(),
    );
    let t0 = std::time::Instant::now();
    for n in 1..=run.steps {
        let r = match ibm.as_mut() {
            Some(ibm) => solver.step(ibm)?,
            None => solver.step(&mut NoForcing)?,
        };
        bar.inc(1);
        if n % run.log_every == 0 || n == run.steps {
            let div = solver.divergence();
            bar.set_message(format!("t={:.4} dt={:.3e} div={:.1e}", r.time, r.dt, div));
            bar.suspend(|| {
                info!(
                    step = r.step,
                    t = r.time,
                    dt = r.dt,
                    cfl = r.cfl,
                    div_max = div,
                    drive = r.drive_force[0],
                    "progress"
                )
            });
            if let Some(ibm) = ibm.as_ref() {
                for (b, l) in ibm.loads.iter().enumerate() {
                    bar.suspend(|| {
                        info!(
                            body = b,
                            force_probe = ?l.force_probe,
                            force_forcing = ?l.force_forcing,
                            "hydrodynamic force on body"
                        )
                    });
                }
            }
        }
        if run.output_every > 0 && n % run.output_every == 0 {
            write(&solver, &mut series)?;
        }
    }
    if run.output_every == 0 {
        write(&solver, &mut series)?;
    }
    bar.finish_and_clear();
    let cells = f.grid.n.iter().product::<usize>() as f64;
    info!(
        steps = run.steps,
        wall_s = t0.elapsed().as_secs_f64(),
        ns_per_cell_step = t0.elapsed().as_secs_f64() * 1e9 / cells / run.steps as f64,
        output = %series.pvd_path().display(),
        "done"
    );
    Ok(())
}

fn parse_grid(s: &str) -> Result<[usize; 3]> {
    let v: Vec<usize> = s
        .split('x')
        .map(|p| p.parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--grid = {s:?}: expected NXxNYxNZ, e.g. 128x128x128"))?;
    if v.len() != 3 || v.contains(&0) {
        bail!("--grid = {s:?}: expected three positive counts NXxNYxNZ, e.g. 128x128x128");
    }
    Ok([v[0], v[1], v[2]])
}

// Large blocks advised for transparent huge pages (`FSI_HUGE_PAGES=0` turns it off).
#[global_allocator]
static ALLOC: coupler_proto::huge_pages::HugePages = coupler_proto::huge_pages::HugePages;

fn main() -> Result<()> {
    coupler_proto::huge_pages::configure_from_env();
    coupler_proto::logging::init();
    let cli = Cli::parse();
    if !matches!(cli.cmd, Cmd::Coupled(_)) {
        coupler_proto::cli::quiet_on_closed_pipe();
    }
    match cli.cmd {
        Cmd::Run { case, quiet } => run(case, quiet),
        Cmd::Coupled(CoupledArgs {
            case,
            run_id,
            restore,
        }) => fluid_solver::coupled::run_coupled(&case, &run_id, restore.as_deref()),
        Cmd::Check(CheckArgs { case, facts: true }) => {
            print!("{}", fluid_solver::coupled::check_facts(&case)?.to_toml());
            Ok(())
        }
        Cmd::Check(CheckArgs { case, facts: false }) => {
            load(&case)?;
            println!("{}: ok", case.display());
            Ok(())
        }
        Cmd::PrintConfig { case } => {
            print!("{}", load(&case)?.to_toml_string());
            Ok(())
        }
        Cmd::Validate { which } => {
            let mut print = |s: String| println!("{s}");
            let (line, pass) = match which.as_str() {
                "taylor-green" => validate::validate_taylor_green(&mut print),
                "poiseuille" => validate::validate_poiseuille(&mut print),
                "sphere-drag" => fluid_solver::ibm::sphere_drag::validate_cli(&mut print),
                "diffusion" => validate::validate_diffusion(&mut print),
                other => {
                    bail!(
                        "validate {other:?}: expected taylor-green, poiseuille, sphere-drag or diffusion"
                    )
                }
            };
            println!("{line}");
            if !pass {
                bail!("validation failed");
            }
            Ok(())
        }
        Cmd::Bench {
            grid,
            steps,
            threads,
            diffusion,
        } => {
            let n = parse_grid(&grid)?;
            if steps == 0 {
                bail!("--steps = 0: expected at least 1");
            }
            let diffusion = match diffusion.as_str() {
                "explicit" => Diffusion::Explicit,
                "implicit" => Diffusion::Implicit,
                other => bail!("--diffusion {other:?}: expected explicit or implicit"),
            };
            let r = bench::run_with(n, steps, threads, diffusion);
            println!(
                "grid={}x{}x{} steps={} median_step_s={:.4e} cpu_ns_per_cell_step={:.1} (all threads) diffusion={} dt={:.4e} ns_per_cell_per_unit_time={:.4e}",
                n[0],
                n[1],
                n[2],
                steps,
                r.ns_per_cell_step * 1e-9 * (n[0] * n[1] * n[2]) as f64,
                r.cpu_ns_per_cell_step,
                if diffusion == Diffusion::Implicit {
                    "implicit"
                } else {
                    "explicit"
                },
                r.dt,
                r.ns_per_cell_step / r.dt
            );
            println!(
                "ns_per_cell_step={:.1} threads={} bytes_per_cell={:.1}",
                r.ns_per_cell_step, r.threads, r.bytes_per_cell
            );
            Ok(())
        }
    }
}
