//! The one logging set-up of the workspace's programs.

/// `tracing` to stderr (stdout stays for what a command prints, such as `check --facts`), the
/// level from `RUST_LOG` (default `info`), colour only on a terminal: a log file (the
/// launcher's `fluid.log`, `solid.log`) gets plain text.
pub fn init() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_target(false)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}
