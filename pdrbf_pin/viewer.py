"""meshcat playback of recorded runs: live in a browser, or as a self-contained HTML page.

Server. meshcat 0.3.2's own server (``meshcat-server``, which ``meshcat.Visualizer()`` spawns
as a subprocess) listens on every interface and outlives its parent. :class:`ViewerServer`
instead runs meshcat's ZMQ/WebSocket bridge in a daemon thread of *this* process, with the
web port bound to the host it is given (loopback by default) and the ZMQ port always on
127.0.0.1. When the process ends, for any reason including SIGKILL, the server ends with it:
there is no child process to orphan.

Scene. One arm per controller run (distinct colours), a translucent ghost arm following the
desired trajectory, and each end effector's path drawn as a line. Arms are side by side
(spaced along x, the camera looks along +y at the x-z plane) or overlaid. Geometry comes from
the URDF's visuals through Pinocchio's ``MeshcatVisualizer``.
"""

from __future__ import annotations

import contextlib
import io
import math
import queue
import socket
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ._io import SIGNATURE, check_output, toolkit_version, write_file
from .errors import ModelError, PdrbfError, ResultsError
from .model import ArmModel
from .simulation import RunResult

#: RGBA colour of each controller's arm, by position in the run (matplotlib's tab10).
ARM_COLOURS = (
    (0.122, 0.467, 0.706, 1.0),
    (0.839, 0.153, 0.157, 1.0),
    (0.173, 0.627, 0.173, 1.0),
    (0.580, 0.404, 0.741, 1.0),
    (1.000, 0.498, 0.055, 1.0),
)
GHOST_COLOUR = (0.55, 0.55, 0.55, 0.35)
DEFAULT_PORT = 7000
#: Ports tried after a busy default port.
PORT_ATTEMPTS = 100
#: Seconds a closing viewer waits for its server thread (it is a daemon: the process never
#: waits for it to end).
SHUTDOWN_TIMEOUT = 2.0
#: Frames per second of the live playback and of the saved page's animation.
LIVE_FPS = 30.0
HTML_FPS = 25.0


class ViewerError(PdrbfError):
    """The viewer cannot start (bad host or port) or cannot show what it was given."""


def port_is_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((host, port))
        except OSError:
            return False
    return True


def _free_loopback_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def choose_port(host: str, port: int | None) -> tuple[int, str | None]:
    """The port to serve on, and a note when the default was busy.

    An explicit ``port`` must be free; with ``None`` the default is tried, then the next ones.
    """
    _check_host(host)
    if port is not None:
        if not 0 < port < 65536:
            raise ViewerError(f"expected a port in 1-65535, got {port}", field="--port")
        if not port_is_free(host, port):
            hint = next(
                (p for p in range(port + 1, port + PORT_ATTEMPTS) if port_is_free(host, p)), None
            )
            suggestion = f"; port {hint} is free" if hint else ""
            raise ViewerError(
                f"port {port} on {host} is already in use{suggestion}", field="--port"
            )
        return port, None
    for candidate in range(DEFAULT_PORT, DEFAULT_PORT + PORT_ATTEMPTS):
        if port_is_free(host, candidate):
            note = (
                None
                if candidate == DEFAULT_PORT
                else (f"port {DEFAULT_PORT} is in use; serving on port {candidate}")
            )
            return candidate, note
    raise ViewerError(
        f"no free port in {DEFAULT_PORT}-{DEFAULT_PORT + PORT_ATTEMPTS - 1} on {host}",
        field="--port",
    )


def _check_host(host: str) -> None:
    try:
        socket.getaddrinfo(host, None, socket.AF_INET)
    except (socket.gaierror, UnicodeError):
        raise ViewerError(f"cannot resolve host {host!r}", field="--host") from None
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        try:
            probe.bind((host, 0))
        except OSError as exc:
            raise ViewerError(
                f"cannot listen on host {host!r} ({exc.strerror})", field="--host"
            ) from None


