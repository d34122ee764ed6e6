"""Checkers that share nothing with the estimators they check: certificate soundness at scale,
dataset evaluations (above estimators)."""
