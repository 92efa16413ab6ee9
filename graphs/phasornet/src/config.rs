//! The choices the paper leaves open, with the defaults of the 5.3M-parameter model.
//! docs/architecture.md says why each default is what it is.

use serde::{Deserialize, Serialize};

use crate::Error;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Maximum disparity D in pixels; the 1/4 cost volume has D/4 hypotheses.
    pub max_disp: usize,
    /// Feature channels C at full resolution (2C at 1/2, 4C at 1/4).
    pub feature_channels: usize,
    /// Phase-augmented transformer blocks at 1, 1/2, 1/4.
    pub feature_blocks: [usize; 3],
    /// Attention heads at 1, 1/2, 1/4.
    pub feature_heads: [usize; 3],
    /// GDFN hidden width as a multiple of the channels (Restormer: 2.66).
    pub ffn_factor: f32,
    /// Hidden channels of the cost-volume refinement at 1/4 and 1/2.
    pub cvr_channels: usize,
    /// Hidden channels of the full-resolution cost-volume refinement (a bottleneck).
    pub cvr_full_channels: usize,
    /// GCFRM Stream-2 channels at full resolution (doubling per level to 1/8).
    pub refine_channels: usize,
    /// GCFRM Stream-2 heads at 1, 1/2, 1/4, 1/8.
    pub refine_heads: [usize; 4],
    /// GCFRM Stream-1 (full-resolution conv stream) channels.
    pub stream1_channels: usize,
    /// ODConv candidate kernels.
    pub odconv_kernels: usize,
    /// The WQA wavelet.
    pub wavelet: String,
    /// PAC adds the phase phi(X) to Q_L and K_R; false is the paper's "w/o PAC" ablation (plain
    /// cross-attention).
    pub phase: bool,
    /// Where WQA takes wavelet-processed features: the query only (the paper), Q, K and V
    /// (the "symmetric WQA" ablation), or nowhere (the "w/o WQA" ablation: Restormer's attention).
    pub wqa: WqaForm,
    /// CDGA gates the decoder's skip; false is the "w/o CDGA" ablation (the skip as it is).
    pub cdga: bool,
    /// The scale of the last cost volume and of GCFRM's finest level: 1, the paper's full
    /// resolution, or 2 (not in the paper): both run at 1/2 on the full-resolution features
    /// averaged 2x2, so every parameter keeps its shape, and a learned convex upsampling
    /// (RAFT-Stereo's) brings the refined disparity to full size.
    pub refine_scale: usize,
    /// 0: d_init is the soft-argmin over every hypothesis (the paper). r > 0 (not in the paper):
    /// over the 2r + 1 hypotheses around the most likely one, so that a two-peaked volume at a
    /// depth edge gives one of its depths, not a mean between them (single-modal weighting).
    pub d_init_window: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WqaForm {
    Asymmetric,
    Symmetric,
    None,
}

/// The d_init window of the named variants: the shipped default and `lite` checkpoints were
/// trained with it (docs/training.md). `half-refine` keeps 0, as its measured run was trained,
/// and so does [`Config::default`] (the paper's soft-argmin), because a configuration written
/// before the field existed means 0.
pub const DEFAULT_VARIANT_WINDOW: u32 = 8;

/// The named configurations: the shipped default architecture, the paper's ablations of it, and
/// a light model for CPUs.
pub const VARIANTS: [&str; 7] = [
    "default",
    "no-pac",
    "no-wqa",
    "no-cdga",
    "symmetric-wqa",
    "lite",
    "half-refine",
];