class ViewerServer:
    """meshcat's bridge in a daemon thread of this process, web port bound to ``host``.

    Use as a context manager, or call :meth:`start` and :meth:`close`.

    Attributes:
        host, port: Where the web page is served.
        zmq_url: Where Python clients send scene commands (always on 127.0.0.1).
        note: A message for the user when the default port was busy.
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = None):
        self.host = host
        self.port, self.note = choose_port(host, port)
        self.zmq_url = f"tcp://127.0.0.1:{_free_loopback_port()}"
        self._thread: threading.Thread | None = None
        self._bridge: Any = None

    @property
    def web_url(self) -> str:
        return f"http://{self.host}:{self.port}/static/"

    def start(self) -> ViewerServer:
        ready: queue.Queue[BaseException | None] = queue.Queue()
        self._thread = threading.Thread(
            target=self._serve, args=(ready,), name="pdrbf-meshcat-server", daemon=True
        )
        self._thread.start()
        error = ready.get(timeout=30)
        if error is not None:
            raise ViewerError(
                f"cannot serve on {self.host}:{self.port} ({error})", field="--port"
            ) from None
        return self

    def _serve(self, ready: queue.Queue[BaseException | None]) -> None:
        import asyncio

        asyncio.set_event_loop(asyncio.new_event_loop())
        try:
            self._bridge = _bound_bridge(self.host, self.port, self.zmq_url)
        except BaseException as exc:  # reported to the starting thread
            ready.put(exc)
            return
        ready.put(None)
        bridge = self._bridge
        bridge.run()
        # The loop has stopped: release both ports before the thread ends.
        bridge.app.http_server.stop()
        for websocket in list(bridge.websocket_pool):
            websocket.close()
        bridge.zmq_stream.close()
        bridge.zmq_socket.close(linger=0)
        bridge.ioloop.close(all_fds=True)

    def close(self) -> None:
        """Stop serving: the web port closes first, then the loop stops; waits at most
        :data:`SHUTDOWN_TIMEOUT` for the server thread."""
        bridge, thread = self._bridge, self._thread
        if bridge is None or thread is None:
            return
        self._bridge = None

        def shutdown() -> None:
            try:
                bridge.app.http_server.stop()  # no new connections from here on
            finally:
                bridge.ioloop.stop()

        bridge.ioloop.add_callback(shutdown)
        thread.join(timeout=SHUTDOWN_TIMEOUT)
        if thread.is_alive():
            # The loop did not get to it in time (a busy machine): close the listening
            # sockets from here. The thread is a daemon; it ends with the process.
            server = bridge.app.http_server
            for listening in list(getattr(server, "_sockets", {}).values()):
                with contextlib.suppress(OSError):
                    listening.close()

    def __enter__(self) -> ViewerServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def _bound_bridge(host: str, port: int, zmq_url: str) -> Any:
    """A ``ZMQWebSocketBridge`` whose web server listens on ``host`` only."""
    import tornado.web
    from meshcat.servers import zmqserver

    class BoundApplication(tornado.web.Application):
        http_server: Any = None

        def listen(self, port: int, address: str | None = None, **kwargs: Any) -> Any:
            self.http_server = super().listen(port, address=host, **kwargs)
            return self.http_server

    class QuietWebSocketHandler(zmqserver.WebSocketHandler):
        # meshcat's handler prints every connection to stderr; the library prints nothing.
        def open(self) -> None:
            self.bridge.websocket_pool.add(self)
            self.bridge.send_scene(self)

        def on_close(self) -> None:
            self.bridge.websocket_pool.discard(self)

    class BoundBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self) -> Any:
            return BoundApplication(
                [
                    (
                        r"/static/(.*)",
                        zmqserver.StaticFileHandlerNoCache,
                        {"path": zmqserver.VIEWER_ROOT, "default_filename": zmqserver.VIEWER_HTML},
                    ),
                    (r"/", QuietWebSocketHandler, {"bridge": self}),
                ],
                log_function=lambda handler: None,
            )

    return BoundBridge(zmq_url=zmq_url, host=host, port=port)


# ---------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class Track:
    """One arm to animate: a name, a colour, and joint positions over time."""

    name: str
    colour: tuple[float, float, float, float]
    t: np.ndarray  # [s], (K,)
    q: np.ndarray  # [rad], (K, n)


GEOMETRIES = ("auto", "visual", "collision")
#: With ``geometry="auto"``, visual meshes larger than this (all files) give way to the
#: collision meshes: each arm copy embeds its meshes, and UR5's visual meshes are 6.6 MB.
AUTO_MESH_BYTES = 2_000_000


def _mesh_bytes(geometry: pin.GeometryModel) -> int:
    paths = {obj.meshPath for obj in geometry.geometryObjects if obj.meshPath}
    return sum(Path(path).stat().st_size for path in paths if Path(path).is_file())


def _kinematic_model(urdf: Path) -> pin.Model:
    """The full model of ``urdf`` as :meth:`ArmModel.from_urdf` builds it (continuous joints
    as unbounded revolute ones, so that a configuration is the joint angles, nq == nv)."""
    import xml.etree.ElementTree as ET

    from .model import _continuous_as_revolute, parse_urdf

    root = parse_urdf(urdf)
    if _continuous_as_revolute(root):
        return pin.buildModelFromXML(ET.tostring(root, encoding="unicode"))
    return pin.buildModelFromUrdf(str(urdf))


def _visual_models(arm: ArmModel, geometry: str = "auto") -> tuple[pin.Model, pin.GeometryModel]:
    """Pinocchio model and the geometry to draw (the same joints as the arm's model)."""
    if geometry not in GEOMETRIES:
        raise ViewerError(
            f"unknown geometry {geometry!r}; expected one of {', '.join(GEOMETRIES)}",
            field="--geometry",
        )
    source = arm.source
    dirs = [str(path) for path in source.package_dirs]
    kinds = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}
    try:
        model = _kinematic_model(source.urdf)
        chosen = "visual" if geometry == "auto" else geometry
        shapes = pin.buildGeomFromUrdf(model, str(source.urdf), kinds[chosen], package_dirs=dirs)
        if geometry == "auto" and _mesh_bytes(shapes) > AUTO_MESH_BYTES:
            shapes = pin.buildGeomFromUrdf(
                model, str(source.urdf), kinds["collision"], package_dirs=dirs
            )
    except (RuntimeError, ValueError) as exc:
        text = " ".join(str(exc).split())
        raise ModelError(f"cannot load the visual meshes ({text})", source=source.urdf) from None
    for shape in shapes.geometryObjects:
        shape.overrideMaterial = True  # each arm takes its run's colour, meshes included
    if source.locked_joints:
        ids = [model.getJointId(name) for name in source.locked_joints]
        model, (shapes,) = pin.buildReducedModel(model, [shapes], ids, pin.neutral(model))
    return model, shapes


