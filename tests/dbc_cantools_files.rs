//! frictiond's DBC decoding against cantools on DBC files of cantools' own test suite
//! (tests/data/cantools/, MIT licence): CANdb++ long names (`SystemMessageLongSymbol`,
//! `SystemSignalLongSymbol`) and extended multiplexing (`SG_MUL_VAL_`: several multiplexors,
//! cascades, value ranges). cantools decodes seeded random payloads
//! (tests/tools/cantools_decode_vectors.py); frictiond must show the same messages, the same
//! signals present and the same values, and find each by its long name and its short one.

mod support;

use std::collections::BTreeMap;
use std::path::Path;

use frictiond::can::dbc::Database;
use support::python;

const FILES: [&str; 9] = [
    "long_names.dbc",
    "long_names_multiple_relations.dbc",
    "mod_name_len_src.dbc",
    "mod_name_len_dest.dbc",
    "issue_784.dbc",
    "issue_184_extended_mux_cascaded.dbc",
    "issue_184_extended_mux_independent_multiplexors.dbc",
    "issue_184_extended_mux_multiple_values.dbc",
    "multiplex_2.dbc",
];

fn vectors() -> Vec<serde_json::Value> {
    let o = python()
        .arg("tests/tools/cantools_decode_vectors.py")
        .args(FILES.map(|f| format!("tests/data/cantools/{f}")))
        .output()
        .expect("python3 with cantools is needed (pip install cantools)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice::<Vec<serde_json::Value>>(&o.stdout).expect("JSON vectors")
}

fn hex(text: &str) -> Vec<u8> {
    (0..text.len() / 2)
        .map(|k| u8::from_str_radix(&text[2 * k..2 * k + 2], 16).unwrap())
        .collect()
}

#[test]
fn long_names_and_extended_multiplexing_decode_as_cantools_does() {
    let vectors = vectors();
    let mut per_file = BTreeMap::new();
    for v in &vectors {
        let file = v["file"].as_str().unwrap();
        *per_file.entry(file.to_string()).or_insert(0) += 1;
        let db = Database::load(Path::new(file)).unwrap();
        let id = v["id"].as_u64().unwrap() as u32;
        let m = db
            .message_by_id(id, v["extended"].as_bool().unwrap())
            .unwrap_or_else(|| panic!("{file}: no message 0x{id:X}"));
        assert_eq!(m.name, v["message"].as_str().unwrap(), "{file}");
        let data = hex(v["data"].as_str().unwrap());
        let got: BTreeMap<String, f64> = m
            .signals
            .iter()
            .enumerate()
            .filter(|&(i, _)| m.signal_present(i, &data))
            .map(|(_, s)| (s.name.clone(), s.decode(&data).unwrap()))
            .collect();
        let expected: BTreeMap<String, f64> = v["signals"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(k, x)| (k.clone(), x.as_f64().unwrap()))
            .collect();
        assert_eq!(got, expected, "{file} {} {}", m.name, v["data"]);
    }
    assert_eq!(
        per_file.len(),
        FILES.len(),
        "every file has vectors: {per_file:?}"
    );
}

#[test]
fn a_long_named_message_and_signal_are_found_by_either_name() {
    let db = Database::load(Path::new("tests/data/cantools/long_names.dbc")).unwrap();
    let long = "SS12345678901234567890123458789012345";
    let (i, m) = db.message_by_name(long).expect("the long name");
    let short = m.short_name.as_deref().expect("the short name is kept");
    assert_eq!(short, "SS123456789012345678901234587890");
    assert_eq!(db.message_by_name(short).map(|(j, _)| j), Some(i));
    let (_, m) = db
        .message_by_name("S1234567890123456789012345678901")
        .unwrap();
    let s = &m.signals[0];
    assert_eq!(s.name, "SS12345678901234567890123456789012");
    assert_eq!(
        m.signal_index("SS123456789012345678901234567890"),
        m.signal_index("SS12345678901234567890123456789012")
    );
}
