//! The `launcher` binary: runs a coupled case.
fn main() {
    println!("launcher: not built yet");
}
