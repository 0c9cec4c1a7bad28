"""Innovation gating thresholds (without importing scipy.stats: ~0.6 s at start-up)."""

from scipy.special import chdtri


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile: ``P(X <= q) = probability`` for ``dof`` degrees of freedom."""
    return float(chdtri(dof, 1.0 - probability))
