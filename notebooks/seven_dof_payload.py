# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # A 7-DOF arm with an unknown payload
#
# The Panda (fingers locked) tracks joint sinusoids while carrying 2 kg its controllers do
# not know about: the plant's hand is heavier, the nominal model is the bare arm. Gains come
# from the nominal mass matrix; the RBF inputs are scaled to each joint's expected error.

# %%
from pathlib import Path

import numpy as np

from pdrbf_pin.experiments import Experiment, run_experiment

ROOT = Path.cwd() if (Path.cwd() / "urdf").is_dir() else Path.cwd().parent
experiment = Experiment.load(
    ROOT / "experiments" / "robots" / "panda_payload.toml", ["duration=4.0"]
)
plant, nominal = experiment.models()
extra = sum(i.mass for i in plant.model.inertias) - sum(i.mass for i in nominal.model.inertias)
print(f"{plant.n} DOF; the plant carries {extra:.2f} kg more than the model")

# %%
run = run_experiment(experiment)
for name, controller_run in run.runs.items():
    per_joint = [joint.rmse for joint in controller_run.metrics.joints]
    print(
        f"{name:10s} ITAE {controller_run.metrics.aggregate.itae:7.3f}  RMSE per joint",
        np.round(per_joint, 4),
    )

# %% [markdown]
# The network learns the payload's gravity torque that Ĝ misses: compare the final τ_NN with
# the gravity difference between plant and model at the final pose.

# %%
result = run.runs["pdg_rbfnn"].result
missing = plant.gravity(result.q[-1]) - nominal.gravity(result.q[-1])
print("G_plant - Ĝ at the end:", np.round(missing, 2))
print("τ_NN at the end:       ", np.round(result.signals["tau_nn"][-1], 2))
assert run.runs["pdg_rbfnn"].metrics.aggregate.itae < run.runs["pdg"].metrics.aggregate.itae
