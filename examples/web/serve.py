"""Serves the browser demo on localhost, cross-origin isolated (COOP/COEP) so that
onnxruntime-web may use WebAssembly threads.

    python3 examples/web/serve.py --model lite-standard.onnx [--port 8000] [--extra DIR]

`--model` is served as /model.onnx (make it with `phasor export --variant lite --ops standard`);
`--extra DIR` is served under /extra/ (the browser test's image pairs). Nothing is computed on the
server, and nothing outside the demo's folder, the model and DIR is ever served: paths are
resolved, links included, and held under their root. Every request gets a status, and an idle
connection is closed after a few seconds.
"""

import argparse
import http.server
import sys
import urllib.parse
from pathlib import Path

HERE = Path(__file__).resolve().parent
# seconds a connection may stay silent before it is closed (a client that never finishes its
# request line, or keeps a connection open without using it)
IDLE_SECONDS = 10
# connections the kernel queues while every thread is busy: a page load opens dozens at once
BACKLOG = 256


class Refused(Exception):
    def __init__(self, status: int, why: str):
        super().__init__(why)
        self.status, self.why = status, why


class Handler(http.server.SimpleHTTPRequestHandler):
    model: Path
    extra: Path | None
    timeout = IDLE_SECONDS

    def __init__(self, *args, **kwargs):
        super().__init__(*args, directory=str(HERE), **kwargs)

    def end_headers(self):
        self.send_header("Cross-Origin-Opener-Policy", "same-origin")
        self.send_header("Cross-Origin-Embedder-Policy", "require-corp")
        self.send_header("Cache-Control", "no-store")
        super().end_headers()

    def parse_request(self):
        self.requestline = str(self.raw_requestline, "iso-8859-1").rstrip("\r\n")
        words = self.requestline.split()
        if len(words) == 2:
            # HTTP/0.9 has no headers, yet the standard parser would wait for them; refuse at
            # once, as 1.0 so that the answer has a status line
            self.command, self.request_version, self.close_connection = None, "HTTP/1.0", True
            self.send_error(400, "HTTP/0.9 requests are not served")
            return False
        return super().parse_request()

    def resolve(self, raw: str) -> Path:
        """The file `raw` names, under its root; Refused where it names nothing servable."""
        path = raw.split("?", 1)[0].split("#", 1)[0]
        try:
            text = urllib.parse.unquote(path, errors="strict")
        except UnicodeDecodeError:
            raise Refused(400, "the path is not UTF-8") from None
        if "\x00" in text:
            raise Refused(400, "the path holds a NUL byte")
        if text == "/model.onnx":
            return self.model
        if self.extra is not None and text.startswith("/extra/"):
            root, rest = self.extra, text.removeprefix("/extra/")
        else:
            root, rest = HERE, text
        parts = [p for p in rest.split("/") if p not in ("", ".")]
        if ".." in parts:
            raise Refused(404, "not found")
        target = root.joinpath(*parts).resolve()
        if not target.is_relative_to(root):
            raise Refused(404, "not found")
        return target

    def translate_path(self, path):
        return str(self.resolve(path))

    def send_head(self):
        try:
            target = self.resolve(self.path)
        except Refused as r:
            self.send_error(r.status, r.why)
            return None
        if target.is_dir() and not (target / "index.html").is_file():
            self.send_error(404, "not found")
            return None
        return super().send_head()

    def list_directory(self, path):
        self.send_error(404, "not found")
        return None

    def log_message(self, *args):
        pass


class Server(http.server.ThreadingHTTPServer):
    request_queue_size = BACKLOG
    daemon_threads = True

    def handle_error(self, request, client_address):
        # one line, not socketserver's traceback: a client that hangs up mid-answer is routine
        print(f"serve: a request from {client_address[0]} failed: {sys.exc_info()[1]!r}", file=sys.stderr)


def port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"{value}: a port is 0 (any free one) to 65535")
    return value


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, required=True, help="the standard-ops export to serve as /model.onnx")
    ap.add_argument("--port", type=port, default=8000, help="the port on 127.0.0.1, 0 to 65535 (default 8000)")
    ap.add_argument("--extra", type=Path, help="a folder to serve under /extra/")
    a = ap.parse_args(argv)
    if not a.model.is_file():
        print(f"serve: {a.model}: no such model file", file=sys.stderr)
        return 2
    if a.extra is not None and not a.extra.is_dir():
        print(f"serve: --extra {a.extra}: no such folder", file=sys.stderr)
        return 2
    if not (HERE / "node_modules" / "onnxruntime-web").is_dir():
        print("serve: examples/web/node_modules is missing: run `npm ci --prefix examples/web`", file=sys.stderr)
        return 2
    Handler.model = a.model.resolve()
    Handler.extra = a.extra.resolve() if a.extra else None
    try:
        server = Server(("127.0.0.1", a.port), Handler)
    except OSError as e:
        print(f"serve: cannot listen on 127.0.0.1:{a.port}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"serve: http://127.0.0.1:{server.server_address[1]}/", flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
