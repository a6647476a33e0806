"""Scoring an ``icemap analyze`` run against ground truth (docs/evaluation.md): simulator truth
or VIAME annotations, the paper's figures beside icemap's.
"""

from icemap.evaluate.run import evaluate, evaluate_run, load_run
from icemap.evaluate.scoring import MatchRules
from icemap.evaluate.truth import Truth, load_truth

__all__ = ["MatchRules", "Truth", "evaluate", "evaluate_run", "load_run", "load_truth"]
