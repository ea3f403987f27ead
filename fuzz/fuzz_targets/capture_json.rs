#![no_main]
//! `cargo +nightly fuzz run capture_json`: see `dlograsp_fuzz::capture_json`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::capture_json::run(data));
