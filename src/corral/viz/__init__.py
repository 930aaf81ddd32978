"""Pictures of runs (matplotlib); reads results, knows no engine."""
