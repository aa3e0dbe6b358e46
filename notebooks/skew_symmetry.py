# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
# ---

# %% [markdown]
# # Ḋ − 2C is skew-symmetric — for the right C
#
# The stability proof (eqs. 27-28) uses xᵀ(Ḋ − 2C)x = 0. We compute Ḋ by finite differences
# of D(q) (independently of C) and check the property for Pinocchio's C on three arms, then
# show that another valid factorisation C′ (same C′q̇) breaks it.

# %%
import numpy as np

from pdrbf_pin.model import ArmModel
from pdrbf_pin.verification import check_skew_symmetry, counterexample_coriolis

for robot in ("double_pendulum", "ur5", "panda"):
    arm = ArmModel.from_robot(robot)
    report = check_skew_symmetry(arm, samples=30, seed=0)
    residual = f"max ‖N+Nᵀ‖/‖Ḋ‖ = {report.antisymmetry:.1e}"
    print(f"{robot:16s} {arm.n} DOF  {residual}  pass={report.passed}")
    assert report.passed

# %% [markdown]
# A counterexample: C′ = C + e₁wᵀ with w ⊥ q̇ gives the same Coriolis torque C′q̇ = Cq̇, yet
# Ḋ − 2C′ is not skew-symmetric — the property belongs to the Christoffel C.

# %%
arm = ArmModel.from_robot("ur5")
c_prime = counterexample_coriolis(arm)
rng = np.random.default_rng(1)
q, v = arm.sample_configuration(rng), rng.uniform(-1, 1, arm.n)
print("‖(C′ - C)q̇‖ =", np.linalg.norm((c_prime(q, v) - arm.coriolis_matrix(q, v)) @ v))
bad = check_skew_symmetry(arm, samples=10, coriolis=c_prime, label="C′")
print(f"C′: max ‖N+Nᵀ‖/‖Ḋ‖ = {bad.antisymmetry:.2f}  pass={bad.passed}")
assert not bad.passed
