//! frictiond: a CAN bus gateway that estimates the road friction coefficient μ in real time.
//!
//! - [`estimator`]: the pure core (the paper's hierarchical S-MHE + inverse tire model, and its
//!   traditional-MHE baseline). No I/O, no clock.
//! - [`sim`]: a truth simulator richer than the estimator's model, and the paper's scenarios.
//! - [`config`]: the TOML configuration.
//! - [`calibration_store`]: what calibration learnt, kept in the state directory.
//! - [`trace`]: the CSV formats of sensor samples and estimates.
//! - [`reproduce`]: the paper's tests, run with both methods.
//! - [`availability`]: how often the estimate is valid, how often wrongly, and the bounds' coverage.

pub mod availability;
pub mod calibration_store;
pub mod can;
pub mod config;
pub mod daemon;
pub mod estimator;
#[cfg(feature = "fuzzing")]
#[doc(hidden)]
pub mod fuzzing;
pub mod gateway;
pub mod plot;
pub mod reproduce;
pub mod sim;
pub mod trace;
pub mod uplink;
