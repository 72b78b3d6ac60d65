//! `--set key.path=value` overrides, applied to the parsed TOML tree before
//! deserialization, so that an override is validated exactly like the file.

use super::SceneError;
use crate::mesh::source::MESH_SOURCES;

fn missing_list(path: &[&str], index: &str) -> String {
    let here = path.join(".");
    format!("{here} is not in the scene, so {here}.{index} cannot be set: set the whole list ({here}=[...])")
}

/// Set `value` at the dotted `key` in `root`.
fn set_path(root: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(format!("'{key}' is not a dotted key path (like stepper.dt)"));
    }
    // Alternatives replace each other: a mesh source, a mass lumping.
    if parts[0] == "mass"
        && parts.len() >= 2
        && let Some(toml::Value::Table(mass)) = root.get_mut("mass")
    {
        mass.retain(|k, _| k == parts[1]);
    }
    if parts[0] == "mesh"
        && parts.len() >= 2
        && MESH_SOURCES.contains(&parts[1])
        && let Some(toml::Value::Table(mesh)) = root.get_mut("mesh")
    {
        mesh.retain(|k, _| {
            let k: &str = k;
            k == parts[1] || !MESH_SOURCES.contains(&k)
        });
    }
    if parts.len() > 1 && !root.contains_key(parts[0]) && parts[1].parse::<usize>().is_ok() {
        return Err(missing_list(&parts[..1], parts[1]));
    }
    let mut cur: &mut toml::Value = root
        .entry(parts[0])
        .or_insert_with(|| if parts.len() == 1 { value.clone() } else { toml::Value::Table(Default::default()) });
    if parts.len() == 1 {
        *cur = value;
        return Ok(());
    }
    for (i, part) in parts.iter().enumerate().skip(1) {
        let last = i + 1 == parts.len();
        let so_far = parts[..i].join(".");
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert(part.to_string(), value);
                    return Ok(());
                }
                if !t.contains_key(*part) && parts[i + 1].parse::<usize>().is_ok() {
                    return Err(missing_list(&parts[..=i], parts[i + 1]));
                }
                t.entry(*part).or_insert_with(|| toml::Value::Table(Default::default()))
            }
            toml::Value::Array(a) => {
                let idx: usize =
                    part.parse().map_err(|_| format!("{so_far} is an array: '{part}' must be an index (0-based)"))?;
                let n = a.len();
                let slot =
                    a.get_mut(idx).ok_or_else(|| format!("{so_far} has {n} entries, index {idx} is out of range"))?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            other => return Err(format!("{so_far} is a {}, not a table", other.type_str())),
        };
    }
    Ok(())
}

/// Parse the value of a `--set`: a TOML value, or else a string.
fn parse_value(text: &str) -> toml::Value {
    let t = text.trim();
    match toml::from_str::<toml::Table>(&format!("v = {t}")) {
        Ok(mut tab) => tab.remove("v").unwrap_or_else(|| toml::Value::String(t.into())),
        Err(_) => toml::Value::String(t.into()),
    }
}

/// Apply `--set` overrides (`key.path=value`) to a parsed TOML table.
pub fn apply_overrides(root: &mut toml::Table, overrides: &[String]) -> Result<(), SceneError> {
    for arg in overrides {
        let Some((key, value)) = arg.split_once('=') else {
            return Err(SceneError::Override {
                arg: arg.clone(),
                message: "expected KEY=VALUE, e.g. stepper.dt=0.001".into(),
            });
        };
        set_path(root, key.trim(), parse_value(value))
            .map_err(|message| SceneError::Override { arg: arg.clone(), message })?;
    }
    Ok(())
}
