"""Evaluation: the benchmark suites (the seeds' experiments, the mismatch suite, the physical
limit, real recordings), their metrics and the report."""

from payloadid.evaluation.metrics import load_metrics
from payloadid.evaluation.methods import CLASSICAL, Split, evaluate, known_methods
from payloadid.evaluation.report import run_benchmark
from payloadid.evaluation.suites import SIZES, SUITES, Context, Sizes

__all__ = ["CLASSICAL", "Context", "SIZES", "SUITES", "Sizes", "Split", "evaluate", "known_methods",
           "load_metrics", "run_benchmark"]
