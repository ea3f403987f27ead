#![no_main]
//! `cargo +nightly fuzz run model_manifest`: see `dlograsp_fuzz::model_manifest`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::model_manifest::run(data));
