#![no_main]
//! `cargo +nightly fuzz run method_config`: see `dlograsp_fuzz::method_config`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::method_config::run(data));
