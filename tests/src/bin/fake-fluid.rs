//! A fake fluid solver speaking the real coupling protocol (see the e2e-tests crate docs).
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // The check is the real fluid solver's: its schema and its facts.
    if let Some(code) =
        e2e_tests::check_main("fake-fluid", &args, fluid_solver::coupled::check_facts)
    {
        return code;
    }
    let a = match e2e_tests::parse_args(&args) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("fake-fluid: {e}");
            return ExitCode::from(2);
        }
    };
    match e2e_tests::run_fake(coupler_proto::messages::role::FLUID, &a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fake-fluid: {e}");
            ExitCode::FAILURE
        }
    }
}
