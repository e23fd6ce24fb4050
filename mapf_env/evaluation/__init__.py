"""The evaluator: run policies through the env, record every step, write CSV/JSON, plot.

>>> from mapf_env.evaluation import run_episode
>>> record = run_episode(env, policy, seed=0)           # doctest: +SKIP
>>> record.sum_of_costs, record.max_step_runtime_s      # doctest: +SKIP
"""

from mapf_env.evaluation.records import (
    EpisodeRecord,
    StepRecord,
    read_csv,
    read_json,
    save_records,
    steps_path_for,
    write_csv,
    write_json,
)
from mapf_env.evaluation.runner import (
    SELECTIONS,
    evaluate,
    record_episode,
    run_episode,
    selection_kwargs,
    thesis_buckets,
)

__all__ = [
    "SELECTIONS",
    "EpisodeRecord",
    "StepRecord",
    "evaluate",
    "read_csv",
    "read_json",
    "record_episode",
    "run_episode",
    "save_records",
    "selection_kwargs",
    "steps_path_for",
    "thesis_buckets",
    "write_csv",
    "write_json",
]
