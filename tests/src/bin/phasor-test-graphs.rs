//! Writes the test graphs for the Python tests, or re-encodes an ONNX file through the project's
//! messages (`--roundtrip IN OUT`), so pytest can compare bytes with what the `onnx` package wrote.

use std::process::ExitCode;

use prost::Message;

fn run(args: &[String]) -> Result<(), String> {
    match args {
        [flag, input, output] if flag == "--roundtrip" => {
            let bytes = std::fs::read(input).map_err(|e| format!("cannot read {input}: {e}"))?;
            let model = phasor_onnx_proto::ModelProto::decode(bytes.as_slice())
                .map_err(|e| format!("{input}: not an ONNX model: {e}"))?;
            phasor_graph::write_atomic(output.as_ref(), &model.encode_to_vec())
                .map_err(|e| format!("cannot write {output}: {e}"))
        }
        [dir] if !dir.starts_with('-') => {
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {dir}: {e}"))?;
            for (name, g) in phasor_tests::zoo().map_err(|e| e.to_string())? {
                let path = std::path::Path::new(dir).join(format!("{name}.onnx"));
                g.save(&path).map_err(|e| e.to_string())?;
            }
            Ok(())
        }
        _ => Err(
            "usage: phasor-test-graphs OUT_DIR | phasor-test-graphs --roundtrip IN.onnx OUT.onnx"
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
