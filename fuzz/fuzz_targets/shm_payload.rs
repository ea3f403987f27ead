#![no_main]
//! `cargo +nightly fuzz run shm_payload`: see `dlograsp_fuzz::shm_payload`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::shm_payload::run(data));
