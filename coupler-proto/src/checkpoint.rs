//! Checkpoints: the state of every program of a run at the start of one coupled step, saved so
//! that `launcher resume CASE_DIR` continues the run to the same bytes as if it never stopped.
//!
//! A checkpoint of step n is a folder `<output>/checkpoints/step_<n, 8 digits>/` with one file
//! per program (`fluid.ckpt`, `solid.ckpt`, `launcher.ckpt`) and a `MANIFEST.toml` that the
//! launcher writes last, once both solvers have answered: a folder without a manifest, or whose
//! files do not match it, is incomplete and never resumed from.
//!
//! Each `.ckpt` file is a 48-byte header then a bincode 2 payload (serde, standard config):
//!
//! | offset | type | field |
//! |---|---|---|
//! | 0 | `[u8; 8]` | magic `FSI-CKPT` |
//! | 8 | u32 | format version ([`FORMAT_VERSION`]) |
//! | 12 | u32 | role ([`crate::messages::role`]; 0 for the launcher) |
//! | 16 | u64 | case hash ([`case_hash`]) |
//! | 24 | u64 | step n |
//! | 32 | u64 | payload length in bytes |
//! | 40 | u64 | FNV-1a 64 of the payload |
//!
//! Every field is little-endian. A file with another magic, format, role or case, a short
//! payload or a wrong checksum is refused with an error naming the file and the reason.

use crate::case::CaseOf;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The version of the checkpoint format: the header above and the payloads of the programs
/// of this workspace. A checkpoint of another version is refused.
pub const FORMAT_VERSION: u32 = 3;

/// The first bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"FSI-CKPT";

/// Bytes of the header.
pub const HEADER_LEN: usize = 48;

/// The role number of the launcher's own file.
pub const LAUNCHER_ROLE: u32 = 0;

/// The manifest's file name.
pub const MANIFEST: &str = "MANIFEST.toml";