def _visualizer_class() -> type:
    """Pinocchio's ``MeshcatVisualizer``, with STL meshes re-exported with facet normals.

    Many STL files (UR5's collision meshes among them) store zero normals, which three.js
    shades black; trimesh recomputes them.
    """
    import meshcat.geometry as mg
    from pinocchio.visualize import MeshcatVisualizer

    class ShadedMeshcatVisualizer(MeshcatVisualizer):
        def loadMeshFromFile(self, geometry_object: Any) -> Any:
            path = Path(geometry_object.meshPath)
            if path.suffix.lower() != ".stl":
                return super().loadMeshFromFile(geometry_object)
            import trimesh

            mesh = trimesh.load(str(path), file_type="stl", force="mesh")
            data = mesh.export(file_obj=None, file_type="stl")
            return mg.StlMeshGeometry.from_stream(io.BytesIO(data))

    return ShadedMeshcatVisualizer


class ArmScene:
    """Arms of several tracks in one meshcat scene (see the module docstring).

    Args:
        visualizer: A ``meshcat.Visualizer`` (live) — the scene draws into it.
        arm: The arm whose URDF visuals are drawn.
        tracks: Arms to draw; the first with ``ghost=True`` is drawn translucent.
        layout: ``"side"`` (spaced along x) or ``"overlay"``.
    """

    def __init__(
        self,
        visualizer: Any,
        arm: ArmModel,
        tracks: list[Track],
        ghost: Track | None = None,
        layout: str = "side",
        geometry: str = "auto",
    ):
        if layout not in ("side", "overlay"):
            raise ViewerError(
                f"unknown layout {layout!r}; expected side or overlay", field="--layout"
            )
        self.visualizer = visualizer
        self.arm = arm
        self.tracks = tracks
        model, visual = _visual_models(arm, geometry)
        reach = self._reach(tracks)
        spacing = 2.2 * reach if layout == "side" else 0.0
        # Centred on the origin: meshcat's orbit controls always look at the world origin.
        centre = 0.5 * (len(tracks) - 1)
        self.offsets = {
            track.name: np.array([(i - centre) * spacing, 0.0, 0.0])
            for i, track in enumerate(tracks)
        }
        self.ghosts = {}
        if ghost is not None:
            for track in tracks if layout == "side" else tracks[:1]:
                name = f"{ghost.name}_{track.name}" if layout == "side" else ghost.name
                self.ghosts[name] = (ghost, self.offsets[track.name])
        self._viz: dict[str, Any] = {}
        for name, colour, offset in self._arms():
            viz = _visualizer_class()(model, visual, visual, copy_models=True)
            viz.initViewer(viewer=visualizer)
            viz.loadViewerModel(rootNodeName=f"arms/{name}", visual_color=list(colour))
            visualizer[f"arms/{name}"].set_transform(_translation(offset))
            self._viz[name] = viz
        self._draw_paths()
        self._place_camera(reach, spacing * (len(tracks) - 1))
        self.duration = float(max(track.t[-1] for track in tracks))

    def _arms(self) -> Iterator[tuple[str, tuple[float, float, float, float], np.ndarray]]:
        for track in self.tracks:
            yield track.name, track.colour, self.offsets[track.name]
        for name, (ghost, offset) in self.ghosts.items():
            yield name, ghost.colour, offset

    def _track_of(self, name: str) -> Track:
        if name in self.ghosts:
            return self.ghosts[name][0]
        return next(track for track in self.tracks if track.name == name)

    def _reach(self, tracks: list[Track]) -> float:
        samples = np.concatenate([track.q[:: max(1, len(track.q) // 50)] for track in tracks])
        return max(
            0.3,
            max(float(np.linalg.norm(self.arm.end_effector_position(q))) for q in samples),
        )

    def _draw_paths(self) -> None:
        import meshcat.geometry as mg

        for name, colour, offset in self._arms():
            track = self._track_of(name)
            stride = max(1, len(track.q) // 2000)
            points = np.array([self.arm.end_effector_position(q) for q in track.q[::stride]])
            points = (points + offset).T.astype(np.float32)
            material = mg.LineBasicMaterial(color=_hex(colour), linewidth=2)
            self.visualizer[f"paths/{name}"].set_object(
                mg.Line(mg.PointsGeometry(points), material)
            )

    def _place_camera(self, reach: float, width: float) -> None:
        """Look along +y at the x-z plane (the paper's arm plane), framing every arm."""
        distance = max(1.3 * reach, 1.15 * (width / 2.0 + reach))
        for node in ("/Grid", "/Axes"):
            self.visualizer[node].set_property("visible", False)
        # A light background keeps the arms' colours apart from meshcat's default blue.
        self.visualizer["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
        self.visualizer["/Background"].set_property("bottom_color", [0.88, 0.88, 0.9])
        # The camera's "rotated" node turns three.js's y-up into z-up: a position (a, b, c)
        # there is (a, -c, b) in the world.
        camera = self.visualizer["/Cameras/default/rotated/<object>"]
        camera.set_property("position", [0.0, 0.15 * reach, distance])

    def sample_index(self, track: Track, t: float) -> int:
        return min(len(track.t) - 1, max(0, int(np.searchsorted(track.t, t))))

    def show(self, t: float) -> None:
        """Pose every arm at time ``t`` [s] (the nearest recorded sample)."""
        for name, viz in self._viz.items():
            track = self._track_of(name)
            viz.display(track.q[self.sample_index(track, t)])

    def animation(self, fps: float = HTML_FPS) -> Any:
        """A meshcat ``Animation`` of the whole run at ``fps`` frames per second."""
        from meshcat.animation import Animation
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        animation = Animation(default_framerate=fps)
        frames = math.floor(self.duration * fps) + 1
        for frame_index in range(frames):
            t = frame_index / fps
            with animation.at_frame(self.visualizer, frame_index) as frame:
                for name, viz in self._viz.items():
                    track = self._track_of(name)
                    pin.forwardKinematics(
                        viz.model, viz.data, track.q[self.sample_index(track, t)]
                    )
                    pin.updateGeometryPlacements(
                        viz.model, viz.data, viz.visual_model, viz.visual_data
                    )
                    for index, geometry in enumerate(viz.visual_model.geometryObjects):
                        transform = applyScalingOnHomegeneousTransform(
                            viz.visual_data.oMg[index].homogeneous, geometry.meshScale
                        )
                        node = viz.getViewerNodeName(geometry, pin.GeometryType.VISUAL)
                        frame[node].set_transform(transform)
        return animation


def _signed(page: str) -> str:
    """``page`` with the toolkit's generated-file comment at the start of its head."""
    comment = f"<!-- {SIGNATURE} view` (pdrbf-pin {toolkit_version()}) -->"
    head = page.find("<head>")
    if head < 0:
        return comment + "\n" + page
    end = head + len("<head>")
    return page[:end] + comment + page[end:]


def _translation(offset: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, 3] = offset
    return transform


def _hex(colour: tuple[float, float, float, float]) -> int:
    red, green, blue = (round(255 * c) for c in colour[:3])
    return red * 256**2 + green * 256 + blue


# ---------------------------------------------------------------------------- results


@dataclass
class Recording:
    """A results directory's arm and runs, ready to play."""

    arm: ArmModel
    runs: dict[str, RunResult]
    directory: Path | None = None

    @classmethod
    def load(cls, directory: str | Path) -> Recording:
        """Read ``experiment.toml`` (for the plant) and ``trajectories/*.npz``."""
        from .experiments import load_results

        directory = Path(directory)
        experiment, runs = load_results(directory)
        plant = experiment.build().plant
        for name, run in runs.items():
            if run.q.shape[1] != plant.n:
                raise ResultsError(
                    f"trajectory {name} has {run.q.shape[1]} joints, the arm {plant.n}",
                    source=directory,
                )
        return cls(plant, runs, directory)

    def tracks(self) -> tuple[list[Track], Track]:
        tracks = [
            Track(name, ARM_COLOURS[i % len(ARM_COLOURS)], run.t, run.q)
            for i, (name, run) in enumerate(self.runs.items())
        ]
        first = next(iter(self.runs.values()))
        return tracks, Track("desired", GHOST_COLOUR, first.t, first.q_d)


class Viewer:
    """Play recorded runs in meshcat: the notebook and CLI entry point.

    Example::

        with Viewer(Recording.load("results/paper/step")) as viewer:
            print(viewer.url)
            viewer.play(speed=1.0)

    Args:
        recording: What to show.
        host, port: Where to serve (loopback by default; ``port=None`` picks 7000 or the next
            free port).
        layout: ``"side"`` or ``"overlay"``.
        geometry: ``"visual"``, ``"collision"`` or ``"auto"`` (visual unless its meshes are
            too large to embed several times, see :data:`AUTO_MESH_BYTES`).
    """

    def __init__(
        self,
        recording: Recording,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        layout: str = "side",
        geometry: str = "auto",
    ):
        self.recording = recording
        self.layout = layout
        self.geometry = geometry
        self.server = ViewerServer(host, port)
        self.scene: ArmScene | None = None
        self._visualizer: Any = None

    @classmethod
    def for_result(cls, arm: ArmModel, runs: Mapping[str, RunResult], **kwargs: Any) -> Viewer:
        """A viewer of in-memory results (e.g. from :func:`pdrbf_pin.simulation.simulate`)."""
        return cls(Recording(arm, dict(runs)), **kwargs)

    @property
    def url(self) -> str:
        return self.server.web_url

    def start(self) -> Viewer:
        import meshcat

        self.server.start()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
                self._visualizer = meshcat.Visualizer(zmq_url=self.server.zmq_url)
            tracks, ghost = self.recording.tracks()
            self.scene = ArmScene(
                self._visualizer, self.recording.arm, tracks, ghost, self.layout, self.geometry
            )
            self.scene.show(0.0)
        except BaseException:
            self.close()
            raise
        return self

    def show(self, t: float) -> None:
        """Pose the arms at time ``t`` [s]."""
        self._scene().show(t)

    @property
    def connections(self) -> int:
        """Browsers connected to the live page."""
        bridge = self.server._bridge
        return 0 if bridge is None else len(bridge.websocket_pool)

    def wait_for_browser(self, poll: float = 0.1) -> None:
        """Block until a browser opens the page (Ctrl-C interrupts)."""
        while self.connections == 0:
            time.sleep(poll)

    def play(self, speed: float = 1.0, loop: bool = False, fps: float = LIVE_FPS) -> None:
        """Play the runs in real time × ``speed`` (blocks; Ctrl-C stops)."""
        if not (math.isfinite(speed) and speed > 0):
            raise ViewerError(f"expected a positive speed, got {speed}", field="--speed")
        scene = self._scene()
        while True:
            start = time.perf_counter()
            t = 0.0
            while t <= scene.duration:
                scene.show(t)
                next_frame = start + (t / speed) + 1.0 / fps
                time.sleep(max(0.0, next_frame - time.perf_counter()))
                t = (time.perf_counter() - start) * speed
            scene.show(scene.duration)
            if not loop:
                return

    def html(self, fps: float = HTML_FPS) -> str:
        """A self-contained page of the scene with the whole run as an animation."""
        scene = self._scene()
        self._visualizer.set_animation(scene.animation(fps), play=True, repetitions=0)
        return _signed(str(self._visualizer.static_html()))

    def save_html(self, path: str | Path, fps: float = HTML_FPS, *, force: bool = False) -> Path:
        """Write :meth:`html` to ``path`` atomically.

        An existing file is replaced only if it is a page the toolkit wrote (its
        generated-file comment), unless ``force``.
        """
        check_output(path, force=force, single_file=True)  # before the page is built
        return write_file(path, self.html(fps), force=force)

    def _scene(self) -> ArmScene:
        if self.scene is None:
            raise ViewerError("the viewer is not started; call start() first")
        return self.scene

    def close(self) -> None:
        if self._visualizer is not None:
            with contextlib.suppress(Exception):
                self._visualizer.window.zmq_socket.close(linger=0)
            self._visualizer = None
        self.server.close()

    def __enter__(self) -> Viewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
