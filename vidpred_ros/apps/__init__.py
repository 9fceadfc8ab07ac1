"""What users run end to end: the demo, the planning demo, and the benchmarks."""
