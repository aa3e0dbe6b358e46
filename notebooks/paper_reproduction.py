# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # The paper's step test against Table 4
#
# `make reproduce` runs all four tests and the sensitivity study; this notebook shows the
# mechanics on the step test: run the experiment file, compare with the published table
# (kept as data in `pdrbf_pin.paper`), and look at the one value that does not reproduce.

# %%
from pathlib import Path

from pdrbf_pin.experiments import Experiment, run_experiment
from pdrbf_pin.paper import TABLE4
from pdrbf_pin.reproduction import compare_table

ROOT = Path.cwd() if (Path.cwd() / "urdf").is_dir() else Path.cwd().parent
run = run_experiment(Experiment.load(ROOT / "experiments" / "paper" / "step.toml"))
rows = compare_table(run, TABLE4)
for row in rows:
    diff = f"{row.shown_difference:>9}"  # relative (%), or in pp for a percentage near zero
    flag = "≠" if row.flagged else " "
    values = f"paper {row.paper:8.4g}  ours {row.ours:8.4g} {diff}"
    print(f"{flag} {row.controller:10s} {row.quantity:24s} {values}")

# %% [markdown]
# The PD+G row was used to fit the two unprinted step amplitudes; every other value is an
# out-of-sample check. The proposed controller's θ1 settling time is the clear miss
# (see docs/paper-notes.md).

# %%
within = sum(not row.flagged for row in rows)
print(f"{within}/{len(rows)} values ok (within 5 %; overshoots near zero within 0.05 pp)")
assert within >= 12
