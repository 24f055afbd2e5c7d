"""Benchmark protocols (in-betweening, text-to-motion), reusable from code; scripts live in benchmarks/."""
