//! `[fluid.ibm]`: immersed bodies and the multi-direct forcing; placeholder, filled by the
//! immersed-boundary issue.

use super::{Problems, Validate};
use serde::{Deserialize, Serialize};

/// The `[fluid.ibm]` table.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IbmSection {}

impl Validate for IbmSection {
    fn validate(&self, _prefix: &str, _problems: &mut Problems) {}
}
