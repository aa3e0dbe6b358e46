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

Page. The live page and the saved one carry the same overlay (:func:`overlay_html`): a
legend naming each arm's controller in its colour (diverged runs marked), the simulated time,
play / pause / speed / loop controls and a time slider, and a small plot of each joint's
error with a cursor at the shown time. The controls drive meshcat's animation of the whole run
(``viewer.animator`` in the page), which both pages hold. The readout reads the time from a
scene node, :data:`CLOCK_NODE`, that moves with the arms whoever moves them: the animation,
or, on the live page, Python's :meth:`Viewer.show` / :meth:`Viewer.play`. A live page follows
Python until its controls are touched, then plays the animation on its own (Python's frames
are ignored) until its "live" button hands it back.
"""

from __future__ import annotations

import contextlib
import html as html_text
import io
import json
import math
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from ._io import SIGNATURE, check_output, toolkit_version, write_file
from .errors import ModelError, PdrbfError, ResultsError
from .metrics import divergence_note
from .model import ArmModel
from .names import label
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
#: Scene node (under the visualizer's root) whose x coordinate [m as stored, read as s] is
#: the time of the pose on screen: a node rather than page state, so that the animation and
#: Python's live frames move it exactly as they move the arms, and the readout cannot drift.
CLOCK_NODE = "clock"
#: Playback speeds offered by the page's speed menu [× real time].
SPEEDS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
#: Points per line of the page's error plot at most (the page stays small for long runs).
ERROR_PLOT_POINTS = 300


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
        overlay: HTML added at the end of the served page's body (the :class:`Viewer` puts
            its legend and controls there); read at each request.
        title: The served page's document title (``""``: meshcat's own); read at each
            request.
    """

    def __init__(self, host: str = "127.0.0.1", port: int | None = None):
        self.host = host
        self.port, self.note = choose_port(host, port)
        self.zmq_url = f"tcp://127.0.0.1:{_free_loopback_port()}"
        self.overlay = ""
        self.title = ""
        self._thread: threading.Thread | None = None
        self._bridge: Any = None

    def index_page(self) -> str:
        """meshcat's page titled :attr:`title`, with :attr:`overlay` at the end of its body."""
        from meshcat.servers import zmqserver

        page = (Path(zmqserver.VIEWER_ROOT) / zmqserver.VIEWER_HTML).read_text(encoding="utf-8")
        return _with_overlay(_titled(page, self.title), self.overlay)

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
            self._bridge = _bound_bridge(self.host, self.port, self.zmq_url, self.index_page)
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


def _bound_bridge(host: str, port: int, zmq_url: str, index: Callable[[], str]) -> Any:
    """A ``ZMQWebSocketBridge`` whose web server listens on ``host`` only and serves
    ``index()`` as its page."""
    import tornado.web
    from meshcat.servers import zmqserver

    class IndexHandler(tornado.web.RequestHandler):
        # The page is built per request: the overlay is set after the server starts.
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.write(index())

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
                    (r"/static/(?:index\.html)?", IndexHandler),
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


