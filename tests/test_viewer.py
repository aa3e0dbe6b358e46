"""meshcat playback: loopback-only server, errors, and real-browser checks of the pictures."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import browser
import numpy as np
import pytest
from conftest import REPO, free_port, pdrbf

from pdrbf_pin.errors import ModelError, ResultsError
from pdrbf_pin.experiments import Experiment, run_experiment, save_run
from pdrbf_pin.viewer import ARM_COLOURS, Recording, Viewer, ViewerError, ViewerServer, choose_port

BLUE, RED = ARM_COLOURS[0][:3], ARM_COLOURS[1][:3]


@pytest.fixture(scope="module")
def results_dir(tmp_path_factory):
    experiment = Experiment.load(
        REPO / "experiments/paper/step.toml", ["duration=2.0", "reference.step_time=[0.0, 1.0]"]
    )
    out = tmp_path_factory.mktemp("view") / "step"
    save_run(run_experiment(experiment), out, figures=False)
    return out


@pytest.fixture(scope="module")
def context():
    yield from browser.launch()


def listening_addresses(port: int) -> set[str]:
    """Local addresses in LISTEN state on ``port``, from /proc/net/tcp and tcp6."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            address, port_hex = fields[1].rsplit(":", 1)
            if int(port_hex, 16) == port and fields[3] == "0A":
                found.add(address)
    return found


def test_server_listens_on_loopback_only():
    with ViewerServer() as server:
        zmq_port = int(server.zmq_url.rsplit(":", 1)[1])
        for port in (server.port, zmq_port):
            addresses = listening_addresses(port)
            assert addresses == {"0100007F"}, (port, addresses)  # 127.0.0.1, and nothing else
        with urllib.request.urlopen(server.web_url, timeout=5) as response:
            assert response.status == 200
    assert listening_addresses(server.port) == set()


def test_busy_port_is_named(tmp_path):
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        busy = holder.getsockname()[1]
        with pytest.raises(
            ViewerError,
            match=rf"--port: port {busy} on 127.0.0.1 is already in use; port \d+ is free",
        ):
            choose_port("127.0.0.1", busy)


def test_busy_default_port_moves_on_and_says_so():
    with socket.socket() as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            holder.bind(("127.0.0.1", 7000))
        except OSError:
            pytest.skip("port 7000 is taken on this machine")
        holder.listen()
        port, note = choose_port("127.0.0.1", None)
    assert port > 7000
    assert note == f"port 7000 is in use; serving on port {port}"


@pytest.mark.parametrize(
    ("host", "message"),
    [
        ("no.such.host.invalid", "cannot resolve host"),
        ("192.0.2.1", "cannot listen on host '192.0.2.1'"),
    ],
)
def test_bad_host(host, message):
    with pytest.raises(ViewerError, match=f"--host: {message}"):
        choose_port(host, None)


def test_results_errors(tmp_path):
    with pytest.raises(ResultsError, match="no such results directory"):
        Recording.load(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match=r"no trajectories/\*\.npz"):
        Recording.load(tmp_path / "empty")


def test_missing_meshes(tmp_path, results_dir):
    urdf = (
        (REPO / "urdf/arm2dof.urdf")
        .read_text()
        .replace('<box size="1.0 0.05 0.05"/>', '<mesh filename="meshes/absent.stl"/>')
    )
    path = tmp_path / "meshy.urdf"
    path.write_text(urdf)
    from pdrbf_pin.model import ArmModel

    recording = Recording.load(results_dir)
    recording.arm = ArmModel.from_urdf(path)
    with pytest.raises(ModelError, match=r"meshy\.urdf: cannot load the visual meshes"):
        Viewer(recording).start()


