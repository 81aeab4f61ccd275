"""How likely a candidate core is a light source: a logistic model of its features.

The model (``LIGHT_MODEL``, a small JSON file in the package) is fitted by ``starfx eval
lightmodel`` on labelled night photos (``starfx.evaluation.lightmodel``): the candidate cores
(``starfx.stages.light_candidates``), sources against non-sources. It holds the feature names
it was fitted on, the range each is clipped to (its 2nd to 98th percentile in the fit: one
odd value weighs no more than a common extreme), their means and spreads, and the
coefficients of the standardised features.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np

from starfx.errors import ConfigError

LIGHT_MODEL = Path(__file__).with_name("models") / "light-sources.json"
CLIP_PERCENT = 2.0  # each feature is clipped to its 2nd-98th percentile of the fit


@cache
def load_model(path: Path = LIGHT_MODEL) -> dict:
    """The fitted model: ``features`` (names), ``low``, ``high``, ``mean``, ``scale``,
    ``intercept``, ``weights``."""
    try:
        model = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise ConfigError(f"{path}: cannot read the light model ({error})") from error
    missing = {"features", "low", "high", "mean", "scale", "intercept", "weights"} - set(model)
    if missing:
        raise ConfigError(f"{path}: not a light model (no {', '.join(sorted(missing))})")
    return model


def source_probability(features: np.ndarray, names: tuple[str, ...], model: dict) -> np.ndarray:
    """P(source) of each row of ``features`` (columns named ``names``), by the model."""
    if not len(features):
        return np.zeros(0)
    try:
        columns = [names.index(name) for name in model["features"]]
    except ValueError as error:
        raise ConfigError(f"the light model needs a feature the stage lacks: {error}") from error
    clipped = np.clip(features[:, columns], model["low"], model["high"])
    standard = (clipped - np.asarray(model["mean"])) / np.asarray(model["scale"])
    logit = model["intercept"] + standard @ np.asarray(model["weights"])
    return 1.0 / (1.0 + np.exp(-np.clip(logit, -40.0, 40.0)))


def fit_logistic(
    features: np.ndarray,
    targets: np.ndarray,
    names: tuple[str, ...],
    l2: float = 1.0,
    sample_weights: np.ndarray | None = None,
) -> dict:
    """A logistic model of ``targets`` (1 source, 0 not) on clipped, standardised ``features``,
    each sample counted by its weight (default 1), by Newton's method with an L2 penalty
    ``l2`` on the weights (not the intercept)."""
    counts = np.ones(len(targets)) if sample_weights is None else np.asarray(sample_weights)
    low, high = np.percentile(features, [CLIP_PERCENT, 100 - CLIP_PERCENT], axis=0)
    features = np.clip(features, low, high)
    mean = features.mean(axis=0)
    scale = features.std(axis=0) + 1e-9
    design = np.column_stack([np.ones(len(features)), (features - mean) / scale])
    penalty = l2 * np.diag(np.r_[0.0, np.ones(design.shape[1] - 1)])
    beta = np.zeros(design.shape[1])
    for _ in range(100):
        p = 1.0 / (1.0 + np.exp(-np.clip(design @ beta, -40.0, 40.0)))
        gradient = design.T @ (counts * (p - targets)) + penalty @ beta
        hessian = (design * (counts * p * (1 - p))[:, None]).T @ design + penalty
        step = np.linalg.solve(hessian, gradient)
        beta -= step
        if np.abs(step).max() < 1e-8:
            break
    return {
        "features": list(names),
        "low": low.tolist(),
        "high": high.tolist(),
        "mean": mean.tolist(),
        "scale": scale.tolist(),
        "intercept": float(beta[0]),
        "weights": beta[1:].tolist(),
    }
