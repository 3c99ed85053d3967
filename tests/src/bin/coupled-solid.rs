//! The real solid solver's coupled end (`solid_solver::coupled::run_coupled`) as a program, with
//! the CLI the `solid-solver coupled` subcommand has: `coupled CASE_DIR --run-id ID`.
use std::process::ExitCode;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some("coupled"), Some(dir), Some("--run-id"), Some(id), None) = (
        args.first().map(String::as_str),
        args.get(1),
        args.get(2).map(String::as_str),
        args.get(3),
        args.get(4),
    ) else {
        eprintln!("usage: coupled-solid coupled CASE_DIR --run-id ID");
        return ExitCode::from(2);
    };
    match solid_solver::coupled::run_coupled(std::path::Path::new(dir), id) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("coupled-solid: {e:#}");
            ExitCode::FAILURE
        }
    }
}
