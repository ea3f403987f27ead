#![no_main]
//! `cargo +nightly fuzz run graph_toml`: see `dlograsp_fuzz::graph_toml`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| dlograsp_fuzz::graph_toml::run(data));
