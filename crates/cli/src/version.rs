//! What `--version` says: the crate version and the commit, then the opsets and the shipped
//! checkpoints each export gets by default.

use std::sync::OnceLock;

/// `0.1.0 (commit 0123456789ab)`.
pub fn short() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(|| {
        format!(
            "{} (commit {})",
            env!("CARGO_PKG_VERSION"),
            env!("PHASOR_GIT_COMMIT")
        )
    })
}

/// [`short`], the opsets an export writes, and each shipped checkpoint with the variant it fits.
pub fn long() -> &'static str {
    static S: OnceLock<String> = OnceLock::new();
    S.get_or_init(|| {
        let mut text = format!(
            "{}\nONNX opset {} by default (20 to 22 with --opset), domain {} version {}\nshipped weights:",
            short(),
            phasor_graph::DEFAULT_OPSET,
            phasor_ops::DOMAIN,
            phasor_ops::DOMAIN_VERSION
        );
        for s in &phasornet::shipped::CHECKPOINTS {
            let fits = match s.variant() {
                Ok(Some(v)) => format!("the `{v}` variant's default"),
                _ => "an architecture of its own".to_string(),
            };
            text.push_str(&format!("\n  {} ({fits})", s.name));
        }
        text
    })
}
