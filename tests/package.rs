//! The Debian package's layout, checked without building it: Cargo.toml's
//! `[package.metadata.deb]` against the repository. The installed config is the example of the
//! project DBC on can0 and works with the DBC installed beside it; every asset exists; nothing
//! is installed where systemd-networkd would act on it. tests/vcan.rs installs the built
//! package in the VM (dpkg -i, the unit under systemd on a bus, dpkg --purge).

mod support;

use std::path::Path;

use support::{frictiond, temp_dir};

/// `[package.metadata.deb]` of Cargo.toml.
fn deb_metadata() -> toml::Table {
    let manifest: toml::Table = std::fs::read_to_string("Cargo.toml")
        .unwrap()
        .parse()
        .unwrap();
    manifest["package"]["metadata"]["deb"]
        .as_table()
        .expect("Cargo.toml has [package.metadata.deb]")
        .clone()
}

/// (source, destination) of each asset, destinations made absolute.
fn assets() -> Vec<(String, String)> {
    deb_metadata()["assets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            let a = a.as_array().expect("assets are [source, dest, mode]");
            (
                a[0].as_str().unwrap().to_string(),
                format!("/{}", a[1].as_str().unwrap()),
            )
        })
        .collect()
}

/// Where `source` is installed, the file name added when the destination is a folder.
fn installed_as(source: &str) -> String {
    let (_, dest) = assets()
        .into_iter()
        .find(|(s, _)| s == source)
        .unwrap_or_else(|| panic!("{source} is not an asset"));
    if dest.ends_with('/') {
        format!(
            "{dest}{}",
            Path::new(source).file_name().unwrap().to_string_lossy()
        )
    } else {
        dest
    }
}

#[test]
fn the_installed_config_is_the_example_on_can0_with_its_dbc_beside_it() {
    assert_eq!(
        installed_as("debian/frictiond.toml"),
        "/etc/frictiond/frictiond.toml"
    );
    assert_eq!(
        installed_as("dbc/frictiond.dbc"),
        "/etc/frictiond/frictiond.dbc"
    );
    // The same mapping as examples/frictiond.toml (which the tests and `demo` use), so the two
    // cannot drift apart: only the header comment and the [can] lines differ.
    let example = std::fs::read_to_string("examples/frictiond.toml").unwrap();
    let packaged = std::fs::read_to_string("debian/frictiond.toml").unwrap();
    let body = packaged
        .split_once("\n# frictiond on a vehicle")
        .map(|(_, rest)| format!("# frictiond on a vehicle{rest}"))
        .expect("the example's text follows the header");
    assert_eq!(
        body,
        example
            .replace("interface = \"vcan0\"", "interface = \"can0\"")
            .replace("dbc = \"../dbc/frictiond.dbc\"", "dbc = \"frictiond.dbc\"")
    );
    // The shipped unit reads it where it is installed.
    let unit = std::fs::read_to_string("systemd/frictiond.service").unwrap();
    assert!(
        unit.contains(
            "\nExecStart=/usr/bin/frictiond run --config /etc/frictiond/frictiond.toml\n"
        ),
        "{unit}"
    );
    assert!(unit.contains("BindsTo=sys-subsystem-net-devices-can0.device"));

    // Laid out as installed, `frictiond check` accepts it: its DBC path holds.
    let etc = temp_dir();
    std::fs::copy("debian/frictiond.toml", etc.path().join("frictiond.toml")).unwrap();
    std::fs::copy("dbc/frictiond.dbc", etc.path().join("frictiond.dbc")).unwrap();
    let check = || {
        frictiond()
            .arg("check")
            .arg("--config")
            .arg(etc.path().join("frictiond.toml"))
            .output()
            .unwrap()
    };
    let o = check();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Without the DBC beside it, it says which file is missing (so the check above used it).
    std::fs::remove_file(etc.path().join("frictiond.dbc")).unwrap();
    let o = check();
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("frictiond.dbc"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn every_asset_exists_and_none_reconfigures_the_bus_on_install() {
    for (source, dest) in assets() {
        if source.starts_with("target/") {
            continue; // built by cargo deb
        }
        if source.contains('*') {
            let (folder, pattern) = source.rsplit_once('/').unwrap();
            let suffix = pattern.trim_start_matches('*');
            let matched = std::fs::read_dir(folder)
                .unwrap()
                .flatten()
                .filter(|e| e.file_name().to_string_lossy().ends_with(suffix))
                .count();
            assert!(matched > 0, "{source} matches nothing");
        } else {
            assert!(Path::new(&source).is_file(), "{source} is missing");
        }
        // systemd-networkd reads .network/.netdev files from these: an installed 80-can0.network
        // would set can0's bitrate on any box that runs networkd, unasked.
        for active in [
            "/etc/systemd/network",
            "/usr/lib/systemd/network",
            "/lib/systemd/network",
            "/run/systemd/network",
        ] {
            assert!(!dest.starts_with(active), "{source} → {dest}");
        }
    }
    let network: Vec<_> = assets()
        .into_iter()
        .filter(|(s, _)| s.ends_with(".network") || s.ends_with(".netdev"))
        .collect();
    assert_eq!(network.len(), 3, "{network:?}");
    assert!(
        network
            .iter()
            .all(|(_, d)| d == "/usr/share/frictiond/network/")
    );

    // The unit comes from systemd/ through cargo-deb's systemd support: installed, not enabled
    // and not started until the box is configured.
    let units = deb_metadata()["systemd-units"].as_table().unwrap().clone();
    assert_eq!(units["unit-scripts"].as_str(), Some("systemd/"));
    assert_eq!(units["enable"].as_bool(), Some(false));
    assert_eq!(units["start"].as_bool(), Some(false));
}
