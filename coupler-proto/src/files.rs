//! Files every program of a run writes the same way: atomically (a reader sees the whole file
//! or the previous one, never half of one), and `.pvd` collections that ParaView opens as a
//! time series.
//!
//! One definition here serves the fluid, the solid, the launcher and the test fakes, so that
//! the naming (`<name>_<step, 8 digits>.<ext>`) and the failure behaviour are the same for all.

use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Digits of the step number in output file names (`fluid_00000120.vti`, `solid_00000120.vtp`).
pub const STEP_DIGITS: usize = 8;

/// The file name of step `step` of the series `name` with extension `ext`.
pub fn step_file_name(name: &str, step: u64, ext: &str) -> String {
    format!("{name}_{step:0width$}.{ext}", width = STEP_DIGITS)
}

/// The temporary name `write_atomic` writes before the rename: `<file>.tmp` beside it.
pub fn temporary_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Writes `bytes` to `path` through a temporary file beside it, flushed to disk, then renamed
/// over `path`. On any failure (a full disk, say) the temporary file is removed and `path` is
/// left as it was.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temporary_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        drop(f);
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A `.pvd` collection `<dir>/<name>.pvd`: the files of a series with their times, rewritten
/// atomically after each new file. Its entries are part of a checkpoint, so that a resumed
/// run's collection lists the files of both halves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PvdSeries {
    dir: PathBuf,
    name: String,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// An empty series `<dir>/<name>.pvd`.
    pub fn new(dir: &Path, name: &str) -> PvdSeries {
        PvdSeries {
            dir: dir.to_path_buf(),
            name: name.to_string(),
            entries: Vec::new(),
        }
    }

    /// The path of the data file of `step` (extension `ext`).
    pub fn file_path(&self, step: u64, ext: &str) -> PathBuf {
        self.dir.join(step_file_name(&self.name, step, ext))
    }

    /// The `.pvd` path.
    pub fn pvd_path(&self) -> PathBuf {
        self.dir.join(format!("{}.pvd", self.name))
    }

    /// The listed files, with their times, in the order written.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    /// The entries of another series of the same files (from a checkpoint), keeping this
    /// series' folder.
    pub fn set_entries(&mut self, entries: Vec<(f64, String)>) {
        self.entries = entries;
    }

    /// Writes `bytes` as the data file of `step` at time `time`, then rewrites the `.pvd`.
    /// Returns the data file's path.
    pub fn write(
        &mut self,
        step: u64,
        time: f64,
        ext: &str,
        bytes: &[u8],
    ) -> std::io::Result<PathBuf> {
        let path = self.file_path(step, ext);
        write_atomic(&path, bytes)?;
        let file = step_file_name(&self.name, step, ext);
        self.entries.retain(|(_, f)| *f != file);
        self.entries.push((time, file));
        write_atomic(&self.pvd_path(), self.pvd_text().as_bytes())?;
        Ok(path)
    }

    /// The text of the `.pvd` file.
    pub fn pvd_text(&self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" \
             byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, f) in &self.entries {
            let _ = writeln!(
                s,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        s
    }
}

/// A fresh, empty scratch folder for this crate's unit tests.
#[cfg(test)]
pub(crate) fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fsi-proto-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_write_leaves_the_old_file_and_no_temporary() {
        let d = scratch("fail");
        let f = d.join("a.csv");
        write_atomic(&f, b"old\n").unwrap();
        // A directory where the temporary file would go makes the create fail.
        std::fs::create_dir_all(temporary_path(&f).join("x")).unwrap();
        assert!(write_atomic(&f, b"new\n").is_err());
        assert_eq!(std::fs::read(&f).unwrap(), b"old\n");
        std::fs::remove_dir_all(temporary_path(&f)).unwrap();
        write_atomic(&f, b"new\n").unwrap();
        assert_eq!(std::fs::read(&f).unwrap(), b"new\n");
        assert!(!temporary_path(&f).exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_series_lists_each_step_once_in_order() {
        let d = scratch("pvd");
        let mut s = PvdSeries::new(&d, "fluid");
        s.write(0, 0.0, "vti", b"a").unwrap();
        s.write(8, 0.5, "vti", b"b").unwrap();
        // A resumed run writes step 8 again: listed once.
        s.write(8, 0.5, "vti", b"b").unwrap();
        let text = std::fs::read_to_string(s.pvd_path()).unwrap();
        assert_eq!(text.matches("fluid_00000008.vti").count(), 1);
        assert!(text.find("fluid_00000000.vti").unwrap() < text.find("fluid_00000008").unwrap());
        assert_eq!(std::fs::read(d.join("fluid_00000008.vti")).unwrap(), b"b");
        let _ = std::fs::remove_dir_all(&d);
    }
}
