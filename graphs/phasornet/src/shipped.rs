//! The trained checkpoint that ships inside the toolchain, `phasor-export`'s default weights.
//! How it was trained and what it scored are in its label, `weights/<NAME>.json`, and in
//! docs/training.md.

use std::path::Path;

use crate::{Config, Weights, WeightsError};

pub const NAME: &str = "phasornet-procedural-v1";
/// float16 safetensors with the twin's names, as `phasor-train` wrote them, halved.
pub const SAFETENSORS: &[u8] = include_bytes!("../weights/phasornet-procedural-v1.safetensors");
/// `phasor-train`'s weights.json for it, plus the held-out figures it was shipped with.
pub const LABEL: &str = include_str!("../weights/phasornet-procedural-v1.json");

fn label() -> Result<serde_json::Value, String> {
    serde_json::from_str(LABEL).map_err(|e| format!("shipped label {NAME}.json: {e}"))
}

/// The architecture the checkpoint was trained for, from its label.
pub fn config() -> Result<Config, String> {
    let label = label()?;
    let config = label
        .get("config")
        .ok_or_else(|| format!("shipped label {NAME}.json: no \"config\""))?;
    Config::from_json(&config.to_string(), None)
        .map_err(|e| format!("shipped label {NAME}.json: {e}"))
}

/// One line for the model's metadata: what the weights are and how they were trained.
pub fn summary() -> Result<String, String> {
    label()?
        .get("summary")
        .and_then(|s| s.as_str())
        .map(str::to_string)
        .ok_or_else(|| format!("shipped label {NAME}.json: no \"summary\""))
}

pub fn weights() -> Result<Weights, WeightsError> {
    Weights::from_bytes(Path::new(&format!("<shipped {NAME}>")), SAFETENSORS)
}