/// The field defaults: the paper's model as the paper gives it. A configuration file that names no
/// variant builds on these, so that every weights.json written before a field existed keeps its
/// meaning. The `default` *variant* differs from it in [`DEFAULT_VARIANT_WINDOW`].
impl Default for Config {
    fn default() -> Self {
        Config {
            max_disp: 192,
            feature_channels: 32,
            feature_blocks: [1, 2, 4],
            feature_heads: [1, 2, 4],
            ffn_factor: 2.66,
            cvr_channels: 88,
            cvr_full_channels: 32,
            refine_channels: 32,
            refine_heads: [1, 2, 4, 8],
            stream1_channels: 16,
            odconv_kernels: 4,
            wavelet: "db3".into(),
            phase: true,
            wqa: WqaForm::Asymmetric,
            cdga: true,
            refine_scale: 1,
            d_init_window: 0,
        }
    }
}

impl Config {
    /// The named configuration `name` (one of [`VARIANTS`]).
    pub fn variant(name: &str) -> Result<Config, Error> {
        Config::named(name).map_err(Error::Config)
    }

    fn named(name: &str) -> Result<Config, String> {
        let mut c = Config {
            d_init_window: DEFAULT_VARIANT_WINDOW,
            ..Config::default()
        };
        match name {
            "default" => {}
            "no-pac" => c.phase = false,
            "no-wqa" => c.wqa = WqaForm::None,
            "no-cdga" => c.cdga = false,
            "symmetric-wqa" => c.wqa = WqaForm::Symmetric,
            "lite" => {
                c.feature_channels = 16;
                c.feature_blocks = [1, 1, 2];
                c.cvr_channels = 36;
                c.cvr_full_channels = 16;
                c.refine_channels = 16;
                c.stream1_channels = 8;
            }
            "half-refine" => {
                // its measured run (docs/training.md) was trained with the paper's soft-argmin
                c.d_init_window = 0;
                c.refine_scale = 2;
            }
            other => {
                return Err(format!(
                    "unknown variant `{other}`; the variants are {}",
                    VARIANTS.join(", ")
                ))
            }
        }
        Ok(c)
    }

    /// A configuration file's contents: the fields of [`Config`], each optional, over the
    /// variant its `"variant"` field names, else over `base` (a variant named on the command
    /// line), else over the field defaults ([`Config::default`], not the `default` variant).
    pub fn from_json(text: &str, base: Option<&str>) -> Result<Config, Error> {
        Config::parse(text, base).map_err(Error::Config)
    }

    fn parse(text: &str, base: Option<&str>) -> Result<Config, String> {
        let mut value = parse_unique_keys(text)?;
        let base = match (
            value.as_object_mut().and_then(|o| o.remove("variant")),
            base,
        ) {
            (Some(_), Some(b)) => {
                return Err(format!(
                    "names a variant, and so does the command line (`{b}`); give one"
                ))
            }
            (None, None) => Config::default(),
            (None, Some(b)) => Config::named(b)?,
            (Some(serde_json::Value::String(v)), None) => Config::named(&v)?,
            (Some(other), None) => return Err(format!("`variant` must be a name, got {other}")),
        };
        let mut merged = serde_json::to_value(&base).map_err(|e| e.to_string())?;
        if let (Some(m), Some(o)) = (merged.as_object_mut(), value.as_object()) {
            for (k, v) in o {
                m.insert(k.clone(), v.clone());
            }
        } else {
            return Err("a configuration is a JSON object".into());
        }
        serde_json::from_value(merged).map_err(|e| e.to_string())
    }

    /// The fields where `other` differs from `self`, as `name: mine vs theirs`, by name.
    pub fn differences(&self, other: &Config) -> Vec<String> {
        let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
            (serde_json::to_value(self), serde_json::to_value(other))
        else {
            return vec!["the configurations cannot be compared".into()];
        };
        a.iter()
            .filter(|(k, v)| b.get(*k) != Some(*v))
            .map(|(k, v)| {
                let theirs = b.get(k).map_or("nothing".into(), |t| t.to_string());
                format!("{k}: {v} vs {theirs}")
            })
            .collect()
    }
}

