"""The in-betweening benchmark, in four parts:

* :mod:`~mofusion.evaluation.inbetween.protocol`: the LaFAN1 protocol (windows, normalisation,
  Zero-Vel and Interp, scoring with the torchmetrics);
* :mod:`~mofusion.evaluation.inbetween.datasets`: benchmark clips of any registered source;
* :mod:`~mofusion.evaluation.inbetween.methods`: fine-tuned models as methods (and the manual
  retargeting baseline);
* :mod:`~mofusion.evaluation.inbetween.report`: seeds, bootstrap intervals, tables, the one writer.
"""

from mofusion.evaluation.inbetween.datasets import bandai_clips, facing_rule, lafan1_clips, source_clips
from mofusion.evaluation.inbetween.methods import (BASELINES, interpolation_blended, manual_method, manual_plans,
                                                   model_method, query_features, query_motions, score_model)
from mofusion.evaluation.inbetween.protocol import (LENGTHS, METHODS, N_PAST, Benchmark, ClipArrays, InbetweenQuery,
                                                    Method, as_quats, boundary_discontinuity, clip_arrays, continuous,
                                                    evaluate_baselines, interpolation, lafan1_forward, lafan1_slerp,
                                                    normalise, quat_fk, windows, zero_velocity)
from mofusion.evaluation.inbetween.report import (bootstrap_improvement, improvement_lines, markdown_table,
                                                  mean_over_seeds, save_results, write_report)

__all__ = [
    "BASELINES", "LENGTHS", "METHODS", "N_PAST", "Benchmark", "ClipArrays", "InbetweenQuery", "Method", "as_quats",
    "bandai_clips", "bootstrap_improvement", "boundary_discontinuity", "clip_arrays", "continuous",
    "evaluate_baselines", "facing_rule", "improvement_lines", "interpolation", "interpolation_blended",
    "lafan1_clips", "lafan1_forward", "lafan1_slerp", "manual_method", "manual_plans", "markdown_table",
    "mean_over_seeds", "model_method", "normalise", "quat_fk", "query_features", "query_motions", "save_results",
    "score_model", "source_clips", "windows", "write_report", "zero_velocity",
]
