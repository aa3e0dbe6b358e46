"""How the toolkit names controllers and indices to a reader: one map for every table,
figure, legend, page title and report."""

from __future__ import annotations

from collections.abc import Mapping

#: Display names of the built-in controllers, by their key in an experiment file (a key of
#: the user's own is shown as it is).
LABELS = {
    "pd": "PD",
    "pdg": "PD+G",
    "ctc": "computed torque",
    "pdg_rbfnn": "PD+G+RBFNN (proposed)",
    "rbfnn_filtered": "K_d s+Ĝ+RBFNN (eq. 30)",
    "pid": "PID",
    "pidg": "PID+G",
    "pidg_2dof": "2-DOF PID+G",
    "pdg_rbfnn_linear": "PD+G+constant neuron (linear ablation)",
    "adaptive_gravity": "PD+adaptive G",
    "slotine_li": "Slotine–Li",
}
#: Display names of the aggregate indices.
INDEX_LABELS = {"itae": "ITAE", "ise": "ISE", "iae": "IAE", "rmse": "RMSE"}


def label(name: str, labels: Mapping[str, str] | None = None) -> str:
    """The display name of the controller keyed ``name`` in an experiment file: its table's
    own ``label`` where ``labels`` (an experiment's, :meth:`Experiment.labels
    <pdrbf_pin.experiments.Experiment.labels>`) has one, else the built-in name (``"pdg"`` →
    ``"PD+G"``, see :data:`LABELS`); a key of the user's own is shown as it is."""
    if labels is not None and name in labels:
        return labels[name]
    return LABELS.get(name, name)
