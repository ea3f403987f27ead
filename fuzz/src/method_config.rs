//! The method's configuration (`configs/*.toml`, `--config FILE`, a graph's `method.config`),
//! parsed by `dlo_core::config::Config::from_toml_str`.
//!
//! Input: the file's bytes (UTF-8, as `read_to_string` requires). What parses is valid by the
//! type's own rules (checked again); a refusal says why.

use dlo_core::config::{Config, ConfigError};

/// One input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Config::from_toml_str(text) {
        Ok(config) => {
            assert!(config.fit.control_points >= 4);
            assert!(config.depth.max_points >= 10);
        }
        Err(e @ ConfigError::Invalid { key, .. }) => crate::assert_names(&e, &[key]),
        Err(e) => assert!(!e.to_string().trim().is_empty(), "an empty error"),
    }
}
