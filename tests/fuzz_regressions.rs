//! Every input the fuzzer ever crashed on (`fuzz/regressions/TARGET/`), and the seed corpora
//! (`fuzz/corpus/TARGET/seed-*`), through the same code as the fuzz targets.

use std::path::Path;

fn each_file(dir: &str, f: fn(&[u8])) -> usize {
    let dir = Path::new(dir);
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    let mut n = 0;
    for entry in entries {
        let path = entry.unwrap().path();
        let data = std::fs::read(&path).unwrap();
        f(&data);
        n += 1;
    }
    n
}

fn run(target: &str, f: fn(&[u8])) {
    let seeds = each_file(&format!("fuzz/corpus/{target}"), f);
    assert!(seeds > 0, "no seed corpus for {target}");
    each_file(&format!("fuzz/regressions/{target}"), f);
}

#[test]
fn dbc() {
    run("dbc", frictiond::fuzzing::dbc);
}

#[test]
fn log_line() {
    run("log_line", frictiond::fuzzing::log_line);
}

#[test]
fn frame_decode() {
    run("frame_decode", frictiond::fuzzing::frame_decode);
}

#[test]
fn config() {
    run("config", frictiond::fuzzing::config);
}

#[test]
fn estimator_step() {
    run("estimator_step", frictiond::fuzzing::estimator_step);
}
