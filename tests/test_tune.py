"""``starfx tune``'s server: what it refuses (token, origin, host, paths, other addresses), what
a change recomputes, what it saves, and that it keeps answering while a preview renders or
after a tab goes away."""

from __future__ import annotations

import base64
import http.client
import json
import shutil
import socket
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import copy_demo_pair

from starfx.cli import main, parse
from starfx.engine.graph.overrides import read_overrides
from starfx.engine.graph.pipeline import load_pipeline
from starfx.engine.imaging.imageio import read_image
from starfx.engine.run.planning import plan_pair
from starfx.engine.shoot.pairs import discover_pairs
from starfx.engine.store.cache import Cache
from starfx.tune import controls
from starfx.tune.server import TOKEN_HEADER, TuneServer
from starfx.tune.session import TuneSession

STEREO = {"features", "calibration", "disparity", "filtering"}


class Tune:
    def __init__(self, server: TuneServer, shoot: Path, out: Path):
        self.server, self.shoot, self.out = server, shoot, out

    def ask(
        self,
        method: str,
        path: str,
        body: dict | None = None,
        token: str | None = "",
        headers: dict | None = None,
    ) -> tuple[int, dict]:
        """A request as a page would make it: the token in its header unless ``token`` is
        None (none) or given (another)."""
        connection = http.client.HTTPConnection("127.0.0.1", self.server.port, timeout=120)
        sent = dict(headers or {})
        if token is not None:
            sent[TOKEN_HEADER] = token or self.server.token
        payload = None if body is None else json.dumps(body)
        if payload is not None:
            sent["Content-Type"] = "application/json"
        connection.request(method, path, body=payload, headers=sent)
        answer = connection.getresponse()
        data = answer.read()
        connection.close()
        kind = answer.getheader("Content-Type", "")
        return answer.status, json.loads(data) if kind.startswith("application/json") else {}

    def preview(self, params=None, lights=None) -> tuple[int, dict]:
        body = {"pair": "demo", "params": params or {}, "lights": lights or []}
        return self.ask("POST", "/api/preview", body)


