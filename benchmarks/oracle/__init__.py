"""The oracle: LOOKAHEAD with a perfect one-sweep model (bench_oracle.py) and its record."""
