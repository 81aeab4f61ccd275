"""The tune page's local web server: the standard library's threading HTTP server.

Every request needs the session's random token (``?token=`` or the ``X-Starfx-Token`` header),
a ``Host`` this server answers to, and, when the browser sends one, an ``Origin`` equal to the
page's own: another site open in the same browser can neither read nor change anything. Each
request runs in a thread of its own, so the page, its state and its saves are answered while
a preview renders; a closed tab only ends its own connection.
"""

from __future__ import annotations

import base64
import hmac
import json
import re
import secrets
import sys
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from starfx.engine.graph.overrides import (
    PairOverrides,
    parse_overrides,
    write_overrides,
)
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.userfiles import nesting_problem
from starfx.errors import ConfigError, StarfxError, one_line
from starfx.tune.controls import controls, saved_nodes, write_tuned_pipeline
from starfx.tune.session import TuneSession

TOKEN_HEADER = "X-Starfx-Token"
MAX_BODY_BYTES = 1 << 20
ASSETS = {"tune.js": "text/javascript", "tune.css": "text/css"}
PIPELINE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


class TuneServer(ThreadingHTTPServer):
    daemon_threads = True  # a request still running does not hold up the server's end
    block_on_close = False

    def __init__(self, session: TuneSession, host: str, port: int, token: str | None = None):
        self.session = session
        self.token = token or secrets.token_urlsafe(24)
        self.host = host
        super().__init__((host, port), TuneHandler)

    @property
    def port(self) -> int:
        return self.server_address[1]

    @property
    def url(self) -> str:
        shown = "127.0.0.1" if self.host in ("", "0.0.0.0", "::") else self.host
        return f"http://{shown}:{self.port}/?token={self.token}"

    def answers_to(self, host_header: str) -> bool:
        """Whether a request's ``Host`` names this server: a loopback name, or the ``--host``
        given (any, when it is a wildcard): a page of another name that resolves here (DNS
        rebinding) is refused."""
        name, _, port = host_header.rpartition(":")
        if port != str(self.port):
            return False
        return name in LOOPBACK_NAMES or self.host in ("", "0.0.0.0", "::") or name == self.host

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A client gone mid-answer (a closed tab) is no error worth a traceback."""
        error = sys.exc_info()[1]
        if isinstance(error, (BrokenPipeError, ConnectionResetError, TimeoutError)):
            return
        super().handle_error(request, client_address)


class TuneHandler(BaseHTTPRequestHandler):
    server: TuneServer
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 (the base's name)
        pass  # the terminal shows the URL and the errors, not every request

    def do_GET(self) -> None:  # noqa: N802 (the standard library's name)
        url = self._checked()
        if url is None:
            return
        if url.path == "/":
            self._send(HTTPStatus.OK, page(self.server.token), "text/html; charset=utf-8")
        elif url.path.startswith("/assets/") and url.path[8:] in ASSETS:
            name = url.path[8:]
            body = resources.files("starfx.tune").joinpath("assets", name).read_bytes()
            self._send(HTTPStatus.OK, body, f"{ASSETS[name]}; charset=utf-8")
        elif url.path == "/api/state":
            self._json(HTTPStatus.OK, self._state())
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page: {url.path}"})

    def do_POST(self) -> None:  # noqa: N802
        url = self._checked()
        if url is None:
            return
        routes = {
            "/api/preview": self._preview,
            "/api/before": self._before,
            "/api/save": self._save,
            "/api/save-pipeline": self._save_pipeline,
        }
        if url.path not in routes:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page: {url.path}"})
            return
        try:
            request = self._body()
            self._json(HTTPStatus.OK, routes[url.path](request))
        except KeyError as error:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no pair {error.args[0]!r} in this shoot"})
        except (ConfigError, ValueError) as error:
            self._json(HTTPStatus.BAD_REQUEST, {"error": str(error)})
        except StarfxError as error:
            self._json(HTTPStatus.UNPROCESSABLE_ENTITY, {"error": str(error)})
        except Exception as error:  # a bug: the page says it, the terminal gets the traceback
            self._json(HTTPStatus.INTERNAL_SERVER_ERROR, {"error": one_line(error)})
            raise

    def _checked(self) -> Any:
        """The request's URL when its token, host and origin are this server's; else None,
        the refusal sent."""
        url = urlsplit(self.path)
        given = parse_qs(url.query).get("token", [""])[0] or self.headers.get(TOKEN_HEADER, "")
        host = self.headers.get("Host", "")
        origin = self.headers.get("Origin")
        if not hmac.compare_digest(given.encode(), self.server.token.encode()):
            problem = "no token, or another: open the URL starfx tune printed"
        elif not self.server.answers_to(host):
            problem = f"this server does not answer to {host!r}"
        elif origin is not None and origin != f"http://{host}":
            problem = f"requests from {origin!r} are refused"
        else:
            return url
        self._json(HTTPStatus.FORBIDDEN, {"error": problem})
        return None

    def _body(self) -> dict[str, Any]:
        given = self.headers.get("Content-Length") or "0"
        length = int(given) if given.strip().isdigit() else -1
        if not 0 <= length <= MAX_BODY_BYTES:
            self.close_connection = True  # the body is not read: the connection cannot go on
            raise ValueError(
                f"Content-Length {given!r}: a request's body is 0 to {MAX_BODY_BYTES} bytes"
            )
        try:
            body = json.loads(self.rfile.read(length) or b"{}")
        except RecursionError:
            raise ValueError("the request is nested too deep") from None
        except ValueError:
            raise ValueError("the request is not JSON") from None
        problem = nesting_problem(body)
        if problem:
            raise ValueError(f"the request is {problem}")
        if not isinstance(body, dict):
            raise ValueError("the request is not a JSON object")
        return body

    def _state(self) -> dict[str, Any]:
        session = self.server.session
        pairs = []
        for name in session.pairs:
            try:
                saved = session.saved(name)
                entry = {"name": name, "saved": _saved_document(saved), "error": None}
            except ConfigError as error:
                entry = {"name": name, "saved": None, "error": str(error)}
            pairs.append({**entry, "lone": session.pair(name).lone})
        return {
            "pipeline": str(session.pipeline.path),
            "out": str(session.out_dir),
            "pairs": pairs,
            "controls": controls(session.look_nodes()),
            # a lone shot's: the pipeline's lone variant (its own highlights, for one)
            "lone_controls": controls(session.look_nodes(lone=True)),
        }

    def _edits(self, request: dict[str, Any]) -> tuple[str, PairOverrides]:
        """The pair a request names and the edits it sends, checked as an overrides file's."""
        name = request.get("pair")
        if not isinstance(name, str):
            raise ValueError("the request names no pair")
        session = self.server.session
        session.pair(name)  # a KeyError for a pair it does not hold
        document = {"params": request.get("params") or {}, "lights": request.get("lights") or []}
        edits = parse_overrides(document, Path("the tune page"))
        return name, edits

    def _preview(self, request: dict[str, Any]) -> dict[str, Any]:
        name, edits = self._edits(request)
        preview = self.server.session.preview(name, edits.params, edits.lights)
        return {
            "image": "data:image/jpeg;base64," + base64.b64encode(preview.jpeg).decode(),
            "width": preview.width,
            "height": preview.height,
            "scale": preview.scale,
            "lights": preview.lights,
            "rejected": preview.rejected,
            "computed": preview.computed,
            "seconds": round(preview.seconds, 4),
            "warnings": preview.warnings,
        }

    def _before(self, request: dict[str, Any]) -> dict[str, Any]:
        name = request.get("pair")
        if not isinstance(name, str):
            raise ValueError("the request names no pair")
        jpeg = self.server.session.before(name)
        return {"image": "data:image/jpeg;base64," + base64.b64encode(jpeg).decode()}

    def _save(self, request: dict[str, Any]) -> dict[str, Any]:
        name, edits = self._edits(request)
        session = self.server.session
        path = session.overrides_file(name)
        params = session.keep_outside_files(name, edits.params)  # copied where runs read them
        write_overrides(PairOverrides(path, params, edits.lights), name)
        return {"path": str(path), "exists": path.is_file()}

    def _save_pipeline(self, request: dict[str, Any]) -> dict[str, Any]:
        name = request.get("name")
        if not isinstance(name, str) or not PIPELINE_NAME.fullmatch(name):
            raise ValueError(
                "a pipeline's name is letters, digits, - and _ (it is written into the output"
                " folder)"
            )
        session = self.server.session
        params = request.get("params") or {}
        document = parse_overrides({"params": params}, Path("the tune page"))
        started_from = load_pipeline(session.pipeline.path)
        tuned = saved_nodes(started_from, session.pipeline, document.params)
        path = write_tuned_pipeline(tuned, session.out_dir / f"{name}.yaml", started_from)
        return {"path": str(path)}

    def _json(self, status: HTTPStatus, document: dict[str, Any]) -> None:
        self._send(status, json.dumps(document).encode(), "application/json")

    def _send(self, status: HTTPStatus, body: bytes, kind: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header(
            "Content-Security-Policy",
            "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
        )
        self.end_headers()
        self.wfile.write(body)


def _saved_document(saved: PairOverrides | None) -> dict[str, Any] | None:
    if saved is None:
        return None
    return {"path": str(saved.path), **{k: v for k, v in saved.record().items() if k != "file"}}


def page(token: str) -> bytes:
    """The page, its token in a meta tag for its scripts."""
    html = resources.files("starfx.tune").joinpath("assets", "tune.html").read_text()
    return html.replace("{{token}}", token).encode()
