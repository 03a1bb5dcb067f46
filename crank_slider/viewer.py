"""3-D viewer of the engine in the browser, on meshcat through Pinocchio's ``MeshcatVisualizer``.

>>> from crank_slider import CrankSlider, EngineParameters
>>> from crank_slider.simulate import simulate
>>> from crank_slider.viewer import EngineViewer
>>> plant = CrankSlider(EngineParameters.default(), elastic=False)
>>> with EngineViewer(plant) as viewer:                      # doctest: +SKIP
...     print(viewer.url())               # open it in a browser on this machine
...     viewer.show(plant.assemble(0.5)[0])
...     viewer.play(simulate(plant, (0.0, 0.1), theta_dot0=73.3), speed=0.1)
...     viewer.export_html("engine.html")     # self-contained page, no server needed

The scene is a meshcat path tree: the engine's visuals (from the URDF, through
``plant.visual_model``) are under ``/meshcat/engine/visuals/<geometry name>``.
The node ``/meshcat/engine`` carries :attr:`EngineViewer.display_transform`,
which maps the plant's world frame to the scene: the cylinder axis (plant +x,
"up" for the model's gravity) points up (scene +z), the crank axis (plant +z)
along scene +y, and the engine's bounding box is centred on the scene origin,
where meshcat's orbit controls turn the camera. meshcat's grid is moved down
to the bottom of the engine and its axes onto the plant's world frame; nothing
is hidden.

meshcat is optional: it is imported when a viewer is made, and a missing
install fails with an install hint.

Security: the server this module starts listens on 127.0.0.1 only (see
:class:`_LocalMeshcatServer`).
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import subprocess
import sys
import threading
import time
import weakref
from collections import deque
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import _pin as P
from ._io import atomic_write_text

if TYPE_CHECKING:  # pragma: no cover
    from .plant import CrankSlider
    from .simulate import SimulationResult

__all__ = ["EngineViewer", "CAMERA_FOV_DEG", "LOCALHOST"]

LOCALHOST = "127.0.0.1"
"""The only address the viewer's own meshcat server listens on."""

CAMERA_FOV_DEG = 75.0
"""Vertical field of view of meshcat's default perspective camera (deg)."""

MAX_FRAMES = 20_000
"""Most animation frames :meth:`EngineViewer.play` records (about 5.5 min at 60 fps)."""

_ROOT = "engine"
_CAMERA_NODE = "/Cameras/default/rotated/<object>"
# Direction from the scene origin (the engine's centre) to the camera, scene
# frame (z up): from the gear end of the crankshaft (plant -z, scene -y),
# 45 deg to the side and 26 deg above, so the throw, rod and piston are seen
# in front of the flywheel and past the gear.
_CAMERA_DIRECTION = np.array([1.0, -1.0, 0.7])
# Camera distance as a multiple of the distance at which the engine's bounding
# sphere just fills the vertical field of view (a sphere bound is loose, so
# less than 1 still leaves a margin around the engine).
_CAMERA_FIT = 0.8

# The server: meshcat 0.3.2's ZMQWebSocketBridge(host="127.0.0.1") binds its
# ZMQ socket to tcp://127.0.0.1:<port>, but its HTTP/websocket file server is
# started with tornado's ``app.listen(port)``, whose address defaults to ""
# (every interface, 0.0.0.0 and ::); "host" is then only written into the
# URL. The script below, run in a child process, wraps the app's listen so
# that it binds LOCALHOST only. The child prints its URLs on stdout.
_SERVER_SCRIPT = r"""
import ctypes
import os
import signal
import sys
import threading
import time

HOST = sys.argv[1]
PARENT = int(sys.argv[2])

# End with the parent, SIGKILL included: the kernel sends SIGTERM when the
# parent dies (Linux prctl PR_SET_PDEATHSIG = 1), and a watchdog thread
# checks the parent pid twice a second (other systems, or a parent thread
# that ended before the process).
try:
    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)
except (OSError, AttributeError):
    pass
if os.getppid() != PARENT:  # the parent died before prctl took effect
    sys.exit(0)


def _watch_parent():
    while os.getppid() == PARENT:
        time.sleep(0.5)
    os._exit(0)


threading.Thread(target=_watch_parent, daemon=True).start()

from meshcat.servers import zmqserver  # noqa: E402


class LocalBridge(zmqserver.ZMQWebSocketBridge):
    def make_app(self):
        app = super().make_app()
        listen = app.listen

        def listen_local(port, address=None, **kwargs):
            return listen(port, address=HOST, **kwargs)

        app.listen = listen_local
        return app


bridge = LocalBridge(host=HOST)
print("zmq_url=" + bridge.zmq_url, flush=True)
print("web_url=" + bridge.web_url, flush=True)
bridge.run()
"""


