//! The workspace's deterministic generator, for initial perturbations and tests.

pub use coupler_proto::rng::SplitMix64;
