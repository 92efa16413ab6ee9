//! Writes the test graphs for the Python tests, re-encodes an ONNX file through the project's
//! messages (`--roundtrip IN OUT`), so pytest can compare bytes with what the `onnx` package wrote,
//! or runs a model in a Rust runtime on `.npy` inputs (`--run tract|ort MODEL IN_DIR OUT_DIR`:
//! `IN_DIR/<input>.npy` in, every output to `OUT_DIR/<output>.npy`).

use std::process::ExitCode;

use prost::Message;

fn run(args: &[String]) -> Result<(), String> {
    match args {
        [flag, input, output] if flag == "--roundtrip" => {
            let bytes = std::fs::read(input).map_err(|e| format!("cannot read {input}: {e}"))?;
            let model = phasor_onnx_proto::ModelProto::decode(bytes.as_slice())
                .map_err(|e| format!("{input}: not an ONNX model: {e}"))?;
            phasor_io::write_atomic(output.as_ref(), &model.encode_to_vec())
                .map_err(|e| format!("cannot write {output}: {e}"))
        }
        [flag, backend, model, input_dir, output_dir] if flag == "--run" => {
            let backend = match backend.as_str() {
                "tract" => phasor_runtime::Backend::Tract,
                "ort" => phasor_runtime::Backend::Ort,
                other => return Err(format!("--run {other}: the backends are tract and ort")),
            };
            let opts = phasor_runtime::Options::default();
            let mut session = phasor_runtime::Session::load(model.as_ref(), backend, &opts)
                .map_err(|e| e.to_string())?;
            let inputs = session
                .input_names()
                .iter()
                .map(|n| phasor_tests::npy::read(&std::path::Path::new(input_dir).join(format!("{n}.npy"))))
                .collect::<Result<Vec<_>, _>>()?;
            let views: Vec<_> = inputs.iter().map(|a| a.view()).collect();
            let outputs = session.run(&views).map_err(|e| e.to_string())?;
            std::fs::create_dir_all(output_dir)
                .map_err(|e| format!("cannot create {output_dir}: {e}"))?;
            for (name, a) in outputs {
                phasor_tests::npy::write(&std::path::Path::new(output_dir).join(format!("{name}.npy")), &a)?;
            }
            Ok(())
        }
        [dir] if !dir.starts_with('-') => {
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {dir}: {e}"))?;
            for (name, g) in phasor_tests::zoo().map_err(|e| e.to_string())? {
                let path = std::path::Path::new(dir).join(format!("{name}.onnx"));
                let bytes = g.to_bytes().map_err(|e| e.to_string())?;
                phasor_io::write_atomic(&path, &bytes)
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            }
            Ok(())
        }
        _ => Err(
            "usage: phasor-test-graphs OUT_DIR | --roundtrip IN.onnx OUT.onnx | --run tract|ort MODEL IN_DIR OUT_DIR"
                .into(),
        ),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("phasor-test-graphs: {e}");
            ExitCode::FAILURE
        }
    }
}
