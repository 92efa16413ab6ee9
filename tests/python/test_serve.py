"""examples/web/serve.py as a hostile client meets it on 127.0.0.1: nothing outside its roots is
served (traversal, doubled slashes, encoded dots, links out), every malformed request gets a
status instead of a traceback or silence, 200 parallel requests are all answered, and a bad or
busy port is a one-line refusal."""

import concurrent.futures
import http.client
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

WEB = Path(__file__).resolve().parents[2] / "examples" / "web"
SERVE = WEB / "serve.py"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("serve")
    (d / "model.onnx").write_bytes(b"not really a model")
    extra = d / "extra"
    (extra / "pairs").mkdir(parents=True)
    (extra / "pairs" / "a.png").write_bytes(b"png bytes")
    (d / "secret.txt").write_text("outside every root")
    os.symlink(d / "secret.txt", extra / "link-out.txt")
    port = free_port()
    p = subprocess.Popen(
        [sys.executable, SERVE, "--model", d / "model.onnx", "--port", str(port), "--extra", extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    line = p.stdout.readline()
    assert line.startswith(f"serve: http://127.0.0.1:{port}/"), line + p.stderr.read()
    yield port, d
    p.terminate()
    p.wait(10)
    assert "Traceback" not in p.stderr.read()


def get(port: int, path: str, timeout: float = 10.0) -> tuple[int, bytes, http.client.HTTPResponse]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    c.putrequest("GET", path, skip_accept_encoding=True)
    c.endheaders()
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, body, r


def test_the_demo_the_model_and_the_extra_folder_are_served_isolated(server):
    port, d = server
    status, body, r = get(port, "/")
    assert status == 200 and b"<html" in body.lower()
    assert r.getheader("Cross-Origin-Opener-Policy") == "same-origin"
    assert r.getheader("Cross-Origin-Embedder-Policy") == "require-corp"
    assert get(port, "/model.onnx")[:2] == (200, b"not really a model")
    assert get(port, "/extra/pairs/a.png")[:2] == (200, b"png bytes")
    assert get(port, "/extra/pairs/a.png?v=1")[:2] == (200, b"png bytes")


@pytest.mark.parametrize(
    "path",
    [
        "/extra/../../../../etc/passwd",
        "/extra//etc/passwd",
        "/extra/../",
        "/extra/",
        "/extra/pairs/",
        "/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
        "/extra/%2e%2e/secret.txt",
        "/extra/link-out.txt",
        "/../secret.txt",
        "//etc/passwd",
        "/node_modules/",
    ],
)
def test_nothing_outside_the_roots_and_no_listing_is_served(server, path):
    port, d = server
    status, body, _ = get(port, path)
    assert status == 404, (path, status, body[:200])
    assert b"root:" not in body and b"outside every root" not in body


@pytest.mark.parametrize("path", ["/%00", "/extra/a%00b.png", "/%ed%a0%80", "/%ff"])
def test_malformed_paths_get_a_400(server, path):
    assert get(server[0], path)[0] == 400, path


def test_an_http_0_9_request_is_answered_and_a_silent_client_is_closed(server):
    port, _ = server
    with socket.create_connection(("127.0.0.1", port), timeout=30) as s:
        s.sendall(b"GET /\r\n")
        answer = s.recv(200)
    assert answer.startswith(b"HTTP/1.0 400"), answer
    # a client that connects and says nothing is disconnected, not waited on for ever
    started = time.monotonic()
    with socket.create_connection(("127.0.0.1", port), timeout=60) as s:
        assert s.recv(10) == b""
    assert time.monotonic() - started < 30


def test_two_hundred_parallel_requests_are_all_answered(server):
    port, _ = server
    with concurrent.futures.ThreadPoolExecutor(200) as pool:
        # a connection the listen queue dropped is retried by the kernel after 1, 3 and 7 s: with
        # a queue of 5 some wait longer than this
        statuses = list(pool.map(lambda _: get(port, "/extra/pairs/a.png", timeout=10)[0], range(200)))
    assert statuses == [200] * 200


def test_a_bad_or_busy_port_is_refused_in_one_line(server, tmp_path):
    port, d = server
    for bad in ["70000", "-1", "http"]:
        o = subprocess.run(
            [sys.executable, SERVE, "--model", d / "model.onnx", "--port", bad], capture_output=True, text=True
        )
        assert o.returncode == 2 and "--port" in o.stderr and "Traceback" not in o.stderr, o.stderr
    o = subprocess.run(
        [sys.executable, SERVE, "--model", d / "model.onnx", "--port", str(port)], capture_output=True, text=True
    )
    assert o.returncode == 2 and f"cannot listen on 127.0.0.1:{port}" in o.stderr, o.stderr
    assert "Traceback" not in o.stderr
    o = subprocess.run(
        [sys.executable, SERVE, "--model", d / "model.onnx", "--extra", tmp_path / "missing"],
        capture_output=True,
        text=True,
    )
    assert o.returncode == 2 and "no such folder" in o.stderr, o.stderr
