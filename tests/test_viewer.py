"""Tests of crank_slider.viewer: unit tests, and screenshots in real headless Chromium.

The browser tests (marked ``browser``) render the viewer's pages with Debian's
Chromium (WebGL through SwiftShader, see tests/browser.py). They FAIL, not
skip, when Chromium is missing: run ``tools/install-chromium.sh``.

Pixel comparisons use :func:`browser.changed_mask`: a pixel has changed when
one of its RGB channels differs by more than 24 of 255 (SwiftShader renders
the same scene to identical pixels, so this only ignores faint shading). The
screenshots are 800 x 600 and are kept in pytest's tmp_path for inspection.
"""

from __future__ import annotations

import base64
import math
import os
import re
import sys
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

from crank_slider import CrankSlider, EngineParameters
from crank_slider import _pin as P
from crank_slider.simulate import simulate
from crank_slider.viewer import CAMERA_FOV_DEG, LOCALHOST, EngineViewer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from browser import Browser, ChromiumMissing, changed_fraction, changed_mask  # noqa: E402

WIDTH, HEIGHT = 800, 600

# Test 1 and 2: the engine must cover more than 10 % of the screenshot (the
# pixels that differ from the same viewer with the engine deleted). The grid
# and axes alone differ from themselves by 0 % (identical renders, checked);
# the framed engine covers about a fifth of the image (measured 19.9 % on the
# static and on the served page); the same engine as a speck, with the camera
# 3x farther away, would cover about 2 %, below the threshold.
MIN_ENGINE_FRACTION = 0.10
# Test 3: between crank angles 0.06 rad and 3.08 rad (near TDC and BDC), the
# piston moves by almost its stroke (68 mm, 90 % of its 75 mm length), so
# much of its swept screen rectangle changes (measured 45 %); outside it only
# the crank throw and the rod move, partly behind the gear (measured 1.7 %).
MIN_PISTON_REGION_CHANGE = 0.25
MAX_OUTSIDE_TO_PISTON_RATIO = 0.33


# ---------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def plant():
    return CrankSlider(EngineParameters.default(), elastic=False)


@pytest.fixture(scope="module")
def viewer(plant):
    with EngineViewer(plant) as v:
        yield v


@pytest.fixture
def make_viewer(plant):
    """EngineViewer factory; every viewer made is closed (its server stopped) afterwards."""
    made = []

    def make(p=None, **kwargs):
        v = EngineViewer(plant if p is None else p, **kwargs)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


@pytest.fixture(scope="module")
def half_revolution(plant):
    """Half a crank revolution (TDC to BDC) of the rigid plant at 700 rpm, motored."""
    omega = 73.3
    return simulate(plant, (0.0, math.pi / omega), theta_dot0=omega, gas=None,
                    friction=False, output_step_deg=2.0)


@pytest.fixture(scope="module")
def get_browser():
    """Call it in a test to get the shared headless Chromium; fails the test if missing."""
    state = {}

    def get():
        if "browser" not in state:
            missing = None
            try:
                state["browser"] = Browser(width=WIDTH, height=HEIGHT)
            except ChromiumMissing as exc:
                missing = str(exc)
            if missing is not None:  # a failure, not a skip: the browser tests must run
                pytest.fail(f"headless Chromium is needed for this test: {missing}",
                            pytrace=False)
        return state["browser"]

    yield get
    if "browser" in state:
        state["browser"].close()


def _engine_ready(n_visuals: int) -> str:
    """JS: the page's scene tree holds the engine's visuals (for the served page)."""
    return ("(() => { const m = viewer.scene_tree.children['meshcat'];"
            " const e = m && m.children['engine']; const v = e && e.children['visuals'];"
            f" return !!v && Object.keys(v.children).length >= {n_visuals}; }})()")


