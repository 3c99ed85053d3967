//! The `launcher` binary: validates a coupled case, starts the fluid and the solid program,
//! drives the coupled steps in the order of SPEC §3 and supervises both.
//!
//! ```text
//! launcher check CASE_DIR          validate the whole case, list every problem, start nothing
//! launcher start CASE_DIR          validate, then run (progress bar, summary)
//! launcher resume CASE_DIR         continue from the newest complete checkpoint
//! launcher validate NAME           coupled cases with known answers (load-transfer, settling,
//!                                  cantilever)
//! ```
//!
//! Exit status: 0 the run finished; 1 a solver failed or died (the message names it);
//! 2 the case was refused; 130 interrupted by Ctrl-C (SIGINT), 143 by SIGTERM.
#![warn(missing_docs)]

mod check;
mod drive;
mod validate;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "launcher", version, about = "Runs a coupled fluid-solid case")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Validate the whole case (all sections, the programs, /dev/shm) without running it.
    Check {
        /// The case directory (holding case.toml).
        case_dir: PathBuf,
    },
    /// Validate, then run the coupled case.
    Start {
        /// The case directory (holding case.toml).
        case_dir: PathBuf,
        /// No progress bar; a log line every `run.log_every` steps instead.
        #[arg(long)]
        no_progress: bool,
        /// Delete an earlier run's outputs in the output folder first (without it, a folder
        /// holding them is refused: resume that run, or replace it).
        #[arg(long)]
        replace: bool,
        /// Run only this many steps (a checkpoint after the last; `resume` continues), for
        /// timing a case, say.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
    },
    /// Continue the coupled case from its newest complete checkpoint
    /// (`<output_dir>/checkpoints/step_N/`, written every `run.checkpoint_every` steps): the
    /// outputs and CSVs go on where they were. `run.steps` may be raised to extend a run.
    Resume {
        /// The case directory (holding case.toml).
        case_dir: PathBuf,
        /// No progress bar; a log line every `run.log_every` steps instead.
        #[arg(long)]
        no_progress: bool,
        /// Run only this many more steps (a checkpoint after the last).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        steps: Option<u64>,
    },
    /// Run a coupled validation through the launcher and both programs: `load-transfer`,
    /// `settling` or `cantilever`.
    /// Ends with `<name>: error=<e> goal=<g> pass|fail`; exit status 0 on pass, 1 on fail.
    Validate {
        /// The validation.
        name: String,
        /// Where its case folders and outputs go.
        #[arg(long, default_value = "validate-output")]
        out: PathBuf,
    },
}

/// What a program's check reported, in a line: "fluid: spacing 1.04e-2, box ... , dt 9.4e-3,
/// about 51.3 MiB".
fn facts_line(f: &coupler_proto::facts::Facts) -> String {
    let mut s = format!("{}: spacing {:.3e}", f.role, f.spacing);
    if let Some([lo, hi]) = f.bounds {
        let which = if f.role == "fluid" {
            "box"
        } else {
            "particles in"
        };
        s.push_str(&format!(", {which} {lo:?}..{hi:?}"));
    }
    if let Some(dt) = f.dt_stable {
        let which = if f.role == "solid" {
            "dt_s"
        } else {
            "largest dt"
        };
        s.push_str(&format!(", {which} {dt:.3e}"));
    }
    s.push_str(&format!(
        ", about {:.1} MiB",
        f.memory_bytes / (1u64 << 20) as f64
    ));
    s
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Check { case_dir } => match check::check(&case_dir) {
            Ok(c) => {
                println!(
                    "{}: ok ({} steps; solid program {}; fluid program {})",
                    c.case_path.display(),
                    c.case.run.steps,
                    c.solid_program.display(),
                    c.fluid_program.display()
                );
                for f in [&c.fluid, &c.solid] {
                    println!("  {}", facts_line(f));
                }
                for note in c.solid.notes.iter().chain(&c.fluid.notes) {
                    println!("  {note}");
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("launcher: case refused: {e}");
                ExitCode::from(2)
            }
        },
        Cmd::Validate { name, out } => match validate::validate(&name, &out.join(&name)) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::from(1),
            Err(e) => {
                eprintln!("launcher: validate {name}: {e}");
                ExitCode::from(2)
            }
        },
        Cmd::Start {
            case_dir,
            no_progress,
            replace,
            steps,
        } => run(
            &case_dir,
            drive::StartOptions {
                progress: !no_progress,
                resume: false,
                replace,
                steps,
            },
        ),
        Cmd::Resume {
            case_dir,
            no_progress,
            steps,
        } => run(
            &case_dir,
            drive::StartOptions {
                progress: !no_progress,
                resume: true,
                replace: false,
                steps,
            },
        ),
    }
}

fn run(case_dir: &std::path::Path, opts: drive::StartOptions) -> ExitCode {
    let checked = match check::check(case_dir) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("launcher: case refused: {e}");
            return ExitCode::from(2);
        }
    };
    match drive::start(checked, opts) {
        Ok(()) => ExitCode::SUCCESS,
        Err(drive::RunFailure { message, code }) => {
            eprintln!("launcher: {message}");
            ExitCode::from(code)
        }
    }
}
