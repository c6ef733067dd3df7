//! See `frictiond::fuzzing::frame_decode` for what this target checks.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| frictiond::fuzzing::frame_decode(data));