# ---------------------------------------------------------- camera model
def _project(viewer: EngineViewer, points_plant: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of plant-frame points on the WIDTH x HEIGHT screenshot.

    The pinhole model of meshcat's camera: at ``viewer.camera_position``
    (scene frame, z up), looking at the scene origin, vertical field of view
    CAMERA_FOV_DEG, aspect WIDTH / HEIGHT.
    """
    tr = viewer.display_transform
    pts = points_plant @ tr[:3, :3].T + tr[:3, 3]
    eye = viewer.camera_position
    fwd = -eye / np.linalg.norm(eye)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = pts - eye
    depth = d @ fwd
    f = 1.0 / math.tan(math.radians(CAMERA_FOV_DEG) / 2)
    x = (d @ right) / depth * f / (WIDTH / HEIGHT)
    y = (d @ up) / depth * f
    return np.column_stack([(1 + x) * WIDTH / 2, (1 - y) * HEIGHT / 2])


def _geometry_outline(plant, q: np.ndarray, name: str) -> np.ndarray:
    """Corners of the local bounding box of visual ``name`` at q, plant frame (m)."""
    gm = plant.visual_model
    gd = gm.createData()
    data = plant.model.createData()
    P.forward_kinematics(plant.model, data, q)
    P.pin.updateGeometryPlacements(plant.model, data, gm, gd)
    gid = gm.getGeometryId(name)
    geom = gm.geometryObjects[gid].geometry
    geom.computeLocalAABB()
    lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    m = gd.oMg[gid]
    return corners @ m.rotation.T + m.translation


def _commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a static page (base64 msgpack)."""
    import umsgpack  # meshcat's dependency

    blobs = re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def _listening_sockets(pid: int) -> list[tuple[str, int]]:
    import psutil

    proc = psutil.Process(pid)
    conns = proc.net_connections(kind="inet")
    return [(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN]


# ------------------------------------------------------------ unit tests
class TestValidation:
    @pytest.mark.parametrize("bad", [0.5, 0.0, -2.0, math.nan, math.inf, True, "2"])
    def test_magnification(self, plant, bad):
        with pytest.raises(ValueError, match=r"magnification must be a finite number >= 1"):
            EngineViewer(plant, magnification=bad)

    @pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, None])
    def test_speed(self, viewer, half_revolution, bad):
        with pytest.raises(ValueError, match=r"speed must be a number in \(0, inf\)"):
            viewer.play(half_revolution, speed=bad)

    @pytest.mark.parametrize("bad", [0, 0.5, 241, 1e9, math.nan, -60])
    def test_fps(self, viewer, half_revolution, bad):
        with pytest.raises(ValueError, match=r"fps must be a number in \[1, 240\]"):
            viewer.play(half_revolution, fps=bad)

    def test_fps_range_ends_accepted(self, viewer, half_revolution):
        viewer.play(half_revolution, fps=1)
        viewer.play(half_revolution, fps=240)

    def test_state_shape(self, viewer, plant):
        with pytest.raises(ValueError, match=r"q must be a finite array of shape \(4,\)"):
            viewer.show(np.zeros(plant.model.nq + 1))
        with pytest.raises(ValueError, match=r"q must be a finite array"):
            viewer.show(np.full(plant.model.nq, np.nan))

    def test_result_shape(self, viewer, half_revolution):
        class Bad:
            t = half_revolution.t
            q = half_revolution.q[:, :2]

        with pytest.raises(ValueError, match=r"result must have t of shape"):
            viewer.play(Bad())

    def test_server_type(self, plant):
        with pytest.raises(TypeError, match="server must be"):
            EngineViewer(plant, server=6000)

    def test_missing_meshcat_hint(self, plant, monkeypatch):
        monkeypatch.setitem(sys.modules, "meshcat", None)
        with pytest.raises(ImportError, match=r"pip install meshcat"):
            EngineViewer(plant)


class TestMagnification:
    def test_rigid_plant_unchanged(self, viewer, plant):
        q, _ = plant.assemble(0.7)
        assert viewer.elastic_joint_indices.size == 0
        np.testing.assert_array_equal(viewer.display_q(q), q)

    def test_elastic_indices_scaled(self, make_viewer):
        p = CrankSlider(EngineParameters.default(), elastic=False)
        p.elastic_joint_indices = np.array([3])  # stands in for the elastic plant's joints
        v = make_viewer(p, magnification=50.0)
        q = np.array([0.3, -0.2, 1e-4, 0.13])
        qd = v.display_q(q)
        np.testing.assert_array_equal(qd[[0, 1, 2]], q[[0, 1, 2]])
        assert qd[3] == pytest.approx(50.0 * q[3])
        v.magnification = 1.0
        np.testing.assert_array_equal(v.display_q(q), q)
        with pytest.raises(ValueError, match="magnification"):
            v.magnification = 0.9


class TestAnimation:
    def test_real_time_and_slowed(self, viewer, half_revolution):
        duration = half_revolution.t[-1] - half_revolution.t[0]
        for speed, fps in ((1.0, 60), (0.1, 60), (0.1, 24)):
            anim = viewer.play(half_revolution, speed=speed, fps=fps)
            clip = next(iter(anim.clips.values()))
            assert clip.fps == fps
            times = clip.tracks["position"].frames
            # keyframes are frame numbers; playback lasts duration / speed seconds
            assert times[0] == 0.0
            assert times[-1] / fps == pytest.approx(duration / speed, rel=1e-9)
            assert np.all(np.diff(times) <= 1.0 + 1e-12)

    def test_moving_parts_only(self, viewer, half_revolution, plant):
        anim = viewer.play(half_revolution, speed=0.5)
        paths = {p.lower() for p in anim.clips}
        assert "/meshcat/engine/visuals/piston_0" in paths
        assert "/meshcat/engine/visuals/crank_0" in paths
        assert "/meshcat/engine/visuals/liner_0" not in paths  # fixed to the world

    def test_first_and_last_frames_match_result(self, viewer, half_revolution, plant):
        anim = viewer.play(half_revolution, speed=0.25)
        track = anim.clips[viewer._vis["engine/visuals/piston_0"].path].tracks["position"]
        # tracks are in the frame of the engine node: the plant's world frame
        for k, q in ((0, half_revolution.q[0]), (-1, half_revolution.q[-1])):
            centre = _geometry_outline(plant, q, "piston_0").mean(0)
            np.testing.assert_allclose(track.values[k], centre, atol=1e-12)


