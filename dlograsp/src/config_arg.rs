//! `--config thesis|default|FILE`.

use std::path::Path;

use anyhow::Context;
use dlo_core::config::Config;

/// A shipped configuration by name, else a TOML file.
pub fn resolve(arg: &str) -> anyhow::Result<Config> {
    if let Some(c) = Config::named(arg) {
        return Ok(c);
    }
    let path = Path::new(arg);
    let text = std::fs::read_to_string(path).with_context(|| {
        format!("--config {arg}: not `thesis` or `default`, and cannot read it as a file")
    })?;
    Config::from_toml_str(&text).with_context(|| format!("{}", path.display()))
}