def _visual_models(
    arm: ArmModel, geometry: str = "auto", package_dirs: Sequence[str | Path] = ()
) -> tuple[pin.Model, pin.GeometryModel]:
    """Pinocchio model and the geometry to draw (the same joints as the arm's model);
    ``package_dirs`` are searched for ``package://`` meshes before the arm's own."""
    if geometry not in GEOMETRIES:
        raise ViewerError(
            f"unknown geometry {geometry!r}; expected one of {', '.join(GEOMETRIES)}",
            field="--geometry",
        )
    source = arm.source
    dirs = [str(Path(path).resolve()) for path in (*package_dirs, *source.package_dirs)]
    kinds = {"visual": pin.GeometryType.VISUAL, "collision": pin.GeometryType.COLLISION}
    chosen = "visual" if geometry == "auto" else geometry
    try:
        model = _kinematic_model(source.urdf)
        shapes = pin.buildGeomFromUrdf(model, str(source.urdf), kinds[chosen], package_dirs=dirs)
        if geometry == "auto" and _mesh_bytes(shapes) > AUTO_MESH_BYTES:
            chosen = "collision"
            shapes = pin.buildGeomFromUrdf(
                model, str(source.urdf), kinds["collision"], package_dirs=dirs
            )
    except (RuntimeError, ValueError) as exc:
        text = " ".join(str(exc).split())
        searched = ", ".join(dirs) or "none"
        raise ModelError(
            f"cannot load the {chosen} meshes ({text}); package folders searched: {searched} "
            "(add one with --package-dir or the experiment's plant.package_dirs)",
            source=source.urdf,
        ) from None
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
        package_dirs: Sequence[str | Path] = (),
    ):
        if layout not in ("side", "overlay"):
            raise ViewerError(
                f"unknown layout {layout!r}; expected side or overlay", field="--layout"
            )
        self.visualizer = visualizer
        self.arm = arm
        self.tracks = tracks
        model, visual = _visual_models(arm, geometry, package_dirs)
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
        """Pose every arm at time ``t`` [s] (the nearest recorded sample), and move the page's
        clock there."""
        for name, viz in self._viz.items():
            track = self._track_of(name)
            viz.display(track.q[self.sample_index(track, t)])
        self.visualizer[CLOCK_NODE].set_transform(_clock(min(max(t, 0.0), self.duration)))

    def animation(self, fps: float = HTML_FPS) -> Any:
        """A meshcat ``Animation`` of the whole run at ``fps`` frames per second; its clip
        time is the simulated time [s] (frame k at k / fps), and it moves the clock too."""
        from meshcat.animation import Animation
        from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

        _check_fps(fps)
        animation = Animation(default_framerate=fps)
        frames = math.floor(self.duration * fps) + 1
        for frame_index in range(frames):
            t = frame_index / fps
            with animation.at_frame(self.visualizer, frame_index) as frame:
                frame[CLOCK_NODE].set_transform(_clock(t))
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


def _check_fps(fps: float) -> None:
    if not (math.isfinite(fps) and fps > 0):
        raise ViewerError(f"expected a positive frame rate, got {fps}", field="fps")


def _clock(t: float) -> np.ndarray:
    """The clock node's transform at time ``t`` [s]: a translation of ``t`` along x."""
    return _translation(np.array([t, 0.0, 0.0]))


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
    #: The experiment's name (``""``: results not read from a results directory).
    experiment: str = ""
    #: Display names by controller key (:meth:`Experiment.labels`).
    labels: dict[str, str] = field(default_factory=dict)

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
        return cls(plant, runs, directory, experiment.name, experiment.labels())

    def only(self, names: Sequence[str]) -> Recording:
        """This recording with the runs ``names`` alone, in that order.

        Raises:
            ResultsError: a name that is not among the runs (named, with the closest one).
        """
        from .errors import did_you_mean

        for name in names:
            if name not in self.runs:
                known = ", ".join(self.runs)
                raise ResultsError(
                    f"no run {name!r}{did_you_mean(name, self.runs)}; the results have {known}",
                    source=self.directory,
                    field="--controllers",
                )
        if not names:
            raise ResultsError(
                f"expected one or more of {', '.join(self.runs)}", field="--controllers"
            )
        return replace(self, runs={name: self.runs[name] for name in names})

    def tracks(self) -> tuple[list[Track], Track]:
        tracks = [
            Track(name, ARM_COLOURS[i % len(ARM_COLOURS)], run.t, run.q)
            for i, (name, run) in enumerate(self.runs.items())
        ]
        first = next(iter(self.runs.values()))
        return tracks, Track("desired", GHOST_COLOUR, first.t, first.q_d)


# ---------------------------------------------------------------------------- the page


def legend_entries(recording: Recording) -> list[dict[str, str]]:
    """One legend entry per arm: ``name``, ``kind`` (``"run"``, or ``"ghost"`` for the
    desired trajectory, last), ``label`` (the toolkit's controller label), ``colour`` (CSS)
    and ``note`` (when and why it diverged; empty when it did not)."""
    tracks, ghost = recording.tracks()
    entries = []
    for track in tracks:
        run = recording.runs[track.name]
        note = divergence_note(run.diverged_at, run.reason) if run.diverged else ""
        entries.append(
            {
                "name": track.name,
                "kind": "run",
                "label": label(track.name, recording.labels),
                "colour": _css(track.colour),
                "note": note,
            }
        )
    entries.append(
        {
            "name": ghost.name,
            "kind": "ghost",
            "label": "desired trajectory",
            "colour": _css(ghost.colour),
            "note": "",
        }
    )
    return entries


