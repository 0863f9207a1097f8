"""Test helpers shared by tests and by hand-run checks (fuzzer, output comparison, demo check)."""
