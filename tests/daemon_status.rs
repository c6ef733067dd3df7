//! What `systemctl status frictiond` shows: the daemon's `STATUS=` line, read from a unix
//! datagram socket that stands in for systemd's `$NOTIFY_SOCKET` (sd-notify writes there).
//!
//! This binary holds one test only: it sets `NOTIFY_SOCKET` for the whole process, which is
//! sound only while no other thread reads the environment.

use std::os::unix::net::UnixDatagram;
use std::path::Path;

use frictiond::can::dbc::Database;
use frictiond::config::Config;
use frictiond::daemon::Daemon;
use frictiond::gateway::pipeline::Pipeline;
use socketcan::{CanFrame, EmbeddedFrame, StandardId};

/// VW MQB's inputs with their qualifiers, without the checksum checks (the frames below are
/// made by hand).
const CONFIG: &str = r#"
[inputs.speed]
message = "ESP_21"
signals = ["ESP_v_Signal"]
[inputs.steering_wheel_angle]
message = "LWI_01"
signals = ["LWI_Lenkradwinkel"]
sign_signal = "LWI_VZ_Lenkradwinkel"
[inputs.yaw_rate]
message = "ESP_02"
signals = ["ESP_Gierrate"]
sign_signal = "ESP_VZ_Gierrate"
qualifier = "ESP_QBit_Gierrate"
qualifier_valid = 0
[inputs.lateral_acceleration]
message = "ESP_02"
signals = ["ESP_Querbeschleunigung"]
qualifier = "ESP_QBit_Querb"
qualifier_valid = 0
[output]
message = "FRICTION_ESTIMATE"
id = 0x3A0
"#;

#[test]
fn the_status_line_says_mu_why_not_valid_frames_and_rejections_once_a_second() {
    let dir = tempfile::tempdir().unwrap();
    let socket_path = dir.path().join("notify");
    let systemd = UnixDatagram::bind(&socket_path).unwrap();
    systemd.set_nonblocking(true).unwrap();
    // SAFETY: the only test of this binary, and nothing else runs yet.
    unsafe { std::env::set_var("NOTIFY_SOCKET", &socket_path) };

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let db = Database::load(&root.join("dbc/vw_mqb.dbc")).unwrap();
    let output = Database::load(&root.join("dbc/frictiond.dbc")).unwrap();
    let config = Config::parse(CONFIG).unwrap();
    let mut daemon = Daemon::new(
        "vcan-unopened",
        Pipeline::new(&config, db, Some(&output)).unwrap(),
    );
    // ESP_02 (0x101) with ESP_QBit_Querb (bit 14) set: a substitute lateral acceleration.
    let mut esp_02 = [0u8; 8];
    esp_02[1] = 0x40;
    let frame = CanFrame::new(StandardId::new(0x101).unwrap(), &esp_02).unwrap();
    daemon.on_frame(frame);
    daemon.on_frame(frame);
    // The first tick is the first output period: FRICTION_ESTIMATE and FRICTION_BOUNDS are
    // due, and both are dropped (no socket).
    daemon.on_tick();

    let mut buf = [0u8; 512];
    let n = systemd.recv(&mut buf).expect("a status datagram");
    let text = std::str::from_utf8(&buf[..n]).unwrap();
    assert_eq!(
        text,
        "STATUS=μ none, not valid: input stale | frames in 2, out 0 | rejected 2 \
         (lateral_acceleration disqualified 2) | send dropped 2\n"
    );
    // The next tick comes 10 ms later: too soon for another line.
    daemon.on_tick();
    assert_eq!(
        systemd.recv(&mut buf).unwrap_err().kind(),
        std::io::ErrorKind::WouldBlock
    );
}