def page_title(recording: Recording) -> str:
    """The document title of a page of ``recording``: ``EXPERIMENT: LABEL vs LABEL`` (the
    runs named as in the legend; the results folder's name, or ``pdrbf view``, when the
    experiment is not known)."""
    what = recording.experiment or (
        recording.directory.name if recording.directory is not None else "pdrbf view"
    )
    return f"{what}: {' vs '.join(label(name, recording.labels) for name in recording.runs)}"


def _titled(page: str, title: str) -> str:
    """``page`` with ``title`` (escaped) as its document title, replacing meshcat's
    ``<title>MeshCat</title>``, or in a new title element at the start of its head;
    ``title`` empty: ``page`` as it is."""
    if not title:
        return page
    element = f"<title>{html_text.escape(title)}</title>"
    start, end = page.find("<title>"), page.find("</title>")
    if 0 <= start < end:
        return page[:start] + element + page[end + len("</title>") :]
    head = page.find("<head>")
    if head < 0:
        return element + page
    return page[: head + len("<head>")] + element + page[head + len("<head>") :]


def overlay_html(recording: Recording, *, live: bool, autoplay: bool) -> str:
    """The legend, time readout, controls and error plot added to a page (module docstring).

    Args:
        recording: The runs shown (for the legend, the duration and the errors).
        live: A page of the live server: it follows Python's frames until its controls are
            used, and has a "live" button to follow them again.
        autoplay: Start the animation when the page opens (the saved page).
    """
    duration = max(float(run.t[-1]) for run in recording.runs.values())
    title = recording.directory.name if recording.directory is not None else ""
    rows = []
    for entry in legend_entries(recording):
        ghost = entry["kind"] == "ghost"
        note = (
            f'<div class="pdrbf-note">{html_text.escape(entry["note"])}</div>'
            if entry["note"]
            else ""
        )
        rows.append(
            f'<div class="pdrbf-entry{" pdrbf-diverged" if note else ""}"'
            f' data-name="{html_text.escape(entry["name"])}">'
            f'<span class="pdrbf-swatch{" pdrbf-ghost" if ghost else ""}"'
            f' style="background:{entry["colour"]}"></span>'
            f'<span class="pdrbf-label">{html_text.escape(entry["label"])}</span>'
            f"{' (diverged)' if note else ''}{note}</div>"
        )
    speeds = "".join(
        f'<option value="{speed:g}"{" selected" if speed == 1.0 else ""}>{speed:g}×</option>'
        for speed in SPEEDS
    )
    live_button = (
        '<button id="pdrbf-live" class="pdrbf-on" title="follow the Python session">live</button>'
        if live
        else ""
    )
    heading = f'<div class="pdrbf-title">{html_text.escape(title)}</div>' if title else ""
    plot, plot_geometry = _error_plot(recording, duration)
    config = {
        "duration": duration,
        "live": live,
        "autoplay": autoplay,
        "clock": CLOCK_NODE,
        "arms": "/meshcat/arms/",
        "plot": plot_geometry,
    }
    script = _OVERLAY_JS.replace("__CONFIG__", json.dumps(config).replace("<", "\\u003c"))
    return (
        f"<style>{_OVERLAY_CSS}</style>\n"
        '<div id="pdrbf-overlay">'
        f'<div id="pdrbf-legend" class="pdrbf-panel">{heading}{"".join(rows)}</div>'
        f'<div id="pdrbf-errors" class="pdrbf-panel">{plot}</div>'
        '<div id="pdrbf-controls" class="pdrbf-panel">'
        '<button id="pdrbf-play" title="play / pause (space)">▶ play</button>'
        f'<input id="pdrbf-scrub" type="range" min="0" max="{duration:.6g}" step="0.01"'
        ' value="0" aria-label="time">'
        '<span id="pdrbf-time">t = 0.00 s</span>'
        f'<span class="pdrbf-of">/ {duration:.2f} s</span>'
        f'<label>speed <select id="pdrbf-speed">{speeds}</select></label>'
        '<label><input id="pdrbf-loop" type="checkbox"> loop</label>'
        f"{live_button}</div></div>\n"
        f"<script>{script}</script>\n"
    )