def _serve(session: TuneSession, host: str = "127.0.0.1") -> TuneServer:
    server = TuneServer(session, host, 0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


@pytest.fixture(scope="module")
def tune(demo_run, tmp_path_factory):
    """A tune server over a shoot holding the demo pair, its cache the demo run's."""
    root = tmp_path_factory.mktemp("tune")
    shoot = copy_demo_pair(demo_run, root / "shoot", "demo")
    pairs = discover_pairs([shoot]).pairs
    cache = Cache(demo_run.out.parent / "cache")
    session = TuneSession(pairs, load_pipeline("default"), cache, root / "out")
    server = _serve(session)
    yield Tune(server, shoot, root / "out")
    server.shutdown()
    server.server_close()


def test_the_page_and_its_state_are_served_with_the_token(tune):
    status, state = tune.ask("GET", "/api/state")
    assert status == 200 and [pair["name"] for pair in state["pairs"]] == ["demo"]
    nodes = [group["node"] for group in state["controls"]]
    assert nodes == ["highlights", "color", "luminance", "render"]
    render = next(group for group in state["controls"] if group["node"] == "render")
    size = next(param for param in render["params"] if param["name"] == "size_fraction")
    assert size["kind"] == "number" and size["low"] == 0.0 and size["value"] == 0.3
    texture = next(param for param in render["params"] if param["name"] == "texture")
    assert "star-filter-6" in texture["choices"]
    connection = http.client.HTTPConnection("127.0.0.1", tune.server.port, timeout=30)
    connection.request("GET", f"/?token={tune.server.token}")
    page = connection.getresponse()
    assert page.status == 200 and tune.server.token in page.read().decode()
    assert "default-src 'self'" in page.getheader("Content-Security-Policy")


@pytest.mark.parametrize(
    ("token", "headers", "why"),
    [
        (None, {}, "no token"),
        ("x" * 32, {}, "no token, or another"),
        ("", {"Origin": "http://evil.example"}, "requests from 'http://evil.example'"),
        ("", {"Host": "evil.example"}, "does not answer to 'evil.example:"),
    ],
)
def test_requests_without_the_token_or_from_elsewhere_are_refused(tune, token, headers, why):
    if "Host" in headers:
        headers = {"Host": f"{headers['Host']}:{tune.server.port}"}
    for method, path, body in (
        ("GET", "/api/state", None),
        ("GET", "/", None),
        ("POST", "/api/save", {"pair": "demo", "lights": [{"x": 1, "y": 1, "star": "off"}]}),
    ):
        status, answer = tune.ask(method, path, body, token=token, headers=headers)
        assert status == 403 and why in answer["error"], (method, path)
    assert not (tune.out / "starfx-overrides").exists(), "nothing was saved"


def test_the_page_own_origin_is_accepted(tune):
    origin = {"Origin": f"http://127.0.0.1:{tune.server.port}"}
    assert tune.ask("GET", "/api/state", headers=origin)[0] == 200


def test_no_file_outside_the_assets_is_served_and_any_readable_texture_is_tried(tune, tmp_path):
    for path in ("/../../etc/passwd", "/assets/../server.py", "/assets/%2e%2e/session.py"):
        assert tune.ask("GET", path)[0] == 404, path
    outside = tmp_path / "texture.png"
    outside.write_bytes((tune.shoot / "demo_L.png").read_bytes())
    status, answer = tune.preview({"render": {"texture": str(outside)}})
    assert status == 200, answer
    status, answer = tune.preview({"render": {"texture": "/etc/passwd"}})
    assert status == 422 and "/etc/passwd" in answer["error"], "checked as a run checks it"
    status, answer = tune.ask("POST", "/api/preview", {"pair": "../demo"})
    assert status == 404 and "no pair" in answer["error"]
    for name in ("../escaped", "/tmp/escaped", "a/b", ".hidden"):
        status, answer = tune.ask("POST", "/api/save-pipeline", {"name": name, "params": {}})
        assert status == 400, name
    assert not list(tmp_path.parent.glob("escaped*")) and not Path("/tmp/escaped.yaml").exists()
    inside = tune.shoot / "my-texture.png"
    inside.write_bytes((tune.shoot / "demo_L.png").read_bytes())
    try:
        assert tune.preview({"render": {"texture": str(inside)}})[0] == 200
    finally:
        inside.unlink()


def _addresses() -> set[str]:
    """This machine's IPv4 addresses other than loopback."""
    found = set()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("192.0.2.123", 9))  # no packet is sent: the route picks the address
            found.add(probe.getsockname()[0])
        except OSError:
            pass
    for *_, address in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
        found.add(address[0])
    return {address for address in found if not address.startswith("127.")}


def _reachable(address: str, port: int) -> bool:
    try:
        with socket.create_connection((address, port), timeout=3):
            return True
    except OSError:
        return False


def test_it_listens_on_loopback_only_unless_host_says_otherwise(tune):
    assert tune.server.socket.getsockname()[0] == "127.0.0.1"
    assert _reachable("127.0.0.1", tune.server.port)
    others = _addresses()
    for address in others:
        assert not _reachable(address, tune.server.port), address
    everywhere = _serve(tune.server.session, host="0.0.0.0")
    try:
        assert everywhere.socket.getsockname()[0] == "0.0.0.0"
        for address in others:  # the check above would have seen a server listening there
            assert _reachable(address, everywhere.port), address
    finally:
        everywhere.shutdown()
        everywhere.server_close()


def test_a_render_change_recomputes_render_alone_and_a_light_edit_the_look(tune):
    status, first = tune.preview()
    assert status == 200 and first["image"].startswith("data:image/jpeg;base64,")
    assert first["width"] == 1200 and not STEREO & set(first["computed"])
    status, bigger = tune.preview({"render": {"size_fraction": 0.45}})
    assert status == 200 and bigger["computed"] == ["render"]
    assert bigger["image"] != first["image"]
    target = max(first["lights"], key=lambda light: light["luminance"])
    off = {"x": target["x"], "y": target["y"], "star": "off"}
    status, edited = tune.preview({"render": {"size_fraction": 0.45}}, [off])
    assert status == 200 and edited["computed"] == [
        "highlights+edits",
        "color",
        "luminance",
        "render",
    ]
    turned = [light for light in edited["lights"] if light.get("by_hand") == "off"]
    assert len(turned) == 1 and turned[0]["luminance"] == 0.0
    assert tune.preview({"render": {"size_fraction": 0.45}}, [off])[1]["computed"] == []


