//! `occufit serve`: the controller and the occupant as running components over TCP, and fit jobs
//! (docs/protocol.md is the contract).
//!
//! Layers: [`component`] (the stepping components' interface and shared state), [`stepper`]
//! (the stepping controller and occupant, built from a model file; with extension blocks
//! [`stepper_ext`]; combined 2.5D models [`stepper_combined`]),
//! [`protocol`] (messages and framing), [`session`] (one connection's state machine),
//! [`jobs`] (the fit-job queue), [`server`] (listener, threads, limits, shutdown).

pub mod component;
pub mod jobs;
pub mod protocol;
pub mod server;
pub mod session;
pub mod stepper;
pub mod stepper_combined;
pub mod stepper_ext;

pub use server::{ServeConfig, Server};