def _error_plot(recording: Recording, duration: float) -> tuple[str, dict[str, float]]:
    """An SVG of each joint's error e = q_d - q [rad] over time (one panel per joint, one
    line per run in its arm's colour), and where its time axis lies (for the cursor)."""
    tracks, _ = recording.tracks()
    n = next(iter(recording.runs.values())).n
    width, left, right = 300.0, 46.0, 6.0
    panel = 46.0 if n <= 3 else 28.0
    span = max(duration, 1e-9)
    parts = []
    for joint in range(n):
        top = 14.0 + joint * panel
        errors = [recording.runs[track.name].error[:, joint] for track in tracks]
        # Zero is always in range: the lines are read against it.
        finite = np.concatenate([e[np.isfinite(e)] for e in errors] + [np.zeros(1)])
        low, high = float(finite.min()), float(finite.max())
        if high - low < 1e-9:
            low, high = low - 1e-3, high + 1e-3
        parts.append(
            f'<rect x="{left}" y="{top}" width="{width - left - right}" height="{panel - 6.0}"'
            ' class="pdrbf-frame"/>'
            f'<text x="{left - 4}" y="{top + 8}" text-anchor="end">{high:.2g}</text>'
            f'<text x="{left - 4}" y="{top + panel - 6}" text-anchor="end">{low:.2g}</text>'
            f'<text x="{left + 4}" y="{top + 10}">joint {joint + 1}</text>'
        )
        for track, error in zip(tracks, errors, strict=True):
            t = recording.runs[track.name].t
            keep = np.arange(0, len(t), max(1, math.ceil(len(t) / ERROR_PLOT_POINTS)))
            keep = keep[np.isfinite(error[keep])]
            xs = left + (width - left - right) * t[keep] / span
            ys = top + (panel - 6.0) * (high - error[keep]) / (high - low)
            points = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(xs, ys, strict=True))
            parts.append(
                f'<polyline points="{points}" fill="none" stroke="{_css(track.colour)}"'
                ' stroke-width="1.2"/>'
            )
    height = 14.0 + n * panel + 4.0
    parts.append(
        f'<line id="pdrbf-cursor" x1="{left}" x2="{left}" y1="12" y2="{height - 8}"'
        ' stroke="#222" stroke-width="1"/>'
    )
    svg = (
        f'<svg width="{width:g}" height="{height:g}" viewBox="0 0 {width:g} {height:g}">'
        '<text x="2" y="10" class="pdrbf-heading">error q_d − q [rad]</text>'
        f"{''.join(parts)}</svg>"
    )
    return svg, {"left": left, "width": width - left - right}


def _with_overlay(page: str, overlay: str) -> str:
    """``page`` with ``overlay`` just before its closing body tag."""
    if not overlay:
        return page
    end = page.rfind("</body>")
    if end < 0:
        return page + overlay
    return page[:end] + overlay + page[end:]


def _css(colour: tuple[float, float, float, float]) -> str:
    red, green, blue = (round(255 * c) for c in colour[:3])
    return f"rgba({red}, {green}, {blue}, {colour[3]:g})"