def _import_meshcat():
    """meshcat and its animation module, or an ImportError with an install hint."""
    try:
        import meshcat
        import meshcat.animation  # noqa: F401
    except ImportError as exc:
        raise ImportError("crank_slider.viewer needs meshcat (the 3-D viewer): "
                          "pip install meshcat") from exc
    return meshcat


def _stop_process(proc: subprocess.Popen, timeout: float = 5.0) -> None:
    """End a child process we started (SIGTERM, then SIGKILL) and reap it."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)


class _LocalMeshcatServer:
    """A meshcat ZMQ/websocket server in a child process, bound to 127.0.0.1 only.

    Both of its sockets (ZMQ from 6000 up, HTTP from 7000 up, the first free
    ports) are bound to :data:`LOCALHOST`; see ``_SERVER_SCRIPT``. The process
    is ended by :meth:`stop`, or when this object is garbage-collected or the
    interpreter exits, and it ends by itself when its parent process dies,
    however it dies (SIGKILL included): PR_SET_PDEATHSIG on Linux and a
    watchdog on the parent pid.
    """

    def __init__(self, timeout: float = 30.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-u", "-c", _SERVER_SCRIPT, LOCALHOST, str(os.getpid())],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True)  # Ctrl-C in a notebook does not take the server down
        self._finalizer = weakref.finalize(self, _stop_process, self.proc)
        self._lines: deque[str] = deque(maxlen=200)
        self._urls: dict[str, str] = {}
        self._ready = threading.Event()
        # drain the child's output for its whole life (a full pipe would block it)
        self._reader = threading.Thread(target=self._read, daemon=True,
                                        name="meshcat-server-output")
        self._reader.start()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.05):
            code = self.proc.poll()
            if code is not None or time.monotonic() > deadline:
                why = (f"exited with code {code}" if code is not None
                       else f"did not start within {timeout} s")
                self.stop()
                raise RuntimeError(f"the meshcat server {why}; its output:\n"
                                   + "\n".join(self._lines))
        self.zmq_url = self._urls["zmq_url"]
        self.web_url = self._urls["web_url"]

    def _read(self) -> None:
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip()
            self._lines.append(line)
            for key in ("zmq_url", "web_url"):
                if line.startswith(key + "="):
                    self._urls[key] = line[len(key) + 1:]
            if len(self._urls) == 2:
                self._ready.set()

    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> None:
        """End the server process (idempotent)."""
        self._finalizer()
        self._reader.join(timeout=5.0)  # it reads up to the end of the pipe
        if not self._reader.is_alive():
            self.proc.stdout.close()


def _outline_points(geom) -> np.ndarray:
    """Points (geometry frame) whose hull holds a coal shape: rims of a cylinder, box corners."""
    radius, half = getattr(geom, "radius", None), getattr(geom, "halfLength", None)
    if radius is not None and half is not None:  # cylinder along its z axis
        a = np.linspace(0.0, 2 * np.pi, 24, endpoint=False)
        ring = np.column_stack([radius * np.cos(a), radius * np.sin(a)])
        return np.vstack([np.column_stack([ring, np.full(a.size, z)]) for z in (-half, half)])
    try:
        geom.computeLocalAABB()
        lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
    except AttributeError:  # pragma: no cover - not a coal shape
        lo, hi = np.full(3, -0.01), np.full(3, 0.01)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])


_REAL = (int, float, np.integer, np.floating)


def _check_magnification(magnification: float) -> float:
    if isinstance(magnification, bool) or not isinstance(magnification, _REAL):
        raise ValueError(f"magnification must be a finite number >= 1, got {magnification!r}")
    m = float(magnification)
    if not (math.isfinite(m) and m >= 1.0):
        raise ValueError(f"magnification must be a finite number >= 1, got {magnification!r}")
    return m


def _check_real(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if math.isinf(hi) else ']'}"
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise ValueError(f"{name} must be a number in {rng}, got {value!r}")
    x = float(value)
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and x <= hi
    if not ok:
        raise ValueError(f"{name} must be a number in {rng}, got {value!r}")
    return x


class EngineViewer:
    """The engine in a meshcat browser viewer, driven by joint states of the plant.

    Parameters
    ----------
    plant : CrankSlider
        Its ``model`` and ``visual_model`` are drawn; ``assemble`` gives the
        initial state and the engine's extent (for the camera).
    magnification : float
        Factor (>= 1) on the elastic deflections before display: the plant's
        ``elastic_joint_indices`` (indices into q of the compliant joints;
        none for the rigid plant) are scaled about their rigid value 0,
        ``q_display[idx] = magnification * q[idx]``.
    server : None, str or meshcat.Visualizer
        None (default): start a meshcat server of our own on 127.0.0.1 (ports
        from 6000 for ZMQ and 7000 for HTTP), shut down by :meth:`close`.
        A str: the ZMQ URL of a running meshcat server to use (it is not shut
        down, and where it listens is up to whoever started it). A
        ``meshcat.Visualizer``: use it as it is.

    Attributes
    ----------
    plant : CrankSlider
    visualizer : pinocchio.visualize.MeshcatVisualizer
        The Pinocchio visualizer (its ``viewer`` is the ``meshcat.Visualizer``).
    root : str
        Scene path of the engine node (``"engine"``, under ``/meshcat``).
    display_transform : ndarray, shape (4, 4)
        Homogeneous transform from the plant's world frame to the scene frame.
    camera_position : ndarray, shape (3,)
        Camera position in the scene frame (m); the camera looks at the scene
        origin (the centre of the engine's bounding box), with a vertical
        field of view of :data:`CAMERA_FOV_DEG`.
    bounds : ndarray, shape (2, 3)
        Lower and upper corner of the engine's bounding box over a crank
        revolution, scene frame (m).
    """

    def __init__(self, plant: CrankSlider, *, magnification: float = 1.0,
                 server: Any = None) -> None:
        meshcat = _import_meshcat()
        from pinocchio.visualize import MeshcatVisualizer

        self.plant = plant
        self._magnification = _check_magnification(magnification)
        nq = int(plant.model.nq)
        idx = np.asarray(getattr(plant, "elastic_joint_indices", ()), dtype=int).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= nq):
            raise ValueError(f"plant.elastic_joint_indices must be indices into q (0..{nq - 1}),"
                             f" got {idx.tolist()}")
        self._elastic = idx
        self._server: _LocalMeshcatServer | None = None
        self._own_window = False
        self._closed = False

        if not (server is None or isinstance(server, str | meshcat.Visualizer)):
            raise TypeError("server must be None, a ZMQ URL (str) or a meshcat.Visualizer, got "
                            f"{type(server).__name__}")
        try:
            if server is None:
                self._server = _LocalMeshcatServer()
                vis = self._connect(meshcat, self._server.zmq_url)
            elif isinstance(server, str):
                vis = self._connect(meshcat, server)
            else:
                vis = server
            self._vis = vis
            self.visualizer = MeshcatVisualizer(plant.model, None, plant.visual_model)
            self.visualizer.initViewer(viewer=vis, open=False)
            self.visualizer.loadViewerModel(rootNodeName=_ROOT)
            self.root = _ROOT
            self._nodes = [(i, self.visualizer.getViewerNodeName(g, P.pin.GeometryType.VISUAL),
                            g) for i, g in enumerate(plant.visual_model.geometryObjects)]
            self._setup_scene()
            self.show(self._initial_q())
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------ set-up
    def _connect(self, meshcat, zmq_url: str):
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL
            vis = meshcat.Visualizer(zmq_url=zmq_url)
        self._own_window = True
        return vis

    def _initial_q(self) -> np.ndarray:
        assemble = getattr(self.plant, "assemble", None)
        if assemble is not None:
            return assemble(0.0)[0]
        return P.pin.neutral(self.plant.model)  # pragma: no cover - any other model

    def _placements(self, q: np.ndarray):
        """(node name, 4x4 transform in the plant frame, geometry) of every visual at q."""
        viz = self.visualizer
        P.forward_kinematics(viz.model, viz.data, q)
        # geometry placements: not in the _pin adapter (the viewer is its only user)
        P.pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        for i, name, g in self._nodes:
            t = viz.visual_data.oMg[i].homogeneous @ np.diag([*np.ravel(g.meshScale), 1.0])
            yield name, t, g

    def _engine_bounds(self) -> np.ndarray:
        """Bounding box (plant frame) of the visuals over a crank revolution."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        assemble = getattr(self.plant, "assemble", None)
        states = ([assemble(th)[0] for th in np.linspace(0.0, 2 * np.pi, 13)[:-1]]
                  if assemble is not None else [self._initial_q()])
        for q in states:
            for _, t, g in self._placements(q):
                pts = _outline_points(g.geometry) @ t[:3, :3].T + t[:3, 3]
                lo, hi = np.minimum(lo, pts.min(0)), np.maximum(hi, pts.max(0))
        return np.array([lo, hi])

    def _setup_scene(self) -> None:
        # plant frame -> scene: plant x (cylinder axis, up) -> scene z,
        # plant y -> scene x, plant z (crank axis) -> scene y; then centre the
        # engine's bounding box on the scene origin (the camera's orbit target)
        rot = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
        box = self._engine_bounds()
        centre = (box[0] + box[1]) / 2
        tr = np.eye(4)
        tr[:3, :3] = rot
        tr[:3, 3] = -rot @ centre
        self.display_transform = tr
        corners = (box - centre) @ rot.T
        self.bounds = np.array([corners.min(0), corners.max(0)])
        vis = self._vis
        vis[self.root].set_transform(tr)
        # meshcat's grid (z = 0) would cut through the engine: put it under it,
        # and its axes on the plant's world frame (crank axis at the origin)
        grid = np.eye(4)
        grid[2, 3] = self.bounds[0, 2]
        vis["/Grid"].set_transform(grid)
        vis["/Axes"].set_transform(tr)
        radius = float(np.linalg.norm(self.bounds[1] - self.bounds[0]) / 2)
        distance = _CAMERA_FIT * radius / math.sin(math.radians(CAMERA_FOV_DEG) / 2)
        d = _CAMERA_DIRECTION / np.linalg.norm(_CAMERA_DIRECTION)
        self.set_camera(distance * d)

    # --------------------------------------------------------------- API
    @property
    def magnification(self) -> float:
        """Display factor on the elastic deflections (>= 1)."""
        return self._magnification

    @magnification.setter
    def magnification(self, value: float) -> None:
        self._magnification = _check_magnification(value)

    @property
    def elastic_joint_indices(self) -> np.ndarray:
        """Indices into q that :attr:`magnification` scales (empty for the rigid plant)."""
        return self._elastic.copy()

    @property
    def server_pid(self) -> int | None:
        """Process id of the meshcat server this viewer started (None if it uses another)."""
        return self._server.pid if self._server is not None else None

    def url(self) -> str:
        """The http URL of the viewer page served by the meshcat server."""
        return self._vis.url()

    def set_camera(self, position) -> None:
        """Put the camera at ``position`` (m, scene frame), looking at the scene origin.

        meshcat's orbit controls aim at the scene origin whatever the
        transform of ``/Cameras/default``, so the camera is placed by the
        ``position`` property of ``/Cameras/default/rotated/<object>``, whose
        frame is three.js's y-up frame: scene (x, y, z) is (x, z, -y) there.
        """
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)) or np.linalg.norm(p) == 0.0:
            raise ValueError(f"position must be a finite nonzero 3-vector, got {position!r}")
        self.camera_position = p
        self._vis[_CAMERA_NODE].set_property("position", [p[0], p[2], -p[1]])

    def display_q(self, q) -> np.ndarray:
        """The joint state drawn for ``q``: elastic coordinates times :attr:`magnification`.

        Parameters
        ----------
        q : array_like, shape (nq,)
            Joint positions (rad, m).
        """
        nq = int(self.plant.model.nq)
        qd = np.array(q, dtype=float)
        if qd.shape != (nq,) or not np.all(np.isfinite(qd)):
            raise ValueError(f"q must be a finite array of shape ({nq},), got shape {qd.shape}")
        if self._elastic.size:
            qd[self._elastic] *= self._magnification
        return qd

    def show(self, q) -> None:
        """Display the joint state ``q`` (shape (nq,), rad and m)."""
        self.visualizer.display(self.display_q(q))

    def play(self, result: SimulationResult, *, speed: float = 1.0, fps: float = 60,
             repetitions: int = 1):
        """Record a simulation result as a meshcat animation and play it in the browser.

        The animation is scrubbable in the viewer's "Animations" panel and is
        part of :meth:`static_html`. Joint states between the result's samples
        are interpolated linearly.

        Parameters
        ----------
        result : SimulationResult
            Anything with ``t`` (shape (n,), s, non-decreasing) and ``q``
            (shape (n, nq)).
        speed : float
            Playback speed, > 0: 1.0 is real time, 0.1 shows the motion 10x
            slower. One second of animation shows ``speed`` seconds of motion.
        fps : float
            Animation frames per second of playback, in [1, 240].
        repetitions : int or math.inf
            How many times the browser plays it on load (an integer >= 1, or
            ``math.inf`` to loop for as long as the page is open).

        Returns
        -------
        meshcat.animation.Animation
            The recorded animation (frame k is at playback time k / fps).
        """
        meshcat = _import_meshcat()
        speed = _check_real("speed", speed, 0.0, math.inf, lo_open=True)
        fps = _check_real("fps", fps, 1.0, 240.0)
        loop = isinstance(repetitions, float) and repetitions == math.inf
        if not loop and (isinstance(repetitions, bool)
                         or not isinstance(repetitions, int | np.integer) or repetitions < 1):
            raise ValueError(f"repetitions must be an integer >= 1 or math.inf, "
                             f"got {repetitions!r}")
        t = np.asarray(getattr(result, "t", None), dtype=float)
        qs = np.asarray(getattr(result, "q", None), dtype=float)
        nq = int(self.plant.model.nq)
        if t.ndim != 1 or t.size < 1 or qs.shape != (t.size, nq):
            raise ValueError(f"result must have t of shape (n,) and q of shape (n, {nq}), got "
                             f"{t.shape} and {qs.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(qs))):
            raise ValueError("result.t and result.q must be finite")
        if np.any(np.diff(t) < 0):
            raise ValueError("result.t must be non-decreasing")
        duration = (t[-1] - t[0]) / speed  # s of playback
        n_whole = int(math.floor(duration * fps + 1e-9))
        frames = [float(k) for k in range(n_whole + 1)]
        if duration * fps - n_whole > 1e-6:
            frames.append(duration * fps)  # a last, fractional frame at the end time
        if len(frames) > MAX_FRAMES:
            raise ValueError(f"the animation would have {len(frames)} frames (at most "
                             f"{MAX_FRAMES}): raise speed or lower fps")
        anim = meshcat.animation.Animation(default_framerate=fps)
        moving = {name for _, name, g in self._nodes if g.parentJoint != 0}
        for frame in frames:
            ts = t[0] + frame / fps * speed
            q = np.array([np.interp(ts, t, qs[:, j]) for j in range(nq)]) if t.size > 1 \
                else qs[0]
            with anim.at_frame(self._vis, frame) as f:
                for name, tf, _ in self._placements(self.display_q(q)):
                    if name in moving:
                        f[name].set_transform(tf)
        # three.js reads Infinity (msgpack float) as "loop forever"
        self._vis.set_animation(anim, play=True,
                                repetitions=math.inf if loop else int(repetitions))
        return anim

    def static_html(self) -> str:
        """A self-contained HTML page of the current scene (and animation), no server needed."""
        return self._vis.static_html()

    def export_html(self, path) -> Path:
        """Write :meth:`static_html` to ``path`` atomically (:func:`crank_slider._io.atomic_path`).

        Returns the path written.
        """
        path = Path(path)
        atomic_write_text(path, self.static_html())
        return path

    def delete_engine(self) -> None:
        """Remove the engine from the scene (meshcat's grid, axes and lights stay).

        For comparisons with an empty scene; the viewer cannot draw the
        engine again afterwards (make a new one).
        """
        self._vis[self.root].delete()

    def close(self) -> None:
        """Disconnect, and shut down the meshcat server if this viewer started it."""
        if self._closed:
            return
        self._closed = True
        vis = getattr(self, "_vis", None)
        if self._own_window and vis is not None:
            with contextlib.suppress(Exception):
                vis.window.zmq_socket.close(linger=0)
        if self._server is not None:
            self._server.stop()

    def __enter__(self) -> EngineViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else self.url()
        return f"<EngineViewer of a {getattr(self.plant, 'kind', '?')} plant at {state}>"
