//! The `fluid-solver` binary.
fn main() {
    println!("fluid-solver: not built yet");
}
