//! occufit: identify how vehicle occupants hold themselves up during braking and lane changes.
//!
//! Modules import one way, in the order the data flows (docs/architecture.md):
//! [`error`], [`io`], [`observe`], [`workers`] at the bottom; [`signal`] (plane, pulse, onset); [`data`],
//! [`modelfile`] and [`rating`] above it; the plant ([`model`]) and the controller ([`control`])
//! apart, meeting in [`sim`]; then [`fit`], [`population`], [`report`]; the CLI ([`cli`]) thin
//! on top, and beside it the Python module (`python`, cargo feature `python`).

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod cli;
pub mod compare;
pub mod control;
pub mod data;
pub mod error;
pub mod fit;
pub mod fmu;
pub mod import;
pub mod io;
pub mod model;
pub mod modelfile;
pub mod observe;
pub mod population;
#[cfg(feature = "python")]
pub mod python;
pub mod rating;
pub mod report;
pub mod serve;
pub mod signal;
pub mod sim;
pub mod workers;

pub use error::{Diagnostic, Error, Result};