/// Why a checkpoint cannot be written or used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is there but cannot be used.
    #[error("{path}: {reason}")]
    Refused {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

fn refused(path: &Path, reason: impl Into<String>) -> CheckpointError {
    CheckpointError::Refused {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// FNV-1a, 64 bits.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The hash of what a checkpoint depends on: the `[fluid]` and `[solid]` tables as written
/// (so every program of a run computes the same hash, whatever schema it reads them with: a
/// default written out is another case) and the physics of `[coupling]` (phases, dt rules,
/// CFL per phase, sub-step limit, gravity). The run's length, output and checkpoint cadence,
/// deadlines and programs' arguments may change between a run and its resume (to extend a
/// run, say); anything else may not.
pub fn case_hash<F, S>(case: &CaseOf<F, S>) -> u64 {
    #[derive(Serialize)]
    struct CouplingPhysics {
        fixed_steps: u64,
        fracture_from: u64,
        dt: Option<f64>,
        dt_max: Option<f64>,
        max_substeps: u64,
        cfl: Option<[f64; 2]>,
        gravity: [f64; 3],
    }
    #[derive(Serialize)]
    struct Physics {
        version: u32,
        fluid: Option<String>,
        solid: Option<String>,
        coupling: Option<CouplingPhysics>,
    }
    let text = |v: &Option<toml::Value>| {
        v.as_ref()
            .map(|v| toml::to_string(v).expect("a TOML table prints"))
    };
    let p = Physics {
        version: case.version,
        fluid: text(&case.written.fluid),
        solid: text(&case.written.solid),
        coupling: case.coupling.as_ref().map(|c| CouplingPhysics {
            fixed_steps: c.fixed_steps,
            fracture_from: c.fracture_from,
            dt: c.dt,
            dt_max: c.dt_max,
            max_substeps: c.max_substeps,
            cfl: c.cfl,
            gravity: c.gravity,
        }),
    };
    let bytes = bincode::serde::encode_to_vec(&p, bincode::config::standard())
        .expect("a case's sections serialise");
    fnv1a(&bytes)
}

/// The folder of the checkpoint of step `step` under `root` (`<output>/checkpoints`).
pub fn step_dir(root: &Path, step: u64) -> PathBuf {
    root.join(format!(
        "step_{step:0width$}",
        width = crate::files::STEP_DIGITS
    ))
}

/// The file of program `role` in a checkpoint folder.
pub fn file_of(dir: &Path, role: u32) -> PathBuf {
    let name = match role {
        LAUNCHER_ROLE => "launcher",
        r => crate::messages::role_name(r),
    };
    dir.join(format!("{name}.ckpt"))
}

/// Writes `state` as program `role`'s checkpoint of step `step` to `path`, atomically.
pub fn write<T: Serialize>(
    path: &Path,
    role: u32,
    case_hash: u64,
    step: u64,
    state: &T,
) -> Result<(), CheckpointError> {
    let payload = bincode::serde::encode_to_vec(state, bincode::config::standard())
        .map_err(|e| refused(path, format!("cannot encode the state: {e}")))?;
    let mut bytes = Vec::with_capacity(HEADER_LEN + payload.len());
    bytes.extend_from_slice(&MAGIC);
    bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    bytes.extend_from_slice(&role.to_le_bytes());
    bytes.extend_from_slice(&case_hash.to_le_bytes());
    bytes.extend_from_slice(&step.to_le_bytes());
    bytes.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    bytes.extend_from_slice(&fnv1a(&payload).to_le_bytes());
    bytes.extend_from_slice(&payload);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    crate::files::write_atomic(path, &bytes).map_err(io(path))
}

/// Reads program `role`'s checkpoint from `path`, refusing it unless it has this format, this
/// role, the case hash `case_hash`, and a payload that is whole. Returns (step, state).
pub fn read<T: DeserializeOwned>(
    path: &Path,
    role: u32,
    case_hash: u64,
) -> Result<(u64, T), CheckpointError> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    let step = check_header(path, &bytes, role, case_hash)?;
    let (state, used) =
        bincode::serde::decode_from_slice(&bytes[HEADER_LEN..], bincode::config::standard())
            .map_err(|e| refused(path, format!("the state does not decode: {e}")))?;
    if used != bytes.len() - HEADER_LEN {
        return Err(refused(path, "the state does not decode: trailing bytes"));
    }
    Ok((step, state))
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// Checks the header and the payload's length and checksum; returns the step.
fn check_header(
    path: &Path,
    bytes: &[u8],
    role: u32,
    case_hash: u64,
) -> Result<u64, CheckpointError> {
    if bytes.len() < HEADER_LEN || bytes[..8] != MAGIC {
        return Err(refused(
            path,
            "not a checkpoint file of this project (no FSI-CKPT header)",
        ));
    }
    let format = u32_at(bytes, 8);
    if format != FORMAT_VERSION {
        return Err(refused(
            path,
            format!(
                "checkpoint format version {format}, this build reads version {FORMAT_VERSION} only"
            ),
        ));
    }
    let r = u32_at(bytes, 12);
    if r != role {
        return Err(refused(
            path,
            format!("a checkpoint of role {r}, expected role {role}"),
        ));
    }
    let h = u64_at(bytes, 16);
    if h != case_hash {
        return Err(refused(
            path,
            format!(
                "a checkpoint of another case (case hash {h:016x}, this case is {case_hash:016x}): \
                 its [fluid], [solid] or the physics of [coupling] differ"
            ),
        ));
    }
    let len = u64_at(bytes, 32) as usize;
    if bytes.len() - HEADER_LEN != len {
        return Err(refused(
            path,
            format!(
                "corrupt or cut short: the header says {len} bytes of state, the file has {}",
                bytes.len() - HEADER_LEN
            ),
        ));
    }
    if fnv1a(&bytes[HEADER_LEN..]) != u64_at(bytes, 40) {
        return Err(refused(
            path,
            "corrupt: the state's checksum does not match",
        ));
    }
    Ok(u64_at(bytes, 24))
}

/// What the manifest of a complete checkpoint says.
#[derive(Debug, Clone, PartialEq)]
pub struct Manifest {
    /// The step the checkpoint resumes at.
    pub step: u64,
    /// t at that step.
    pub time: f64,
    /// The case hash.
    pub case_hash: u64,
    /// The files with their lengths and checksums.
    pub files: Vec<(String, u64, u64)>,
}

/// Writes the manifest of the checkpoint in `dir` over the files of `roles`, which must all be
/// there; the folder is then complete.
pub fn write_manifest(
    dir: &Path,
    step: u64,
    time: f64,
    case_hash: u64,
    roles: &[u32],
) -> Result<Manifest, CheckpointError> {
    let mut files = Vec::new();
    for &r in roles {
        let f = file_of(dir, r);
        let bytes = std::fs::read(&f).map_err(io(&f))?;
        let name = f
            .file_name()
            .expect("a file name")
            .to_string_lossy()
            .into_owned();
        files.push((name, bytes.len() as u64, fnv1a(&bytes)));
    }
    let m = Manifest {
        step,
        time,
        case_hash,
        files,
    };
    let mut s = format!(
        "# A complete checkpoint: `launcher resume CASE_DIR` continues from here.\n\
         format = {FORMAT_VERSION}\nprotocol = {}\nstep = {step}\ntime = {time:e}\n\
         case_hash = \"{case_hash:016x}\"\n",
        crate::messages::PROTOCOL_VERSION
    );
    for (name, len, sum) in &m.files {
        let _ = write!(
            s,
            "\n[[file]]\nname = \"{name}\"\nbytes = {len}\nfnv1a = \"{sum:016x}\"\n"
        );
    }
    let path = dir.join(MANIFEST);
    crate::files::write_atomic(&path, s.as_bytes()).map_err(io(&path))?;
    Ok(m)
}

/// The coupler protocols whose checkpoints this build resumes: version 5 added a message
/// (the markers again, `kind::MARKERS_AGAIN`) and left every state a checkpoint holds as it
/// was, so version 4's resume.
const RESUMED_PROTOCOLS: [u32; 2] = [4, crate::messages::PROTOCOL_VERSION];

/// Reads the manifest of the checkpoint in `dir` and checks that it is of this format and
/// protocol and case and that every file it names is there, whole.
pub fn verify(dir: &Path, case_hash: u64) -> Result<Manifest, CheckpointError> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct File {
        name: String,
        bytes: u64,
        fnv1a: String,
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Raw {
        format: u32,
        protocol: u32,
        step: u64,
        time: f64,
        case_hash: String,
        file: Vec<File>,
    }
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            refused(&path, "missing: the checkpoint was not completed")
        } else {
            io(&path)(e)
        }
    })?;
    let raw: Raw = toml::from_str(&text).map_err(|e| refused(&path, format!("unreadable: {e}")))?;
    if raw.format != FORMAT_VERSION {
        return Err(refused(
            &path,
            format!(
                "checkpoint format version {}, this build reads version {FORMAT_VERSION} only",
                raw.format
            ),
        ));
    }
    if !RESUMED_PROTOCOLS.contains(&raw.protocol) {
        return Err(refused(
            &path,
            format!(
                "written by programs of coupler protocol {}, these speak protocol {}",
                raw.protocol,
                crate::messages::PROTOCOL_VERSION
            ),
        ));
    }
    let h = u64::from_str_radix(&raw.case_hash, 16)
        .map_err(|_| refused(&path, format!("bad case_hash {:?}", raw.case_hash)))?;
    if h != case_hash {
        return Err(refused(
            &path,
            format!(
                "a checkpoint of another case (case hash {h:016x}, this case is {case_hash:016x}): \
                 its [fluid], [solid] or the physics of [coupling] differ"
            ),
        ));
    }
    let mut files = Vec::new();
    for f in raw.file {
        let p = dir.join(&f.name);
        let bytes = std::fs::read(&p).map_err(io(&p))?;
        let sum = fnv1a(&bytes);
        if bytes.len() as u64 != f.bytes || format!("{sum:016x}") != f.fnv1a {
            return Err(refused(
                &p,
                format!(
                    "does not match the manifest ({} bytes, fnv1a {sum:016x}; the manifest says \
                     {} bytes, {}): corrupt or replaced",
                    bytes.len(),
                    f.bytes,
                    f.fnv1a
                ),
            ));
        }
        files.push((f.name, f.bytes, sum));
    }
    Ok(Manifest {
        step: raw.step,
        time: raw.time,
        case_hash: h,
        files,
    })
}

