//! Run outputs (design.md section 3): VTU fields and their PVD series, energy.csv,
//! summary.json and energy.png. Every file is written whole: to a temporary name, then renamed,
//! so an interrupted run leaves only complete files.

pub mod checkpoint;
pub mod energy;
pub mod fields;
pub mod plot;
pub mod summary;
pub mod vtu;

use std::io;
use std::path::Path;

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".partial");
    std::fs::write(&tmp, bytes)?;
    std::fs::rename(&tmp, path)
}