/// `text` as JSON, refusing an object that gives one key twice: serde_json would keep the last
/// value without a word, and a configuration's author means one of them.
fn parse_unique_keys(text: &str) -> Result<serde_json::Value, String> {
    use serde::de::{Deserializer, Error as _, MapAccess, SeqAccess, Visitor};
    struct Unique(serde_json::Value);
    impl<'de> Deserialize<'de> for Unique {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Unique, D::Error> {
            d.deserialize_any(UniqueVisitor).map(Unique)
        }
    }
    struct UniqueVisitor;
    impl<'de> Visitor<'de> for UniqueVisitor {
        type Value = serde_json::Value;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON value")
        }
        fn visit_bool<E>(self, v: bool) -> Result<Self::Value, E> {
            Ok(v.into())
        }
        fn visit_i64<E>(self, v: i64) -> Result<Self::Value, E> {
            Ok(v.into())
        }
        fn visit_u64<E>(self, v: u64) -> Result<Self::Value, E> {
            Ok(v.into())
        }
        fn visit_f64<E>(self, v: f64) -> Result<Self::Value, E> {
            Ok(v.into())
        }
        fn visit_str<E>(self, v: &str) -> Result<Self::Value, E> {
            Ok(v.into())
        }
        fn visit_unit<E>(self) -> Result<Self::Value, E> {
            Ok(serde_json::Value::Null)
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let mut items = Vec::new();
            while let Some(Unique(v)) = seq.next_element()? {
                items.push(v);
            }
            Ok(items.into())
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut out = serde_json::Map::new();
            while let Some(key) = map.next_key::<String>()? {
                if out.contains_key(&key) {
                    return Err(A::Error::custom(format!("the key `{key}` is given twice")));
                }
                let Unique(v) = map.next_value()?;
                out.insert(key, v);
            }
            Ok(out.into())
        }
    }
    serde_json::from_str::<Unique>(text)
        .map(|u| u.0)
        .map_err(|e| e.to_string())
}

/// The range each field may take. The bounds keep the largest configuration exportable in
/// seconds and in a few GB (widths up to 4x the default, up to 8 blocks per level); the model
/// is not meant to be scaled beyond them.
pub const MAX_DISP_RANGE: (usize, usize) = (4, 1024);
pub const CHANNELS_MAX: usize = 128;
pub const CVR_CHANNELS_MAX: usize = 256;
pub const BLOCKS_MAX: usize = 8;
pub const ODCONV_KERNELS_MAX: usize = 16;
pub const FFN_FACTOR_MAX: f32 = 8.0;

impl Config {
    /// Checks every field against its range; the message names the field.
    pub fn validate(&self) -> Result<(), Error> {
        self.check_fields().map_err(Error::Config)
    }

