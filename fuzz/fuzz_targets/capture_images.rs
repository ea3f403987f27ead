#![no_main]
//! `cargo +nightly fuzz run capture_images`: see `dlograsp_fuzz::capture_images`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::capture_images::run(data));
