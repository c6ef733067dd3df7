//! Soak: long replays in constant memory, with every frame accounted for.
//!
//! `replay --loop N` plays a log N times in a row on one pipeline and reports the resident
//! memory after each loop; after the first loop it must stay within 256 KiB of it (the
//! allocator's arenas grow by a 64 KiB step now and then, a leak by every loop).

mod support;

use support::{replay_json, simulate_candump, temp_dir};

fn assert_flat(rss: &[serde_json::Value]) {
    let kib: Vec<u64> = rss.iter().map(|v| v.as_u64().unwrap()).collect();
    let after_warm_up = kib[1..].iter().max().unwrap();
    assert!(
        *after_warm_up <= kib[0] + 256,
        "resident memory grew: {kib:?} KiB"
    );
}

fn assert_counts_add_up(summary: &serde_json::Value) {
    let c = &summary["counts"];
    let sum: u64 = ["decoded", "ignored", "rejected"]
        .iter()
        .map(|k| c[k].as_u64().unwrap())
        .sum();
    assert_eq!(sum, c["lines"].as_u64().unwrap(), "{c}");
}

#[test]
fn the_rav4_drive_looped_for_ten_minutes_runs_in_flat_memory() {
    let s = replay_json(&[
        "../shared/data/logs/comma2k19_rav4_seg40.log",
        "--config",
        "examples/toyota-rav4.toml",
        "--loop",
        "10",
    ]);
    assert_counts_add_up(&s);
    assert_eq!(s["counts"]["lines"], 98_800 * 10);
    assert_eq!(s["counts"]["rejected"], 0);
    assert_eq!(
        s["output_frames"],
        2 * 600 * 10,
        "FRICTION_ESTIMATE and FRICTION_BOUNDS every 100 ms for 10 minutes"
    );
    assert_eq!(s["valid_steps"], 0);
    assert_flat(s["rss_kib_after_each_loop"].as_array().unwrap());
}

#[test]
fn an_hour_of_synthetic_driving_runs_in_flat_memory() {
    let dir = temp_dir();
    let log = dir.path().join("ramp.log");
    simulate_candump("ramp", 600, &["--steer-deg", "3"], &log);
    let s = replay_json(&[
        log.to_str().unwrap(),
        "--config",
        "examples/frictiond.toml",
        "--loop",
        "6",
    ]);
    assert_counts_add_up(&s);
    assert_eq!(s["counts"]["rejected"], 0);
    // 100 Hz for an hour: a step at each of a loop's 60,001 instants (0 to 600 s), the first
    // too, whose frames are all in before it steps.
    assert_eq!(s["steps"], 6 * 60_001, "100 Hz for an hour");
    // FRICTION_ESTIMATE and FRICTION_BOUNDS, each at 10 Hz.
    let frames = s["output_frames"].as_u64().unwrap();
    assert!(
        (72_000..=72_020).contains(&frames),
        "{frames} output frames"
    );
    assert!(s["valid_steps"].as_u64().unwrap() > 0);
    assert_flat(s["rss_kib_after_each_loop"].as_array().unwrap());
}
