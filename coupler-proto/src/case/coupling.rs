//! `[coupling]`: placeholder, filled by the issue that builds this part.

use super::{Problems, Validate};
use serde::{Deserialize, Serialize};

/// The `[coupling]` table of a case.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingSection {}

impl Validate for CouplingSection {
    fn validate(&self, _prefix: &str, _problems: &mut Problems) {}
}