def test_continuous_joint_arm(tmp_path):
    """The viewer's model is built as the arm's (continuous joints as revolute ones)."""
    continuous = REPO / "tests" / "data" / "continuous_arm.urdf"
    experiment = Experiment.load(
        REPO / "experiments/paper/step.toml",
        ["duration=0.3", f'plant.urdf="{continuous}"', f'nominal.urdf="{continuous}"'],
    )
    out = save_run(run_experiment(experiment), tmp_path / "continuous", figures=False)
    with Viewer(Recording.load(out)) as viewer:
        viewer.show(0.2)
        page = viewer.save_html(tmp_path / "continuous.html", fps=10)
    assert "MeshCat" in page.read_text()
    done = pdrbf("view", str(out), "--html", str(tmp_path / "cli.html"))
    assert done.returncode == 0, done.stderr


def assert_arms_drawn(image):
    assert browser.colour_pixels(image, BLUE) > 150, "the PD+G arm (blue) is not drawn"
    assert browser.colour_pixels(image, RED) > 150, "the RBFNN arm (red) is not drawn"


def test_live_page_draws_and_moves(context, results_dir):
    with Viewer(Recording.load(results_dir)) as viewer:
        page = context.new_page()
        page.goto(viewer.url)
        deadline = time.time() + 20
        while viewer.connections == 0 and time.time() < deadline:
            time.sleep(0.1)
        assert viewer.connections == 1
        viewer.show(0.0)
        time.sleep(1.5)
        start = browser.screenshot(page)
        viewer.show(1.6)  # joint 2 has stepped at t = 1 s
        time.sleep(1.0)
        later = browser.screenshot(page)
        page.close()
    assert_arms_drawn(start)
    assert_arms_drawn(later)
    assert np.abs(start - later).mean() > 1e-3


def test_saved_page_plays_offline(context, results_dir, tmp_path):
    with Viewer(Recording.load(results_dir)) as viewer:
        page_path = viewer.save_html(tmp_path / "step.html")
    assert page_path.stat().st_size < 3_000_000
    page = context.new_page()
    page.goto(page_path.as_uri())
    page.wait_for_function(
        "typeof viewer !== 'undefined' && viewer.animator !== undefined", timeout=20_000
    )
    page.evaluate("viewer.animator.pause(); viewer.animator.seek(0.05)")
    time.sleep(1.0)
    start = browser.screenshot(page)
    page.evaluate("viewer.animator.seek(1.8)")
    time.sleep(1.0)
    later = browser.screenshot(page)
    page.close()
    assert_arms_drawn(start)
    assert np.abs(start - later).mean() > 1e-3


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_example_robot_data_meshes(context, tmp_path, robot):
    experiment = Experiment.load(
        REPO / "experiments/paper/step.toml",
        [
            f'plant.robot="{robot}"',
            f'nominal.robot="{robot}"',
            "duration=0.2",
            "reference.amplitude=0.1",
            "reference.step_time=0.0",
            "controllers.pdg.kp=50.0",
            "controllers.pdg.kd=5.0",
            "controllers.pdg_rbfnn.kp=50.0",
            "controllers.pdg_rbfnn.kd=5.0",
            "controllers.pdg_rbfnn.widths=1.0",
            "initial={}",
            f'reference={{kind="step", amplitude={[0.1] * (6 if robot == "ur5" else 7)}, step_time={[0.0] * (6 if robot == "ur5" else 7)}}}',
        ],
    )
    out = tmp_path / robot
    save_run(run_experiment(experiment), out, figures=False)
    with Viewer(Recording.load(out)) as viewer:
        page_path = viewer.save_html(tmp_path / f"{robot}.html", fps=10)
    page = context.new_page()
    page.goto(page_path.as_uri())
    page.wait_for_function("typeof viewer !== 'undefined'", timeout=20_000)
    time.sleep(3.0)  # meshes are parsed in the page
    image = browser.screenshot(page)
    page.close()
    assert browser.colour_pixels(image, BLUE) > 100
    assert browser.colour_pixels(image, RED) > 100


def cli(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "pdrbf_pin.cli", "view", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO,
    )


