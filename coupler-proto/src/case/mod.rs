//! The case file (`CASE_DIR/case.toml`): serde types and validation.
//!
//! A case has a `version = 1` line and one table per part of the physics it uses:
//! `[fluid]`, `[solid]`, `[coupling]`, `[run]`. A fluid-only case has no `[solid]` table; a
//! solid-only case has no `[fluid]` table. Unknown keys are errors (`deny_unknown_fields`).
//!
//! Loading is two stages: [`Case::load`] parses (serde and TOML report the line and the key) and
//! then calls [`Validate::validate`] on every section, which collects *all* problems into one
//! [`CaseError::Invalid`] so a user fixes a case in one pass.

pub mod coupling;
pub mod fluid;
pub mod ibm;
pub mod run;
pub mod solid;

use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The case file name inside a case directory.
pub const CASE_FILE: &str = "case.toml";

/// The only schema version this build understands.
pub const SCHEMA_VERSION: u32 = 1;

/// One problem found in a case: which key, what value, what was expected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Dotted path of the key, e.g. `fluid.grid.n`.
    pub key: String,
    /// The offending value as written (or as understood).
    pub value: String,
    /// What would have been accepted.
    pub expected: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} = {}: expected {}",
            self.key, self.value, self.expected
        )
    }
}

/// A list of problems, filled by the `validate` functions of each section.
#[derive(Debug, Default, Clone)]
pub struct Problems(pub Vec<Problem>);

impl Problems {
    /// Records a problem unless `ok` holds. Returns `ok`, so that dependent checks can be skipped.
    pub fn check(
        &mut self,
        ok: bool,
        key: impl Into<String>,
        value: impl fmt::Debug,
        expected: impl Into<String>,
    ) -> bool {
        if !ok {
            self.push(key, format!("{value:?}"), expected);
        }
        ok
    }

    /// Records a problem unconditionally.
    pub fn push(
        &mut self,
        key: impl Into<String>,
        value: impl Into<String>,
        expected: impl Into<String>,
    ) {
        self.0.push(Problem {
            key: key.into(),
            value: value.into(),
            expected: expected.into(),
        });
    }

    /// Checks that `value` is finite and strictly positive.
    pub fn positive(&mut self, key: impl Into<String>, value: f64) -> bool {
        self.check(
            value.is_finite() && value > 0.0,
            key,
            value,
            "a finite number > 0",
        )
    }

    /// Checks that `value` is finite and >= 0.
    pub fn non_negative(&mut self, key: impl Into<String>, value: f64) -> bool {
        self.check(
            value.is_finite() && value >= 0.0,
            key,
            value,
            "a finite number >= 0",
        )
    }

    /// Checks `lo <= value <= hi` (and finite).
    pub fn in_range(&mut self, key: impl Into<String>, value: f64, lo: f64, hi: f64) -> bool {
        self.check(
            value.is_finite() && value >= lo && value <= hi,
            key,
            value,
            format!("a number in [{lo}, {hi}]"),
        )
    }

    /// True when no problem was recorded.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// A section of the case that can check itself. `prefix` is the dotted path of the section
/// (`"fluid"`, `"solid"`), to be put in front of every key reported.
pub trait Validate {
    /// Appends every problem of this section to `problems`.
    fn validate(&self, prefix: &str, problems: &mut Problems);
}

/// Why a case could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum CaseError {
    /// The case file could not be read.
    #[error("cannot read case file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (unknown key, wrong type).
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// TOML/serde's message, which names the line and the key.
        message: String,
    },
    /// The file parsed but some values are wrong. Every problem is listed.
    #[error("{path}: {} problem(s):\n{}", problems.len(), problems.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// All problems found.
        problems: Vec<Problem>,
    },
}

/// A whole case file. Each program reads the sections it needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Schema version; must be [`SCHEMA_VERSION`].
    pub version: u32,
    /// A one-line description shown in logs.
    #[serde(default)]
    pub description: String,
    /// The flow, if the case has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<fluid::FluidSection>,
    /// The peridynamic solid, if the case has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid: Option<solid::SolidSection>,
    /// How the two are coupled (only in coupled cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupling: Option<coupling::CouplingSection>,
    /// Run length, output cadence and checks common to all programs.
    #[serde(default)]
    pub run: run::RunSection,
}