_OVERLAY_CSS = """
#pdrbf-overlay { position: fixed; inset: 0; pointer-events: none; z-index: 10;
  font: 13px/1.35 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222; }
#pdrbf-overlay .pdrbf-panel { position: absolute; pointer-events: auto;
  background: rgba(255, 255, 255, 0.88); border-radius: 6px; padding: 6px 10px;
  box-shadow: 0 1px 4px rgba(0, 0, 0, 0.25); }
#pdrbf-legend { top: 10px; left: 10px; max-width: 40vw; }
#pdrbf-legend .pdrbf-title { font-weight: 600; margin-bottom: 2px; }
#pdrbf-legend .pdrbf-entry { white-space: nowrap; }
#pdrbf-legend .pdrbf-swatch { display: inline-block; width: 14px; height: 14px;
  border-radius: 3px; margin-right: 6px; vertical-align: -2px; }
#pdrbf-legend .pdrbf-ghost { border: 1px dashed #666; box-sizing: border-box; }
#pdrbf-legend .pdrbf-diverged { color: #a00; }
#pdrbf-legend .pdrbf-note { font-size: 11px; margin-left: 20px; white-space: normal; }
#pdrbf-errors { left: 10px; bottom: 58px; padding: 4px 6px; }
#pdrbf-errors svg { display: block; font-size: 10px; }
#pdrbf-errors .pdrbf-frame { fill: none; stroke: #bbb; }
#pdrbf-errors .pdrbf-heading { font-weight: 600; }
#pdrbf-controls { left: 10px; right: 10px; bottom: 10px; display: flex;
  align-items: center; gap: 10px; }
#pdrbf-controls button { min-width: 5.5em; }
#pdrbf-controls #pdrbf-live.pdrbf-on { background: #c62828; color: #fff; }
#pdrbf-scrub { flex: 1; }
#pdrbf-time { font-variant-numeric: tabular-nums; min-width: 6.2em; text-align: right;
  font-weight: 600; }
#pdrbf-controls .pdrbf-of { margin-left: -6px; }
"""

