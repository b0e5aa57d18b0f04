//! Helpers shared by the integration tests.
#![allow(dead_code)]

/// Prints a skip reason straight to stderr (bypassing the test harness's output capture, so it
/// shows in CI logs).
macro_rules! skip_note {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

use std::path::PathBuf;

/// The shared folder beside the repository (`../shared`), if present.
pub fn shared_dir() -> Option<PathBuf> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    root.is_dir().then(|| root.canonicalize().unwrap())
}

/// Returns the shared Fetch URDF path, or prints why a test is skipped.
pub fn shared_fetch_urdf(test: &str) -> Option<PathBuf> {
    match shared_dir() {
        Some(d) => {
            let p = d.join("robots/fetch/fetch.urdf");
            if p.is_file() {
                Some(p)
            } else {
                skip_note!("SKIP {test}: {} not found", p.display());
                None
            }
        }
        None => {
            skip_note!("SKIP {test}: ../shared (the project's shared data folder) is absent");
            None
        }
    }
}
