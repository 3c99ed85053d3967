//! The real fluid solver's coupled end (`fluid_solver::coupled::run_coupled`) as a program, with
//! the CLI the `fluid-solver coupled` subcommand has: `coupled CASE_DIR --run-id ID`, and its `check CASE_DIR --facts`.

fn main() -> std::process::ExitCode {
    e2e_tests::coupled_main(
        "coupled-fluid",
        fluid_solver::coupled::run_coupled,
        fluid_solver::coupled::check_facts,
    )
}
