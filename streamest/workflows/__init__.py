"""Workflows that run the estimators and compare, diagnose, or repeat them: compare, consistency,
the tumbling report, the residual diagnosis, campaigns. report/ renders what they return."""
