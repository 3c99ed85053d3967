//! The real solid solver's coupled end (`solid_solver::coupled::run_coupled`) as a program, with
//! the CLI the `solid-solver coupled` subcommand has: `coupled CASE_DIR --run-id ID`.

fn main() -> std::process::ExitCode {
    e2e_tests::coupled_main("coupled-solid", solid_solver::coupled::run_coupled)
}