/// The checkpoint folders under `root`, newest (highest step) first.
pub fn list(root: &Path) -> Vec<(u64, PathBuf)> {
    let mut v: Vec<(u64, PathBuf)> = std::fs::read_dir(root)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.strip_prefix("step_")?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect();
    v.sort_by_key(|e| std::cmp::Reverse(e.0));
    v
}

/// A checkpoint folder passed over, and why.
pub type Skipped = (PathBuf, String);

/// The newest complete checkpoint under `root` of the case `case_hash` (its folder and
/// manifest), with what was wrong with each newer one that was passed over.
pub fn latest(root: &Path, case_hash: u64) -> (Option<(PathBuf, Manifest)>, Vec<Skipped>) {
    let mut skipped = Vec::new();
    for (_, dir) in list(root) {
        match verify(&dir, case_hash) {
            Ok(m) => return (Some((dir, m)), skipped),
            Err(e) => skipped.push((dir, e.to_string())),
        }
    }
    (None, skipped)
}

/// Removes all but the newest `keep` complete checkpoints under `root` (incomplete folders
/// older than the newest complete one go too).
pub fn prune(root: &Path, case_hash: u64, keep: usize) {
    let mut complete = 0;
    for (_, dir) in list(root) {
        let ok = verify(&dir, case_hash).is_ok();
        if ok && complete < keep {
            complete += 1;
        } else if complete > 0 {
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::files::scratch;

    type State = (Vec<f64>, u64, String);

    #[test]
    fn a_state_reads_back_and_every_kind_of_bad_file_is_refused_by_name() {
        let d = scratch("rw");
        let f = d.join("solid.ckpt");
        let state = (
            vec![1.0f64, -2.5, f64::MIN_POSITIVE],
            7u64,
            String::from("log"),
        );
        write(&f, 2, 0xabc, 40, &state).unwrap();
        let (step, back): (u64, State) = read(&f, 2, 0xabc).unwrap();
        assert_eq!((step, &back), (40, &state));
        let msg = |r: Result<(u64, State), CheckpointError>| r.unwrap_err().to_string();
        let m = msg(read(&f, 2, 0xdef));
        assert!(
            m.contains("solid.ckpt") && m.contains("another case"),
            "{m}"
        );
        let m = msg(read(&f, 1, 0xabc));
        assert!(m.contains("role 2, expected role 1"), "{m}");
        let mut bytes = std::fs::read(&f).unwrap();
        bytes[8] = 9;
        std::fs::write(&f, &bytes).unwrap();
        let m = msg(read(&f, 2, 0xabc));
        assert!(m.contains("format version 9"), "{m}");
        bytes[8] = FORMAT_VERSION as u8;
        let last = bytes.len() - 1;
        bytes[last] ^= 1;
        std::fs::write(&f, &bytes).unwrap();
        let m = msg(read(&f, 2, 0xabc));
        assert!(m.contains("checksum"), "{m}");
        std::fs::write(&f, &bytes[..last]).unwrap();
        let m = msg(read(&f, 2, 0xabc));
        assert!(m.contains("cut short"), "{m}");
        std::fs::write(&f, b"hello").unwrap();
        let m = msg(read(&f, 2, 0xabc));
        assert!(m.contains("not a checkpoint"), "{m}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn only_a_complete_set_is_resumed_and_a_bad_newer_one_is_named() {
        let root = scratch("set");
        for step in [10, 20, 30] {
            let dir = step_dir(&root, step);
            write(&file_of(&dir, 1), 1, 5, step, &step).unwrap();
            write(&file_of(&dir, 2), 2, 5, step, &step).unwrap();
            if step != 30 {
                write_manifest(&dir, step, 0.5, 5, &[1, 2]).unwrap();
            }
        }
        // 30 has no manifest; 20's solid file is replaced after its manifest was written.
        write(&file_of(&step_dir(&root, 20), 2), 2, 5, 21, &21u64).unwrap();
        let (found, skipped) = latest(&root, 5);
        let (dir, m) = found.unwrap();
        assert_eq!((dir, m.step), (step_dir(&root, 10), 10));
        assert_eq!(skipped.len(), 2);
        assert!(skipped[0].1.contains("not completed"), "{}", skipped[0].1);
        assert!(
            skipped[1].1.contains("does not match the manifest"),
            "{}",
            skipped[1].1
        );
        // Another case finds nothing, and says why.
        // A manifest of protocol 4 (before the markers-again message) is resumed; one of a
        // protocol this build does not know is refused by name.
        let manifest = step_dir(&root, 10).join(MANIFEST);
        let text = std::fs::read_to_string(&manifest).unwrap();
        let now = format!("protocol = {}\n", crate::messages::PROTOCOL_VERSION);
        for (p, ok) in [(4, true), (3, false), (99, false)] {
            std::fs::write(&manifest, text.replace(&now, &format!("protocol = {p}\n"))).unwrap();
            match verify(&step_dir(&root, 10), 5) {
                Ok(m) => assert!(ok && m.step == 10, "protocol {p} resumed"),
                Err(e) => assert!(
                    !ok && e.to_string().contains(&format!("coupler protocol {p},")),
                    "protocol {p}: {e}"
                ),
            }
        }
        std::fs::write(&manifest, &text).unwrap();
        let (none, why) = latest(&root, 6);
        assert!(none.is_none() && why.len() == 3);
        assert!(why[1].1.contains("another case") && why[2].1.contains("another case"));
        prune(&root, 5, 1);
        assert_eq!(
            list(&root).len(),
            3,
            "nothing older than the newest complete one"
        );
        let _ = std::fs::remove_dir_all(&root);
    }
}
