"""Serves the browser demo on localhost, cross-origin isolated (COOP/COEP) so that
onnxruntime-web may use WebAssembly threads.

    python3 examples/web/serve.py --model lite-standard.onnx [--port 8000] [--extra DIR]

`--model` is served as /model.onnx (make it with `phasor-export --variant lite --ops standard`);
`--extra DIR` is served under /extra/ (the browser test's image pairs). Nothing is computed on the
server.
"""

import argparse
import functools
import http.server
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


class Handler(http.server.SimpleHTTPRequestHandler):
    model: Path
    extra: Path | None

    def end_headers(self):
        self.send_header("Cross-Origin-Opener-Policy", "same-origin")
        self.send_header("Cross-Origin-Embedder-Policy", "require-corp")
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def translate_path(self, path):
        clean = path.split("?", 1)[0]
        if clean == "/model.onnx":
            return str(self.model)
        if self.extra is not None and clean.startswith("/extra/"):
            return str(self.extra / clean.removeprefix("/extra/"))
        return super().translate_path(path)

    def log_message(self, *args):
        pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--port", type=int, default=8000)
    ap.add_argument("--extra", type=Path)
    a = ap.parse_args(argv)
    if not a.model.is_file():
        print(f"serve: {a.model}: no such model file", file=sys.stderr)
        return 2
    if not (HERE / "node_modules" / "onnxruntime-web").is_dir():
        print("serve: examples/web/node_modules is missing: run `npm ci --prefix examples/web`", file=sys.stderr)
        return 2
    Handler.model, Handler.extra = a.model.resolve(), a.extra.resolve() if a.extra else None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", a.port), functools.partial(Handler, directory=str(HERE)))
    print(f"serve: http://127.0.0.1:{server.server_address[1]}/", flush=True)
    server.serve_forever()
    return 0


if __name__ == "__main__":
    sys.exit(main())
