//! The gateway: CAN frames in, friction frames out.
//!
//! [`pipeline::Pipeline`] is the whole path from a decoded frame to an encoded output frame,
//! driven only by the timestamps it is given. The daemon feeds it from a socket and the wall
//! clock of frame arrival; `replay` feeds it from a candump log and the log's timestamps. That
//! is what makes offline and live replay agree.

use std::sync::LazyLock;

use crate::can::dbc::Database;

pub mod e2e;
pub mod integrity;
pub mod pipeline;
pub mod replay;

/// The project's own DBC (`dbc/frictiond.dbc`), built in so that `simulate --candump` and the
/// defaults work from any folder.
pub const PROJECT_DBC: &str = include_str!("../../dbc/frictiond.dbc");

/// [`PROJECT_DBC`], parsed once.
pub fn project_database() -> &'static Database {
    static DATABASE: LazyLock<Database> = LazyLock::new(|| {
        // Built into the binary and parsed by a unit test, so it cannot fail at run time.
        Database::parse(PROJECT_DBC).expect("dbc/frictiond.dbc is a valid DBC")
    });
    &DATABASE
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_project_dbc_parses() {
        let db = super::project_database();
        assert!(db.message_by_name("FRICTION_ESTIMATE").is_some());
        assert!(db.message_by_name("VEHICLE_DYNAMICS").is_some());
    }
}
