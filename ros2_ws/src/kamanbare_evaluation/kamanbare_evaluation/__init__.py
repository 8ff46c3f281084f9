"""Runs and their evaluation: the runner (scripts/run), the mission driver, the offline loop, the run
metrics, the report and figures, and the scenario matrix."""