impl Case {
    /// Reads `dir/case.toml` (or `dir` itself if it is a file), parses and validates it.
    pub fn load(dir: impl AsRef<Path>) -> Result<Case, CaseError> {
        let dir = dir.as_ref();
        let path = if dir.is_dir() {
            dir.join(CASE_FILE)
        } else {
            dir.to_path_buf()
        };
        let text = std::fs::read_to_string(&path).map_err(|source| CaseError::Io {
            path: path.clone(),
            source,
        })?;
        Case::from_toml_str(&text, &path)
    }

    /// Reads and parses `dir/case.toml` (or `dir` itself if it is a file) without validating
    /// it, so that a caller (the launcher) can add its own problems to [`Validate::validate`]'s
    /// and list them all at once. Returns the case and the file's path.
    pub fn load_unvalidated(dir: impl AsRef<Path>) -> Result<(Case, PathBuf), CaseError> {
        let dir = dir.as_ref();
        let path = if dir.is_dir() {
            dir.join(CASE_FILE)
        } else {
            dir.to_path_buf()
        };
        let text = std::fs::read_to_string(&path).map_err(|source| CaseError::Io {
            path: path.clone(),
            source,
        })?;
        let case = toml::from_str(&text).map_err(|e| CaseError::Parse {
            path: path.clone(),
            message: e.to_string(),
        })?;
        Ok((case, path))
    }

    /// What the fluid returns to a coupled solid: `[fluid.ibm] load`, its default when the
    /// case leaves it out.
    pub fn load_rule(&self) -> ibm::LoadRule {
        self.fluid
            .as_ref()
            .and_then(|f| f.ibm.as_ref())
            .map(|i| i.load)
            .unwrap_or_default()
    }

    /// Parses and validates a case from TOML text; `path` is only used in messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Case, CaseError> {
        let case: Case = toml::from_str(text).map_err(|e| CaseError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut problems = Problems::default();
        case.validate("", &mut problems);
        if problems.is_empty() {
            Ok(case)
        } else {
            Err(CaseError::Invalid {
                path: path.to_path_buf(),
                problems: problems.0,
            })
        }
    }

    /// The case as TOML, defaults filled in (for `print-config`): a contact switch left out
    /// is written as the value it takes (see `SolidSection::contact_on`).
    pub fn to_toml_string(&self) -> String {
        let mut case = self.clone();
        if let Some(s) = case.solid.as_mut() {
            s.contact.enabled = Some(s.contact_on());
        }
        toml::to_string_pretty(&case).expect("a Case always serialises")
    }
}

impl Validate for Case {
    fn validate(&self, _prefix: &str, problems: &mut Problems) {
        problems.check(
            self.version == SCHEMA_VERSION,
            "version",
            self.version,
            format!("{SCHEMA_VERSION}"),
        );
        if self.fluid.is_none() && self.solid.is_none() {
            problems.push(
                "fluid / solid",
                "both absent",
                "at least one of the tables [fluid] and [solid]",
            );
        }
        if let Some(f) = &self.fluid {
            f.validate("fluid", problems);
        }
        if let Some(s) = &self.solid {
            s.validate("solid", problems);
        }
        if let Some(c) = &self.coupling {
            c.validate("coupling", problems);
            if self.fluid.is_none() || self.solid.is_none() {
                problems.push(
                    "coupling",
                    "present",
                    "both [fluid] and [solid] tables in a coupled case",
                );
            } else {
                coupling::check_facts(c, &coupling::facts_of(self), problems);
                coupling::check_sections(self, problems);
            }
        }
        self.run.validate("run", problems);
    }
}

/// Joins a section prefix and a key: `key("fluid", "grid.n") == "fluid.grid.n"`.
pub fn key(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}
