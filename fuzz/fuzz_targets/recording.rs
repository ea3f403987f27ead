#![no_main]
//! `cargo +nightly fuzz run recording`: see `dlograsp_fuzz::recording`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::recording::run(data));