def test_a_bad_param_is_a_clear_refusal(tune):
    status, answer = tune.preview({"render": {"size_fraction": -1}})
    assert status == 400 and "size_fraction must be" in answer["error"]
    status, answer = tune.preview({"render": {"sise_fraction": 0.2}})
    assert status == 400 and "did you mean 'size_fraction'" in answer["error"]
    status, answer = tune.preview(lights=[{"x": 1, "y": 2, "star": "maybe"}])
    assert status == 400 and "star must be one of on, off, add" in answer["error"]


def test_save_writes_the_overrides_that_a_run_then_plans_with(tune):
    lights = [{"x": 100.0, "y": 700.0, "star": "add", "radius_px": 3}]
    body = {"pair": "demo", "params": {"luminance": {"c_intensity": 1.3}}, "lights": lights}
    status, saved = tune.ask("POST", "/api/save", body)
    path = tune.out / "starfx-overrides" / "demo.yaml"
    try:
        assert status == 200 and saved["path"] == str(path) and path.is_file()
        overrides = read_overrides(path)
        assert overrides.params == {"luminance": {"c_intensity": 1.3}}
        assert [light.star for light in overrides.lights] == ["add"]
        state = tune.ask("GET", "/api/state")[1]
        assert state["pairs"][0]["saved"]["lights"] == lights
        pair = discover_pairs([tune.shoot]).pairs[0]
        cache = Cache(tune.out / "cache")
        plan = plan_pair(pair, load_pipeline("default"), cache, path.parent)
        assert (
            plan.pipeline.nodes["luminance"].params["c_intensity"] == 1.3 and plan.overrides.lights
        )
    finally:
        path.unlink(missing_ok=True)


def test_save_as_pipeline_writes_a_variant_of_the_pipeline_it_started_from(tune):
    params = {"render": {"size_fraction": 0.4, "strength": 1.0}, "color": {}}
    body = {"name": "tuned", "params": params}
    status, saved = tune.ask("POST", "/api/save-pipeline", body)
    assert status == 200 and saved["path"] == str(tune.out / "tuned.yaml")
    text = (tune.out / "tuned.yaml").read_text()
    assert "extends: default" in text and "strength" not in text, "only what differs"
    pipeline = load_pipeline(tune.out / "tuned.yaml")
    assert pipeline.nodes["render"].params["size_fraction"] == 0.4


def test_a_tuned_pipeline_keeps_what_tune_s_set_changed(tmp_path):
    started_from = load_pipeline("default")
    pipeline = load_pipeline(
        "default", ["disparity.block_size=7", "luminance.impl=paper", "render.strength=1.2"]
    )
    nodes = controls.saved_nodes(started_from, pipeline, {"render": {"size_fraction": 0.4}})
    assert nodes["disparity"] == {"params": {"block_size": 7}}
    assert nodes["render"] == {"params": {"size_fraction": 0.4, "strength": 1.2}}
    assert nodes["luminance"]["impl"] == "paper"
    assert set(nodes) == {"disparity", "luminance", "render"}
    path = controls.write_tuned_pipeline(nodes, tmp_path / "tuned.yaml", started_from)
    tuned = load_pipeline(path)
    for name, node in pipeline.nodes.items():
        if name != "render":
            assert (tuned.nodes[name].impl, tuned.nodes[name].params) == (node.impl, node.params)
    assert tuned.nodes["render"].params == {**pipeline.nodes["render"].params, "size_fraction": 0.4}
    _, args = parse(["tune", "shoot", "--set", "render.strength=1.2"])
    assert args.overrides == ["render.strength=1.2"]


