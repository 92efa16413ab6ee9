//! The machine a benchmark ran on. Hosts behind a VM change from day to day (an Intel Xeon with
//! AMX one day, an AMD EPYC with AVX2 the next), and a figure means nothing without its CPU.

use serde::{Deserialize, Serialize};

/// The CPU, as far as the platform says.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Host {
    /// The CPU's model name ("Intel(R) Xeon(R) Processor", "AMD EPYC 7B13"), or "unknown".
    pub cpu: String,
    /// Model identifiers where the model name is as vague as "Intel(R) Xeon(R) Processor":
    /// "family 6 model 143", or `None`.
    #[serde(default)]
    pub model_id: Option<String>,
    pub arch: String,
    /// Logical CPUs this process may use.
    pub logical_cpus: usize,
    /// The vector extensions that change the kernels' speed, in [`EXTENSIONS`]' order and
    /// spelling (Linux's /proc/cpuinfo flag names).
    pub extensions: Vec<String>,
}

/// The extensions reported, x86 then Arm: the ones oneDNN, MLAS and tract-linalg pick kernels by.
pub const EXTENSIONS: &[&str] = &[
    "avx",
    "avx2",
    "fma",
    "avx_vnni",
    "avx512f",
    "avx512bw",
    "avx512vl",
    "avx512_vnni",
    "avx512_bf16",
    "avx512_fp16",
    "amx_tile",
    "amx_bf16",
    "amx_int8",
    "asimd",
    "asimddp",
    "sve",
    "sve2",
    "bf16",
    "i8mm",
];

impl Host {
    /// This machine: from /proc/cpuinfo where there is one, from the CPU's own feature bits on
    /// other x86-64 systems, and "unknown" elsewhere.
    pub fn this() -> Host {
        let logical_cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let arch = std::env::consts::ARCH.to_string();
        if let Ok(text) = std::fs::read_to_string("/proc/cpuinfo") {
            if let Some(mut h) = Host::from_cpuinfo(&text) {
                h.logical_cpus = logical_cpus;
                h.arch = arch;
                return h;
            }
        }
        Host {
            cpu: "unknown".into(),
            model_id: None,
            arch,
            logical_cpus,
            extensions: detected_extensions(),
        }
    }

    /// Reads the first processor's block of a Linux /proc/cpuinfo (x86 "model name" and
    /// "flags", Arm "Features" and "CPU part"); `None` when it names no CPU and no flags.
    pub fn from_cpuinfo(text: &str) -> Option<Host> {
        let first = text.split("\n\n").next().unwrap_or("");
        let field = |key: &str| {
            first.lines().find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == key).then(|| v.trim().to_string())
            })
        };
        let cpu = field("model name").or_else(|| field("Hardware"));
        let flags = field("flags").or_else(|| field("Features"));
        if cpu.is_none() && flags.is_none() {
            return None;
        }
        let model_id = match (field("cpu family"), field("model")) {
            (Some(f), Some(m)) => Some(format!("family {f} model {m}")),
            _ => match (field("CPU implementer"), field("CPU part")) {
                (Some(i), Some(p)) => Some(format!("implementer {i} part {p}")),
                _ => None,
            },
        };
        let have: Vec<&str> = flags.as_deref().unwrap_or("").split_whitespace().collect();
        Some(Host {
            cpu: cpu.unwrap_or_else(|| "unknown".into()),
            model_id,
            arch: std::env::consts::ARCH.into(),
            logical_cpus: 1,
            extensions: EXTENSIONS
                .iter()
                .filter(|e| have.contains(e))
                .map(|e| e.to_string())
                .collect(),
        })
    }

    /// One line: "Intel(R) Xeon(R) Processor (family 6 model 143), x86_64, 2 logical CPUs:
    /// avx2 fma avx512f ...".
    pub fn line(&self) -> String {
        let id = self
            .model_id
            .as_ref()
            .map(|m| format!(" ({m})"))
            .unwrap_or_default();
        let ext = if self.extensions.is_empty() {
            "no vector extensions known".to_string()
        } else {
            self.extensions.join(" ")
        };
        format!(
            "{}{id}, {}, {} logical CPUs: {ext}",
            self.cpu, self.arch, self.logical_cpus
        )
    }
}

