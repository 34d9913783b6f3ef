"""`mechhw metric train` and `make-pairs`: labelled pairs JSON in, metric JSON out (and back)."""

from __future__ import annotations

from pathlib import Path

from mechhw.design import metric
from mechhw.errors import InputError
from mechhw.files import metric as metricfile

__all__ = ["make_pairs", "train_metric"]


def train_metric(pairs_path, out, gamma: float = 1.0, k_reg: float = 1e-3, samples: int = 64) -> metric.Metric:
    """Train the metric weights (paper Sec. 5.2) on a pairs file and write the metric to ``out``."""
    for name, value in (("--gamma", gamma), ("--samples", samples - 3)):
        if not value > 0:
            raise InputError("<command line>", name, "must be positive")
    if k_reg < 0:
        raise InputError("<command line>", "--k-reg", "must be >= 0")
    pairs = metricfile.load_pairs(pairs_path)
    try:
        m = metric.train(pairs, gamma=gamma, k_reg=k_reg, n=samples)
    except metric.TrainingError as e:
        raise InputError(pairs_path, "pairs", str(e)) from e
    metricfile.save_metric(m, out)
    return m


def make_pairs(out, seed: int = 0) -> tuple[metric.PairSet, Path]:
    """Write the synthetic labelled pairs of ``seed`` (the shipped set is seed 0) to ``out``."""
    pairs = metric.make_training_pairs(seed=seed)
    return pairs, metricfile.save_pairs(pairs, out)
