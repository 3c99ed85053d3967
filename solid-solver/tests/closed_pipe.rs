//! A solver whose output is piped into a reader that has gone (`solid-solver bench | head -1`)
//! ends by SIGPIPE, quietly, as other command-line tools do; it does not panic on the write.

#[cfg(unix)]
#[test]
fn a_closed_pipe_ends_the_program_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let case = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../configs/bar-wave");
    let (reader, writer) = std::io::pipe().expect("a pipe");
    // The reader is gone before the program writes: its first write fails.
    drop(reader);
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_solid-solver"))
        .arg("print-config")
        .arg(&case)
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .expect("the program runs");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "it panicked: {err}");
    // 13: SIGPIPE.
    assert_eq!(out.status.signal(), Some(13), "{:?}: {err}", out.status);
}
