//! The `solid-solver` binary.
fn main() {
    println!("solid-solver: not built yet");
}
