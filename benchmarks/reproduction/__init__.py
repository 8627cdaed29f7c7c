"""The reproduction of the paper's simulation study: its runner, record builder, checks and record."""
