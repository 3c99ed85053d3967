//! Outputs: VTK particle files, histograms (CSV + PNG) and the broken-bond log. Files are
//! written under a temporary name and renamed, so they are complete or absent.

pub mod histogram;
pub mod plot;
pub mod vtk;

use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` through `path.tmp` + rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = std::io::BufWriter::new(std::fs::File::create(&tmp)?);
        f.write_all(bytes)?;
        f.flush()?;
    }
    std::fs::rename(&tmp, path)
}
