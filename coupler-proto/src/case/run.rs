//! `[run]`: run length, output cadence and health checks common to all programs.

use super::{Problems, Validate, key};
use serde::{Deserialize, Serialize};

/// Run length and output cadence.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunSection {
    /// Number of (fluid, or solid outer) time steps.
    pub steps: u64,
    /// Write fields every this many steps (0: only at the end).
    pub output_every: u64,
    /// Output folder, relative to the case directory and inside it.
    pub output_dir: String,
    /// Check for NaN / divergence / dt collapse every this many steps.
    pub check_every: u64,
    /// Log progress every this many steps.
    pub log_every: u64,
    /// Write a checkpoint every this many coupled steps (0: none). `launcher resume CASE_DIR`
    /// continues from the latest complete one.
    pub checkpoint_every: u64,
    /// How many complete checkpoints to keep (the older ones are removed); at least 1.
    pub checkpoint_keep: u64,
}

impl Default for RunSection {
    fn default() -> Self {
        RunSection {
            steps: 100,
            output_every: 0,
            output_dir: "output".into(),
            check_every: 10,
            log_every: 10,
            checkpoint_every: 0,
            checkpoint_keep: 2,
        }
    }
}

impl Validate for RunSection {
    fn validate(&self, prefix: &str, p: &mut Problems) {
        p.check(
            self.steps > 0,
            key(prefix, "steps"),
            self.steps,
            "at least 1",
        );
        p.check(
            self.check_every > 0,
            key(prefix, "check_every"),
            self.check_every,
            "at least 1",
        );
        p.check(
            self.log_every > 0,
            key(prefix, "log_every"),
            self.log_every,
            "at least 1",
        );
        p.check(
            self.checkpoint_keep > 0,
            key(prefix, "checkpoint_keep"),
            self.checkpoint_keep,
            "at least 1",
        );
        let inside = !self.output_dir.is_empty()
            && std::path::Path::new(&self.output_dir)
                .components()
                .all(|c| {
                    matches!(
                        c,
                        std::path::Component::Normal(_) | std::path::Component::CurDir
                    )
                });
        p.check(
            inside,
            key(prefix, "output_dir"),
            &self.output_dir,
            "a non-empty path inside the case directory (relative, without `..`)",
        );
    }
}