def test_it_answers_while_a_preview_renders_and_after_a_tab_goes_away(tune):
    session = tune.server.session
    answers: list[int] = []
    with session._lock:  # a preview that takes as long as this block
        waiting = threading.Thread(
            target=lambda: answers.append(tune.preview({"render": {"strength": 0.7}})[0])
        )
        waiting.start()
        time.sleep(0.3)
        started = time.monotonic()
        assert tune.ask("GET", "/api/state")[0] == 200
        assert time.monotonic() - started < 5 and not answers, "answered while it rendered"
    waiting.join(60)
    assert answers == [200]
    for _ in range(3):  # a tab closed mid-request: its connection ends, the server does not
        with socket.create_connection(("127.0.0.1", tune.server.port)) as gone:
            body = json.dumps({"pair": "demo", "params": {"render": {"strength": 0.8}}})
            head = (
                f"POST /api/preview HTTP/1.1\r\nHost: 127.0.0.1:{tune.server.port}\r\n"
                f"{TOKEN_HEADER}: {tune.server.token}\r\nContent-Length: {len(body)}\r\n\r\n"
            )
            gone.sendall((head + body).encode())
    with socket.create_connection(("127.0.0.1", tune.server.port)) as half:
        half.sendall(b"POST /api/preview HTTP/1.1\r\nContent-Length: 500\r\n\r\n{")
    assert tune.ask("GET", "/api/state")[0] == 200
    assert tune.preview({"render": {"strength": 0.9}})[0] == 200


