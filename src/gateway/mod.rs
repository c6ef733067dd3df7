//! The gateway: CAN frames in, friction frames out.
//!
//! [`pipeline::Pipeline`] is the whole path from a decoded frame to an encoded output frame,
//! driven only by the timestamps it is given. The daemon feeds it from a socket and the wall
//! clock of frame arrival; `replay` feeds it from a candump log and the log's timestamps. That
//! is what makes offline and live replay agree.

pub mod e2e;
pub mod integrity;
pub mod pipeline;

pub mod candump;
pub mod replay;

/// The project's own DBC (`dbc/frictiond.dbc`), built in so that `simulate --candump` and the
/// defaults work from any folder.
pub const PROJECT_DBC: &str = include_str!("../../dbc/frictiond.dbc");
