//! A fake solid solver speaking the real coupling protocol (see the e2e-tests crate docs).
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    // The check is the real solid solver's: its schema and its facts.
    if let Some(code) =
        e2e_tests::check_main("fake-solid", &args, solid_solver::coupled::check_facts)
    {
        return code;
    }
    let a = match e2e_tests::parse_args(&args) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("fake-solid: {e}");
            return ExitCode::from(2);
        }
    };
    match e2e_tests::run_fake(coupler_proto::messages::role::SOLID, &a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fake-solid: {e}");
            ExitCode::FAILURE
        }
    }
}