def test_a_missing_shoot_or_a_taken_port_is_one_line(tune, tmp_path, capsys):
    assert main(["tune", str(tmp_path / "nowhere"), "-o", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "nowhere: no such file or folder" in error
    taken = ["tune", str(tune.shoot), "-o", str(tmp_path / "out"), "--port", str(tune.server.port)]
    assert main([*taken, "--cache", str(tmp_path / "cache")]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "cannot serve there" in error and "--port 0" in error


def test_a_large_photo_is_previewed_shrunk_and_looks_like_its_result_shrunk(tune, demo_run):
    """At preview size the render works on the photo shrunk, its lights scaled: the preview
    is the full result shrunk (a mean of at most 3 levels off on the stars' pixels), nearer it
    than a preview of another look is, and the records stay in image pixels."""
    pairs = list(tune.server.session.pairs.values())
    session = TuneSession(pairs, load_pipeline("default"), tune.server.session.cache, tune.out, 600)
    preview = session.preview("demo", {}, ())
    assert (preview.width, preview.height, preview.scale) == (600, 400, 0.5)
    rows = demo_run.manifest()["highlights"]
    assert [(r["x"], r["y"]) for r in preview.lights] == [(r["x"], r["y"]) for r in rows]

    def shrunk(pixels):
        return cv2.resize(pixels, (600, 400), interpolation=cv2.INTER_AREA).astype(float)

    result = shrunk(read_image(demo_run.out / "demo.png").pixels)
    base = shrunk(read_image(pairs[0].base).pixels)
    star = np.abs(result - base).sum(axis=2) > 30  # where the result's stars show
    assert star.mean() > 0.002

    def off_by(shown: bytes) -> float:
        decoded = cv2.imdecode(np.frombuffer(shown, np.uint8), cv2.IMREAD_COLOR)
        return float(np.abs(cv2.cvtColor(decoded, cv2.COLOR_BGR2RGB) - result)[star].mean())

    assert off_by(preview.jpeg) <= 3.0, "the preview is the export shrunk, within 3 levels"
    for other in ({"size_fraction": 0.45}, {"strength": 0.7}):
        assert off_by(preview.jpeg) < off_by(session.preview("demo", {"render": other}, ()).jpeg)


def test_a_cache_cleared_under_the_page_is_filled_again(tune):
    """The stereo entries removed (``starfx cache clear`` while tuning): the pair is run again,
    and its entries are back under the same keys."""
    session = tune.server.session
    assert tune.preview()[0] == 200
    for name in ("features", "calibration", "disparity", "filtering"):
        manifest = json.loads((tune.out / "demo.json").read_text())
        session.cache.discard(manifest["nodes"][name]["key"])
    session._memo.clear()
    status, again = tune.preview({"render": {"strength": 0.6}})
    assert status == 200 and again["computed"][-1] == "render"
    manifest = json.loads((tune.out / "demo.json").read_text())
    assert not manifest["nodes"]["filtering"]["cached"], "the pair was run again"
    assert session.cache.get(manifest["nodes"]["filtering"]["key"]) is not None


def test_save_as_pipeline_takes_a_texture_of_the_shoot_and_refuses_one_elsewhere(tune, tmp_path):
    inside = tune.shoot / "shoot-texture.png"
    outside = tmp_path / "texture.png"
    for path in (inside, outside):
        path.write_bytes((tune.shoot / "demo_L.png").read_bytes())
    try:
        body = {"name": "textured", "params": {"render": {"texture": str(inside)}}}
        assert tune.ask("POST", "/api/save-pipeline", body)[0] == 200
        body = {"name": "elsewhere", "params": {"render": {"texture": str(outside)}}}
        assert tune.ask("POST", "/api/save-pipeline", body)[0] == 200, "a pipeline names any file"
        assert str(outside) in (tune.out / "elsewhere.yaml").read_text()
    finally:
        inside.unlink()


def _raw(tune, request: bytes) -> bytes:
    """What the server answers to ``request`` sent as is, within 20 s."""
    with socket.create_connection(("127.0.0.1", tune.server.port), timeout=20) as connection:
        connection.sendall(request)
        answer = b""
        while b"\r\n\r\n" not in answer or len(answer.split(b"\r\n\r\n", 1)[1]) < int(
            answer.split(b"Content-Length: ", 1)[1].split(b"\r\n", 1)[0]
            if b"Content-Length: " in answer
            else 1
        ):
            chunk = connection.recv(65536)
            if not chunk:
                break
            answer += chunk
    return answer


@pytest.mark.parametrize("length", ["-1", "1e9", "x"])
def test_a_content_length_that_is_negative_or_no_number_is_refused(tune, length):
    head = (
        f"POST /api/preview HTTP/1.1\r\nHost: 127.0.0.1:{tune.server.port}\r\n"
        f"{TOKEN_HEADER}: {tune.server.token}\r\nContent-Length: {length}\r\n\r\n"
    )
    answer = _raw(tune, head.encode() + b"{" * 100_000)  # a body it must not read to the end
    assert answer.startswith(b"HTTP/1.1 400"), answer[:200]
    assert b"a request's body is 0 to 1048576 bytes" in answer
    assert tune.ask("GET", "/api/state")[0] == 200


@pytest.mark.parametrize(
    "lights, words",
    [
        ("50 levels", "nested deeper than 32 levels"),
        ('"deep"', "nested too deep"),
        ([{"x": 1e300, "y": 5, "star": "add"}], "x is at most 1000000"),
    ],
)
def test_a_deeply_nested_request_or_a_light_at_1e300_is_a_400(tune, lights, words):
    if lights == '"deep"':  # past Python's recursion limit
        body = b'{"pair": "demo", "lights": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    elif lights == "50 levels":  # within it, past starfx's
        body = b'{"pair": "demo", "lights": ' + b"[" * 50 + b"]" * 50 + b"}"
    else:
        body = json.dumps({"pair": "demo", "lights": lights}).encode()
    head = (
        f"POST /api/preview HTTP/1.1\r\nHost: 127.0.0.1:{tune.server.port}\r\n"
        f"{TOKEN_HEADER}: {tune.server.token}\r\nContent-Length: {len(body)}\r\n\r\n"
    )
    answer = _raw(tune, head.encode() + body)
    assert answer.startswith(b"HTTP/1.1 400"), answer[:300]
    assert words.encode() in answer


def test_save_keeps_a_texture_from_anywhere_where_a_run_of_the_saved_file_reads_it(tune):
    """A texture outside the shoot is copied beside the overrides file, which names the copy:
    a run of it accepts it, whatever happens to the original."""
    tune.out.mkdir(exist_ok=True)
    tried = tune.out / "tried.png"
    tried.write_bytes((tune.shoot / "demo_L.png").read_bytes())
    path = tune.out / "starfx-overrides" / "demo.yaml"
    try:
        assert tune.preview({"render": {"texture": str(tried)}})[0] == 200
        body = {"pair": "demo", "params": {"render": {"texture": str(tried)}}, "lights": []}
        assert tune.ask("POST", "/api/save", body)[0] == 200
        copy = Path(read_overrides(path).params["render"]["texture"])
        assert copy.parent == path.parent / "textures" and copy.read_bytes() == tried.read_bytes()
        tried.unlink()
        pair = discover_pairs([tune.shoot]).pairs[0]
        plan = plan_pair(pair, load_pipeline("default"), Cache(tune.out / "cache"), path.parent)
        assert plan.error is None and plan.pipeline.nodes["render"].files["texture"] == copy
    finally:
        path.unlink(missing_ok=True)
        tried.unlink(missing_ok=True)


def test_a_refused_save_as_pipeline_keeps_the_one_saved_before(tune):
    body = {"name": "kept", "params": {"render": {"size_fraction": 0.4}}}
    assert tune.ask("POST", "/api/save-pipeline", body)[0] == 200
    before = (tune.out / "kept.yaml").read_text()
    bad = {"name": "kept", "params": {"render": {"size_fraction": 7.0}}}
    status, answer = tune.ask("POST", "/api/save-pipeline", bad)
    assert status == 400 and "size_fraction" in answer["error"], answer
    assert str(tune.out / "kept.yaml") in answer["error"] and ".w-" not in answer["error"]
    assert (tune.out / "kept.yaml").read_text() == before
    assert not [p for p in tune.out.iterdir() if p.name.startswith(".kept")], "no temporary left"


def _decoded(data_url: str) -> np.ndarray:
    encoded = np.frombuffer(base64.b64decode(data_url.split(",", 1)[1]), np.uint8)
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR)


def test_before_is_the_photo_without_stars_at_the_preview_size(tune):
    status, after = tune.preview()
    status_before, before = tune.ask("POST", "/api/before", {"pair": "demo"})
    assert status == status_before == 200
    with_stars, photo = _decoded(after["image"]), _decoded(before["image"])
    assert photo.shape == with_stars.shape
    base = cv2.imread(str(tune.shoot / "demo_L.png"))
    shrunk = cv2.resize(base, photo.shape[1::-1], interpolation=cv2.INTER_AREA)
    # JPEG apart, the photo itself; the stars add light where the lights are
    assert np.abs(photo.astype(int) - shrunk).mean() < 3
    assert ((with_stars.astype(int) - photo).max(axis=2) > 30).mean() > 0.002
    assert tune.ask("POST", "/api/before", {"pair": "nope"})[0] == 404


def test_the_look_controls_turn_and_whiten_the_stars(tune):
    _, plain = tune.preview()
    _, white = tune.preview({"render": {"saturation": 0.0}})
    _, turned = tune.preview({"render": {"rotation_deg": 30.0}})
    plain, white, turned = (_decoded(p["image"]).astype(int) for p in (plain, white, turned))
    stars = np.abs(turned - plain).max(axis=2) > 40
    assert stars.mean() > 0.001, "30 degrees turns the rays off where they were"
    chroma = lambda image: (image.max(axis=2) - image.min(axis=2))[stars].mean()  # noqa: E731
    assert chroma(white) < chroma(plain)


def test_a_lone_shot_gets_the_controls_of_the_lone_variant(demo_run, tmp_path):
    shoot = tmp_path / "shoot"
    shoot.mkdir()
    shutil.copy(demo_run.manifest()["base"], shoot / "night.png")
    pairs = discover_pairs([shoot]).pairs
    session = TuneSession(pairs, load_pipeline("default"), Cache(tmp_path / "cache"), tmp_path)
    server = _serve(session)
    try:
        status, state = Tune(server, shoot, tmp_path).ask("GET", "/api/state")
    finally:
        server.shutdown()
        server.server_close()
    assert status == 200 and [pair["lone"] for pair in state["pairs"]] == [True]
    impls = {group["node"]: group["impl"] for group in state["lone_controls"]}
    assert impls["highlights"] == "light-sources"
    assert {group["node"]: group["impl"] for group in state["controls"]}["highlights"] == "lights"
