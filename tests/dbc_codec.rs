//! The DBC codec against cantools: vectors made by `tests/vectors/dbc_vectors.py` (cantools
//! encodes random values and decodes them back); frictiond must decode every payload to the
//! same values and encode the values to the same bytes.

use std::collections::BTreeMap;
use std::path::Path;

use frictiond::can::dbc::Database;

/// One vector: message name, payload, signal values.
type Vector = (String, Vec<u8>, BTreeMap<String, f64>);

fn vectors() -> (Database, Vec<Vector>) {
    let db = Database::load(Path::new("tests/vectors/codec.dbc")).expect("codec.dbc loads");
    let text = std::fs::read_to_string("tests/vectors/codec.csv").unwrap();
    let rows = text
        .lines()
        .skip(1)
        .map(|line| {
            let mut cols = line.splitn(3, ',');
            let name = cols.next().unwrap().to_string();
            let hex = cols.next().unwrap();
            let data = (0..hex.len())
                .step_by(2)
                .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap())
                .collect();
            let signals = cols
                .next()
                .unwrap()
                .split(';')
                .filter(|s| !s.is_empty())
                .map(|kv| {
                    let (k, v) = kv.split_once('=').unwrap();
                    (k.to_string(), v.parse::<f64>().unwrap())
                })
                .collect();
            (name, data, signals)
        })
        .collect();
    (db, rows)
}

fn close(a: f64, b: f64) -> bool {
    a == b || (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn decodes_like_cantools() {
    let (db, rows) = vectors();
    assert!(rows.len() >= 1000);
    for (n, (name, data, expected)) in rows.iter().enumerate() {
        let (_, m) = db.message_by_name(name).unwrap();
        assert_eq!(data.len(), m.size, "vector {n}");
        let mut got = BTreeMap::new();
        for (i, s) in m.signals.iter().enumerate() {
            if m.signal_present(i, data) {
                got.insert(s.name.clone(), s.decode(data).unwrap());
            }
        }
        assert_eq!(
            got.keys().collect::<Vec<_>>(),
            expected.keys().collect::<Vec<_>>(),
            "vector {n} ({name}): signals present"
        );
        for (k, v) in expected {
            assert!(
                close(got[k], *v),
                "vector {n} ({name}) {k}: {} vs cantools {v}",
                got[k]
            );
        }
    }
}

#[test]
fn encodes_like_cantools() {
    let (db, rows) = vectors();
    for (n, (name, data, expected)) in rows.iter().enumerate() {
        let (_, m) = db.message_by_name(name).unwrap();
        let mut out = vec![0u8; m.size];
        for (k, v) in expected {
            let s = &m.signals[m.signal_index(k).unwrap()];
            s.encode(*v, &mut out)
                .unwrap_or_else(|e| panic!("vector {n} ({name}): {e}"));
        }
        assert_eq!(&out, data, "vector {n} ({name})");
    }
}

#[test]
fn the_vectors_cover_every_feature() {
    let (db, rows) = vectors();
    let all: Vec<_> = db.messages().iter().flat_map(|m| &m.signals).collect();
    use frictiond::can::dbc::RawKind::*;
    assert!(
        all.iter()
            .any(|s| !s.little_endian && s.start_bit % 8 < 7 && s.size > 8)
    );
    assert!(all.iter().any(|s| s.little_endian && s.size > 8));
    for kind in [Unsigned, Signed, Float32, Float64] {
        assert!(all.iter().any(|s| s.kind == kind), "{kind:?}");
    }
    assert!(all.iter().any(|s| s.size == 64 && s.kind != Float64));
    assert!(all.iter().any(|s| s.factor != 1.0 && s.offset != 0.0));
    assert!(db.messages().iter().any(|m| m.extended));
    assert!(db.messages().iter().any(|m| m.size == 64));
    assert!(db.messages().iter().any(|m| m.multiplexor.is_some()));
    assert!(rows.iter().any(|r| r.0 == "MUXED"));
}

#[test]
fn every_shared_dbc_loads() {
    let dir = Path::new("../shared/data/dbc");
    let entries = std::fs::read_dir(dir).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (the shared data must sit beside the repo)",
            dir.display()
        )
    });
    let mut n = 0;
    for entry in entries {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "dbc") {
            let db = Database::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert!(!db.messages().is_empty(), "{}", path.display());
            n += 1;
        }
    }
    assert_eq!(n, 3);
}

#[test]
fn real_toyota_signals_decode() {
    let db = Database::load(Path::new(
        "../shared/data/dbc/toyota_new_mc_pt_generated.dbc",
    ))
    .unwrap();
    let m = db.message_by_id(0x24, false).expect("KINEMATICS");
    assert_eq!(m.name, "KINEMATICS");
    let yaw = &m.signals[m.signal_index("YAW_RATE").unwrap()];
    assert_eq!((yaw.start_bit, yaw.size, yaw.little_endian), (1, 10, false));
    // Raw 512 is 512·0.244 − 125 = −0.072 deg/s.
    let mut data = [0u8; 8];
    yaw.write_raw(512, &mut data).unwrap();
    assert_eq!(data[0] & 0x03, 0x02);
    assert_eq!(data[1], 0x00);
    assert!((yaw.decode(&data).unwrap() - (512.0 * 0.244 - 125.0)).abs() < 1e-9);
}
