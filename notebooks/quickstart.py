# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Quickstart: the paper's arm, one experiment, one plot
#
# Load the 2-DOF arm of the paper from its URDF, check the property the stability proof
# rests on, run PD+G and PD+G+RBFNN on the staggered-step test, and compare them.
# (Open with `jupytext --to notebook notebooks/quickstart.py`, or run it as a script.)

# %%
from pathlib import Path

import numpy as np

from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.model import ArmModel
from pdrbf_pin.verification import check_skew_symmetry

ROOT = Path.cwd() if (Path.cwd() / "urdf").is_dir() else Path.cwd().parent
arm = ArmModel.from_urdf(ROOT / "urdf" / "arm2dof.urdf")
print(arm, "damping B =", arm.damping)

# %% [markdown]
# Pinocchio gives D(q), C(q, q̇) and G(q). Ḋ - 2C must be skew-symmetric:

# %%
report = check_skew_symmetry(arm, samples=50, seed=0)
print(f"max ‖N + Nᵀ‖/‖Ḋ‖ = {report.antisymmetry:.2e} -> {'pass' if report.passed else 'FAIL'}")
assert report.passed

# %% [markdown]
# Run the step test (Section 4.1) with both controllers; `--set`-style overrides work here too.

# %%
experiment = Experiment.load(ROOT / "experiments" / "paper" / "step.toml")
run = run_experiment(experiment)
for name, controller_run in run.runs.items():
    aggregate = controller_run.metrics.aggregate
    print(
        f"{name:10s} ITAE {aggregate.itae:.3f}  ISE {aggregate.ise:.4f}  IAE {aggregate.iae:.3f}"
    )

# %% [markdown]
# The adaptive network learns a torque: τ_NN at the end of the run.

# %%
final_tau_nn = run.runs["pdg_rbfnn"].result.signals["tau_nn"][-1]
print("τ_NN(T) =", np.round(final_tau_nn, 4), "N·m")

# %% [markdown]
# Tracking, error and torque of the proposed controller (a matplotlib figure).

# %%
figure = run.runs["pdg_rbfnn"].result.plot()
assert len(figure.axes) == 6
