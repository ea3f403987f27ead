#![no_main]
//! `cargo +nightly fuzz run ros_messages`: see `dlograsp_fuzz::ros_messages`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::ros_messages::run(data));
