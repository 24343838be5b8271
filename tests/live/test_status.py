"""The live status server: GET only (405 for the rest), Host header checked, a port in use is
a one-line error."""

from __future__ import annotations

import http.client
import socket

import pytest

from fieldcount.errors import ServiceError
from fieldcount.live.status import StatusServer


@pytest.fixture
def server(tmp_path):
    s = StatusServer(lambda: {"trees": 3}, tmp_path, "127.0.0.1", 0).start()
    yield s
    s.stop()


def _ask(server, method: str, host: str | None = None) -> tuple[int, dict]:
    c = http.client.HTTPConnection(*server.address, timeout=5)
    headers = {} if host is None else {"Host": host}
    c.request(method, "/status.json", headers=headers)
    r = c.getresponse()
    r.read()
    return r.status, dict(r.getheaders())


@pytest.mark.parametrize("method", ["HEAD", "OPTIONS", "POST", "PUT", "DELETE", "PATCH", "BREW"])
def test_every_method_but_get_is_405(server, method):
    code, headers = _ask(server, method)
    assert code == 405 and headers.get("Allow") == "GET"


def test_get_and_host_check(server):
    port = server.address[1]
    assert _ask(server, "GET")[0] == 200
    assert _ask(server, "GET", f"localhost:{port}")[0] == 200
    assert _ask(server, "GET", f"[::1]:{port}")[0] == 200
    assert _ask(server, "GET", f"evil.example:{port}")[0] == 403  # DNS rebinding


def test_port_in_use_is_one_line(tmp_path):
    holder = socket.socket()
    holder.bind(("127.0.0.1", 0))
    holder.listen()
    port = holder.getsockname()[1]
    try:
        with pytest.raises(ServiceError) as e:
            StatusServer(lambda: {}, tmp_path, "127.0.0.1", port)
        assert f"--status-port {port}" in str(e.value) and "\n" not in str(e.value)
    finally:
        holder.close()


def test_exposed_only_beyond_loopback(tmp_path):
    s = StatusServer(lambda: {}, tmp_path, "127.0.0.1", 0)
    assert not s.exposed
    s.httpd.server_close()
