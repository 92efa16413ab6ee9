//! Which architecture and which weights an export gets, from what its user named. The rule is
//! written once, here; `phasor export` reads the files and prints the notes.

use std::path::Path;

use crate::{shipped, Config, Weights};

/// What the user named for the architecture.
pub struct Named<'a> {
    /// A JSON configuration's text and its file.
    pub config: Option<(&'a str, &'a Path)>,
    /// A named variant (the base of `config`, where both are given).
    pub variant: Option<&'a str>,
    /// Weights read from a file, and the file.
    pub weights: Option<(&'a Weights, &'a Path)>,
    /// A maximum disparity over everything else.
    pub max_disp: Option<usize>,
}

/// What was chosen, and what the user should know about the choice.
pub struct Chosen<T> {
    pub value: T,
    pub notes: Vec<String>,
}

/// The architecture: the configuration (over the variant), else the variant, else the one the
/// weights record (`phasornet.config` metadata), else the `default` variant; then `max_disp`.
/// The result is validated, its error naming the argument or file it came from.
pub fn architecture(named: &Named) -> Result<Chosen<Config>, String> {
    let trained = match named.weights.and_then(|(w, _)| w.trained_config()) {
        Some(c) => Some(c.map_err(|e| e.to_string())?),
        None => None,
    };
    let weights_name = || {
        named
            .weights
            .map_or(String::new(), |(_, p)| p.display().to_string())
    };
    let mut notes = Vec::new();
    let mut config = match (named.config, named.variant, &trained) {
        (Some((text, p)), _, _) => Config::from_json(text, named.variant)
            .map_err(|e| format!("configuration {}: {e}", p.display()))?,
        (None, Some(v), _) => Config::variant(v).map_err(|e| format!("--variant: {e}"))?,
        (None, None, Some(t)) => {
            notes.push(format!(
                "weights {}: exporting the architecture they record (phasornet.config)",
                weights_name()
            ));
            t.clone()
        }
        (None, None, None) => Config::variant("default").map_err(|e| e.to_string())?,
    };
    if let Some(d) = named.max_disp {
        config.max_disp = d;
    }
    match (&trained, named.weights) {
        (Some(t), _) => {
            let differ = config.differences(t);
            if !differ.is_empty() {
                notes.push(format!(
                    "warning: weights {} record another architecture than the one exported ({}; \
                     this export vs their phasornet.config); leave out --config and --variant to \
                     export theirs",
                    weights_name(),
                    differ.join(", ")
                ));
            }
        }
        (None, Some(_)) if named.config.is_none() && config.d_init_window != 0 => {
            notes.push(format!(
                "note: weights {} record no architecture (phasornet.config), so they get the \
                 `{}` variant's, whose d_init_window is {}; weights trained with 0 (the paper's \
                 soft-argmin: phasor-train's default before it moved to 8, and the twin's plain \
                 Config()) need --config with their weights.json",
                weights_name(),
                named.variant.unwrap_or("default"),
                config.d_init_window
            ))
        }
        _ => {}
    }
    config
        .validate()
        .map_err(|e| match (named.config, named.max_disp) {
            (_, Some(d)) if e.to_string().starts_with("max_disp") => format!("--max-disp {d}: {e}"),
            (Some((_, p)), _) => format!("configuration {}: {e}", p.display()),
            (None, _) => format!("configuration: {e}"),
        })?;
    Ok(Chosen {
        value: config,
        notes,
    })
}

/// The weights: the file's, then the seed's, then the shipped checkpoint trained for `config`,
/// else seed 0 with a warning. With them, the `phasornet.weights` entry that names them.
pub fn weights(
    file: Option<(Weights, &Path)>,
    seed: Option<u64>,
    config: &Config,
) -> Result<Chosen<(Weights, String)>, String> {
    if let Some((w, p)) = file {
        let notes = w
            .notes()
            .iter()
            .map(|n| format!("weights {}: {n}", p.display()))
            .collect();
        return Ok(Chosen {
            value: (w, format!("file:{}", p.display())),
            notes,
        });
    }
    if let Some(seed) = seed {
        return Ok(Chosen {
            value: (Weights::seeded(seed), format!("seeded:{seed}")),
            notes: vec![],
        });
    }
    if let Some(s) = shipped::for_config(config).map_err(|e| e.to_string())? {
        let summary = s.summary().map_err(|e| e.to_string())?;
        let w = s.weights().map_err(|e| e.to_string())?;
        return Ok(Chosen {
            value: (w, format!("shipped:{} ({summary})", s.name)),
            notes: vec![],
        });
    }
    let names: Vec<&str> = shipped::CHECKPOINTS.iter().map(|s| s.name).collect();
    Ok(Chosen {
        value: (Weights::seeded(0), "seeded:0".into()),
        notes: vec![format!(
            "warning: no shipped checkpoint ({}) was trained for this architecture; using \
             untrained weights (seed 0). Give --weights, or --seed to silence this",
            names.join(", ")
        )],
    })
}
