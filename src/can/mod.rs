//! CAN side: the DBC codec and the candump log format (read and written). No sockets here; the
//! daemon owns those.

pub mod dbc;
pub mod log;