    fn check_fields(&self) -> Result<(), String> {
        let (dmin, dmax) = MAX_DISP_RANGE;
        if !self.max_disp.is_multiple_of(4) || !(dmin..=dmax).contains(&self.max_disp) {
            return Err(format!(
                "max_disp must be a multiple of 4 from {dmin} to {dmax}, got {}",
                self.max_disp
            ));
        }
        for (name, v, max) in [
            ("feature_channels", self.feature_channels, CHANNELS_MAX),
            ("cvr_channels", self.cvr_channels, CVR_CHANNELS_MAX),
            ("cvr_full_channels", self.cvr_full_channels, CHANNELS_MAX),
            ("refine_channels", self.refine_channels, CHANNELS_MAX),
            ("stream1_channels", self.stream1_channels, CHANNELS_MAX),
            ("odconv_kernels", self.odconv_kernels, ODCONV_KERNELS_MAX),
        ] {
            if !(1..=max).contains(&v) {
                return Err(format!("{name} must be from 1 to {max}, got {v}"));
            }
        }
        for (i, &b) in self.feature_blocks.iter().enumerate() {
            if !(1..=BLOCKS_MAX).contains(&b) {
                return Err(format!(
                    "feature_blocks[{i}] must be from 1 to {BLOCKS_MAX}, got {b}"
                ));
            }
        }
        for (i, (&h, c)) in self.feature_heads.iter().zip([1, 2, 4]).enumerate() {
            let ch = self.feature_channels * c;
            if h == 0 || !ch.is_multiple_of(h) {
                return Err(format!(
                    "feature_heads[{i}] = {h} does not divide {ch} channels"
                ));
            }
        }
        for (i, &h) in self.refine_heads.iter().enumerate() {
            let ch = self.refine_channels << i;
            if h == 0 || !ch.is_multiple_of(h) {
                return Err(format!(
                    "refine_heads[{i}] = {h} does not divide {ch} channels"
                ));
            }
        }
        if !(self.ffn_factor > 0.0 && self.ffn_factor <= FFN_FACTOR_MAX) {
            return Err(format!(
                "ffn_factor must be above 0 and at most {FFN_FACTOR_MAX}, got {}",
                self.ffn_factor
            ));
        }
        let narrowest = self.feature_channels.min(self.refine_channels);
        if (narrowest as f32 * self.ffn_factor) < 1.0 {
            return Err(format!(
                "ffn_factor {} gives the GDFN of {narrowest} channels no hidden channel",
                self.ffn_factor
            ));
        }
        if !matches!(self.refine_scale, 1 | 2) {
            return Err(format!(
                "refine_scale must be 1 or 2, got {}",
                self.refine_scale
            ));
        }
        if self.d_init_window > i32::MAX as u32 {
            return Err(format!(
                "d_init_window must be at most 2^31 - 1, got {}",
                self.d_init_window
            ));
        }
        phasor_ops::Wavelet::new(&self.wavelet, "zero", "Dwt2").map_err(|e| e.message)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_are_valid_and_files_build_on_them() {
        for v in VARIANTS {
            assert_eq!(
                Config::variant(v)
                    .unwrap()
                    .validate()
                    .map_err(|e| e.to_string()),
                Ok(()),
                "{v}"
            );
        }
        assert!(Config::variant("tiny")
            .unwrap_err()
            .to_string()
            .contains("no-pac, no-wqa"));
        let c = Config::from_json(r#"{"variant": "lite", "max_disp": 96}"#, None).unwrap();
        assert_eq!((c.feature_channels, c.max_disp), (16, 96));
        let c = Config::from_json(r#"{"cdga": false}"#, Some("no-pac")).unwrap();
        assert!(!c.cdga && !c.phase && c.wqa == WqaForm::Asymmetric);
        assert_eq!(Config::from_json("{}", None).unwrap(), Config::default());
        // a file without a variant, like every weights.json from before d_init_window, means 0;
        // the variants have the shipped window, but for half-refine's measured run
        let old = Config::from_json(r#"{"max_disp": 192, "cdga": true}"#, None).unwrap();
        assert_eq!(old.d_init_window, 0);
        let window = |v: &str| Config::variant(v).unwrap().d_init_window;
        assert_eq!(window("default"), DEFAULT_VARIANT_WINDOW);
        assert_eq!(window("no-pac"), DEFAULT_VARIANT_WINDOW);
        assert_eq!(window("symmetric-wqa"), DEFAULT_VARIANT_WINDOW);
        assert_eq!(window("lite"), DEFAULT_VARIANT_WINDOW);
        assert_eq!(window("half-refine"), 0);
        let named = Config::from_json(r#"{"variant": "default"}"#, None).unwrap();
        assert_eq!(named, Config::variant("default").unwrap());
        assert_eq!(
            Config::default().differences(&named),
            ["d_init_window: 0 vs 8"]
        );
        assert!(named.differences(&named).is_empty());
        let e = Config::from_json(r#"{"variant": "lite"}"#, Some("no-pac"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("give one"), "{e}");
        let e = Config::from_json(r#"{"wqa": "both"}"#, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unknown variant `both`") || e.contains("asymmetric"),
            "{e}"
        );
        let e = Config::from_json(r#"{"colour": 1}"#, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("colour"), "{e}");
    }

    /// A change that breaks one field.
    type Mutation = fn(&mut Config);

    #[test]
    fn a_key_given_twice_is_refused_at_any_depth() {
        let e = Config::from_json(r#"{"max_disp": 96, "max_disp": 128}"#, None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the key `max_disp` is given twice at line 1 column 27"
        );
        let e = Config::from_json(
            r#"{"feature_heads": [1, 2, 4], "x": {"a": 1, "a": 2}}"#,
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(e.starts_with("the key `a` is given twice"), "{e}");
        // the same key in two objects is no repeat; values of every JSON kind come through
        let c = Config::from_json(r#"{"cdga": false, "feature_heads": [1, 2, 4]}"#, None).unwrap();
        assert!(!c.cdga);
        let v = parse_unique_keys(r#"{"a": {"k": 1}, "b": {"k": [true, null, -2, 3.5, "s"]}}"#);
        assert_eq!(
            v.unwrap(),
            serde_json::json!({"a": {"k": 1}, "b": {"k": [true, null, -2, 3.5, "s"]}})
        );
    }

    #[test]
    fn every_field_is_range_checked() {
        assert_eq!(
            Config::default().validate().map_err(|e| e.to_string()),
            Ok(())
        );
        let bad: [(&str, Mutation); 19] = [
            ("refine_scale must be 1 or 2, got 4", |c| c.refine_scale = 4),
            ("refine_scale must be 1 or 2, got 0", |c| c.refine_scale = 0),
            (
                "d_init_window must be at most 2^31 - 1, got 2147483648",
                |c| c.d_init_window = 1 << 31,
            ),
            ("feature_heads[1] = 0 does not divide 64", |c| {
                c.feature_heads[1] = 0
            }),
            ("feature_heads[2] = 3 does not divide 128", |c| {
                c.feature_heads[2] = 3
            }),
            ("refine_heads[3] = 0 does not divide 256", |c| {
                c.refine_heads[3] = 0
            }),
            ("refine_heads[2] = 3 does not divide 128", |c| {
                c.refine_heads[2] = 3
            }),
            ("ffn_factor must be above 0", |c| c.ffn_factor = 0.0),
            (
                "ffn_factor 0.01 gives the GDFN of 32 channels no hidden",
                |c| c.ffn_factor = 0.01,
            ),
            ("unknown wavelet `sym4`", |c| c.wavelet = "sym4".into()),
            ("max_disp", |c| c.max_disp = 100_000),
            ("max_disp", |c| c.max_disp = 0),
            ("feature_channels", |c| c.feature_channels = usize::MAX),
            ("cvr_channels", |c| c.cvr_channels = 4_000_000_000),
            ("odconv_kernels", |c| c.odconv_kernels = 100_000_000),
            ("feature_blocks[0]", |c| c.feature_blocks[0] = 1_000_000),
            ("ffn_factor", |c| c.ffn_factor = 1e30),
            ("ffn_factor", |c| c.ffn_factor = f32::NAN),
            ("stream1_channels", |c| c.stream1_channels = 0),
        ];
        for (field, set) in bad {
            let mut c = Config::default();
            set(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.starts_with(field), "{field}: {e}");
        }
        // at the limits: heads that divide their channels, one hidden GDFN channel
        let good: [fn(&mut Config); 3] = [
            |c| c.feature_heads = [1, 4, 8],
            |c| c.refine_heads = [2, 4, 8, 16],
            |c| c.ffn_factor = 1.0 / 32.0,
        ];
        for set in good {
            let mut c = Config::default();
            set(&mut c);
            assert_eq!(c.validate().map_err(|e| e.to_string()), Ok(()), "{c:?}");
        }
    }
}