def child_processes(pid: int) -> list[int]:
    """Processes whose parent is ``pid``, read from /proc."""
    children = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            children.append(int(stat.parent.name))
    return children


def serve(results_dir, attempts: int = 3):
    """``pdrbf view`` on a free port: (process, port, url). A port found free can be taken by
    another process before the viewer binds it; the viewer then exits saying so, and a new
    port is tried."""
    for attempt in range(attempts):
        port = free_port()
        process = cli(str(results_dir), "--port", str(port), "--loop", "--no-wait")
        line = process.stdout.readline()
        if line or attempt == attempts - 1:
            break
        error = process.stderr.read()
        process.wait(timeout=30)
        assert "Address already in use" in error, error
    assert line.startswith("meshcat viewer: http://127.0.0.1:"), line + process.stderr.read()
    return process, port, line.split(": ", 1)[1].strip()


def wait_until(condition, timeout: float, poll: float = 0.05) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` seconds have passed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll)
    return bool(condition())


def test_cli_ctrl_c_shuts_everything_down(results_dir):
    process, port, url = serve(results_dir)
    try:
        with urllib.request.urlopen(url, timeout=30) as response:
            assert response.status == 200
        process.send_signal(signal.SIGINT)
        # The viewer gives its server thread at most SHUTDOWN_TIMEOUT; the deadline here is
        # for a loaded machine, well above it.
        stdout, stderr = process.communicate(timeout=60)
        assert process.returncode == 0, stderr
        assert "stopped" in stdout
    finally:
        process.kill()
    assert wait_until(lambda: listening_addresses(port) == set(), timeout=10)


def test_server_close_is_prompt_and_closes_the_web_port():
    from pdrbf_pin.viewer import SHUTDOWN_TIMEOUT

    server = ViewerServer().start()
    assert listening_addresses(server.port)
    start = time.monotonic()
    server.close()
    assert time.monotonic() - start < SHUTDOWN_TIMEOUT + 1.0
    assert wait_until(lambda: listening_addresses(server.port) == set(), timeout=10)


def test_cli_killed_parent_leaves_no_server(results_dir):
    process, port, _ = serve(results_dir)
    assert child_processes(process.pid) == []  # the server is a thread, not a child process
    process.kill()
    process.wait(timeout=30)
    assert wait_until(lambda: listening_addresses(port) == set(), timeout=10)


def test_cli_html_and_bad_input(results_dir, tmp_path):
    out = tmp_path / "page.html"
    done = pdrbf("view", str(results_dir), "--html", str(out))
    assert done.returncode == 0, done.stderr
    assert "MeshCat" in out.read_text()
    assert "Generated by `pdrbf view`" in out.read_text()[:4096]
    again = pdrbf("view", str(results_dir), "--html", str(out))  # its own page: replaced
    assert again.returncode == 0, again.stderr
    foreign = tmp_path / "mine.html"
    foreign.write_text("<html>my page</html>")
    refused = pdrbf("view", str(results_dir), "--html", str(foreign))
    assert refused.returncode == 2
    assert f"{foreign}: exists and was not written by pdrbf" in refused.stderr
    assert "choose another --html, or pass --force" in refused.stderr
    assert foreign.read_text() == "<html>my page</html>"
    forced = pdrbf("view", str(results_dir), "--html", str(foreign), "--force")
    assert forced.returncode == 0, forced.stderr
    assert "MeshCat" in foreign.read_text()
    for args, message in (
        ([str(tmp_path / "nothing")], "no such results directory"),
        ([str(results_dir), "--port", "0"], "--port: expected a port in 1-65535, got 0"),
        ([str(results_dir), "--speed", "-1"], "expected positive --speed and --fps"),
    ):
        bad = pdrbf("view", *args)
        assert bad.returncode == 2
        assert message in bad.stderr
        assert "Traceback" not in bad.stderr


# ---------------------------------------------------------------------------- the overlay

LABELS = ("PD+G", "PD+G+RBFNN (proposed)")
#: The document title of both pages of the step runs: the experiment, then the controllers.
TITLE = "step: PD+G vs PD+G+RBFNN (proposed)"
#: Two renders show different poses when more than DIFFERENT_PIXELS pixels differ by more
#: than CHANGED (0-1 per channel; the arms sweep thousands of pixels between the scrubbed
#: times); two renders of the same time may differ by SAME_MAX at most (a PNG level or two).
CHANGED = 0.1
DIFFERENT_PIXELS = 500
SAME_MAX = 2.0 / 255.0


def changed_pixels(first: np.ndarray, second: np.ndarray) -> int:
    return int(np.count_nonzero(np.abs(first - second).max(axis=2) > CHANGED))


def scrub_to(page, t: float) -> np.ndarray:
    """Move the page's time slider to ``t`` [s] as a user would (an ``input`` event), wait for
    the readout and a rendered frame, and screenshot the scene with the overlay hidden."""
    page.evaluate(
        "t => { const s = document.getElementById('pdrbf-scrub'); s.value = t;"
        " s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); }",
        t,
    )
    page.wait_for_function(
        "text => document.getElementById('pdrbf-time').textContent === text",
        arg=f"t = {t:.2f} s",
        timeout=10_000,
    )
    return scene_screenshot(page)


def scene_screenshot(page) -> np.ndarray:
    """The 3D scene only: the overlay (whose readout and slider move too) hidden."""
    page.evaluate(
        "() => new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))"
    )
    page.evaluate("document.getElementById('pdrbf-overlay').style.visibility = 'hidden'")
    image = browser.screenshot(page)
    page.evaluate("document.getElementById('pdrbf-overlay').style.visibility = ''")
    return image


def readout(page) -> float:
    text = page.inner_text("#pdrbf-time")
    assert text.startswith("t = "), text
    assert text.endswith(" s"), text
    return float(text[4:-2])


def assert_legend(page):
    assert page.title() == TITLE  # the browser's tab names the experiment and controllers
    legend = page.inner_text("#pdrbf-legend")
    for name in (*LABELS, "desired trajectory"):
        assert name in legend, legend
    swatches = page.eval_on_selector_all(
        "#pdrbf-legend .pdrbf-swatch", "els => els.map(e => getComputedStyle(e).backgroundColor)"
    )
    for swatch, colour in zip(swatches, (BLUE, RED), strict=False):
        assert swatch == "rgb({}, {}, {})".format(*(round(255 * c) for c in colour)), swatches


def test_saved_page_legend_time_and_scrubbing(context, results_dir, tmp_path):
    with Viewer(Recording.load(results_dir)) as viewer:
        page_path = viewer.save_html(tmp_path / "step.html")
    page = context.new_page()
    page.goto(page_path.as_uri())
    page.wait_for_function("window.pdrbf !== undefined && pdrbf.started", timeout=20_000)
    assert_legend(page)
    # Playing at 0.1× (the 2 s run lasts 20 s), the readout advances.
    page.select_option("#pdrbf-speed", "0.1")
    assert page.evaluate("viewer.animator.mixer.timeScale") == pytest.approx(0.1)
    if page.inner_text("#pdrbf-play").startswith("▶"):  # the run had ended: play it again
        page.click("#pdrbf-play")
    first = readout(page)
    page.wait_for_function(
        f"parseFloat(document.getElementById('pdrbf-time').textContent.slice(4)) > {first}",
        timeout=10_000,
    )
    page.click("#pdrbf-play")  # pause
    assert page.inner_text("#pdrbf-play") == "▶ play"
    assert not page.evaluate("viewer.animator.playing")
    early = scrub_to(page, 0.5)
    late = scrub_to(page, 1.8)  # joint 2 has stepped at t = 1 s
    again = scrub_to(page, 0.5)
    page.close()
    assert_arms_drawn(early)
    assert_arms_drawn(late)
    assert changed_pixels(early, late) > DIFFERENT_PIXELS
    assert np.abs(early - again).max() <= SAME_MAX


def test_live_page_legend_follows_python_and_takes_over(context, results_dir):
    with Viewer(Recording.load(results_dir)) as viewer:
        page = context.new_page()
        page.goto(viewer.url)
        assert wait_until(lambda: viewer.connections == 1, timeout=20)
        page.wait_for_function(
            "window.pdrbf !== undefined && viewer.animator.actions.length > 0", timeout=20_000
        )
        assert_legend(page)
        assert page.inner_text("#pdrbf-live") == "live"
        viewer.show(1.25)  # Python drives the page: the readout follows
        page.wait_for_function(
            "document.getElementById('pdrbf-time').textContent === 't = 1.25 s'",
            timeout=10_000,
        )
        following = scene_screenshot(page)
        scrubbed = scrub_to(page, 0.3)  # the page's slider takes over from Python
        assert not page.evaluate("pdrbf.follow")
        viewer.show(1.6)  # ignored while the page plays on its own
        page.wait_for_function("pdrbf.dropped > 0", timeout=10_000)
        assert readout(page) == pytest.approx(0.3)
        page.click("#pdrbf-live")  # follow Python again
        viewer.show(1.6)
        page.wait_for_function(
            "document.getElementById('pdrbf-time').textContent === 't = 1.60 s'",
            timeout=10_000,
        )
        page.close()
    assert_arms_drawn(scrubbed)
    assert changed_pixels(following, scrubbed) > DIFFERENT_PIXELS


def test_overlay_marks_diverged_runs_and_escapes_names(results_dir):
    from dataclasses import replace

    from pdrbf_pin.viewer import overlay_html

    recording = Recording.load(results_dir)
    pdg = recording.runs["pdg"]
    recording.runs = {
        "pdg": replace(pdg, diverged=True, diverged_at=0.75, reason="|q̇| too large"),
        "<b>mine</b>": recording.runs["pdg_rbfnn"],
    }
    page = overlay_html(recording, live=False, autoplay=True)
    assert "PD+G</span> (diverged)" in page
    assert "diverged at t = 0.75 s (|q̇| too large)" in page
    assert "&lt;b&gt;mine&lt;/b&gt;" in page
    assert "<b>mine</b>" not in page


def test_pages_are_titled_with_the_experiment_and_the_controllers(results_dir):
    import re

    with Viewer(Recording.load(results_dir)) as viewer:
        saved, live = viewer.html(), viewer.server.index_page()
    for page in (saved, live):
        assert re.findall(r"<title>(.*?)</title>", page, flags=re.S) == [TITLE]
        assert "MeshCat</title>" not in page


def test_page_title_escapes_names_and_falls_back_to_the_folder(results_dir):
    from pdrbf_pin.viewer import _titled, page_title

    recording = Recording.load(results_dir)
    assert page_title(recording) == TITLE
    recording.runs = {"<b>mine</b>": recording.runs["pdg"], "slotine_li": recording.runs["pdg"]}
    recording.experiment = ""
    assert page_title(recording) == "step: <b>mine</b> vs Slotine–Li"  # the folder's name
    page = _titled("<html><head><title>MeshCat</title></head></html>", page_title(recording))
    assert "<title>step: &lt;b&gt;mine&lt;/b&gt; vs Slotine–Li</title>" in page
    assert (
        _titled("<html><head></head></html>", "x") == "<html><head><title>x</title></head></html>"
    )


def test_bad_frame_rate(results_dir, tmp_path):
    with Viewer(Recording.load(results_dir)) as viewer:
        for fps in (0.0, -1.0, float("nan")):
            with pytest.raises(ViewerError, match=r"^fps: expected a positive frame rate, got"):
                viewer.save_html(tmp_path / "page.html", fps=fps)
    assert not (tmp_path / "page.html").exists()
