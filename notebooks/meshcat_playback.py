# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Watching the runs in meshcat
#
# A `Viewer` serves the scene on 127.0.0.1 from a thread of this kernel (nothing outlives
# it). Open `viewer.url` in a browser and call `viewer.play()`; here we only build the scene,
# pose it, and save a self-contained page that plays offline.

# %%
import tempfile
from pathlib import Path

from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.viewer import Viewer

ROOT = Path.cwd() if (Path.cwd() / "urdf").is_dir() else Path.cwd().parent
experiment = Experiment.load(ROOT / "experiments" / "paper" / "step.toml", ["duration=6.0"])
run = run_experiment(experiment)
plant, _ = experiment.models()
results = {name: controller_run.result for name, controller_run in run.runs.items()}

# %% [markdown]
# `port=None` takes no fixed port: the viewer serves on 7000 if it is free, else on the next
# free port (`viewer.url` says which), so a second kernel or a running `pdrbf view` is no
# obstacle.

# %%
with Viewer.for_result(plant, results, port=None) as viewer:
    print("open", viewer.url, "then viewer.play(speed=1.0)")
    viewer.show(5.5)  # pose both arms (and the ghost) half a second after joint 2's step
    page = viewer.save_html(Path(tempfile.mkdtemp()) / "step.html", fps=20)
print(f"saved {page} ({page.stat().st_size / 1e6:.1f} MB)")
assert page.stat().st_size > 100_000