class TestExport:
    def test_static_html_has_scene(self, viewer, plant):
        html = viewer.static_html()
        assert "MeshCat.Viewer" in html
        assert "<script src" not in html.replace(" ", "")  # self-contained: no external JS
        cmds = _commands(html)
        objects = {c["path"] for c in cmds if c["type"] == "set_object"}
        for g in plant.visual_model.geometryObjects:
            assert f"/meshcat/engine/visuals/{g.name}" in objects
        props = [c for c in cmds if c["type"] == "set_property"
                 and c["path"] == "/Cameras/default/rotated/<object>"]
        assert props and props[-1]["property"] == "position"

    def test_static_html_has_animation(self, viewer, half_revolution):
        viewer.play(half_revolution, speed=0.1)
        anims = [c for c in _commands(viewer.static_html()) if c["type"] == "set_animation"]
        assert len(anims) == 1
        assert {a["path"] for a in anims[0]["animations"]} >= {
            "/meshcat/engine/visuals/piston_0", "/meshcat/engine/visuals/rod_0"}

    def test_animation_loops(self, viewer, half_revolution):
        # repetitions=math.inf reaches the page as Infinity: three.js's LoopRepeat
        # then plays for as long as the page is open
        viewer.play(half_revolution, speed=0.1, repetitions=math.inf)
        anims = [c for c in _commands(viewer.static_html()) if c["type"] == "set_animation"]
        assert anims[-1]["options"]["repetitions"] == math.inf
        with pytest.raises(ValueError, match="repetitions must be an integer >= 1 or math.inf"):
            viewer.play(half_revolution, repetitions=0)

    def test_export_is_atomic(self, viewer, tmp_path, monkeypatch):
        out = tmp_path / "sub" / "engine.html"
        assert viewer.export_html(out) == out
        text = out.read_text(encoding="utf-8")
        assert text == viewer.static_html()
        assert sorted(p.name for p in out.parent.iterdir()) == ["engine.html"]

        def fail(*args):
            raise OSError("disk full")

        monkeypatch.setattr(os, "replace", fail)
        with pytest.raises(OSError, match="disk full"):
            viewer.export_html(out)
        assert sorted(p.name for p in out.parent.iterdir()) == ["engine.html"]  # no temp left
        assert out.read_text(encoding="utf-8") == text  # old file intact


class TestServer:
    def test_binds_localhost_only(self, viewer):
        url = urlparse(viewer.url())
        assert url.scheme == "http" and url.hostname == LOCALHOST == "127.0.0.1"
        listening = _listening_sockets(viewer.server_pid)
        assert len(listening) == 2, listening  # ZMQ and HTTP/websocket
        assert all(ip == "127.0.0.1" for ip, _ in listening), listening
        assert url.port in {port for _, port in listening}

    def test_close_stops_server(self, make_viewer):
        import psutil

        v = make_viewer()
        pid = v.server_pid
        assert psutil.pid_exists(pid)
        with v:
            pass  # context manager exit closes it
        assert not psutil.pid_exists(pid)
        v.close()  # idempotent

    def test_external_server_left_running(self, make_viewer, plant):
        import psutil

        owner = make_viewer()
        zmq_url = owner._server.zmq_url
        guest = make_viewer(server=zmq_url)
        assert guest.server_pid is None and guest.url() == owner.url()
        guest.close()
        assert psutil.Process(owner.server_pid).is_running()


# --------------------------------------------------------- browser tests
@pytest.mark.browser
def test_export_page_shows_engine(make_viewer, plant, get_browser, tmp_path):
    browser = get_browser()
    v = make_viewer()
    v.show(plant.assemble(0.5)[0])
    full = browser.screenshot(v.export_html(tmp_path / "engine.html"), tmp_path / "engine.png")
    v.delete_engine()
    empty = browser.screenshot(v.export_html(tmp_path / "empty.html"), tmp_path / "empty.png")
    again = browser.screenshot(tmp_path / "empty.html")
    frac = changed_fraction(full, empty)
    print(f"static page: engine covers {frac:.1%} of the screenshot")
    assert changed_fraction(again, empty) == 0.0  # the renderer is deterministic
    assert frac > MIN_ENGINE_FRACTION, (
        f"only {frac:.2%} of the pixels differ from the empty scene; see {tmp_path}")


