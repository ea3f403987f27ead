//! `--config thesis|default|FILE[,KEY=VALUE...]`.
//!
//! Overrides after the name change single settings for an ablation without another file:
//! `default,grasp.descent=none` is `default` without its contact-guarded descent,
//! `default,control.cycles=2,grasp.descent.speed_m_s=0.01` changes two numbers. A value is TOML
//! (`0.01`, `true`, `"arc_length_midpoint"`); `none` removes the key. The configuration's `name`
//! becomes the whole argument, so a report tells the variants apart.

use std::path::Path;

use anyhow::{bail, Context};
use dlo_core::config::{Config, DEFAULT_TOML, THESIS_TOML};

/// A shipped configuration by name, else a TOML file; then the overrides.
pub fn resolve(arg: &str) -> anyhow::Result<Config> {
    let mut parts = arg.split(',');
    let base = parts.next().unwrap_or_default();
    let overrides: Vec<&str> = parts.collect();
    if overrides.is_empty() {
        if let Some(c) = Config::named(base) {
            return Ok(c);
        }
    }
    let text = match base {
        "thesis" => THESIS_TOML.to_string(),
        "default" => DEFAULT_TOML.to_string(),
        file => std::fs::read_to_string(Path::new(file)).with_context(|| {
            format!("--config {arg}: not `thesis` or `default`, and cannot read {file} as a file")
        })?,
    };
    if overrides.is_empty() {
        return Config::from_toml_str(&text).with_context(|| base.to_string());
    }
    let mut table: toml::Table = toml::from_str(&text).with_context(|| base.to_string())?;
    for o in &overrides {
        apply(&mut table, o).with_context(|| format!("--config {arg}"))?;
    }
    let mut config = Config::from_toml_str(&toml::to_string(&table)?)
        .with_context(|| format!("--config {arg}"))?;
    config.name = arg.to_string();
    Ok(config)
}

fn apply(table: &mut toml::Table, assignment: &str) -> anyhow::Result<()> {
    let Some((key, value)) = assignment.split_once('=') else {
        bail!("`{assignment}` is not KEY=VALUE");
    };
    let path: Vec<&str> = key.trim().split('.').collect();
    let Some((last, parents)) = path.split_last() else {
        bail!("`{assignment}` has no key");
    };
    let mut at = table;
    for (i, p) in parents.iter().enumerate() {
        at = match at.get_mut(*p) {
            Some(toml::Value::Table(t)) => t,
            _ => bail!(
                "`{}` is not a table of the configuration",
                path[..=i].join(".")
            ),
        };
    }
    let value = value.trim();
    if value == "none" {
        if at.remove(*last).is_none() {
            bail!("`{key}` is not set, nothing to remove");
        }
        return Ok(());
    }
    let parsed: toml::Table = toml::from_str(&format!("v = {value}"))
        .with_context(|| format!("`{key}`: `{value}` is not a TOML value"))?;
    if let Some(v) = parsed.get("v") {
        at.insert((*last).to_string(), v.clone());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_change_one_setting_and_name_the_variant() {
        let c = resolve("default,grasp.descent=none,control.cycles=2").unwrap();
        assert_eq!(c.name, "default,grasp.descent=none,control.cycles=2");
        assert!(c.grasp.descent.is_none());
        assert_eq!(c.control.cycles, 2);
        let d = Config::default_config();
        assert!(d.grasp.descent.is_some());
        assert_eq!((c.fit, c.refine), (d.fit, d.refine));
        let c = resolve("thesis,grasp.tip_below_centre_m=0.001").unwrap();
        assert_eq!(c.grasp.tip_below_centre_m, 0.001);
        assert_eq!(resolve("thesis").unwrap(), Config::thesis());
    }

    #[test]
    fn a_bad_override_names_the_key() {
        let e = |arg: &str| format!("{:#}", resolve(arg).unwrap_err());
        assert!(e("default,grasp.nope.x=1").contains("`grasp.nope` is not a table"));
        assert!(e("thesis,grasp.descent=none").contains("`grasp.descent` is not set"));
        assert!(e("default,control.cycles").contains("is not KEY=VALUE"));
        assert!(e("default,control.cycles=-1").contains("control.cycles"));
        assert!(e("default,control.gamma=[").contains("not a TOML value"));
    }
}
