"""Pydantic models of the tools' structured answers (their output schemas)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "BlockBrief", "BlockList", "ParameterInfo", "PortInfo", "BlockDescription", "ModelRef", "ModelList",
    "BlockInfoOut", "ModelSummary", "ExportedModel", "ImportedModel", "AddedBlock", "RemovedBlock",
    "ParametersSet", "Connected", "Disconnected", "ProblemOut", "Validation", "SignalSummary", "SimulationAnswer",
    "SignalData", "Comparison", "FitAnswer", "Eigenvalue", "LinearizationAnswer", "SweepAnswer", "Deleted",
]


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class BlockBrief(_Out):
    name: str
    category: str
    summary: str


class BlockList(_Out):
    count: int
    blocks: list[BlockBrief] | None = Field(None, description="With a category or query: each block's summary.")
    index: dict[str, list[str]] | None = Field(None, description="Without either: block type names by category.")
    categories: list[str] = Field(description="Every category, for filtering with list_blocks(category=...).")


class ParameterInfo(_Out):
    name: str
    type: str
    required: bool
    description: str
    default: Any = None
    unit: str | None = None
    choices: list[Any] | None = None


class PortInfo(_Out):
    name: str
    description: str
    shape: str = "any"


class BlockDescription(_Out):
    name: str
    category: str
    summary: str
    description: str
    parameters: list[ParameterInfo]
    inputs: list[PortInfo]
    outputs: list[PortInfo]
    differentiable: bool
    example: str = Field(description="Python constructor call.")
    example_add_block: dict[str, Any] | None = Field(None, description="Arguments for add_block doing the same.")


class ModelRef(_Out):
    model_id: str
    name: str
    blocks: int
    connections: int


class ModelList(_Out):
    models: list[ModelRef]


class Deleted(_Out):
    model_id: str
    name: str


class BlockInfoOut(_Out):
    name: str
    type: str
    parameters: dict[str, Any]
    inputs: list[str]
    outputs: list[str]
    derived: dict[str, Any] | None = Field(None, description="Values the block computed, e.g. an LQR's gain K.")


class ModelSummary(_Out):
    model_id: str
    name: str
    description: str | None = None
    stop_time: float
    solver: str
    parameters: dict[str, Any] = Field(description="Model-level parameters.")
    blocks: list[BlockInfoOut]
    subsystems: list[str] = Field(description="Names of nested subsystems (export_model shows them in full).")
    connections: list[str] = Field(description="'source -> target' per wire.")
    unconnected_inputs: list[str]


class ExportedModel(_Out):
    model_id: str
    format: str
    content: str


class ImportedModel(_Out):
    model_id: str
    name: str
    blocks: int
    connections: int
    problems: list["ProblemOut"] = Field(description="validate_model's findings; empty means it will simulate.")


class AddedBlock(_Out):
    model_id: str
    block: BlockInfoOut


class RemovedBlock(_Out):
    model_id: str
    removed: str
    removed_connections: list[str]


class ParametersSet(_Out):
    model_id: str
    block: str
    parameters: dict[str, Any] = Field(description="All parameters the block now has (unset ones use defaults).")


class Connected(_Out):
    model_id: str
    connection: str


class Disconnected(_Out):
    model_id: str
    removed: str


class ProblemOut(_Out):
    kind: str
    message: str
    fix: str
    block: str | None = None
    port: str | None = None


class Validation(_Out):
    model_id: str
    ok: bool
    problems: list[ProblemOut]


class SignalSummary(_Out):
    final: float | None = None
    min: float | None = None
    max: float | None = None
    mean: float | None = Field(None, description="Time average over the run.")
    rms: float | None = Field(None, description="Time-weighted root mean square over every sample.")
    std: float | None = Field(None, description="Time-weighted standard deviation.")
    peak_time: float | None = Field(None, description="Time of the largest excursion in the direction of change.")
    crossing_time: float | None = Field(None, description="First time the signal reaches the threshold asked "
                                                          "for (null: never).")
    jumps: int | None = Field(None, description="Instant changes (events, discrete updates).")
    jump_times: list[float | None] | None = Field(None, description="The first 10 jump times.")
    start_time: float | None = Field(None, description="When the signal starts to move (settling counts from "
                                                       "here).")
    settling_time: float | None = Field(None, description="From start_time to staying within 2% of the final "
                                                          "value.")
    overshoot_percent: float | None = None
    rise_time: float | None = Field(None, description="10% to 90% of the change.")
    nonfinite: bool | None = None


class SimulationAnswer(_Out):
    run_id: str
    model_id: str
    stop_time: float
    signals: dict[str, SignalSummary] = Field(description="Per recorded 'block.port' (vectors per component).")
    events: dict[str, int] = Field(description="Events that fired, by 'block.event', with counts.")
    event_times: dict[str, list[float]] = Field(default_factory=dict, description="Their first 10 times.")
    steps: int = Field(description="Accepted solver steps.")
    rejected_steps: int
    samples: int = Field(description="Recorded samples; get_signal returns them downsampled.")
    wall_time_s: float
    recompiled: bool = Field(description="True when this call compiled a new program; a new parameter value "
                                         "reuses the program of the same structure and signals.")


class SignalData(_Out):
    run_id: str
    signal: str
    time: list[float]
    values: list[Any]
    points: int
    total_points: int
    statistics: dict[str, float | None] | None = Field(
        None, description="min, max, mean, rms, std of the window over all its samples (not the downsampled ones).")


class Comparison(_Out):
    run_id: str
    signal: str
    reference: str
    rms_difference: float | None
    max_abs_difference: float | None
    time_of_max_difference: float | None
    mean_difference: float | None
    reference_rms: float | None = Field(None, description="RMS of the reference, to judge the difference by.")
    points: int = Field(description="Samples compared (the reference interpolated at the signal's times).")


class FitAnswer(_Out):
    model_id: str
    parameters: dict[str, Any] = Field(description="Fitted value per 'block.param'.")
    initial: dict[str, Any] = Field(description="Starting value per 'block.param'.")
    loss_initial: float
    loss_final: float
    iterations: int
    simulations: int = Field(description="Simulations run (each with its exact derivatives).")
    converged: bool
    applied: bool
    method: str
    wall_time_s: float


class Eigenvalue(_Out):
    real: float
    imag: float


class LinearizationAnswer(_Out):
    model_id: str
    inputs: list[str]
    outputs: list[str]
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]]
    eigenvalues: list[Eigenvalue]
    stable: bool
    damping_ratios: list[float | None]
    natural_frequencies: list[float | None]


class SweepAnswer(_Out):
    model_id: str
    parameter: str
    values: list[Any] = Field(description="The values swept, in order.")
    table: dict[str, dict[str, list[float | None]]] = Field(
        description="Per signal, per statistic (simulate's summary fields): one entry per value, in the order of "
                    "values; null where it is not defined for that run (e.g. settling_time of a run that did not "
                    "settle). Statistics null for every value are left out.")
    wall_time_s: float


ImportedModel.model_rebuild()
