//! The command line every participant program answers (docs/coupling.md), defined once: the
//! launcher builds it from these functions, the fluid and solid binaries parse it with these
//! arguments, and a program written elsewhere implements the same two commands:
//!
//! - `PROGRAM coupled CASE_DIR --run-id ID [--restore DIR]`: one end of a coupled run;
//! - `PROGRAM check CASE_DIR [--facts]`: validate the program's section of the case (with
//!   `--facts`: print the facts the launcher checks across sections, as TOML, or exit 2 with
//!   the message).

use crate::transport::RunId;
use std::ffi::OsString;
use std::path::{Path, PathBuf};

/// `coupled CASE_DIR --run-id ID [--restore DIR]`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct CoupledArgs {
    /// The case directory.
    pub case: PathBuf,
    /// The run id the launcher made (16 hex digits).
    #[arg(long)]
    pub run_id: String,
    /// A checkpoint folder to restore the state from before READY (`launcher resume`).
    #[arg(long)]
    pub restore: Option<PathBuf>,
}

/// `check CASE_DIR [--facts]`.
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct CheckArgs {
    /// The case directory (or case file).
    pub case: PathBuf,
    /// Check only this program's section and print the facts the launcher checks a coupled
    /// case with (docs/coupling.md), as TOML.
    #[arg(long)]
    pub facts: bool,
}

/// The two commands alone, for a program that answers nothing else (the test programs).
#[derive(clap::Parser, Debug)]
#[command(about = "A participant of a coupled run (docs/coupling.md)")]
pub enum ParticipantCommand {
    /// One end of a coupled run, started by `launcher start`.
    Coupled(CoupledArgs),
    /// Validates this program's section of the case.
    Check(CheckArgs),
}

/// The arguments of `coupled` for a run (after the program's name).
pub fn coupled_argv(case: &Path, run: RunId, restore: Option<&Path>) -> Vec<OsString> {
    let mut v: Vec<OsString> = vec![
        "coupled".into(),
        case.into(),
        "--run-id".into(),
        run.to_string().into(),
    ];
    if let Some(dir) = restore {
        v.push("--restore".into());
        v.push(dir.into());
    }
    v
}

/// The arguments of `check --facts` (after the program's name).
pub fn check_facts_argv(case: &Path) -> Vec<OsString> {
    vec!["check".into(), case.into(), "--facts".into()]
}

/// Restores the default action of SIGPIPE, which Rust's runtime ignores: a solver whose output
/// is piped into `head` or `grep -m 1` then ends quietly once the reader has gone, as other
/// command-line tools do, instead of panicking on the failed write. The solvers call it for
/// every command but `coupled` (there they write to files, and a broken channel must end in an
/// error the launcher can report, not in a signal); the launcher never does (it must outlive a
/// closed pipe to stop its children cleanly).
pub fn quiet_on_closed_pipe() {
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to its default has no preconditions.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// Runs `cmd` with its standard output a pipe whose reader is already gone, so that its first
/// write fails, and returns its status and standard error: the tests of
/// [`quiet_on_closed_pipe`] in each solver. On Unix the status of a program that ended quietly
/// has `signal() == Some(13)` (SIGPIPE).
pub fn run_with_closed_stdout(
    cmd: &mut std::process::Command,
) -> std::io::Result<std::process::Output> {
    let (reader, writer) = std::io::pipe()?;
    drop(reader);
    cmd.stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn what_the_launcher_builds_is_what_a_participant_parses() {
        let run = RunId(0x0123_4567_89ab_cdef);
        for restore in [None, Some(Path::new("out/checkpoints/step_00000010"))] {
            let argv = coupled_argv(Path::new("cases/a b"), run, restore);
            let parsed = ParticipantCommand::try_parse_from(
                std::iter::once(OsString::from("prog")).chain(argv),
            )
            .unwrap();
            let ParticipantCommand::Coupled(a) = parsed else {
                panic!("not coupled: {parsed:?}")
            };
            assert_eq!(a.case, Path::new("cases/a b"));
            assert_eq!(RunId::parse(&a.run_id).unwrap(), run);
            assert_eq!(a.restore.as_deref(), restore);
        }
        let parsed = ParticipantCommand::try_parse_from(
            std::iter::once(OsString::from("prog")).chain(check_facts_argv(Path::new("c"))),
        )
        .unwrap();
        let ParticipantCommand::Check(c) = parsed else {
            panic!("not check: {parsed:?}")
        };
        assert!(c.facts);
        assert_eq!(c.case, Path::new("c"));
    }
}
