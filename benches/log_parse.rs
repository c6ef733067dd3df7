//! Per-line cost of reading a candump log, the estimator left out, side by side in one run.
//!
//! `cargo bench --bench log_parse`. Every line of the RAV4 drive (98,800 lines; the 400-line
//! head in tests/data when ../shared/data is not there) through: the one-pass byte parser
//! into a reused frame, as `replay` reads (`parse_line_into`); the same through
//! `parse_line_bytes`, which returns the frame; the first, `str`-based parser it replaced
//! (`reference::parse_line`), on the lines already split; and that with `BufRead::lines`, as
//! `replay` read before. divan's throughput column gives lines per second.

use std::io::BufRead;
use std::sync::LazyLock;

use divan::counter::ItemsCount;
use frictiond::can::log::{LogFrame, LogLine, parse_line_bytes, parse_line_into, reference};

fn main() {
    divan::main();
}

static LOG: LazyLock<String> = LazyLock::new(|| {
    std::fs::read_to_string("../shared/data/logs/comma2k19_rav4_seg40.log")
        .unwrap_or_else(|_| include_str!("../tests/data/comma2k19_rav4_head.log").to_string())
});

fn lines() -> ItemsCount {
    ItemsCount::new(LOG.lines().count())
}

#[divan::bench]
fn bytes_into_a_reused_frame(b: divan::Bencher) {
    b.counter(lines()).bench(|| {
        let mut frame = LogFrame::EMPTY;
        let mut frames = 0;
        for line in LOG.as_bytes().split(|&b| b == b'\n') {
            if let Ok(Some(_)) = parse_line_into(line, &mut frame) {
                frames += frame.data().len();
            }
        }
        frames
    });
}

#[divan::bench]
fn bytes_returning_the_frame(b: divan::Bencher) {
    b.counter(lines()).bench(|| {
        let mut frames = 0;
        for line in LOG.as_bytes().split(|&b| b == b'\n') {
            if let Ok(LogLine::Frame(r)) = parse_line_bytes(line) {
                frames += r.frame.data().len();
            }
        }
        frames
    });
}

#[divan::bench]
fn reference_str_parser(b: divan::Bencher) {
    b.counter(lines()).bench(|| {
        let mut frames = 0;
        for line in LOG.lines() {
            if let Ok(LogLine::Frame(r)) = reference::parse_line(line) {
                frames += r.frame.data().len();
            }
        }
        frames
    });
}

#[divan::bench]
fn reference_str_parser_with_bufread_lines(b: divan::Bencher) {
    b.counter(lines()).bench(|| {
        let mut frames = 0;
        for line in LOG.as_bytes().lines() {
            let line = line.unwrap();
            if let Ok(LogLine::Frame(r)) = reference::parse_line(&line) {
                frames += r.frame.data().len();
            }
        }
        frames
    });
}
