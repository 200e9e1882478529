//! Tests only: where the shared reference data folder is. Owns finding it; knows nothing else.
//!
//! The folder is `$MOTIONLAB_SHARED`, else `shared/` beside the workspace (`../shared` of the
//! repository root). A test that needs it fails, naming both places, when it is not there:
//! none passes without the data it checks.

use std::path::{Path, PathBuf};

/// The shared folder's path, not checked.
pub fn shared_dir() -> PathBuf {
    std::env::var_os("MOTIONLAB_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
}

/// The shared folder; panics when it is missing.
pub fn shared() -> PathBuf {
    let dir = shared_dir();
    if !dir.is_dir() {
        missing(&dir);
    }
    dir
}

/// A path inside the shared folder (`data/...`, `design/...`); panics when it does not exist.
pub fn shared_path(rel: impl AsRef<Path>) -> PathBuf {
    let p = shared_dir().join(rel);
    if !p.exists() {
        missing(&p);
    }
    p
}

fn missing(p: &Path) -> ! {
    panic!(
        "this test needs the shared reference data, but {} does not exist: set MOTIONLAB_SHARED to the shared folder or put it at shared/ beside the workspace",
        p.display()
    )
}
