//! The real solid solver's coupled end (`solid_solver::coupled::run_coupled`) as a program, with
//! the CLI the `solid-solver coupled` subcommand has: `coupled CASE_DIR --run-id ID`, and its `check CASE_DIR --facts`.

fn main() -> std::process::ExitCode {
    e2e_tests::coupled_main(
        "coupled-solid",
        solid_solver::coupled::run_coupled,
        solid_solver::coupled::check_facts,
    )
}
