//! Argument structures and thin drivers of each subcommand. Each file owns one subcommand; the
//! work itself lives in the library modules.

pub mod check;
pub mod compare;
pub mod corridor;
pub mod defaults;
pub mod fit;
pub mod flags;
pub mod fmu;
pub mod import;
pub mod model;
pub mod progress;
pub mod rate;
pub mod report;
pub mod serve;
pub mod simulate;
pub mod types;

use crate::error::{Error, Result};
use std::path::Path;

/// Write `text` to `path` atomically, or to standard output when `path` is `None`.
pub fn emit(path: Option<&Path>, text: &str) -> Result<()> {
    match path {
        Some(p) => crate::io::write_atomic(p, text.as_bytes()),
        None => {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            out.write_all(text.as_bytes()).map_err(|e| Error::io("<stdout>", e))?;
            Ok(())
        }
    }
}
