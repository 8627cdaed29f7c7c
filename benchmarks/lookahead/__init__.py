"""Issue 12's LOOKAHEAD study: its record builder, the sweep-model gap and the ranking benchmarks."""