@pytest.mark.browser
def test_served_page_shows_engine(make_viewer, plant, get_browser, tmp_path):
    browser = get_browser()
    v = make_viewer()
    url = v.url()
    assert urlparse(url).hostname == "127.0.0.1"
    v.show(plant.assemble(0.5)[0])
    n = len(plant.visual_model.geometryObjects)
    full = browser.screenshot(url, tmp_path / "served.png", ready=_engine_ready(n))
    v.delete_engine()
    empty = browser.screenshot(url, tmp_path / "served_empty.png")
    frac = changed_fraction(full, empty)
    print(f"served page: engine covers {frac:.1%} of the screenshot")
    assert frac > MIN_ENGINE_FRACTION, (
        f"only {frac:.2%} of the pixels differ from the empty scene; see {tmp_path}")


@pytest.mark.browser
def test_animation_frames(make_viewer, plant, half_revolution, get_browser, tmp_path):
    """Two frames of the recorded animation, seeked in the static page, differ at the piston.

    The piston's screen region is the bounding rectangle of its bounding box
    at both states, projected with the camera model (:func:`_project`) and
    padded by 8 px.
    """
    browser = get_browser()
    res = half_revolution
    v = make_viewer()
    speed = 0.1
    v.play(res, speed=speed, fps=60)
    page_file = v.export_html(tmp_path / "animation.html")
    duration = (res.t[-1] - res.t[0]) / speed  # s of playback
    times = (0.02 * duration, 0.98 * duration)
    page = browser.open(page_file)
    shots = []
    try:
        for k, t in enumerate((*times, times[0])):
            page.evaluate(f"viewer.animator.pause(); viewer.animator.seek({t});")
            img = browser.capture(page)
            img.save(tmp_path / f"frame{k}.png")
            shots.append(img)
    finally:
        page.close()
    assert changed_fraction(shots[0], shots[2]) == 0.0  # seeking back gives the same image

    # piston region: both states' piston outline, projected
    qa, qb = (np.array([np.interp(res.t[0] + t * speed, res.t, res.q[:, j])
                        for j in range(plant.model.nq)]) for t in times)
    assert qa[plant.i_crank] < 0.1 and qb[plant.i_crank] > 3.0  # near TDC and BDC
    px = _project(v, np.vstack([_geometry_outline(plant, q, "piston_0") for q in (qa, qb)]))
    c0, r0 = np.floor(px.min(0)).astype(int) - 8
    c1, r1 = np.ceil(px.max(0)).astype(int) + 8
    c0, r0, c1, r1 = max(c0, 0), max(r0, 0), min(c1, WIDTH), min(r1, HEIGHT)
    assert c1 - c0 > 20 and r1 - r0 > 20, (c0, r0, c1, r1)  # on screen

    mask = changed_mask(shots[0], shots[1])
    region = np.zeros_like(mask)
    region[r0:r1, c0:c1] = True
    inside = float(mask[region].mean())
    outside = float(mask[~region].mean())
    print(f"animation: piston region {c0}:{c1} x {r0}:{r1} px, {inside:.1%} of it changed; "
          f"{outside:.1%} changed elsewhere")
    assert inside > MIN_PISTON_REGION_CHANGE, f"see {tmp_path}"
    assert outside < MAX_OUTSIDE_TO_PISTON_RATIO * inside, f"see {tmp_path}"


_LEAK_CHECK = """
import json, sys
import psutil
sys.path.insert(0, sys.argv[1])
from browser import Browser


def cmd(p):
    try:
        return " ".join(p.cmdline())
    except psutil.Error:
        return ""


b = Browser(width=200, height=150)
b.screenshot("data:text/html,<body style='background:red'></body>")
profile = b._profile
kids = psutil.Process().children(recursive=True)  # playwright's driver and Chromium
names = [cmd(p).split(" ")[0] for p in kids]
b.close()
gone, alive = psutil.wait_procs(kids, timeout=10)
alive = [p.pid for p in alive]
alive += [p.pid for p in psutil.process_iter() if profile in cmd(p)]  # reparented ones too
print(json.dumps({"started": names, "alive": alive}))
"""


@pytest.mark.browser
def test_browser_close_leaves_no_process(get_browser):
    """A Browser's Chromium and playwright driver processes end with close().

    Run in a child interpreter: playwright allows one sync session per thread.
    """
    import json
    import subprocess

    get_browser()  # fails with the install hint if Chromium is missing
    out = subprocess.run([sys.executable, "-c", _LEAK_CHECK, str(Path(__file__).parent)],
                         capture_output=True, text=True, timeout=60, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert any("chromium" in n for n in report["started"]), report
    assert report["alive"] == [], report
