"""sandsim test suite (a package, so test modules can share helpers as tests.<module>)."""
