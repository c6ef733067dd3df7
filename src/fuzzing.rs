//! The bodies of the fuzz targets (`fuzz/`), here so that every crash the fuzzer finds can be
//! replayed as a regression test on stable Rust (`tests/fuzz_regressions.rs`) with the very
//! same code. Each function panics exactly when the property it checks fails. Behind the
//! `fuzzing` feature, so that it is not part of the library's API.

use std::sync::LazyLock;

use crate::can::dbc::Database;
use crate::estimator::{self, EstimatorParams, Measurement, Method, TireParams, VehicleParams};

/// DBC text into can-dbc and our validation; whatever validates must decode and re-encode.
pub fn dbc(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(db) = Database::parse(text) else {
        return;
    };
    for m in db.messages() {
        let payload = vec![0xA5u8; m.size];
        for (i, s) in m.signals.iter().enumerate() {
            let _ = m.signal_present(i, &payload);
            if let Some(v) = s.decode(&payload) {
                let mut out = vec![0u8; m.size];
                let _ = s.encode(v, &mut out);
            }
        }
    }
}

/// candump log lines: parsed or refused, by the one-pass byte parser exactly as by the
/// reference `str` parser it replaced; and where the replay's reader of common lines (which
/// finds the line's end itself, in the buffer that holds the lines after it) reads a line at
/// all, it reads it as `parse_line_into` does.
pub fn log_line(data: &[u8]) {
    use crate::can::log::{LogLine, common_line_agrees, parse_line_bytes, reference};
    let mut start = 0;
    for line in data.split(|&b| b == b'\n') {
        let parsed = parse_line_bytes(line);
        if let Ok(text) = std::str::from_utf8(line) {
            assert_eq!(parsed, reference::parse_line(text), "{text:?}");
        }
        if let Ok(LogLine::Frame(r)) = parsed {
            assert!(r.frame.data().len() <= 64);
        }
        common_line_agrees(line, &data[start..]);
        start += line.len() + 1;
    }
}

static DBS: LazyLock<[Database; 2]> = LazyLock::new(|| {
    [
        crate::gateway::project_database().clone(),
        Database::parse(include_str!("../tests/vectors/codec.dbc")).expect("a valid DBC"),
    ]
});

/// Payloads of any length against real DBCs: every raw value read re-encodes to itself.
pub fn frame_decode(data: &[u8]) {
    let Some((&selector, payload)) = data.split_first() else {
        return;
    };
    let db = &DBS[usize::from(selector) % DBS.len()];
    let m = &db.messages()[usize::from(selector / 2) % db.messages().len()];
    for (i, s) in m.signals.iter().enumerate() {
        let _ = m.signal_present(i, payload);
        let Some(raw) = s.raw(payload) else { continue };
        let mut out = vec![0u8; payload.len()];
        s.write_raw(raw, &mut out)
            .expect("a raw value read from a payload fits it");
        assert_eq!(s.raw(&out), Some(raw));
        let _ = s.decode(payload).map(|v| s.encode(v, &mut out));
    }
}

/// TOML configs: refused with a message, or accepted and then usable.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(c) = crate::config::Config::parse(text) {
        let _ = c.estimator_params();
        let db = crate::gateway::project_database().clone();
        let _ = crate::gateway::pipeline::Pipeline::new(&c, db, None);
    }
}

/// The estimator fed arbitrary samples (48 bytes each: dt, speed, steer, yaw rate, a_y, a_x
/// as little-endian f64), finite or not: the estimate stays finite, the confidence in [0, 1].
pub fn estimator_step(data: &[u8]) {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    // The MHE is a thousand times slower; it gets the short inputs.
    let method = if which % 4 == 0 && rest.len() < 48 * 20 {
        Method::Mhe
    } else {
        Method::Hierarchical
    };
    let mut est = estimator::build(
        method,
        EstimatorParams::new(VehicleParams::default(), TireParams::default()),
    );
    let mut t = 0.0;
    for chunk in rest.chunks_exact(48) {
        let f = |i: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&chunk[8 * i..8 * i + 8]);
            f64::from_le_bytes(b)
        };
        // Mostly plausible times (so the dynamics run), sometimes anything.
        let dt = f(0);
        t = if dt.is_finite() && dt.abs() < 1.0 {
            t + dt.abs()
        } else {
            dt
        };
        let m = Measurement {
            t,
            speed: f(1),
            steer: f(2),
            yaw_rate: f(3),
            ay: f(4),
            ax: f(5),
            wheel_speeds: None,
        };
        let e = est.step(&m);
        assert!(
            e.mu.is_finite() && e.mu_front.is_finite() && e.mu_rear.is_finite(),
            "{e:?}"
        );
        assert!((0.0..=1.0).contains(&e.confidence), "{e:?}");
        // The bounds are ordered, within the range, and a valid μ has narrow ones (σ ≤
        // 0.1 μ / 1.96, bounds ±1.645 σ, so width ≤ 0.17 μ).
        assert!(
            0.0 <= e.mu_lower && e.mu_lower <= e.mu_upper && e.mu_upper <= 1.2 + 1e-9,
            "{e:?}"
        );
        if method == Method::Hierarchical {
            assert!(
                !e.valid || e.mu_upper - e.mu_lower <= 0.17 * e.mu + 1e-9,
                "{e:?}"
            );
        } else {
            assert!(!(e.valid && e.confidence < 0.5), "{e:?}");
        }
    }
}
