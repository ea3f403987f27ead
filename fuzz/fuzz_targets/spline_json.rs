#![no_main]
//! `cargo +nightly fuzz run spline_json`: see `dlograsp_fuzz::spline_json`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::spline_json::run(data));