# The page's side: every frame, the readout, slider and cursor show the clock node's time;
# the controls drive meshcat's Animator (play, pause, seek, mixer.timeScale).
_OVERLAY_JS = """
(function () {
  "use strict";
  var config = __CONFIG__;
  var $ = function (id) { return document.getElementById(id); };
  var play = $("pdrbf-play"), scrub = $("pdrbf-scrub"), readout = $("pdrbf-time"),
    speed = $("pdrbf-speed"), loop = $("pdrbf-loop"), live = $("pdrbf-live"),
    cursor = $("pdrbf-cursor");
  var state = {follow: config.live, ready: false, dragging: false, mixer: null,
    playing: false, started: false, dropped: 0};
  // The page's handle for the console and the tests: pdrbf.seek(t), pdrbf.toggle(),
  // pdrbf.time(), pdrbf.follow (a live page following Python).
  window.pdrbf = state;

  function animator() { return window.viewer ? window.viewer.animator : undefined; }
  function loaded() { var a = animator(); return a !== undefined && a.actions.length > 0; }
  function clockTime() {
    return window.viewer.scene_tree.find(["meshcat", config.clock]).object.position.x;
  }
  function seek(t) {
    if (!loaded()) { return; }
    var a = animator();
    t = Math.max(0, Math.min(a.duration, Number(t)));
    // An animation loaded paused has inactive actions, which the mixer skips: activate them
    // (this starts no clock; only meshcat's play() does).
    a.actions.forEach(function (action) { action.play(); });
    a.seek(t);
    a.display_progress(t);  // meshcat's own time slider too
  }
  function takeControl() {
    if (!state.follow || !loaded()) { return; }
    state.follow = false;  // from here Python's frames are ignored (see handle_command)
    if (live) { live.classList.remove("pdrbf-on"); }
    animator().pause();
    seek(clockTime());
  }
  function toggle() {
    if (!loaded()) { return; }
    takeControl();
    var a = animator();
    if (a.playing) { a.pause(); } else { a.play(); }
  }
  state.seek = function (t) { takeControl(); seek(t); };
  state.toggle = toggle;
  state.time = clockTime;

  play.addEventListener("click", toggle);
  scrub.addEventListener("input", function () {
    takeControl(); state.dragging = true; seek(scrub.value);
  });
  scrub.addEventListener("change", function () { state.dragging = false; });
  speed.addEventListener("change", function () {
    var a = animator();
    if (a) { a.mixer.timeScale = Number(speed.value); }
  });
  if (live) {
    live.addEventListener("click", function () {
      if (loaded()) { animator().pause(); }
      state.follow = true;
      live.classList.add("pdrbf-on");
    });
  }
  document.addEventListener("keydown", function (event) {
    if (event.code === "Space" && event.target === document.body) {
      event.preventDefault(); toggle();
    }
  });

  function install() {
    if (config.live) {
      // While the page plays on its own, Python's poses of the arms and clock would fight
      // the animation: drop them (everything else still goes through).
      var viewer = window.viewer, original = viewer.handle_command.bind(viewer);
      viewer.handle_command = function (cmd) {
        if (!state.follow && cmd.type === "set_transform" &&
            (cmd.path.indexOf(config.arms) === 0 || cmd.path === "/meshcat/" + config.clock)) {
          state.dropped += 1;
          return;
        }
        original(cmd);
      };
    }
    state.ready = true;
  }

  function update() {
    if (!window.viewer) { return; }
    if (!state.ready) { install(); }
    var a = animator();
    if (loaded() && a.mixer !== state.mixer) {  // meshcat makes a new mixer per animation
      state.mixer = a.mixer;
      a.mixer.timeScale = Number(speed.value);
      if (config.autoplay && !state.started) { state.started = true; a.play(); }
    }
    var t = clockTime();
    readout.textContent = "t = " + t.toFixed(2) + " s";
    if (!state.dragging) { scrub.value = t; }
    if (cursor) {
      var x = config.plot.left + config.plot.width * Math.min(1, t / (config.duration || 1));
      cursor.setAttribute("x1", x); cursor.setAttribute("x2", x);
    }
    var playing = !state.follow && loaded() && a.playing;
    // meshcat resets every action to 0 when the clip ends: that, not a pause, loops.
    if (state.playing && !playing && loop.checked &&
        a.actions.every(function (action) { return action.time === 0; })) {
      a.play(); playing = true;
    }
    state.playing = playing;
    play.textContent = playing ? "❚❚ pause" : "▶ play";
  }
  function frame() { requestAnimationFrame(frame); update(); }
  update();  // the saved page's animation is already loaded: start it at once
  requestAnimationFrame(frame);
})();
"""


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
        package_dirs: Folders searched first for ``package://`` meshes (``--package-dir``).
    """

    def __init__(
        self,
        recording: Recording,
        *,
        host: str = "127.0.0.1",
        port: int | None = None,
        layout: str = "side",
        geometry: str = "auto",
        package_dirs: Sequence[str | Path] = (),
    ):
        self.recording = recording
        self.layout = layout
        self.geometry = geometry
        self.package_dirs = tuple(package_dirs)
        self.server = ViewerServer(host, port)
        self.scene: ArmScene | None = None
        self._visualizer: Any = None
        self._animations: dict[float, Any] = {}  # by frame rate [1/s]
        self._shown_fps: float | None = None  # the animation the live page holds

    @classmethod
    def for_result(cls, arm: ArmModel, runs: Mapping[str, RunResult], **kwargs: Any) -> Viewer:
        """A viewer of in-memory results (e.g. from :func:`pdrbf_pin.simulation.simulate`)."""
        return cls(Recording(arm, dict(runs)), **kwargs)

    @property
    def url(self) -> str:
        return self.server.web_url

    def start(self) -> Viewer:
        import meshcat

        self.server.overlay = overlay_html(self.recording, live=True, autoplay=False)
        self.server.title = page_title(self.recording)
        self.server.start()
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
                self._visualizer = meshcat.Visualizer(zmq_url=self.server.zmq_url)
            tracks, ghost = self.recording.tracks()
            self.scene = ArmScene(
                self._visualizer,
                self.recording.arm,
                tracks,
                ghost,
                self.layout,
                self.geometry,
                self.package_dirs,
            )
            self.scene.show(0.0)
            # The live page's controls play this animation in the browser.
            self._show_animation(HTML_FPS)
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
        """A self-contained page of the scene with the whole run as an animation at ``fps``
        frames per second, with the legend, time readout and controls, titled
        :func:`page_title`; it plays when opened."""
        _check_fps(fps)
        self._show_animation(fps)
        page = _with_overlay(
            _titled(str(self._visualizer.static_html()), page_title(self.recording)),
            overlay_html(self.recording, live=False, autoplay=True),
        )
        return _signed(page)

    def _show_animation(self, fps: float) -> None:
        """Load the run's animation at ``fps`` [1/s] into the scene, paused (the page's
        controls, or its autoplay, start it)."""
        if self._shown_fps == fps:
            return
        if fps not in self._animations:
            self._animations[fps] = self._scene().animation(fps)
        self._visualizer.set_animation(self._animations[fps], play=False, repetitions=1)
        self._shown_fps = fps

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
