"""Experiments: configuration (:mod:`.config`), runs (:mod:`.runner`), results (:mod:`.results`).

An experiment file is parsed and validated once into an :class:`Experiment`, then built once
into a :class:`Setup` (:meth:`Experiment.build`) that runs, sweeps, tuning, checks and the
viewer take. The file format is described in :mod:`.config`.
"""

from ..controllers.adaptive import FilteredRBFConfig
from ..controllers.computed_torque import ComputedTorqueConfig
from ..controllers.pd import PDConfig
from ..controllers.rbf import RBFNNConfig, expected_error_scale
from .config import (
    DEFAULT_SAMPLES,
    CartesianReferenceConfig,
    CsvReferenceConfig,
    Experiment,
    ExperimentConfig,
    InitialConfig,
    ModelSourceConfig,
    NoDisturbanceConfig,
    Setup,
    SinusoidDisturbanceConfig,
    SinusoidReferenceConfig,
    StepDisturbanceConfig,
    StepReferenceConfig,
    WaypointsReferenceConfig,
    apply_override,
    as_setup,
    parse_value,
    perturbed_arm,
    read_toml,
    step_amplitudes,
)
from .portable import PortableExperiment
from .results import (
    format_table,
    load_results,
    metrics_table,
    metrics_table_notes,
    run_summary_markdown,
    save_run,
)
from .runner import (
    ControllerRun,
    ControllerTask,
    ExperimentRun,
    PlantDraws,
    batch_metrics,
    drawn_plants,
    improvement,
    plant_draws,
    run_controller,
    run_experiment,
    run_experiments,
    run_on_plants,
    run_task,
    sample_count,
)

__all__ = [
    "DEFAULT_SAMPLES",
    "CartesianReferenceConfig",
    "ComputedTorqueConfig",
    "ControllerRun",
    "ControllerTask",
    "CsvReferenceConfig",
    "Experiment",
    "ExperimentConfig",
    "ExperimentRun",
    "FilteredRBFConfig",
    "InitialConfig",
    "ModelSourceConfig",
    "NoDisturbanceConfig",
    "PDConfig",
    "PlantDraws",
    "PortableExperiment",
    "RBFNNConfig",
    "Setup",
    "SinusoidDisturbanceConfig",
    "SinusoidReferenceConfig",
    "StepDisturbanceConfig",
    "StepReferenceConfig",
    "WaypointsReferenceConfig",
    "apply_override",
    "as_setup",
    "batch_metrics",
    "drawn_plants",
    "expected_error_scale",
    "format_table",
    "improvement",
    "load_results",
    "metrics_table",
    "metrics_table_notes",
    "parse_value",
    "perturbed_arm",
    "plant_draws",
    "read_toml",
    "run_controller",
    "run_experiment",
    "run_experiments",
    "run_on_plants",
    "run_summary_markdown",
    "run_task",
    "sample_count",
    "save_run",
    "step_amplitudes",
]
