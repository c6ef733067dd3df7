//! Empty inputs are user mistakes: each gets an error that names the file, not "0 frames".

mod support;

use support::{frictiond, temp_dir};

fn failure(args: &[&std::ffi::OsStr]) -> String {
    let o = frictiond().args(args).output().unwrap();
    assert!(
        !o.status.success(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8(o.stderr).unwrap()
}

#[test]
fn decode_refuses_an_empty_dbc_and_one_without_messages() {
    let dir = temp_dir();
    let log = dir.path().join("x.log");
    std::fs::write(&log, "(0.000000) can0 101#0000000000000000\n").unwrap();
    for (name, text, why) in [
        ("empty.dbc", "", "the file is empty"),
        (
            "none.dbc",
            "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n",
            "no message is defined (no BO_ line): is this the right DBC?",
        ),
    ] {
        let dbc = dir.path().join(name);
        std::fs::write(&dbc, text).unwrap();
        let err = failure(&[
            "decode".as_ref(),
            "--dbc".as_ref(),
            dbc.as_os_str(),
            log.as_os_str(),
        ]);
        assert_eq!(
            err.trim_end(),
            format!("frictiond: {}: {why}", dbc.display()),
            "{err}"
        );
    }
}

#[test]
fn the_gateway_refuses_a_dbc_without_messages() {
    let dir = temp_dir();
    let dbc = dir.path().join("none.dbc");
    std::fs::write(&dbc, "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n").unwrap();
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        "[can]\ninterface = \"vcan0\"\ndbc = \"none.dbc\"\n",
    )
    .unwrap();
    let err = failure(&["check".as_ref(), "--config".as_ref(), config.as_os_str()]);
    assert!(
        err.contains(&format!("{}: no message is defined", dbc.display())),
        "{err}"
    );
}

#[test]
fn estimate_refuses_a_csv_without_samples() {
    let dir = temp_dir();
    let out = dir.path().join("est.csv");
    for (name, text) in [
        ("empty.csv", ""),
        ("header.csv", "t,speed,steer,yaw_rate,ay,ax\n"),
    ] {
        let csv = dir.path().join(name);
        std::fs::write(&csv, text).unwrap();
        let err = failure(&[
            "estimate".as_ref(),
            csv.as_os_str(),
            "--csv".as_ref(),
            out.as_os_str(),
        ]);
        assert_eq!(
            err.trim_end(),
            format!(
                "frictiond: {}: no samples (the file is empty or has only a header)",
                csv.display()
            ),
            "{err}"
        );
    }
}
