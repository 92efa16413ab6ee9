//! The choices the paper leaves open, with the defaults of the 5.3M-parameter model.
//! docs/architecture.md says why each default is what it is.

use serde::{Deserialize, Serialize};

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
}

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
        }
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), String> {
        if self.max_disp == 0 || self.max_disp % 4 != 0 {
            return Err(format!(
                "max_disp must be a positive multiple of 4, got {}",
                self.max_disp
            ));
        }
        for (i, (&h, c)) in self.feature_heads.iter().zip([1, 2, 4]).enumerate() {
            let ch = self.feature_channels * c;
            if h == 0 || ch % h != 0 {
                return Err(format!(
                    "feature_heads[{i}] = {h} does not divide {ch} channels"
                ));
            }
        }
        for (i, &h) in self.refine_heads.iter().enumerate() {
            let ch = self.refine_channels << i;
            if h == 0 || ch % h != 0 {
                return Err(format!(
                    "refine_heads[{i}] = {h} does not divide {ch} channels"
                ));
            }
        }
        if self.feature_blocks.iter().any(|&b| b == 0) {
            return Err("feature_blocks must all be at least 1".into());
        }
        if [
            self.feature_channels,
            self.cvr_channels,
            self.cvr_full_channels,
            self.refine_channels,
            self.stream1_channels,
            self.odconv_kernels,
        ]
        .contains(&0)
        {
            return Err("channel counts and odconv_kernels must be positive".into());
        }
        if !(self.ffn_factor > 0.0) {
            return Err(format!(
                "ffn_factor must be positive, got {}",
                self.ffn_factor
            ));
        }
        phasor_ops::Wavelet::new(&self.wavelet, "zero", "Dwt2").map_err(|e| e.message)?;
        Ok(())
    }
}
