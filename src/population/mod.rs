//! Population statistics of trials: pointwise corridors ([`corridor`]) and arc-length corridors
//! after ARCGen ([`arcgen`]).

pub mod arcgen;
pub mod combined;
pub mod corridor;
pub mod defaults;
pub mod types;
