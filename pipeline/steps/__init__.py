"""Command-line steps: each parses arguments, calls the stage's functions, writes outputs."""
