//! The case file (`CASE_DIR/case.toml`): serde types and validation.
//!
//! A case has a `version = 1` line and one table per part of the physics it uses:
//! `[fluid]`, `[solid]`, `[coupling]`, `[run]`. A fluid-only case has no `[solid]` table; a
//! solid-only case has no `[fluid]` table. Unknown keys are errors (`deny_unknown_fields`).
//!
//! Loading is two stages: [`CaseOf::load`] parses (serde and TOML report the line and the key) and
//! then calls [`Validate::validate`] on every section, which collects *all* problems into one
//! [`CaseError::Invalid`] so a user fixes a case in one pass.

pub mod coupling;
pub mod run;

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

    /// Writes out, before `print-config` prints the section, a value that is left out to mean
    /// a default that depends on other keys (the solid's contact switch). Nothing by default.
    fn fill_printed(&mut self) {}
}

/// A section another program owns, read as the TOML table it is: its program checks it
/// (`PROGRAM check CASE_DIR`), so here it has nothing to check.
impl Validate for toml::Table {
    fn validate(&self, _prefix: &str, _problems: &mut Problems) {}
}

/// The case as the launcher reads it: `[coupling]` and `[run]` by their schema, `[fluid]` and
/// `[solid]` as the tables their programs check.
pub type RawCase = CaseOf<toml::Table, toml::Table>;

/// The `[fluid]` and `[solid]` tables as written, whatever schema a program reads them with:
/// the case hash covers these, so that every program of a run computes the same hash.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Written {
    /// `[fluid]` as written.
    pub fluid: Option<toml::Value>,
    /// `[solid]` as written.
    pub solid: Option<toml::Value>,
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

/// A whole case file. Each program reads the sections it needs with its own schema (`F` for
/// `[fluid]`, `S` for `[solid]`); a section it does not own it reads as a `toml::Table` and
/// leaves to its program ([`RawCase`], [`FluidCase`]). [`Case`] reads both sections by this
/// crate's schemas.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(
    deny_unknown_fields,
    bound(
        serialize = "F: Serialize, S: Serialize",
        deserialize = "F: Deserialize<'de>, S: Deserialize<'de>"
    )
)]
pub struct CaseOf<F, S> {
    /// Schema version; must be [`SCHEMA_VERSION`].
    pub version: u32,
    /// A one-line description shown in logs.
    #[serde(default)]
    pub description: String,
    /// The flow, if the case has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<F>,
    /// The peridynamic solid, if the case has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solid: Option<S>,
    /// How the two are coupled (only in coupled cases).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupling: Option<coupling::CouplingSection>,
    /// Run length, output cadence and checks common to all programs.
    #[serde(default)]
    pub run: run::RunSection,
    /// The `[fluid]` and `[solid]` tables as written (for the case hash).
    #[serde(skip)]
    pub written: Written,
}

fn case_path(dir: &Path) -> PathBuf {
    if dir.is_dir() {
        dir.join(CASE_FILE)
    } else {
        dir.to_path_buf()
    }
}

impl<F, S> CaseOf<F, S>
where
    F: serde::de::DeserializeOwned + Validate,
    S: serde::de::DeserializeOwned + Validate,
{
    /// Reads `dir/case.toml` (or `dir` itself if it is a file), parses and validates it.
    pub fn load(dir: impl AsRef<Path>) -> Result<Self, CaseError> {
        let path = case_path(dir.as_ref());
        let text = std::fs::read_to_string(&path).map_err(|source| CaseError::Io {
            path: path.clone(),
            source,
        })?;
        Self::from_toml_str(&text, &path)
    }

    /// Reads and parses `dir/case.toml` (or `dir` itself if it is a file) without validating
    /// it, so that a caller (the launcher) can add its own problems to [`Validate::validate`]'s
    /// and list them all at once. Returns the case and the file's path.
    pub fn load_unvalidated(dir: impl AsRef<Path>) -> Result<(Self, PathBuf), CaseError> {
        let path = case_path(dir.as_ref());
        let text = std::fs::read_to_string(&path).map_err(|source| CaseError::Io {
            path: path.clone(),
            source,
        })?;
        let case = Self::parse(&text, &path)?;
        Ok((case, path))
    }

    fn parse(text: &str, path: &Path) -> Result<Self, CaseError> {
        let bad = |e: toml::de::Error| CaseError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let mut case: Self = toml::from_str(text).map_err(bad)?;
        let table: toml::Table = toml::from_str(text).map_err(bad)?;
        case.written = Written {
            fluid: table.get("fluid").cloned(),
            solid: table.get("solid").cloned(),
        };
        Ok(case)
    }

    /// Parses and validates a case from TOML text; `path` is only used in messages.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self, CaseError> {
        let case = Self::parse(text, path)?;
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
}

impl<F, S> CaseOf<F, S>
where
    F: Serialize + Validate + Clone,
    S: Serialize + Validate + Clone,
{
    /// The case as TOML, defaults filled in (for `print-config`): a value left out to mean a
    /// default that depends on other keys is written as the value it takes
    /// ([`Validate::fill_printed`]).
    pub fn to_toml_string(&self) -> String {
        let mut case = self.clone();
        if let Some(f) = case.fluid.as_mut() {
            f.fill_printed();
        }
        if let Some(s) = case.solid.as_mut() {
            s.fill_printed();
        }
        toml::to_string_pretty(&case).expect("a Case always serialises")
    }
}

impl<F, S> CaseOf<F, S> {
    /// The same case with other `[fluid]` and `[solid]` sections (the tables as written stay).
    fn with_sections<F2, S2>(&self, fluid: Option<F2>, solid: Option<S2>) -> CaseOf<F2, S2> {
        CaseOf {
            version: self.version,
            description: self.description.clone(),
            fluid,
            solid,
            coupling: self.coupling.clone(),
            run: self.run.clone(),
            written: self.written.clone(),
        }
    }
}

fn unread(v: &Option<toml::Value>) -> Option<toml::Table> {
    v.as_ref().and_then(|v| v.as_table().cloned())
}

impl<F: Clone, S> CaseOf<F, S> {
    /// The same case with its `[solid]` table as written, unread (what the fluid program
    /// reads): for a driver that holds both solvers in one process.
    pub fn solid_unread(&self) -> CaseOf<F, toml::Table> {
        self.with_sections(self.fluid.clone(), unread(&self.written.solid))
    }
}

impl<F, S: Clone> CaseOf<F, S> {
    /// The same case with its `[fluid]` table as written, unread (what the solid program
    /// reads): for a driver that holds both solvers in one process.
    pub fn fluid_unread(&self) -> CaseOf<toml::Table, S> {
        self.with_sections(unread(&self.written.fluid), self.solid.clone())
    }
}

/// The case's own checks and each section's that this program reads by schema. The checks
/// across sections are the launcher's, from each program's facts (`crate::facts`).
impl<F: Validate, S: Validate> Validate for CaseOf<F, S> {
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
            }
        }
        self.run.validate("run", problems);
    }
}

/// Checks one section alone (a program's `check --facts`: the launcher checks the rest):
/// `Err` lists every problem of it.
pub fn validate_section<T: Validate>(t: &T, prefix: &str, path: &Path) -> Result<(), CaseError> {
    let mut p = Problems::default();
    t.validate(prefix, &mut p);
    if p.is_empty() {
        Ok(())
    } else {
        Err(CaseError::Invalid {
            path: path.to_path_buf(),
            problems: p.0,
        })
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
