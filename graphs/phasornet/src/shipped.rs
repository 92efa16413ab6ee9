//! The trained checkpoints that ship inside the toolchain, `phasor-export`'s default weights for
//! the architectures they were trained for. How each was trained and what it scored are in its
//! label, `weights/<NAME>.json`, and in docs/training.md.

use std::path::Path;

use crate::{Config, Error, Weights};

/// One checkpoint: safetensors with the twin's names, as `phasor-train` wrote them (the shipped
/// ones halved to float16), and its label, `phasor-train`'s weights.json plus the held-out
/// figures. The shipped ones are built in; others are read from a folder of such pairs.
pub struct Checkpoint<'a> {
    pub name: &'a str,
    pub safetensors: &'a [u8],
    pub label: &'a str,
}

/// A checkpoint built into the toolchain.
pub type Shipped = Checkpoint<'static>;

macro_rules! shipped {
    ($name:literal) => {
        Shipped {
            name: $name,
            safetensors: include_bytes!(concat!("../weights/", $name, ".safetensors")),
            label: include_str!(concat!("../weights/", $name, ".json")),
        }
    };
}

/// The default architecture's checkpoint, then `lite`'s.
pub static CHECKPOINTS: [Shipped; 2] = [
    shipped!("phasornet-real-v6"),
    shipped!("phasornet-lite-real-v2"),
];

impl Checkpoint<'_> {
    fn label_error(&self, message: String) -> Error {
        Error::Shipped {
            name: self.name.to_string(),
            message,
        }
    }

    fn label_json(&self) -> Result<serde_json::Value, Error> {
        serde_json::from_str(self.label).map_err(|e| self.label_error(e.to_string()))
    }

    /// The architecture the checkpoint was trained for, from its label.
    pub fn config(&self) -> Result<Config, Error> {
        let label = self.label_json()?;
        let config = label
            .get("config")
            .ok_or_else(|| self.label_error("no \"config\"".into()))?;
        Config::from_json(&config.to_string(), None).map_err(|e| self.label_error(e.to_string()))
    }

    /// One line for the model's metadata: what the weights are and how they were trained.
    pub fn summary(&self) -> Result<String, Error> {
        self.label_json()?
            .get("summary")
            .and_then(|s| s.as_str())
            .map(str::to_string)
            .ok_or_else(|| self.label_error("no \"summary\"".into()))
    }

    /// The named variant whose architecture the checkpoint was trained for, if one is.
    pub fn variant(&self) -> Result<Option<&'static str>, Error> {
        let config = self.config()?;
        Ok(crate::VARIANTS
            .iter()
            .find(|v| Config::variant(v).is_ok_and(|c| c == config))
            .copied())
    }

    /// How many numbers its tensors hold, from the safetensors header.
    pub fn parameters(&self) -> Result<usize, Error> {
        let st = safetensors::SafeTensors::deserialize(self.safetensors).map_err(|e| {
            Error::WeightsRead {
                path: format!("{}.safetensors", self.name).into(),
                message: format!("not a safetensors file: {e}"),
            }
        })?;
        Ok(st
            .tensors()
            .iter()
            .map(|(_, t)| t.shape().iter().product::<usize>())
            .sum())
    }

    pub fn weights(&self) -> Result<Weights, Error> {
        Weights::from_bytes(
            Path::new(&format!("<shipped {}>", self.name)),
            self.safetensors,
        )
    }
}

/// The shipped checkpoint trained for exactly this architecture, if any.
pub fn for_config(config: &Config) -> Result<Option<&'static Shipped>, Error> {
    for s in &CHECKPOINTS {
        if s.config()? == *config {
            return Ok(Some(s));
        }
    }
    Ok(None)
}
