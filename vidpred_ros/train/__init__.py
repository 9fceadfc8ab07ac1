"""Training, metrics, evaluation and pictures."""