#[cfg(target_arch = "x86_64")]
fn detected_extensions() -> Vec<String> {
    let mut v = Vec::new();
    let mut push = |on: bool, name: &str| {
        if on {
            v.push(name.to_string());
        }
    };
    push(is_x86_feature_detected!("avx"), "avx");
    push(is_x86_feature_detected!("avx2"), "avx2");
    push(is_x86_feature_detected!("fma"), "fma");
    push(is_x86_feature_detected!("avx512f"), "avx512f");
    push(is_x86_feature_detected!("avx512bw"), "avx512bw");
    push(is_x86_feature_detected!("avx512vl"), "avx512vl");
    push(is_x86_feature_detected!("avx512vnni"), "avx512_vnni");
    push(is_x86_feature_detected!("avx512bf16"), "avx512_bf16");
    v
}

#[cfg(not(target_arch = "x86_64"))]
fn detected_extensions() -> Vec<String> {
    Vec::new()
}

#[cfg(test)]
mod tests {
    use super::*;

    const XEON: &str =
        "processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 143\n\
model name\t: Intel(R) Xeon(R) Processor\nflags\t\t: fpu sse4_2 avx avx2 fma avx512f avx512bw \
avx512vl avx512_vnni avx512_bf16 amx_bf16 amx_tile amx_int8 avx512_fp16\n\nprocessor\t: 1\n\
model name\t: something else\nflags\t\t: fpu\n";

    const EPYC: &str = "processor\t: 0\ncpu family\t: 25\nmodel\t\t: 1\n\
model name\t: AMD EPYC 7B13\nflags\t\t: fpu avx avx2 fma sse4a\n";

    const GRAVITON: &str = "processor\t: 0\nBogoMIPS\t: 243.75\n\
Features\t: fp asimd evtstrm aes asimddp sve i8mm bf16\nCPU implementer\t: 0x41\n\
CPU part\t: 0xd40\n";

    #[test]
    fn cpuinfo_gives_the_first_cpus_name_and_the_listed_extensions_in_order() {
        let h = Host::from_cpuinfo(XEON).unwrap();
        assert_eq!(h.cpu, "Intel(R) Xeon(R) Processor");
        assert_eq!(h.model_id.as_deref(), Some("family 6 model 143"));
        assert_eq!(
            h.extensions,
            [
                "avx",
                "avx2",
                "fma",
                "avx512f",
                "avx512bw",
                "avx512vl",
                "avx512_vnni",
                "avx512_bf16",
                "avx512_fp16",
                "amx_tile",
                "amx_bf16",
                "amx_int8"
            ]
        );
        let e = Host::from_cpuinfo(EPYC).unwrap();
        assert_eq!(e.cpu, "AMD EPYC 7B13");
        assert_eq!(e.extensions, ["avx", "avx2", "fma"]);
        assert!(!e.extensions.iter().any(|x| x.starts_with("avx512")));
    }

    #[test]
    fn arm_cpuinfo_reads_features_and_the_part() {
        let h = Host::from_cpuinfo(GRAVITON).unwrap();
        assert_eq!(h.cpu, "unknown");
        assert_eq!(h.model_id.as_deref(), Some("implementer 0x41 part 0xd40"));
        assert_eq!(h.extensions, ["asimd", "asimddp", "sve", "bf16", "i8mm"]);
    }

    #[test]
    fn text_without_a_cpu_is_not_a_host() {
        assert_eq!(Host::from_cpuinfo(""), None);
        assert_eq!(Host::from_cpuinfo("processor : 0\n"), None);
    }

    #[test]
    fn this_machine_names_itself() {
        let h = Host::this();
        assert!(h.logical_cpus >= 1);
        assert_eq!(h.arch, std::env::consts::ARCH);
        let line = h.line();
        assert!(
            line.contains(&h.cpu) && line.contains("logical CPUs"),
            "{line}"
        );
        #[cfg(target_arch = "x86_64")]
        if is_x86_feature_detected!("avx2") {
            assert!(h.extensions.iter().any(|e| e == "avx2"), "{line}");
        }
    }
}
